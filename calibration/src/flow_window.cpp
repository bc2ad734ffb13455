#include "silotwin/calibration/flow_window.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include <fmt/format.h>

#include "silotwin/core/curves.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::calib {

std::string FlowWindow::describe() const {
  return fmt::format("t = {:.4g} .. {:.4g} s (rows {}..{}, {})", t_begin_s, t_end_s, begin,
                     end == 0 ? 0 : end - 1, user_chosen ? "user window" : "default window");
}

FlowWindow SelectFlowWindow(const Run& run, const WindowOptions& options) {
  const std::size_t rows = run.rows();
  if (rows == 0) throw InputError(fmt::format("{}: the run has no samples", run.name));
  const auto& t = run.at("t_s").values;
  const auto& q = run.at("Q_per_s").values;
  for (std::size_t i = 1; i < rows; ++i)
    if (!(t[i] > t[i - 1]))
      throw InputError(
          fmt::format("{}: t_s must increase (row {}: {} after {})", run.name, i, t[i], t[i - 1]));

  FlowWindow w;
  const bool user_time = options.t_begin_s || options.t_end_s;
  const bool user_height = options.h_low_mm || options.h_high_mm;
  if (user_time || user_height) {
    w.user_chosen = true;
    const double t0 = options.t_begin_s.value_or(-INFINITY);
    const double t1 = options.t_end_s.value_or(INFINITY);
    const double h0 = options.h_low_mm.value_or(-INFINITY);
    const double h1 = options.h_high_mm.value_or(INFINITY);
    if (!(t0 < t1))
      throw InputError(
          fmt::format("{}: window start {} s is not before its end {} s", run.name, t0, t1));
    if (!(h0 < h1))
      throw InputError(
          fmt::format("{}: window h_low {} mm is not below h_high {} mm", run.name, h0, h1));
    const std::vector<double>* h = user_height ? &run.at("h_mm").values : nullptr;
    auto inside = [&](std::size_t i) {
      return t[i] >= t0 && t[i] <= t1 && (!h || ((*h)[i] >= h0 && (*h)[i] <= h1));
    };
    std::size_t i = 0;
    while (i < rows && !inside(i)) ++i;
    w.begin = i;
    while (i < rows && inside(i)) ++i;
    w.end = i;
    if (w.size() == 0)
      throw InputError(
          fmt::format("{}: the chosen window holds no samples (the run covers t = {} .. "
                      "{} s)",
                      run.name, t.front(), t.back()));
  } else {
    const auto flowing = FindFlowingPart(run.at("h_mm").values, q);
    if (!flowing)
      throw InputError(
          fmt::format("{}: Q_per_s is never positive: the run has no flowing part", run.name));
    const std::size_t first = flowing->first, last = flowing->last;
    const double cut = options.transient_fraction * (t[last] - t[first]);
    const double t0 = t[first] + cut, t1 = t[last] - cut;
    std::size_t i = first;
    while (i <= last && t[i] < t0) ++i;
    w.begin = i;
    while (i <= last && t[i] <= t1) ++i;
    w.end = i;
    if (w.size() < options.min_samples)
      throw InputError(fmt::format(
          "{}: only {} samples remain once the transients are cut (flowing t = {:.4g} .. {:.4g} s, "
          "{:.0f} % cut at each end); at least {} are needed — the run is all transient",
          run.name, w.size(), t[first], t[last], 100 * options.transient_fraction,
          options.min_samples));
  }
  if (w.size() < options.min_samples)
    throw InputError(fmt::format("{}: the window holds only {} samples; at least {} are needed",
                                 run.name, w.size(), options.min_samples));
  w.t_begin_s = t[w.begin];
  w.t_end_s = t[w.end - 1];
  return w;
}

MeanWithError BatchMean(std::span<const double> values, std::size_t blocks) {
  const std::size_t n = values.size();
  if (blocks < 2 || n < 2 * blocks)
    throw InputError(
        fmt::format("a batch-means error over {} blocks needs at least {} samples, got {}", blocks,
                    2 * blocks, n));
  double total = 0;
  for (double v : values) total += v;
  MeanWithError m;
  m.samples = n;
  m.mean = total / static_cast<double>(n);
  // Blocks of (nearly) equal length; each block mean weighted by its length.
  double sum_sq = 0;
  for (std::size_t b = 0; b < blocks; ++b) {
    const std::size_t lo = b * n / blocks, hi = (b + 1) * n / blocks;
    double s = 0;
    for (std::size_t i = lo; i < hi; ++i) s += values[i];
    const double len = static_cast<double>(hi - lo);
    const double dev = s / len - m.mean;
    sum_sq += len * dev * dev;
  }
  // Var(block mean) ~ sigma_b^2 / len, so the weighted sum estimates (blocks-1) Var(x)*tau; the
  // mean's variance is that over n.
  const double variance_of_mean =
      sum_sq / (static_cast<double>(blocks - 1) * static_cast<double>(n));
  m.std_error = std::sqrt(variance_of_mean);
  return m;
}

}  // namespace silotwin::calib
