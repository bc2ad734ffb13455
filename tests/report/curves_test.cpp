// Height binning, repeat statistics, flowing part, crossing times and the Q comparison, each
// against values worked out by hand.
#include "silotwin/report/curves.hpp"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

namespace silotwin::report {
namespace {

TEST(HeightBins, CoverTheRangeWithEdgesOnMultiplesOfTheWidth) {
  const HeightBins b = HeightBins::Covering(3.0, 21.0, 5.0);
  EXPECT_DOUBLE_EQ(b.lower_mm, 0.0);
  EXPECT_EQ(b.count, 5u);  // [0,5) ... [20,25): 21 lies in the last
  EXPECT_DOUBLE_EQ(b.center_mm(0), 2.5);
  EXPECT_EQ(*b.index(21.0), 4u);
  EXPECT_EQ(*b.index(5.0), 1u);  // an edge belongs to the bin above
  EXPECT_FALSE(b.index(-0.1));
  EXPECT_FALSE(b.index(25.0));
  EXPECT_FALSE(b.index(std::nan("")));
  // The top of the range on an edge still gets a bin.
  EXPECT_TRUE(HeightBins::Covering(0.0, 20.0, 5.0).index(20.0));
}

TEST(BinMeans, AverageTheSamplesOfEachBinAndSkipNonFinite) {
  const HeightBins b = HeightBins::Covering(0, 9.9, 5.0);
  const std::vector<double> h = {1, 2, 3, 6, 7, 8};
  const std::vector<double> y = {10, 20, std::nan(""), 1, 2, 6};
  const auto m = BinMeans(b, h, y);
  ASSERT_EQ(m.size(), 2u);
  EXPECT_DOUBLE_EQ(m[0], 15.0);
  EXPECT_DOUBLE_EQ(m[1], 3.0);
  EXPECT_TRUE(std::isnan(BinMeans(HeightBins::Covering(0, 20, 5), h, y)[3]));  // empty bin
}

TEST(AcrossRepeats, SampleMeanAndStandardDeviationPerBin) {
  // Three repeats 98, 100, 102: mean 100, sample std 2; a bin only one repeat has: no spread.
  const auto s = AcrossRepeats({{98, 5, std::nan("")},
                                {100, std::nan(""), std::nan("")},
                                {102, std::nan(""), std::nan("")}});
  EXPECT_DOUBLE_EQ(s.mean[0], 100.0);
  EXPECT_DOUBLE_EQ(s.std[0], 2.0);
  EXPECT_EQ(s.repeats[0], 3);
  EXPECT_DOUBLE_EQ(s.mean[1], 5.0);
  EXPECT_TRUE(std::isnan(s.std[1]));
  EXPECT_TRUE(std::isnan(s.mean[2]));
  EXPECT_EQ(s.repeats[2], 0);
}

TEST(FlowingSpan, LeavesOutTheOpeningAndTheStop) {
  // A discharge from 100 mm: opening transient (Q 5, 15), steady flow 40..48, then stopped at 10
  // mm.
  const std::vector<double> h = {100, 99, 97, 90, 70, 50, 30, 12, 10, 10, 10};
  const std::vector<double> q = {5, 15, 40, 41, 42, 44, 48, 40, 0, 0, 0};
  const auto span = FindFlowingSpan(h, q);
  ASSERT_TRUE(span);
  // The median of the positive Q is 41, the threshold 20.5: the span runs from h = 97 to 12.
  EXPECT_DOUBLE_EQ(span->h_top_mm, 97.0);
  EXPECT_DOUBLE_EQ(span->h_bottom_mm, 12.0);
  EXPECT_FALSE(FindFlowingSpan(h, std::vector<double>(h.size(), 0.0)));
  const auto both = Intersect(*span, {20, 150});
  ASSERT_TRUE(both);
  EXPECT_DOUBLE_EQ(both->h_bottom_mm, 20.0);
  EXPECT_DOUBLE_EQ(both->h_top_mm, 97.0);
  EXPECT_FALSE(Intersect(*span, {100, 150}));
}

TEST(TimeAtHeight, InterpolatesTheFirstCrossing) {
  const std::vector<double> t = {0, 1, 2, 3};
  const std::vector<double> h = {100, 80, 60, 60};
  EXPECT_DOUBLE_EQ(*TimeAtHeight(t, h, 90), 0.5);
  EXPECT_DOUBLE_EQ(*TimeAtHeight(t, h, 60), 2.0);
  EXPECT_FALSE(TimeAtHeight(t, h, 50));   // never reached
  EXPECT_FALSE(TimeAtHeight(t, h, 120));  // already below at the start
}

TEST(CompareFlow, ConstantRelativeOffsetGivesThatOffsetAsRmsAndMax) {
  const HeightBins b = HeightBins::Covering(0, 99, 10);  // 10 bins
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
