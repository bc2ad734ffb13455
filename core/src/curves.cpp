#include "silotwin/core/curves.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "silotwin/core/statistics.hpp"

namespace silotwin {

// ---- cells -------------------------------------------------------------------------------------

HeightCells HeightCells::Covering(double h_min_mm, double h_max_mm, double width_mm) {
  HeightCells cells;
  cells.width_mm = width_mm;
  cells.lower_mm = std::floor(h_min_mm / width_mm) * width_mm;
  const double upper =
      std::max(cells.lower_mm + width_mm, std::ceil(h_max_mm / width_mm) * width_mm);
  cells.count = static_cast<std::size_t>(std::llround((upper - cells.lower_mm) / width_mm));
  // h_max on an edge belongs to the cell above it: one more cell so that it is covered.
  if (h_max_mm >= cells.lower_edge_mm(cells.count)) ++cells.count;
  cells.upper_mm = cells.lower_edge_mm(cells.count);
  return cells;
}

HeightCells HeightCells::Spanning(double bottom_mm, double top_mm, std::size_t count) {
  HeightCells cells;
  cells.lower_mm = bottom_mm;
  cells.upper_mm = top_mm;
  cells.count = count;
  cells.width_mm = (top_mm - bottom_mm) / static_cast<double>(count);
  cells.closed_top = true;
  return cells;
}

std::vector<double> HeightCells::centers_mm() const {
  std::vector<double> c(count);
  for (std::size_t i = 0; i < count; ++i) c[i] = center_mm(i);
  return c;
}

std::optional<std::size_t> HeightCells::index(double h_mm) const {
  if (!(h_mm >= lower_mm && (h_mm < upper_mm || (closed_top && h_mm == upper_mm))))
    return std::nullopt;  // also NaN
  // The clamp keeps a sample just below the top in the top cell whatever the rounding.
  return std::min(count - 1, static_cast<std::size_t>((h_mm - lower_mm) / width_mm));
}

// ---- a curve on cells --------------------------------------------------------------------------

CellMeans MeansInCells(const HeightCells& cells, std::span<const double> h_mm,
                       std::span<const double> y, std::span<const double> y_err,
                       std::span<const double> t_s) {
  const std::size_t n_cells = cells.count;
  const std::size_t rows = std::min(h_mm.size(), y.size());
  constexpr std::size_t kOutside = std::numeric_limits<std::size_t>::max();
  std::vector<std::size_t> cell_of(rows, kOutside);
  CellMeans m;
  m.mean.assign(n_cells, 0.0);
  m.h_mm.assign(n_cells, 0.0);
  m.t_s.assign(n_cells, 0.0);
  m.samples.assign(n_cells, 0);
  std::vector<double> err_sum(n_cells, 0.0);
  const bool with_err = !y_err.empty(), with_t = !t_s.empty();
  for (std::size_t i = 0; i < rows; ++i) {
    if (!std::isfinite(y[i])) continue;
    const auto c = cells.index(h_mm[i]);
    if (!c) continue;
    cell_of[i] = *c;
    m.mean[*c] += y[i];
    m.h_mm[*c] += h_mm[i];
    if (with_t) m.t_s[*c] += t_s[i];
    if (with_err) err_sum[*c] += y_err[i];
    ++m.samples[*c];
  }
  std::size_t filled = 0;
  for (std::size_t c = 0; c < n_cells; ++c) {
    if (m.samples[c] == 0) {
      m.mean[c] = m.h_mm[c] = m.t_s[c] = kNaN;
      continue;
    }
    ++filled;
    const auto n = static_cast<double>(m.samples[c]);
    m.mean[c] /= n;
    m.h_mm[c] /= n;
    m.t_s[c] = with_t ? m.t_s[c] / n : kNaN;
  }
  // Scatter about the cell means and its lag-one autocorrelation, pooled over the cells.
  double ss = 0, lag = 0;
  std::size_t n = 0, pairs = 0;
  for (std::size_t i = 0; i < rows; ++i) {
    if (cell_of[i] == kOutside) continue;
    const double d = y[i] - m.mean[cell_of[i]];
    ss += d * d;
    ++n;
    if (i + 1 < rows && cell_of[i + 1] == cell_of[i]) {
      lag += d * (y[i + 1] - m.mean[cell_of[i]]);
      ++pairs;
    }
  }
  const double variance = n > filled ? ss / static_cast<double>(n - filled) : 0.0;
  const double rho =
      (pairs > 0 && ss > 0)
          ? std::clamp(lag / static_cast<double>(pairs) / (ss / static_cast<double>(n)), 0.0, 0.95)
          : 0.0;
  m.error.assign(n_cells, kNaN);
  for (std::size_t c = 0; c < n_cells; ++c) {
    if (m.samples[c] == 0) continue;
    const double n_eff = static_cast<double>(m.samples[c]) * (1 - rho) / (1 + rho);
    const double per_sample =
        with_err ? err_sum[c] / static_cast<double>(m.samples[c]) : std::sqrt(variance);
    m.error[c] = per_sample / std::sqrt(std::max(1.0, n_eff));
  }
  return m;
}

// ---- repeats -----------------------------------------------------------------------------------

RepeatAverage AcrossRepeats(std::span<const CellMeans> repeats) {
  const std::size_t count = repeats.empty() ? 0 : repeats.front().mean.size();
  RepeatAverage a;
  CellMeans& m = a.mean;
  m.mean.assign(count, kNaN);
  m.error.assign(count, kNaN);
  m.h_mm.assign(count, kNaN);
  m.t_s.assign(count, kNaN);
  m.samples.assign(count, 0);
  a.spread.assign(count, kNaN);
  a.repeats.assign(count, 0);
  // A repeat without a column (errors, heights, times) leaves it NaN in the average.
  auto at = [](const std::vector<double>& v, std::size_t i) { return i < v.size() ? v[i] : kNaN; };
  for (std::size_t i = 0; i < count; ++i) {
    double sum = 0, var = 0, h = 0, t = 0;
    std::size_t samples = 0;
    int n = 0;
    for (const CellMeans& r : repeats) {
      if (!std::isfinite(r.mean[i])) continue;
      sum += r.mean[i];
      var += at(r.error, i) * at(r.error, i);
      h += at(r.h_mm, i);
      t += at(r.t_s, i);
      samples += i < r.samples.size() ? r.samples[i] : 0;
      ++n;
    }
    a.repeats[i] = n;
    m.samples[i] = samples;
    if (n == 0) continue;
    m.mean[i] = sum / n;
    m.error[i] = std::sqrt(var) / n;
    m.h_mm[i] = h / n;
    m.t_s[i] = t / n;
    if (n < 2) continue;
    double squares = 0;
    for (const CellMeans& r : repeats)
      if (std::isfinite(r.mean[i])) squares += (r.mean[i] - m.mean[i]) * (r.mean[i] - m.mean[i]);
    a.spread[i] = std::sqrt(squares / (n - 1));
  }
  return a;
}

RepeatAverage AcrossRepeats(const std::vector<std::vector<double>>& values) {
  std::vector<CellMeans> repeats(values.size());
  for (std::size_t r = 0; r < values.size(); ++r) repeats[r].mean = values[r];
  return AcrossRepeats(repeats);
}

// ---- the flowing part --------------------------------------------------------------------------

std::optional<HeightSpan> Intersect(const HeightSpan& a, const HeightSpan& b) {
  HeightSpan s{std::max(a.h_bottom_mm, b.h_bottom_mm), std::min(a.h_top_mm, b.h_top_mm)};
  if (s.h_bottom_mm >= s.h_top_mm) return std::nullopt;
  return s;
}

namespace {

// Each sample's share of the height the curve covers: its distance to the next sample with a
// finite h (the last one: to the previous), 0 for a sample without h.
std::vector<double> HeightWeights(std::span<const double> h_mm, std::size_t samples) {
  std::vector<double> w(samples, 0.0);
  std::optional<std::size_t> previous;
  for (std::size_t k = 0; k < samples; ++k) {
    if (!std::isfinite(h_mm[k])) continue;
    if (previous) w[*previous] = std::abs(h_mm[k] - h_mm[*previous]);
    previous = k;
  }
  // The last finite sample weighs what the one before it does.
  if (previous) {
    std::optional<std::size_t> before;
    for (std::size_t k = 0; k < *previous; ++k)
      if (std::isfinite(h_mm[k])) before = k;
    if (before) w[*previous] = w[*before];
  }
  return w;
}

// The weighted median: the smallest value at which the cumulative weight passes half the total.
// Equal weights give the plain (upper) median, value n/2 of the sorted n.
double WeightedMedian(std::vector<std::pair<double, double>> value_weight) {
  std::sort(value_weight.begin(), value_weight.end());
  double total = 0;
  for (const auto& [v, w] : value_weight) total += w;
  if (!(total > 0)) {  // no sample spans any height: every one weighs the same
    for (auto& [v, w] : value_weight) w = 1;
    total = static_cast<double>(value_weight.size());
  }
  double cumulative = 0;
  for (const auto& [v, w] : value_weight) {
    cumulative += w;
    if (2 * cumulative > total) return v;
  }
  return value_weight.back().first;
}

}  // namespace

std::optional<FlowingPart> FindFlowingPart(std::span<const double> h_mm,
                                           std::span<const double> Q_per_s) {
  const std::size_t samples = std::min(h_mm.size(), Q_per_s.size());
  const std::vector<double> weight = HeightWeights(h_mm, samples);
  std::vector<std::pair<double, double>> positive;
  for (std::size_t k = 0; k < samples; ++k)
    if (std::isfinite(Q_per_s[k]) && std::isfinite(h_mm[k]) && Q_per_s[k] > 0)
      positive.emplace_back(Q_per_s[k], weight[k]);
  if (positive.empty()) return std::nullopt;
  const double threshold = 0.5 * WeightedMedian(std::move(positive));

  std::optional<std::size_t> first, last;
  for (std::size_t k = 0; k < samples; ++k) {
    if (!(std::isfinite(h_mm[k]) && Q_per_s[k] >= threshold)) continue;  // NaN compares false
    if (!first) first = k;
    last = k;
  }
  const double a = h_mm[*first], b = h_mm[*last];
  return FlowingPart{*first, *last, {std::min(a, b), std::max(a, b)}};
}

}  // namespace silotwin
