// Curves along h (core/curves.hpp): cells, cell means and their errors, repeats' averages and the
// flowing part, each against values worked out by hand or against the statistics they estimate.
#include "silotwin/core/curves.hpp"

#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace silotwin {
namespace {

TEST(HeightCells, CoverTheRangeWithEdgesOnMultiplesOfTheWidth) {
  const HeightCells b = HeightCells::Covering(3.0, 21.0, 5.0);
  EXPECT_DOUBLE_EQ(b.lower_mm, 0.0);
  EXPECT_EQ(b.count, 5u);  // [0,5) ... [20,25): 21 lies in the last
  EXPECT_DOUBLE_EQ(b.center_mm(0), 2.5);
  EXPECT_EQ(*b.index(21.0), 4u);
  EXPECT_EQ(*b.index(5.0), 1u);  // an edge belongs to the cell above
  EXPECT_FALSE(b.index(-0.1));
  EXPECT_FALSE(b.index(25.0));
  EXPECT_FALSE(b.index(std::nan("")));
  // The top of the range on an edge still gets a cell.
  EXPECT_TRUE(HeightCells::Covering(0.0, 20.0, 5.0).index(20.0));
}

TEST(HeightCells, SpanningARangeKeepsBothEnds) {
  const HeightCells c = HeightCells::Spanning(10.0, 40.0, 3);
  EXPECT_DOUBLE_EQ(c.width_mm, 10.0);
  EXPECT_EQ(*c.index(10.0), 0u);
  EXPECT_EQ(*c.index(20.0), 1u);
  EXPECT_EQ(*c.index(40.0), 2u);  // the top edge is the top cell's
  EXPECT_FALSE(c.index(40.0 + 1e-9));
  EXPECT_FALSE(c.index(10.0 - 1e-9));
  EXPECT_DOUBLE_EQ(c.center_mm(2), 35.0);
}

TEST(MeansInCells, AverageTheSamplesOfEachCellAndSkipNonFinite) {
  const HeightCells b = HeightCells::Covering(0, 9.9, 5.0);
  const std::vector<double> h = {1, 2, 3, 6, 7, 8};
  const std::vector<double> y = {10, 20, std::nan(""), 1, 2, 6};
  const CellMeans m = MeansInCells(b, h, y);
  ASSERT_EQ(m.mean.size(), 2u);
  EXPECT_DOUBLE_EQ(m.mean[0], 15.0);
  EXPECT_DOUBLE_EQ(m.mean[1], 3.0);
  EXPECT_DOUBLE_EQ(m.h_mm[0], 1.5);  // the NaN sample at 3 mm does not count
  EXPECT_EQ(m.samples[1], 3u);
  EXPECT_TRUE(std::isnan(m.t_s[0]));  // no times given
  const CellMeans wide = MeansInCells(HeightCells::Covering(0, 20, 5), h, y);
  EXPECT_TRUE(std::isnan(wide.mean[3]));  // an empty cell
  EXPECT_TRUE(std::isnan(wide.error[3]));
}

// Independent samples: the error of a cell mean is sigma / sqrt(n); an AR(1) series of
// coefficient phi has (1 + phi) / (1 - phi) times the variance of the mean, which the effective
// sample count restores.
TEST(MeansInCells, ErrorOfTheMeanForIndependentAndCorrelatedSamples) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> normal(0.0, 1.0);
  const std::size_t n = 200000, cells = 20;
  std::vector<double> h(n), white(n), red(n);
  const double phi = 0.6;
  double x = 0;
  for (std::size_t i = 0; i < n; ++i) {
    h[i] = 100.0 * static_cast<double>(i) / static_cast<double>(n);
    white[i] = 5 + normal(rng);
    x = phi * x + std::sqrt(1 - phi * phi) * normal(rng);  // unit variance
    red[i] = 5 + x;
  }
  const HeightCells c = HeightCells::Spanning(0, 100, cells);
  const double per_cell = static_cast<double>(n / cells);
  const CellMeans w = MeansInCells(c, h, white);
  const CellMeans r = MeansInCells(c, h, red);
  for (std::size_t k = 0; k < cells; ++k) {
    EXPECT_NEAR(w.error[k], 1 / std::sqrt(per_cell), 0.02 / std::sqrt(per_cell));
    EXPECT_NEAR(r.error[k], std::sqrt((1 + phi) / (1 - phi) / per_cell),
                0.05 * std::sqrt((1 + phi) / (1 - phi) / per_cell));
  }
  // A given error column is each sample's error.
  const std::vector<double> err(n, 3.0);
  EXPECT_NEAR(MeansInCells(c, h, white, err).error[0], 3 / std::sqrt(per_cell),
              0.02 * 3 / std::sqrt(per_cell));
}

