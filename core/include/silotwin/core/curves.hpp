// Curves along the column height h: the one place that says how silotwin cuts h into cells, puts a
// sampled curve on them, decides which part of a discharge flows, and averages repeats. The
// tracker's average of several videos, the calibration's residuals and fitted laws, and the
// report's comparisons all use these rules, so that they compare the same parts of a run in the
// same way. Nothing here knows about files: spans of samples in, numbers out. Non-finite samples
// (a tracker's window edges, frames it could not track) are skipped everywhere.
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <vector>

namespace silotwin {

// Equal cells [lower + i w, lower + (i+1) w), i < count, numbered from the bottom. A sample on an
// edge between two cells belongs to the cell above; one on the top edge belongs to the top cell
// only when the cells span a given range exactly (Spanning), so that no sample of the range is
// lost.
struct HeightCells {
  double lower_mm = 0;
  double upper_mm = 1;
  double width_mm = 1;
  std::size_t count = 1;
  bool closed_top = false;

  // The fewest cells of width w, edges at multiples of w, that cover [h_min, h_max].
  static HeightCells Covering(double h_min_mm, double h_max_mm, double width_mm);
  // `count` equal cells from bottom to top, both ends included.
  static HeightCells Spanning(double bottom_mm, double top_mm, std::size_t count);

  double lower_edge_mm(std::size_t i) const { return lower_mm + static_cast<double>(i) * width_mm; }
  double center_mm(std::size_t i) const { return lower_edge_mm(i) + 0.5 * width_mm; }
  std::vector<double> centers_mm() const;
  std::optional<std::size_t> index(double h_mm) const;
};

// A curve on height cells: per cell the mean of the samples whose h falls in it (NaN where none
// does), the standard error of that mean, and the mean h and t of those samples.
//
// The error: each sample's error (the mean of a given error column over the cell's samples, else
// the scatter of all samples about their cell means, pooled over the cells) over the square root
// of the effective number of samples, n (1 - rho) / (1 + rho), rho the lag-one autocorrelation of
// that scatter: neighbouring samples of a sliding-window Q are not independent.
struct CellMeans {
  std::vector<double> mean;
  std::vector<double> error;
  std::vector<double> h_mm;  // mean height of the cell's samples
  std::vector<double> t_s;   // mean time of the cell's samples (NaN without times)
  std::vector<std::size_t> samples;
};

// `y_err` and `t_s` may be empty (no error column, no times).
CellMeans MeansInCells(const HeightCells& cells, std::span<const double> h_mm,
                       std::span<const double> y, std::span<const double> y_err = {},
                       std::span<const double> t_s = {});

// Repeats of one measurement averaged cell by cell (or element by element, for any curves on a
// common grid), over the repeats that have data there.
struct RepeatAverage {
  // The mean of the repeats' means, its error the error of that mean from the repeats' own errors
  // (sqrt(sum e^2) / n), the mean h and t, the samples of all repeats.
  CellMeans mean;
  std::vector<double>
      spread;                // sample standard deviation (n - 1) between the repeats; NaN for n < 2
  std::vector<int> repeats;  // how many repeats have data in the cell
};
RepeatAverage AcrossRepeats(std::span<const CellMeans> repeats);
// Plain values per repeat (no errors, heights or times).
RepeatAverage AcrossRepeats(const std::vector<std::vector<double>>& values);

// A range of column height.
struct HeightSpan {
  double h_bottom_mm = 0;
  double h_top_mm = 0;
};
// The common part of two spans; nullopt if they do not overlap.
std::optional<HeightSpan> Intersect(const HeightSpan& a, const HeightSpan& b);

// The flowing part of a discharge: from the first to the last sample whose flow rate reaches half
// the median flow rate along h. The median is taken over the samples with a positive Q, each
// weighted by the height it spans (its distance to the next sample), so the time a run spends at
// rest, before the start or after the stop, does not count however long it is; on a curve already
// on equal cells every cell weighs the same. The part leaves out the opening transient and the
// stop at the end, where Q says nothing about the flow, and keeps the whole of a forced discharge,
// whose Q rises as it empties.
struct FlowingPart {
  std::size_t first = 0, last = 0;  // samples, first <= last
  HeightSpan span;                  // from the lower to the higher of those two samples' h
};
// nullopt if no sample flows (no finite positive Q at a finite h).
std::optional<FlowingPart> FindFlowingPart(std::span<const double> h_mm,
                                           std::span<const double> Q_per_s);

}  // namespace silotwin
