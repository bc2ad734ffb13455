// A quick forced discharge (unlabelled, ~7 s): the scaled scene of forced_fixture.hpp with a 12 mm
// (1 Ds) fill and a heavy overweight (10.5 g on the 3.5 g piston, 1.2 kPa, seven times the Janssen
// pressure of the column's weight). The bottom pressure rises as the column shortens, where
// an unforced discharge's bottom pressure falls (simulate_long_test.cpp). The two-overweight,
// two-seed version is forced_long_test.cpp.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include "forced_fixture.hpp"
#include "silotwin/core/error.hpp"
#include "support/sanitizers.hpp"

namespace silotwin::twin {
namespace {

TEST_F(SimulateTest, ForcedDischargeOfAShortColumnRaisesTheBottomPressure) {
  SILOTWIN_SKIP_UNDER_SANITIZERS("SimulateTest.InterruptedRunResumesBitExactly (a forced run)");
  ForcedOptions o;
  o.fill_mm = 12;
  o.overweight_g = 10.5;
  const Scene scene = MakeForcedScene(dir_, o, "short");
  const SimulateSummary s = Run(scene, "short.h5");
  ASSERT_TRUE(s.finished);
  EXPECT_NE(s.stop_reason.find("piston landed"), std::string::npos) << s.stop_reason;
  const silotwin::Run r = Series("short.h5");
  // h is 13.8 mm after the piston settles, 11 mm after the start-up compaction: early band 8-11
  // mm, late 3.5-6 mm (before the dead zone at 3 d). Measured (2026-12-13), Release: Q 3136 ->
  // 3783 per s, P_bottom 814 -> 1065 Pa; ASan build (other floating-point bits, another chaotic
  // trajectory): Q 3400 -> 3356 per s, P 891 -> 1062 Pa. With 345 and 227 crossings in the bands
  // the counting noise of the Q ratio is sqrt(1/345 + 1/227) = 8.5 %: one short run cannot resolve
  // Q's rise (the two seeds and overweights of forced_long_test.cpp do), so only the bottom
  // pressure's rise is asserted here: above 10 %, half the smaller rise measured (+19 %).
  const Band early = InHeightBand(r, 8, 11), late = InHeightBand(r, 3.5, 6);
  std::printf("short forced column: Q %.0f -> %.0f per s, P_bottom %.0f -> %.0f Pa\n",
              early.Q_per_s, late.Q_per_s, early.P_bottom_Pa, late.P_bottom_Pa);
  EXPECT_GT(early.grains, 200);
  EXPECT_GT(late.grains, 150);
  EXPECT_GT(late.P_bottom_Pa, 1.1 * early.P_bottom_Pa);
}

// The quick forced scene on 2 and on 1 engine threads ([run] threads), the fill included (each
// count settles its own packing: the packing key holds the count). On 2 threads a second run from
// scratch repeats the first bit for bit, every column and number. Across counts the per-thread
// sums add in another order, the rounding differs and the chaotic trajectories part within
// milliseconds, so there the physics must agree within the spread of independent repeats: the
// same parcels (the fill inserts the same grains), the mean Q within 4 sigma of counting noise
// (n ~ 0.6 x grains out crossings in its window, relative sd of a ratio sqrt(2/n): 5 %; a granular
// flow is sub-Poisson, so this is conservative), and the grains that leave before the piston lands
// within 4 sigma of the dead zone's count noise (sd ~ sqrt(2 x grains left)). Measured (Release,
// 2026-12-20): 1524 parcels; 1 thread 1223 out, Q 3210 /s; 2 threads 1214 out, Q 3112 /s.
TEST_F(SimulateTest, ThreadedForcedDischargeRepeatsBitExactlyAndAgreesAcrossThreadCounts) {
  SILOTWIN_SKIP_UNDER_SANITIZERS(
      "SimulateTest.InterruptedRunResumesBitExactly (a forced run on 2 threads) and "
      "Checkpoint.ResumesBitExactlyAndThreadsReproduce");
  ForcedOptions o;
  o.fill_mm = 12;
  o.overweight_g = 10.5;
  auto run = [&](int threads, const std::string& out) {
    o.threads = threads;
    const Scene scene = MakeForcedScene(dir_, o, "threads" + std::to_string(threads));
    std::filesystem::remove_all(dir_ / "packings");  // fill and settle again
    const SimulateSummary s = Run(scene, out);
    EXPECT_TRUE(s.finished) << out;
    EXPECT_FALSE(s.packing_reused) << out;
    EXPECT_EQ(Series(out).numbers.at("threads"), threads) << out;
    return s;
  };
  const SimulateSummary two = run(2, "two.h5");
  run(2, "two_again.h5");
  const silotwin::Run a = Series("two.h5"), b = Series("two_again.h5");
  ExpectSameSeries(a, b, "2 threads, run again");
  for (const auto& [key, value] : a.numbers) EXPECT_EQ(value, b.numbers.at(key)) << key;
  const SimulateSummary one = run(1, "one.h5");
  std::printf("1 thread: %zu parcels, %.0f out, Q %.0f per s; 2 threads: %zu, %.0f, %.0f\n",
              one.parcels, one.grains_out, one.mean_Q_per_s, two.parcels, two.grains_out,
              two.mean_Q_per_s);
  ASSERT_EQ(one.parcels, two.parcels);
  const double n = 0.6 * std::min(one.grains_out, two.grains_out);
  EXPECT_NEAR(two.mean_Q_per_s / one.mean_Q_per_s, 1.0, 4 * std::sqrt(2 / n));
  const double left = static_cast<double>(one.parcels) - one.grains_out;
  EXPECT_NEAR(two.grains_out - one.grains_out, 0.0, 4 * std::sqrt(2 * std::max(left, 1.0)));
}

}  // namespace
}  // namespace silotwin::twin
