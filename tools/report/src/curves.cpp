#include "silotwin/report/curves.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace silotwin::report {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}

HeightBins HeightBins::Covering(double h_min_mm, double h_max_mm, double width_mm) {
  HeightBins bins;
  bins.width_mm = width_mm;
  bins.lower_mm = std::floor(h_min_mm / width_mm) * width_mm;
  const double upper =
      std::max(bins.lower_mm + width_mm, std::ceil(h_max_mm / width_mm) * width_mm);
  bins.count = static_cast<std::size_t>(std::llround((upper - bins.lower_mm) / width_mm));
  // h_max on an edge belongs to the bin above it: one more bin so that it is covered.
  if (h_max_mm >= bins.lower_mm + static_cast<double>(bins.count) * width_mm) ++bins.count;
  return bins;
}

std::vector<double> HeightBins::centers_mm() const {
  std::vector<double> c(count);
  for (std::size_t i = 0; i < count; ++i) c[i] = center_mm(i);
  return c;
}

std::optional<std::size_t> HeightBins::index(double h_mm) const {
  if (!std::isfinite(h_mm)) return std::nullopt;
  const double i = std::floor((h_mm - lower_mm) / width_mm);
  if (i < 0 || i >= static_cast<double>(count)) return std::nullopt;
  return static_cast<std::size_t>(i);
}

std::vector<double> BinMeans(const HeightBins& bins, std::span<const double> h_mm,
                             std::span<const double> y) {
  std::vector<double> sum(bins.count, 0.0);
  std::vector<int> n(bins.count, 0);
  const std::size_t samples = std::min(h_mm.size(), y.size());
  for (std::size_t k = 0; k < samples; ++k) {
    if (!std::isfinite(y[k])) continue;
    if (auto i = bins.index(h_mm[k])) {
      sum[*i] += y[k];
      ++n[*i];
    }
  }
  std::vector<double> mean(bins.count, kNaN);
  for (std::size_t i = 0; i < bins.count; ++i)
    if (n[i] > 0) mean[i] = sum[i] / n[i];
  return mean;
}

RepeatStatistics AcrossRepeats(const std::vector<std::vector<double>>& per_repeat) {
  const std::size_t count = per_repeat.empty() ? 0 : per_repeat.front().size();
  RepeatStatistics s{std::vector<double>(count, kNaN), std::vector<double>(count, kNaN),
                     std::vector<int>(count, 0)};
  for (std::size_t i = 0; i < count; ++i) {
    double sum = 0;
    int n = 0;
    for (const auto& r : per_repeat)
      if (std::isfinite(r[i])) sum += r[i], ++n;
    s.repeats[i] = n;
    if (n == 0) continue;
    s.mean[i] = sum / n;
    if (n < 2) continue;
    double squares = 0;
    for (const auto& r : per_repeat)
      if (std::isfinite(r[i])) squares += (r[i] - s.mean[i]) * (r[i] - s.mean[i]);
    s.std[i] = std::sqrt(squares / (n - 1));
  }
  return s;
}

std::optional<FlowingSpan> FindFlowingSpan(std::span<const double> h_mm,
                                           std::span<const double> Q_per_s) {
  const std::size_t samples = std::min(h_mm.size(), Q_per_s.size());
  std::vector<double> positive;
  for (std::size_t k = 0; k < samples; ++k)
    if (std::isfinite(Q_per_s[k]) && std::isfinite(h_mm[k]) && Q_per_s[k] > 0)
      positive.push_back(Q_per_s[k]);
  if (positive.empty()) return std::nullopt;
  auto middle = positive.begin() + static_cast<std::ptrdiff_t>(positive.size() / 2);
  std::nth_element(positive.begin(), middle, positive.end());
  const double threshold = 0.5 * *middle;

  std::optional<std::size_t> first, last;
  for (std::size_t k = 0; k < samples; ++k) {
    if (!(std::isfinite(h_mm[k]) && Q_per_s[k] >= threshold)) continue;  // NaN compares false
    if (!first) first = k;
    last = k;
  }
  const double a = h_mm[*first], b = h_mm[*last];
  return FlowingSpan{std::min(a, b), std::max(a, b)};
}

std::optional<FlowingSpan> Intersect(const FlowingSpan& a, const FlowingSpan& b) {
  FlowingSpan s{std::max(a.h_bottom_mm, b.h_bottom_mm), std::min(a.h_top_mm, b.h_top_mm)};
  if (s.h_bottom_mm >= s.h_top_mm) return std::nullopt;
  return s;
}

std::optional<double> TimeAtHeight(std::span<const double> t_s, std::span<const double> h_mm,
                                   double h_target_mm) {
  const std::size_t samples = std::min(t_s.size(), h_mm.size());
  std::optional<std::size_t> previous;  // the last finite sample above the target
  for (std::size_t k = 0; k < samples; ++k) {
    if (!std::isfinite(t_s[k]) || !std::isfinite(h_mm[k])) continue;
    if (h_mm[k] > h_target_mm) {
      previous = k;
      continue;
    }
    if (h_mm[k] == h_target_mm) return t_s[k];
    if (!previous) return std::nullopt;  // starts below the target: it never falls to it
    const double h0 = h_mm[*previous], h1 = h_mm[k];
    const double t0 = t_s[*previous], t1 = t_s[k];
    return t0 + (t1 - t0) * (h0 - h_target_mm) / (h0 - h1);
  }
  return std::nullopt;
}

FlowComparison CompareFlow(const HeightBins& bins, const std::vector<double>& Q_measured,
                           const std::vector<double>& Q_simulated, const FlowingSpan& span) {
  FlowComparison c;
  c.relative.assign(bins.count, kNaN);
  double squares = 0;
  for (std::size_t i = 0; i < bins.count && i < Q_measured.size() && i < Q_simulated.size(); ++i) {
    const double lo = bins.lower_mm + static_cast<double>(i) * bins.width_mm;
    if (lo < span.h_bottom_mm || lo + bins.width_mm > span.h_top_mm) continue;
    const double qm = Q_measured[i], qs = Q_simulated[i];
    if (!std::isfinite(qm) || !std::isfinite(qs) || qm <= 0) continue;
    const double r = (qs - qm) / qm;
    c.relative[i] = r;
    squares += r * r;
    c.max_abs_relative = std::max(c.max_abs_relative, std::abs(r));
    if (c.bins_compared++ == 0) c.h_bottom_mm = lo;
    c.h_top_mm = lo + bins.width_mm;
  }
  if (c.bins_compared > 0)
    c.rms_relative = std::sqrt(squares / static_cast<double>(c.bins_compared));
  return c;
}

}  // namespace silotwin::report
