// The noise model of the calibration's residuals: each residual's replay noise, and the common
// modes of every curve (offset, tilt, bend), which a realisation shifts as a whole (the response
// surface's covariance, response_surface.hpp, is built from them).
#pragma once

#include <algorithm>
#include <array>
#include <cstddef>
#include <vector>

#include <Eigen/Dense>

#include "silotwin/calibration/curve_residuals.hpp"

namespace silotwin::calib {

// A realisation shifts a whole curve: two replays differ in Q(h) (and P_bottom(h)) mostly by a
// common relative offset of a few per cent, far beyond the cells' own scatter, and so does a
// measured run. On the forced twin scene one replay's mean Q and mean P_bottom over the window
// scatter by 2 % each, uncorrelated (r = -0.01 and 0.03 at the two loads, 339 replays), and a
// replay from the same packing at nearby parameters is no closer (0.3 %): the flow is chaotic, so
// the offset is the realisation's, not the packing's. Cells taken as independent average that
// offset away, and the error comes out several times too small (0.450 +- 0.005 for a truth of
// 0.5 on the twin). So each curve carries common modes: a relative offset epsilon of all its
// cells, whose direction in the weighted residuals is w_j = d r_j / d epsilon = mean_j / error_j,
// and, since a realisation's slow fluctuations also tilt and bend a curve over the window (on the
// twin, Q's tilt and bend scatter by 2.8 and 3.4 % against the 1.8 % its cells' own noise would
// give them), the same with a relative change linear and quadratic along the window (Legendre
// P1, P2 over the cells): w_j P_k(x_j).
constexpr int kCurveModes = 3;
struct CurveOffset {
  std::size_t target = 0;             // the measured run
  std::size_t offset = 0, count = 0;  // its residuals
  int kind = 0;                       // 0: Q(h), 1: P_bottom(h)
  double repeats = 1;                 // the measured runs the target's curve is the mean of
  Eigen::MatrixXd modes;              // count x kCurveModes: w_j P_k(x_j)
  // Least squares of a misfit on the modes: amplitudes = projector * misfit.
  Eigen::MatrixXd projector;  // kCurveModes x count
  // The variance the cells' independent replay noise alone gives each fitted amplitude, so that
  // it is not counted twice: diag(P diag(v^2) P^T).
  Eigen::VectorXd independent_var;
  // The leverage of each cell on the modes (the hat matrix' diagonal): the share of its
  // independent noise the modes absorb.
  Eigen::VectorXd leverage;
};
constexpr int kCurveKinds = 2;

// The variances of a curve's common modes per kind: what one measured run's realisation gives
// (its repeats' spread, at least what the twin's own replays give; a target that is the mean of N
// repeats has 1 / N of it) and one replay's (the scatter of the replays about the response
// surface, beyond the cells' own noise).
struct OffsetVariances {
  // Per kind and mode (offset, tilt, bend), relative, squared; a measured run's tilt and bend are
  // taken to be the replays' (its repeats estimate only the offset).
  std::array<std::array<double, kCurveModes>, kCurveKinds> measured{};
  std::array<std::array<double, kCurveModes>, kCurveKinds> replay{};
  // The cells' own noise as the replays scatter, over what their samples' scatter says (squared):
  // a sliding-window Q is correlated over more samples than a cell holds, so its cells' errors
  // from the scatter within them come out ~3x too small on the forced twin, while the spiky
  // P_bottom's come out too large. Applied to the measured cells too: the same estimate made them.
  std::array<double, kCurveKinds> cell_scale_sq{1.0, 1.0};
};

// The spread of the measured repeats' offsets about their target's mean, pooled over the targets
// per kind: one run's offset e_k is the precision-weighted mean of its relative difference from
// the mean over the cells (weights w_j = mean_j^2 / sigma_j^2, sigma_j^2 the repeats' mean cell
// variance). E[sum_k e_k^2] = (N - 1) (var_offset + cell_scale^2 / sum_j w_j), so the offset
// variance is (squares - cell_scale^2 * cells) / dof, once the replays have said what the cells'
// noise scale is.
struct RepeatSpread {
  double squares = 0;  // sum of e_k^2 over every target's repeats
  double cells = 0;    // sum over the targets of (N - 1) / sum_j w_j
  double dof = 0;      // sum over the targets of N - 1
  double OffsetVariance(double cell_scale_sq) const {
    return dof > 0 ? std::max(0.0, (squares - cell_scale_sq * cells) / dof) : 0.0;
  }
};

// The replay noise of each residual in weighted units (its share of the residual's error), the
// measured curves' modes in the residuals' order and the spread of the measured repeats: what every
// stage after the start point shares.
struct NoiseModel {
  std::vector<double> noise;
  std::vector<CurveOffset> curves;
  std::array<RepeatSpread, kCurveKinds> repeat_spread{};
};
// Once the targets' replay noise is set (SetReplayNoise).
NoiseModel MakeNoiseModel(const std::vector<MeasuredTarget>& targets, const ResidualOptions& o);

}  // namespace silotwin::calib
