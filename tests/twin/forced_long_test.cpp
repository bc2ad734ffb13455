// The forced discharge of docs/physics.md in the scaled scene of
// data_samples/scenes/forced_small.toml
// (12 mm tube, 6 mm orifice, 18 mm of 1 mm grains, a 3.5 g piston), softened 20x instead of the
// scene's 30x (see RunSeeds), two overweights with two fill seeds each: Q and the bottom pressure
// rise as the column that screens the load shortens, and the heavier overweight's rise is larger
// and comes earlier. Four runs of ~20 s each: label `long`; a single-run version runs unlabelled
// in forced_test.cpp.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "forced_fixture.hpp"

namespace silotwin::twin {
namespace {

// Bands of the column height h (the piston's face, mm), fixed for the 18 mm fill (h = 20.5 mm
// after the piston settles on the looser packing, 17.4 mm once the start-up compaction is over):
// early 13-17 mm (after the start-up, while the column still screens the load: e^(-h/Ds) < 0.34),
// middle 8-13 mm, late 3.5-8 mm (before the dead zone is reached at about 3 d). Each band holds
// about 500 crossings, so one run's Q in a band has a counting noise of sqrt(500)/500 = 4.5 %
// and a rise Q_late / Q_early - 1 about 6.3 %; the mean of the two seeds about 4.5 %.
constexpr double kEarlyLo = 13, kEarlyHi = 17, kMidLo = 8, kMidHi = 13, kLateLo = 3.5, kLateHi = 8;

struct Rises {
  double q_late = 0;     // Q_late / Q_early - 1, mean of the seeds
  double q_noise = 0;    // its counting noise (sigma of the mean)
  double p_mid_Pa = 0;   // P_mid - P_early, mean of the seeds
  double p_late = 0;     // P_late / P_early - 1, mean of the seeds
  double p_late_Pa = 0;  // P_late - P_early, mean of the seeds
};

class ForcedDischarge : public SimulateTest {
 protected:
  Rises RunSeeds(double overweight_g) {
    // The runs end below the late band, before the piston reaches the dead zone: there the heavier
    // load rests on a few force chains through three layers of grains, and at this softening a
    // grain carrying a tenth of it (0.014 N) overlaps by 13 % of its radius (Hertz); with the
    // piston's stick-slip impacts one seed of the merged engine reached the watchdog's 25 % as the
    // piston landed (t = 0.75 s, below every band). Less softening (10x) keeps the landing but
    // halves the rise of Q this test measures (+9 % +- 4.5 % for the heavier load): softening
    // biases forced flow upwards (bench/README.md), so the bands, not the landing, are the test.
    // At 30x the heavier load still reached the watchdog inside the late band in 2 of 6 seeds
    // (h = 6.0 and 5.1 mm, with the balance every 10 steps; 1 of 6 at the landing with it every
    // step): a change of realisation could fail the test. At 20x all 8 runs (both loads, seeds
    // 1-4, 2026-12-21) reached the landing, and the rises stayed: Q +17 to +22 % (heavy), +5 to
    // +9 % (light); P +56 % and +47 %.
    stop_below_h_mm_ = kLateLo + 0.5;
    Rises r;
    double q_var = 0;
    for (long long seed : {1, 2}) {
      ForcedOptions o;
      o.overweight_g = overweight_g;
      o.seed = seed;
      o.softening = 20;
      const std::string name = fmt::format("ow{}_seed{}", overweight_g, seed);
      const Scene scene = MakeForcedScene(dir_, o, name);
      const SimulateSummary s = Run(scene, name + ".h5");
      EXPECT_TRUE(s.finished) << name;
      EXPECT_NE(s.stop_reason.find("h below"), std::string::npos) << s.stop_reason;
      const silotwin::Run run = Series(name + ".h5");
      const Band early = InHeightBand(run, kEarlyLo, kEarlyHi);
      const Band mid = InHeightBand(run, kMidLo, kMidHi);
      const Band late = InHeightBand(run, kLateLo, kLateHi);
      std::printf(
          "overweight %4.1f g, seed %lld: Q %4.0f / %4.0f / %4.0f per s, P_bottom %4.0f / %4.0f / "
          "%4.0f Pa (h %g-%g / %g-%g / %g-%g mm)\n",
          overweight_g, seed, early.Q_per_s, mid.Q_per_s, late.Q_per_s, early.P_bottom_Pa,
          mid.P_bottom_Pa, late.P_bottom_Pa, kEarlyHi, kEarlyLo, kMidHi, kMidLo, kLateHi, kLateLo);
      EXPECT_GT(early.grains, 300) << name;  // each band really holds a few hundred crossings
      EXPECT_GT(late.grains, 300) << name;
      r.q_late += 0.5 * (late.Q_per_s / early.Q_per_s - 1);
      q_var += 1 / late.grains + 1 / early.grains;  // relative variance of the ratio
      r.p_mid_Pa += 0.5 * (mid.P_bottom_Pa - early.P_bottom_Pa);
      r.p_late += 0.5 * (late.P_bottom_Pa / early.P_bottom_Pa - 1);
      r.p_late_Pa += 0.5 * (late.P_bottom_Pa - early.P_bottom_Pa);
    }
    r.q_noise = 0.5 * std::sqrt(q_var);
    return r;
  }
};

// Measured at 30x softening (2026-12-13): overweight 3.5 g (the reference's 130 g, scaled): Q +9.0 / +8.9 %, P
// +36 / +43 %; 10.5 g: Q +23 / +18 %, P +77 / +69 % (seeds 1 / 2, late against early band). The
// middle band's pressure rise: +128 / +103 Pa against +186 / +163 Pa. On the merged engine (exact
// tally, grains removed once free): Q +6.2 % and +17.4 % (noise 4.4 %), P +179 / +210 Pa against
// +408 / +392 Pa, middle band +124 against +200 Pa. With the balance tally and the thread team
// (2026-12-20, runs ended below the late band): Q +7.4 % and +15.0 % (noise 4.6 / 4.5 %), P +183
// against +451 Pa, middle band +103 against +199 Pa.
TEST_F(ForcedDischarge, FlowAndBottomPressureRiseMoreAndEarlierUnderAHeavierOverweight) {
  const Rises light = RunSeeds(3.5), heavy = RunSeeds(10.5);
  std::printf(
      "rises: light Q %+.3f (noise %.3f), P %+.3f (%+.0f Pa), P_mid %+.0f Pa; heavy Q %+.3f "
      "(noise %.3f), P %+.3f (%+.0f Pa), P_mid %+.0f Pa\n",
      light.q_late, light.q_noise, light.p_late, light.p_late_Pa, light.p_mid_Pa, heavy.q_late,
      heavy.q_noise, heavy.p_late, heavy.p_late_Pa, heavy.p_mid_Pa);
  // Q rises during the discharge: the heavier overweight's rise by more than 3 sigma of its
  // counting noise, the lighter's (about 2 sigma) at least to above zero.
  EXPECT_GT(heavy.q_late, 3 * heavy.q_noise);
  EXPECT_GT(light.q_late, 0);
  // The bottom pressure rises (an unforced discharge's falls): by more than 15 % for both, a third
  // of the smaller rise measured; P's band means vary by a few % between seeds.
  EXPECT_GT(light.p_late, 0.15);
  EXPECT_GT(heavy.p_late, 0.15);
  // Larger: the heavier overweight's rises exceed the lighter's. For Q the difference measured is
  // 0.11 against a counting noise of the difference of sqrt(2) x 4.5 % = 0.064, so only its sign
  // is asserted (1.7 sigma: a change of the engine that reshuffles the chaotic trajectories fails
  // it with a chance of about 4 %; the printed figures then tell whether the physics changed).
  // For P the rise in pascals: measured +162 / +195 Pa (light) against +434 / +400 Pa (heavy) in
  // two builds of the engine; the seeds' rises differ by 31 Pa at most, a noise of the difference
  // of the two-seed means of about 25 Pa: asserted 100 Pa apart. (The relative rise is no measure
  // of "larger": the heavier load also starts from a higher pressure; it came out +51 % against
  // +63 % in one build, +40 % against +73 % in the other.)
  EXPECT_GT(heavy.q_late, light.q_late);
  EXPECT_GT(heavy.p_late_Pa, light.p_late_Pa + 100.0)
      << "light +" << light.p_late_Pa << " Pa, heavy +" << heavy.p_late_Pa << " Pa";
  // Earlier: in the middle band, before the late one, the heavier overweight's pressure has
  // already risen more (Janssen: the rise at height h, (P_load - rho_b g lambda) e^(-h/lambda),
  // grows with the load). Measured 59 Pa apart; the seeds' middle-band rises differ by 25 Pa, a
  // noise of the difference of the two-seed means of about 17 Pa: asserted above 20 Pa.
  EXPECT_GT(heavy.p_mid_Pa - light.p_mid_Pa, 20.0)
      << "light +" << light.p_mid_Pa << " Pa, heavy +" << heavy.p_mid_Pa << " Pa";
}

}  // namespace
}  // namespace silotwin::twin
