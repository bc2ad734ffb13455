// The two kinds of failure a silotwin command can end with, and the exit status each maps to.
//
// InputError: the user's input (arguments, a file, a frame) breaks a rule. The message names the
// file, key or frame and the rule. Exit status 2.
// RunError: the input was valid but the work failed at run time (a watchdog fired, a write failed).
// Exit status 1.
#pragma once

#include <stdexcept>
#include <string>

namespace silotwin {

class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class RunError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr int kExitOk = 0;
inline constexpr int kExitRunFailure = 1;
inline constexpr int kExitBadInput = 2;

}  // namespace silotwin
