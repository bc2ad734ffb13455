// The process's CPU time, all threads together: the speed figures per CPU-second, which the load
// of a shared machine leaves nearly untouched where wall-clock rates halve.
#pragma once

#include <ctime>

namespace silotwin::twin {

inline double ProcessCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

}  // namespace silotwin::twin