TEST(AcrossRepeats, SampleMeanStandardDeviationAndErrorOfTheMean) {
  // Three repeats 98, 100, 102: mean 100, sample std 2; a cell only one repeat has: no spread.
  const RepeatAverage s = AcrossRepeats({{98, 5, std::nan("")},
                                         {100, std::nan(""), std::nan("")},
                                         {102, std::nan(""), std::nan("")}});
  EXPECT_DOUBLE_EQ(s.mean.mean[0], 100.0);
  EXPECT_DOUBLE_EQ(s.spread[0], 2.0);
  EXPECT_EQ(s.repeats[0], 3);
  EXPECT_DOUBLE_EQ(s.mean.mean[1], 5.0);
  EXPECT_TRUE(std::isnan(s.spread[1]));
  EXPECT_TRUE(std::isnan(s.mean.mean[2]));
  EXPECT_EQ(s.repeats[2], 0);
  // The error of the mean of two repeats with errors 3 and 4: 5 / 2.
  CellMeans a, b;
  a.mean = {10}, a.error = {3}, a.h_mm = {1}, a.t_s = {0.5}, a.samples = {4};
  b.mean = {12}, b.error = {4}, b.h_mm = {2}, b.t_s = {1.5}, b.samples = {6};
  const std::vector<CellMeans> both = {a, b};
  const RepeatAverage ab = AcrossRepeats(both);
  EXPECT_DOUBLE_EQ(ab.mean.error[0], 2.5);
  EXPECT_DOUBLE_EQ(ab.mean.h_mm[0], 1.5);
  EXPECT_DOUBLE_EQ(ab.mean.t_s[0], 1.0);
  EXPECT_EQ(ab.mean.samples[0], 10u);
}

TEST(FlowingPart, LeavesOutTheOpeningAndTheStop) {
  // A discharge from 100 mm: opening transient (Q 5, 15), steady flow 40..48, then stopped at 10
  // mm.
  const std::vector<double> h = {100, 99, 97, 90, 70, 50, 30, 12, 10, 10, 10};
  const std::vector<double> q = {5, 15, 40, 41, 42, 44, 48, 40, 0, 0, 0};
  const auto part = FindFlowingPart(h, q);
  ASSERT_TRUE(part);
  // Along h the samples weigh 1, 2, 7, 20, 20, 20, 18, 2, ...: the median of the positive Q is
  // 42 (half the weight lies below it), the threshold 21: the part runs from h = 97 to 12.
  EXPECT_DOUBLE_EQ(part->span.h_top_mm, 97.0);
  EXPECT_DOUBLE_EQ(part->span.h_bottom_mm, 12.0);
  EXPECT_EQ(part->first, 2u);
  EXPECT_EQ(part->last, 7u);
  EXPECT_FALSE(FindFlowingPart(h, std::vector<double>(h.size(), 0.0)));
  const auto both = Intersect(part->span, {20, 150});
  ASSERT_TRUE(both);
  EXPECT_DOUBLE_EQ(both->h_bottom_mm, 20.0);
  EXPECT_DOUBLE_EQ(both->h_top_mm, 97.0);
  EXPECT_FALSE(Intersect(part->span, {100, 150}));
}

TEST(FlowingPart, OnEqualCellsTheMedianIsThePlainOne) {
  // Cell centres 1 mm apart: every cell weighs the same, the median of {10, 20, 30, 40} is the
  // upper one, 30, the threshold 15: the 10 at the bottom is left out.
  const std::vector<double> h = {0.5, 1.5, 2.5, 3.5};
  const std::vector<double> q = {10, 20, 30, 40};
  const auto part = FindFlowingPart(h, q);
  ASSERT_TRUE(part);
  EXPECT_EQ(part->first, 1u);
  EXPECT_EQ(part->last, 3u);
}

// A video that starts long before the plug is pulled: ten times more frames at rest, where the
// tracker's Q is noise about zero (half of it positive), than flowing. Rest spans no height, so it
// does not pull the median down and no rest frame counts as flowing.
TEST(FlowingPart, ALongRestDoesNotCount) {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> noise(0.0, 30.0);
  std::vector<double> h, q;
  for (int i = 0; i < 1000; ++i) h.push_back(150 + 0.01 * noise(rng) / 30), q.push_back(noise(rng));
  for (int i = 0; i < 100; ++i) h.push_back(150 - 1.2 * i), q.push_back(1000 + noise(rng));
  for (int i = 0; i < 1000; ++i) h.push_back(30 + 0.01 * noise(rng) / 30), q.push_back(noise(rng));
  const auto part = FindFlowingPart(h, q);
  ASSERT_TRUE(part);
  EXPECT_EQ(part->first, 1000u);
  EXPECT_EQ(part->last, 1099u);
}

}  // namespace
}  // namespace silotwin
