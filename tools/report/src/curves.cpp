#include "silotwin/report/curves.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "silotwin/core/statistics.hpp"

namespace silotwin::report {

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

FlowComparison CompareFlow(const HeightCells& bins, const std::vector<double>& Q_measured,
                           const std::vector<double>& Q_simulated, const HeightSpan& span) {
  FlowComparison c;
  c.relative.assign(bins.count, kNaN);
  double squares = 0;
  for (std::size_t i = 0; i < bins.count && i < Q_measured.size() && i < Q_simulated.size(); ++i) {
    const double lo = bins.lower_edge_mm(i);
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
