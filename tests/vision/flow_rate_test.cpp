// h(t) -> Q(t) against analytic derivatives, its uncertainty against the actual scatter, and the
// average of repeats.
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "silotwin/core/error.hpp"
#include "silotwin/vision/flow_rate.hpp"

namespace silotwin::vision {
namespace {

TEST(FlowRate, ExactForAQuadraticColumnHeight) {
  std::vector<double> t, h;
  for (int i = 0; i < 100; ++i)
    t.push_back(i / 25.0), h.push_back(150 - 20 * t.back() - 3 * t.back() * t.back());
  const FlowEstimate f = EstimateFlowRate(t, h, 1000.0, 0.0);
  for (std::size_t i = 0; i < t.size(); ++i)
    EXPECT_NEAR(f.Q_per_s[i], 1000.0 * (20 + 6 * t[i]), 1e-6) << "frame " << i;
}

TEST(FlowRate, UncertaintyCoversTheScatterOnNoisyHeights) {
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.01);  // 0.01 mm tracking noise
  std::vector<double> t, h, q_true;
  for (int i = 0; i < 200; ++i) {
    const double ti = i / 25.0;
    t.push_back(ti);
    h.push_back(150 - 25 * ti - 1.5 * ti * ti + noise(rng));
    q_true.push_back(1000.0 * (25 + 3 * ti));
  }
  const FlowEstimate f = EstimateFlowRate(t, h, 1000.0, 0.0);
  EXPECT_NEAR(f.h_noise_mm, 0.01, 0.002);
  int inside = 0;
  for (std::size_t i = 5; i + 5 < t.size(); ++i)
    inside += std::abs(f.Q_per_s[i] - q_true[i]) < f.Q_err_per_s[i];
  // a standard uncertainty covers about 68 % (window bias bound included: at least 60 %)
  EXPECT_GT(inside, 0.6 * 190);
}

TEST(FlowRate, WindowShrinksWhereTheFlowChangesFast) {
  std::vector<double> t, h;
  for (int i = 0; i < 150; ++i) {
    const double ti = i / 25.0;
    t.push_back(ti);
    // steady descent, then a sharp acceleration after t = 4 s
    h.push_back(150 - 25 * ti - (ti > 4 ? 40 * std::pow(ti - 4, 3) : 0.0) +
                0.005 * std::sin(i * 2.1));
  }
  const FlowEstimate f = EstimateFlowRate(t, h, 1000.0, 0.0);
  EXPECT_GT(f.half_window[50], f.half_window[125]);
}

Run Repeat(const std::string& name, double scale) {
  Run r;
  r.name = name;
  r.kind = "measurement";
  std::vector<double> h, q, flags;
  for (int i = 0; i < 50; ++i)
    h.push_back(150 - 2 * i), q.push_back(scale * (1000 + 5 * i)), flags.push_back(0);
  r.add("h_mm", h);
  r.add("Q_per_s", q);
  r.add("flags", flags, "", "1");
  return r;
}

TEST(AverageRepeats, MeanAndSpreadOnTheCommonGrid) {
  const silotwin::Run avg = AverageRepeats({Repeat("a", 0.99), Repeat("b", 1.01)}, 1.0, "avg");
  EXPECT_EQ(avg.kind, "average");
  const auto& h = avg.at("h_mm").values;
  const auto& q = avg.at("Q_per_s").values;
  const auto& sd = avg.at("Q_std_per_s").values;
  // 1 mm cells over 52..150 mm; frames every 2 mm fill every other one, at the frames' own h.
  ASSERT_EQ(h.size(), 50u);
  for (std::size_t i = 0; i < h.size(); ++i) {
    const double base = 1000 + 5 * (150 - h[i]) / 2;
    EXPECT_NEAR(q[i], base, 1e-9);
    EXPECT_NEAR(sd[i], 0.01 * base * std::sqrt(2.0), 1e-9);  // sample std of +-1 %
  }
  EXPECT_THROW(AverageRepeats({Repeat("a", 1)}, 1.0, "x"), InputError);
}

}  // namespace
}  // namespace silotwin::vision
