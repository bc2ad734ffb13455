#include "silotwin/core/statistics.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>

namespace silotwin {

double Median(std::vector<double> v) {
  std::erase_if(v, [](double x) { return !std::isfinite(x); });
  if (v.empty()) return kNaN;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace silotwin
