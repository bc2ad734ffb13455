// The median every module uses: missing values (NaN, inf) skipped, the upper middle of an even
// count, NaN when nothing is left.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "silotwin/core/statistics.hpp"

namespace silotwin {
namespace {

TEST(Median, OfAnOddCountIsTheMiddleValue) { EXPECT_EQ(Median({5.0, -1.0, 3.0}), 3.0); }

TEST(Median, OfAnEvenCountIsTheUpperMiddleValue) { EXPECT_EQ(Median({4.0, 1.0, 3.0, 2.0}), 3.0); }

TEST(Median, SkipsMissingValues) {
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_EQ(Median({kNaN, 2.0, inf, 1.0, kNaN, 9.0, -inf}), 2.0);
}

TEST(Median, OfNothingFiniteIsNaN) {
  EXPECT_TRUE(std::isnan(Median({})));
  EXPECT_TRUE(std::isnan(Median({kNaN, kNaN})));
}

}  // namespace
}  // namespace silotwin
