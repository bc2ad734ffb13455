// The clocks of a run. Wall time paces progress lines and checkpoints; CPU time gives the speed
// figures per CPU-second, which the load of a shared machine leaves nearly untouched where
// wall-clock rates halve: the process's (all its threads), or the calling thread's alone for a
// one-thread run beside others in one process (CpuClock::kThread).
#pragma once

#include <chrono>
#include <ctime>

#include "silotwin/twin/simulate.hpp"

namespace silotwin::twin {

using Clock = std::chrono::steady_clock;

inline double CpuSeconds(CpuClock clock = CpuClock::kProcess) {
  timespec t{};
  clock_gettime(clock == CpuClock::kThread ? CLOCK_THREAD_CPUTIME_ID : CLOCK_PROCESS_CPUTIME_ID,
                &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

}  // namespace silotwin::twin
