// The calibration's polish: a local quadratic response surface of every residual, fitted to the
// replays around the current point and minimised by generalised least squares with the
// residuals' covariance (curve_modes.hpp), its designs added until the replays' noise is a small
// share of the parameters' variance (dem_calibration.hpp explains why).
#pragma once

#include <cstddef>
#include <vector>

#include <Eigen/Dense>

#include "ceres_search.hpp"
#include "curve_modes.hpp"
#include "evaluator.hpp"

namespace silotwin::calib {

// A local model of every residual, r(u) = a + G (u - u0) + a full quadratic (the curvatures and
// the cross terms), fitted by least squares to the distinct successful replays within the box
// around u0 (half-widths `steps`). Each replay is an independent realisation (a DEM replay is
// chaotic: two replays from one packing at nearby parameters differ as much as two packings do), so
// the more replays the box holds, the less of their noise is left in a and G.
struct ResponseSurface {
  Eigen::VectorXd a;                // residuals at u0
  Eigen::MatrixXd G;                // m x n, per unit of u
  Eigen::MatrixXd information;      // G^T W G less the part the replay noise in G contributes
  Eigen::MatrixXd raw_information;  // G^T W G as fitted, the noise's part included
  Eigen::MatrixXd meat;             // G^T W V W G, V the variance of a
  Eigen::MatrixXd replay_meat;      // the replays' part of the meat (the rest is the measurement's)
  Eigen::MatrixXd W;                // m x m, the inverse covariance of a (GLS weights)
  std::size_t points = 0;
  OffsetVariances offsets;  // the curves' common modes that went into V

  // The Gauss-Newton step to the surface's minimum, within a stencil step and the bounds, taken
  // only along directions the noise-corrected information determines to better than the
  // parameters' resolution: along the others the surface's slope is replay noise.
  Eigen::VectorXd Step(const std::vector<ParameterSpec>& specs, const std::vector<double>& u,
                       const std::vector<double>& steps) const;
  void Shift(const Eigen::VectorXd& delta) { a += G * delta; }
};

// The surface around u0 over the replays within `steps` of it; where they cannot determine it
// (failed stencil points), the fallback's centre and stencil Jacobian.
ResponseSurface FitResponseSurface(const std::vector<Evaluator::Evaluated>& evaluated,
                                   const std::vector<double>& u0, const std::vector<double>& steps,
                                   const NoiseModel& noise, const ReplayCallback& fallback);

// What the polish ends on: the surface at the answer, the box its designs spanned, the replays'
// share of the largest variance and the designs evaluated.
struct Polish {
  ResponseSurface surface;
  std::vector<double> box;
  double replay_share = 1;
  int designs = 0;
};
// From Ceres's answer `u` (moved to the surface's minimum); `callback` at u, its stencil
// Jacobian computed.
Polish PolishOnResponseSurface(Evaluator& evaluator, const ReplayCallback& callback,
                               const CalibrationOptions& options, const NoiseModel& noise,
                               std::vector<double>& u);

}  // namespace silotwin::calib
