// The report's comparisons of curves along the column height h.
//
// Every curve of a report is put on one set of equal-width height cells (core/curves.hpp: the
// cells, the cell means, the flowing part and the repeats' average are the project's one rule for
// each), so measured repeats, their mean and the simulations are compared cell by cell at the
// same heights (the samples of a video and of a DEM run never coincide in h). Nothing here knows
// about files: spans of samples in, numbers out.
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <vector>

#include "silotwin/core/curves.hpp"

namespace silotwin::report {

// The first time the column height falls to h_target (linear between the two samples that
// bracket it, or a sample exactly at it); nullopt if it never does, or if the first sample is
// already below it.
std::optional<double> TimeAtHeight(std::span<const double> t_s, std::span<const double> h_mm,
                                   double h_target_mm);

// Relative difference of a simulated against a measured flow rate, cell by cell, over the cells
// that lie entirely inside `span` and where both curves have data.
struct FlowComparison {
  std::vector<double> relative;  // (Q_sim - Q_meas) / Q_meas per cell, NaN where not compared
  std::size_t bins_compared = 0;
  double rms_relative = 0;      // sqrt(mean(relative^2)) over the compared cells
  double max_abs_relative = 0;  // max |relative| over the compared cells
  // The heights the compared cells cover, from the lower edge of the lowest to the upper edge of
  // the highest (0, 0 if none is compared).
  double h_bottom_mm = 0;
  double h_top_mm = 0;
};
FlowComparison CompareFlow(const HeightCells& cells, const std::vector<double>& Q_measured,
                           const std::vector<double>& Q_simulated, const HeightSpan& span);

}  // namespace silotwin::report
