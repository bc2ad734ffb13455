// The calibration's errors: each parameter's standard error, its identifiability and the
// correlation, from the response surface at the answer (response_surface.hpp), in coordinates
// scaled by each parameter's resolution (1 = the uncertainty at which the parameter stops being
// useful).
#pragma once

#include <vector>

#include <Eigen/Dense>

#include "response_surface.hpp"
#include "silotwin/core/calibration_file.hpp"

namespace silotwin::calib {

// The parameters' resolutions as a vector, in the search's coordinates.
Eigen::VectorXd Resolutions(const std::vector<ParameterSpec>& specs);

// A direction of an information matrix with information at all: the errors invert the
// information along such directions only.
bool IsInformative(double eigenvalue, double largest);
// The information's pseudo-inverse over its informative directions.
Eigen::MatrixXd InformativePseudoInverse(const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>& eig);

// The largest share, over the parameters, of a variance that the replays' noise (rather than the
// measurement's) contributes: H^+ M_replay H^+ against H^+ M H^+, in resolution units.
double ReplayShareOfVariance(const ResponseSurface& s, const Eigen::VectorXd& resolution);

struct ParameterErrors {
  std::vector<FittedParameter> parameters;  // value, error, identifiable and why not
  std::vector<double> correlation;          // n x n; NaN where either is not identifiable
  // The information's eigenvalues in resolution units (below 1: a direction the data leave
  // undetermined).
  double smallest_eigenvalue = 0, largest_eigenvalue = 0;
};
// At the answer `u` (the search's coordinates).
ParameterErrors EstimateErrors(const ResponseSurface& surface,
                               const std::vector<ParameterSpec>& specs,
                               const std::vector<double>& u);

}  // namespace silotwin::calib
