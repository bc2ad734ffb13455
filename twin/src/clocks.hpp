// The two clocks of a run. Wall time paces progress lines and checkpoints; the process's CPU
// time, all threads together, gives the speed figures per CPU-second, which the load of a shared
// machine leaves nearly untouched where wall-clock rates halve.
#pragma once

#include <chrono>
#include <ctime>

namespace silotwin::twin {

using Clock = std::chrono::steady_clock;

inline double ProcessCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

}  // namespace silotwin::twin
