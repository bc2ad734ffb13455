// Progress display for long work. Shown on stderr only when stderr is a terminal and the user did
// not ask for --quiet, so piped or redirected output is never garbled by carriage returns.
#pragma once

#include <chrono>
#include <string>

namespace silotwin {

// Global switch set by the CLI's --quiet.
void SetQuiet(bool quiet);
bool Quiet();

class Progress {
 public:
  // `total` in the caller's units (steps, frames, seconds of simulated time); 0 if unknown.
  Progress(std::string label, double total);
  ~Progress();  // ends the line if anything was drawn
  // Redraws at most 5 times a second; `detail` is appended ("t = 0.12 s, 2.1e6 p-steps/s").
  void update(double done, const std::string& detail = "");
  void finish(const std::string& detail = "");
  bool enabled() const { return enabled_; }
  double elapsed_s() const;

 private:
  std::string label_;
  double total_;
  bool enabled_;
  bool drawn_ = false;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
};

}  // namespace silotwin
