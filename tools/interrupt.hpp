// Ctrl-C and SIGTERM as a flag that long commands poll (simulate, sweep): their runs save their
// state and stop. The handlers are installed for the guard's lifetime.
#pragma once

#include <atomic>

namespace silotwin::cli {

class InterruptGuard {
 public:
  InterruptGuard();   // SIGINT and SIGTERM set the flag
  ~InterruptGuard();  // the default handlers again
  InterruptGuard(const InterruptGuard&) = delete;
  InterruptGuard& operator=(const InterruptGuard&) = delete;
  const std::atomic<bool>* flag() const;
};

}  // namespace silotwin::cli
