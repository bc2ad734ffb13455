// The space the calibration searches: Ceres, the stencil and the response surface work in u, the
// parameter itself for a linear one and its logarithm for a log-scaled one (stiffness), so that
// steps, boxes and resolutions are in u too.
#pragma once

#include <cmath>
#include <vector>

#include "silotwin/calibration/dem_calibration.hpp"

namespace silotwin::calib {

inline double ToInternal(const ParameterSpec& p, double theta) {
  return p.scale == ParameterScale::kLog ? std::log(theta) : theta;
}
inline double ToPhysical(const ParameterSpec& p, double u) {
  return p.scale == ParameterScale::kLog ? std::exp(u) : u;
}
std::vector<double> ToPhysical(const std::vector<ParameterSpec>& specs,
                               const std::vector<double>& u);

// InputError for bounds that are inverted or exclude the start, a log scale over non-positive
// values, a resolution or derivative step that is not positive.
void CheckSpec(const ParameterSpec& p);

}  // namespace silotwin::calib
