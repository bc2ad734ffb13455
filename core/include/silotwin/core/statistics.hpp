// Small statistics every module uses: the NaN that marks a missing value, and the median.
#pragma once

#include <limits>
#include <vector>

namespace silotwin {

// A value that is not there (an untracked frame, an empty cell): NaN, skipped by the statistics.
inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The median of the finite values of v (for an even count, the upper of the two middle ones);
// NaN if none is finite.
double Median(std::vector<double> v);

}  // namespace silotwin
