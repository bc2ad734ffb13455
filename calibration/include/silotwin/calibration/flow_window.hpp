// The part of a discharge that a fit uses, and the mean flow rate over it with an honest error.
//
// The default window is the run's flowing part (core/curves.hpp: from the first to the last sample
// whose Q_per_s reaches half its median along h, the rule the tracker and the report use too)
// with `transient_fraction` of its duration cut at each end: the start-up after the plug is pulled
// and the final collapse of the column are transients, not the law being fitted. A user window in
// time and/or column height replaces the default one (and is intersected when both are given).
// Every failure is an InputError naming the run and the rule.
//
// The mean over a window comes with the batch-means standard error: the window is cut into
// `blocks` contiguous blocks and the scatter of the block means gives the error. Unlike the naive
// sd / sqrt(n), it stays honest when neighbouring samples are correlated (a sliding-window Q is),
// as long as a block is longer than the correlation time.
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <string>

#include "silotwin/core/timeseries.hpp"

namespace silotwin::calib {

struct WindowOptions {
  std::optional<double> t_begin_s, t_end_s;   // user window in time
  std::optional<double> h_low_mm, h_high_mm;  // user window in column height (needs h_mm)
  double transient_fraction = 0.15;  // of the flowing duration cut at each end (default window)
  std::size_t min_samples = 40;      // fewer samples in the window is an error
};

// Rows [begin, end) of a run.
struct FlowWindow {
  std::size_t begin = 0;
  std::size_t end = 0;
  double t_begin_s = 0;
  double t_end_s = 0;
  bool user_chosen = false;
  std::size_t size() const { return end - begin; }
  std::string describe() const;  // "t = 1.2 .. 7.9 s (rows 30..197)"
};

// Needs t_s, Q_per_s and h_mm. Throws InputError "<run>: ..." for an empty run, a run that never
// flows, a window that holds no or too few samples, a user window that is inverted or lies outside
// the run.
FlowWindow SelectFlowWindow(const Run& run, const WindowOptions& options = {});

struct MeanWithError {
  double mean = 0;
  double std_error = 0;
  std::size_t samples = 0;
};

// Batch-means estimate; needs at least 2 samples per block (InputError otherwise).
MeanWithError BatchMean(std::span<const double> values, std::size_t blocks = 20);

}  // namespace silotwin::calib
