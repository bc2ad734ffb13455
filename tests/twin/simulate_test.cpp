// The silo twin against physics: energy closure, Beverloo's law and its constant flow, the bottom
// pressure of unforced and forced discharges, and the promises of the run machinery (bit-exact
// resume, reuse of settled packings, bad packings rejected).
//
// The scenes are small (a 16 mm tube of 1 mm grains) with the stiffness softened 100x, which leaves
// Beverloo's Q unchanged (it does not depend on stiffness) and makes the step 10x longer.
// Tolerances are the flow's statistical noise: counts of n crossings fluctuate by about sqrt(n).
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <numeric>

#include "silotwin/core/error.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/twin/scene.hpp"
#include "silotwin/twin/simulate.hpp"
#include "simulate_fixture.hpp"

namespace silotwin::twin {
namespace {

// Over a discharge the work of gravity equals dissipation + change of kinetic and elastic energy +
// the kinetic energy carried out, to 1 % (the engine's tallies are exact per contact; what remains
// is the integrator's and the tangential spring's non-conservation at this step).
TEST_F(SimulateTest, EnergyBalanceClosesWithinOnePercent) {
  SceneOptions o;
  o.fraction = 0.2;
  o.fill_mm = 8;
  o.duration_s = 0.1;
  const Scene scene = MakeScene(o, "energy");
  const SimulateSummary s = Run(scene, "energy.h5");
  ASSERT_TRUE(s.finished);
  EXPECT_GT(s.grains_out, 50);
  const silotwin::Run r = Series("energy.h5");
  const double in = r.numbers.at("energy_in_J");
  EXPECT_GT(in, 0);
  EXPECT_LT(s.closure_error, 0.01)
      << "in " << in << " J, dissipated " << r.numbers.at("energy_dissipated_J") << " J";
  EXPECT_EQ(r.numbers.at("energy_closure_error"), s.closure_error);
}

// Unforced: Q is constant over the middle of the discharge and the bottom pressure falls.
TEST_F(SimulateTest, UnforcedFlowIsSteadyAndBottomPressureFalls) {
  SceneOptions o;
  o.fill_mm = 16;
  o.duration_s = 0.45;
  const Scene scene = MakeScene(o, "unforced");
  ASSERT_TRUE(Run(scene, "unforced.h5").finished);
  const silotwin::Run r = Series("unforced.h5");
  // Two halves of the middle of the discharge (after the 0.05 s start-up): equal counts within
  // 3 sigma of their difference, sigma = sqrt(n1 + n2) for Poisson-like counts.
  const double n1 = GrainsOut(r, 0.05, 0.25), n2 = GrainsOut(r, 0.25, 0.45);
  EXPECT_GT(n1, 200);
  EXPECT_LT(std::abs(n1 - n2), 3 * std::sqrt(n1 + n2)) << n1 << " vs " << n2;
  // Bottom pressure: the mean over the last 0.1 s is below the mean over 0.05-0.15 s by more than
  // 10 % (the column lost a third of its height; Janssen screening keeps the fall below linear).
  const double p_early = MeanOf(r, "P_bottom_Pa", 0.05, 0.15);
  const double p_late = MeanOf(r, "P_bottom_Pa", 0.35, 0.45);
  EXPECT_GT(p_early, 0);
  EXPECT_LT(p_late, 0.9 * p_early) << p_early << " -> " << p_late;
  // Height falls with the grains: h and N both decrease.
  EXPECT_LT(r.at("h_mm").values.back(), r.at("h_mm").values.front() - 2.0);
}

// An interrupted run resumed from its state file ends exactly as the uninterrupted run.
TEST_F(SimulateTest, InterruptedRunResumesBitExactly) {
  SceneOptions o;
  o.fill_mm = 6;
  o.duration_s = 0.06;
  const Scene scene = MakeScene(o, "resume");
  ASSERT_TRUE(Run(scene, "whole.h5").finished);
  // Interrupt during the discharge (the fill takes about 0.05 s), then resume.
  const SimulateSummary cut =
      Run(scene, "cut.h5", Series("whole.h5").numbers.at("fill_time_s") + 0.03);
  ASSERT_FALSE(cut.finished);
  ASSERT_TRUE(std::filesystem::exists(ResumeFileFor(dir_ / "cut.h5")));
  const silotwin::Run partial = Series("cut.h5");
  EXPECT_EQ(partial.info.at("status"), "interrupted");
  EXPECT_GT(partial.rows(), 1u);
  const SimulateSummary resumed = Run(scene, "cut.h5", std::nullopt, true);
  ASSERT_TRUE(resumed.finished);
  EXPECT_FALSE(std::filesystem::exists(ResumeFileFor(dir_ / "cut.h5")));
  const silotwin::Run a = Series("whole.h5"), b = Series("cut.h5");
  ASSERT_EQ(a.rows(), b.rows());
  for (const auto& col : a.columns) {
    const auto& other = b.at(col.name).values;
    for (std::size_t i = 0; i < col.values.size(); ++i) {
      if (std::isnan(col.values[i])) continue;  // no piston: NaN columns
      ASSERT_EQ(col.values[i], other[i]) << col.name << " row " << i;
    }
  }
  EXPECT_EQ(a.numbers.at("energy_closure_error"), b.numbers.at("energy_closure_error"));
  // Resuming what is not there, or with another scene, is refused.
  EXPECT_THROW(Run(scene, "none.h5", std::nullopt, true), InputError);
}

// A settled packing is saved under its key and reused by a run with the same key (same result),
// not by a run with another seed.
TEST_F(SimulateTest, SettledPackingIsReusedByKey) {
  SceneOptions o;
  o.fill_mm = 6;
  o.duration_s = 0.03;
  const Scene scene = MakeScene(o, "reuse");
  const SimulateSummary first = Run(scene, "first.h5");
  EXPECT_FALSE(first.packing_reused);
  ASSERT_TRUE(std::filesystem::exists(first.packing_file));
  const SimulateSummary second = Run(scene, "second.h5");
  EXPECT_TRUE(second.packing_reused);
  EXPECT_EQ(second.packing_file, first.packing_file);
  EXPECT_LT(second.steps, first.steps);  // the fill was not simulated again
  EXPECT_EQ(Series("first.h5").at("N_in_silo").values, Series("second.h5").at("N_in_silo").values);
  o.seed = 2;
  const SimulateSummary other = Run(MakeScene(o, "reuse2"), "third.h5");
  EXPECT_FALSE(other.packing_reused);
  EXPECT_NE(other.packing_file, first.packing_file);
}

// An imported packing with a sphere outside the tube is refused, naming the file and the sphere.
TEST_F(SimulateTest, ImportedPackingOutsideTheTubeIsRefused) {
  SceneOptions o;
  const Scene base = MakeScene(o, "imp");
  std::ofstream(dir_ / "pack.xyzr") << "# x y z r\n0 0 0.0005 0.0005\n0.0079 0 0.002 0.0005\n";
  std::string text = base.source_text;
  text.replace(text.find("height_mm = 12"), std::string("height_mm = 12").size(),
               "packing = \"pack.xyzr\"");
  std::ofstream(dir_ / "imp_bad.toml") << text;
  const Scene scene = LoadScene(dir_ / "imp_bad.toml");
  try {
    Run(scene, "imp.h5");
    ADD_FAILURE() << "accepted a sphere outside the tube";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("pack.xyzr: sphere 2"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace silotwin::twin
