// Crossing times and the Q comparison, against values worked out by hand (the cells, the flowing
// part and the repeats' statistics they build on are core's: tests/core/curves_test.cpp).
#include "silotwin/report/curves.hpp"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

namespace silotwin::report {
namespace {

TEST(TimeAtHeight, InterpolatesTheFirstCrossing) {
  const std::vector<double> t = {0, 1, 2, 3};
  const std::vector<double> h = {100, 80, 60, 60};
  EXPECT_DOUBLE_EQ(*TimeAtHeight(t, h, 90), 0.5);
  EXPECT_DOUBLE_EQ(*TimeAtHeight(t, h, 60), 2.0);
  EXPECT_FALSE(TimeAtHeight(t, h, 50));   // never reached
  EXPECT_FALSE(TimeAtHeight(t, h, 120));  // already below at the start
}

TEST(CompareFlow, ConstantRelativeOffsetGivesThatOffsetAsRmsAndMax) {
  const HeightCells b = HeightCells::Covering(0, 99, 10);  // 10 bins
  std::vector<double> meas(b.count), sim(b.count);
  for (std::size_t i = 0; i < b.count; ++i) {
    meas[i] = 1000 + 10.0 * static_cast<double>(i);
    sim[i] = meas[i] * (i % 2 ? 1.03 : 0.96);  // +3 % and -4 % alternating
  }
  // Bins fully inside [10, 90]: [10,20) ... [80,90): 8 bins, four of each sign.
  const FlowComparison c = CompareFlow(b, meas, sim, {10, 90});
  EXPECT_EQ(c.bins_compared, 8u);
  EXPECT_NEAR(c.rms_relative, std::sqrt((0.03 * 0.03 + 0.04 * 0.04) / 2), 1e-12);
  EXPECT_NEAR(c.max_abs_relative, 0.04, 1e-12);
  EXPECT_TRUE(std::isnan(c.relative[0]));
  EXPECT_TRUE(std::isnan(c.relative[9]));
  EXPECT_NEAR(c.relative[1], 0.03, 1e-12);
}

}  // namespace
}  // namespace silotwin::report
