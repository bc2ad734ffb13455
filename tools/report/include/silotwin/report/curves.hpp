// Curve analysis for comparing runs along the column height h.
//
// Every curve of a report is reduced onto one set of equal-width height bins, so measured repeats,
// their mean and the simulations are compared bin by bin at the same heights (the samples of a
// video and of a DEM run never coincide in h). Nothing here knows about files: spans of samples in,
// numbers out. Non-finite samples (a tracker's window edges) are skipped everywhere.
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <vector>

namespace silotwin::report {

// Bins [lower + i w, lower + (i+1) w), i < count, with edges at multiples of w.
struct HeightBins {
  double lower_mm = 0;
  double width_mm = 1;
  std::size_t count = 0;

  // The fewest bins of width w that cover [h_min, h_max].
  static HeightBins Covering(double h_min_mm, double h_max_mm, double width_mm);
  double center_mm(std::size_t i) const {
    return lower_mm + (static_cast<double>(i) + 0.5) * width_mm;
  }
  std::vector<double> centers_mm() const;
  std::optional<std::size_t> index(double h_mm) const;
};

// Mean of y over the samples whose h falls in each bin; NaN for a bin without samples.
std::vector<double> BinMeans(const HeightBins& bins, std::span<const double> h_mm,
                             std::span<const double> y);

// Mean and sample standard deviation (n - 1) across repeats, bin by bin. mean is NaN where no
// repeat has data, std is NaN where fewer than two do.
struct RepeatStatistics {
  std::vector<double> mean;
  std::vector<double> std;
  std::vector<int> repeats;  // how many repeats have data in the bin
};
RepeatStatistics AcrossRepeats(const std::vector<std::vector<double>>& per_repeat);

// The flowing part of a discharge: the height span from the first to the last sample whose flow
// rate reaches half the median positive flow rate. It leaves out the opening transient and the
// stop at the end, where relative differences of Q say nothing about the flow.
struct FlowingSpan {
  double h_bottom_mm = 0;
  double h_top_mm = 0;
};
// nullopt if no sample flows (no finite positive Q).
std::optional<FlowingSpan> FindFlowingSpan(std::span<const double> h_mm,
                                           std::span<const double> Q_per_s);
// The common part of two spans; nullopt if they do not overlap.
std::optional<FlowingSpan> Intersect(const FlowingSpan& a, const FlowingSpan& b);

// The first time the column height falls to h_target (linear between the two samples that
// bracket it, or a sample exactly at it); nullopt if it never does, or if the first sample is
// already below it.
std::optional<double> TimeAtHeight(std::span<const double> t_s, std::span<const double> h_mm,
                                   double h_target_mm);

// Relative difference of a simulated against a measured flow rate, bin by bin, over the bins that
// lie entirely inside `span` and where both curves have data.
struct FlowComparison {
  std::vector<double> relative;  // (Q_sim - Q_meas) / Q_meas per bin, NaN where not compared
  std::size_t bins_compared = 0;
  double rms_relative = 0;      // sqrt(mean(relative^2)) over the compared bins
  double max_abs_relative = 0;  // max |relative| over the compared bins
  // The heights the compared bins cover, from the lower edge of the lowest to the upper edge of
  // the highest (0, 0 if none is compared).
  double h_bottom_mm = 0;
  double h_top_mm = 0;
};
FlowComparison CompareFlow(const HeightBins& bins, const std::vector<double>& Q_measured,
                           const std::vector<double>& Q_simulated, const FlowingSpan& span);

}  // namespace silotwin::report
