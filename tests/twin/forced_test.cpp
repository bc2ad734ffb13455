// A quick forced discharge (unlabelled, ~7 s): the scaled scene of forced_fixture.hpp with a 12 mm
// (1 Ds) fill and a heavy overweight (10.5 g on the 3.5 g piston, 1.2 kPa, seven times the Janssen
// pressure of the column's weight). The bottom pressure rises as the column shortens, where
// an unforced discharge's bottom pressure falls (simulate_long_test.cpp). The two-overweight,
// two-seed version is forced_long_test.cpp.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "forced_fixture.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::twin {
namespace {

TEST_F(SimulateTest, ForcedDischargeOfAShortColumnRaisesTheBottomPressure) {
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

}  // namespace
}  // namespace silotwin::twin
