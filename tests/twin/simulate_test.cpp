// The silo twin against physics: energy closure, Beverloo's law and its constant flow, the bottom
// pressure of unforced and forced discharges, and the promises of the run machinery (bit-exact
// resume, reuse of settled packings, bad packings rejected).
//
// The scenes are small (a 16 mm tube of 1 mm grains) with the stiffness softened 100x, which leaves
// Beverloo's Q unchanged (it does not depend on stiffness) and makes the step 10x longer.
// Tolerances are the flow's statistical noise: counts of n crossings fluctuate by about sqrt(n).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <numeric>

#include "silotwin/core/error.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/core/version.hpp"
#include "silotwin/twin/scene.hpp"
#include "silotwin/twin/simulate.hpp"
#include "simulate_fixture.hpp"

namespace silotwin::twin {
namespace {

// Over a discharge the work of gravity and of the piston's load equals the dissipation (the
// engine's exact tally, the validation mode: with the default, the dissipation is taken from this
// balance) + the change of kinetic (velocity Verlet's) and elastic energy + the kinetic energy
// carried out by the removed grains, unforced and with a loaded piston, at the scenes' default
// step (0.6 of the stable limit). What remains is the trapezoid rule's O(dt^2) error on the
// Hertz potential (the engine's kExact tally). Measured here (Release): 0.027 %
// unforced, 0.0088 % forced; on the same unforced scene with seeds 2 and 3: 0.0066 % and 0.074 %,
// with friction 0: 0.025 %, at 0.3 / 1.0 of the limit: 0.025 % / 0.12 %. The issue asks for 1 %;
// this asserts 0.3 %, four times the worst seen at this step, so that a leak of a tenth of the
// issue's bound fails.
constexpr double kClosureTolerance = 0.003;

TEST_F(SimulateTest, EnergyBalanceClosesToAPercent) {
  exact_dissipation_ = true;
  // The closure error of a small discharge (16 mm tube, 8 mm of grains, 6 mm orifice).
  auto closure = [&](const SceneOptions& o, const std::string& name) {
    const SimulateSummary s = Run(MakeScene(o, name), name + ".h5");
    EXPECT_TRUE(s.finished);
    EXPECT_GT(s.grains_out, 50);
    const silotwin::Run r = Series(name + ".h5");
    const double in = r.numbers.at("energy_in_J");
    EXPECT_GT(in, 0);
    EXPECT_EQ(r.numbers.at("energy_closure_error"), s.closure_error);
    std::printf("%s: work in %.4g J, dissipated %.4g J, closure error %.3g %%\n", name.c_str(), in,
                r.numbers.at("energy_dissipated_J"), 100 * s.closure_error);
    return s.closure_error;
  };
  SceneOptions o;
  o.fill_mm = 8;
  o.duration_s = 0.1;
  EXPECT_LT(closure(o, "unforced"), kClosureTolerance);
  // The column's own packing fraction (measured 0.574): a random packing of frictional spheres,
  // between random loose (~0.55, less by the looser layer on the wall of this narrow tube) and
  // random close (0.64).
  EXPECT_GT(Series("unforced.h5").numbers.at("packing_fraction"), 0.53);
  EXPECT_LT(Series("unforced.h5").numbers.at("packing_fraction"), 0.64);
  o.piston = true;
  o.overweight_g = 20;
  o.softening = 30;  // the loaded column's overlaps stay small (as in the forced long test)
  EXPECT_LT(closure(o, "forced"), kClosureTolerance);
}

// An interrupted run resumed from its state file ends exactly as the uninterrupted run: every
// column and every number, the tallies' too (the resume file holds every tally by name and the
// tally's record of the last step: the energies of the balance, or the exact tally's kept force
// parts, so the step after the resume books its dissipation as the uninterrupted run does), with
// W_D from the balance and from the exact tally. Forced, on two threads (the resumed run has the
// same thread chunks), so that the piston and the per-thread sums are in it.
TEST_F(SimulateTest, InterruptedRunResumesBitExactly) {
  SceneOptions o;
  o.fill_mm = 6;
  o.duration_s = 0.06;
  o.piston = true;
  o.overweight_g = 10;
  o.softening = 30;
  o.threads = 2;
  const Scene scene = MakeScene(o, "resume");
  for (bool exact : {false, true}) {
    SCOPED_TRACE(exact ? "exact tally" : "energy balance");
    exact_dissipation_ = exact;
    const std::string whole = exact ? "whole_exact.h5" : "whole.h5";
    const std::string cut_file = exact ? "cut_exact.h5" : "cut.h5";
    const SimulateSummary first = Run(scene, whole);
    ASSERT_TRUE(first.finished);
    // Interrupt during the discharge (the fill takes about 0.07 s), then resume.
    const SimulateSummary cut =
        Run(scene, cut_file, Series(whole).numbers.at("fill_time_s") + 0.03);
    ASSERT_FALSE(cut.finished);
    ASSERT_TRUE(std::filesystem::exists(ResumeFileFor(dir_ / cut_file)));
    const silotwin::Run partial = Series(cut_file);
    EXPECT_EQ(partial.info.at("status"), "interrupted");
    EXPECT_GT(partial.rows(), 1u);
    const SimulateSummary resumed = Run(scene, cut_file, std::nullopt, true);
    ASSERT_TRUE(resumed.finished);
    EXPECT_FALSE(std::filesystem::exists(ResumeFileFor(dir_ / cut_file)));
    // The whole run's cost, over its two pieces: the piston's and the discharge's particle-steps
    // of the uninterrupted run exactly (the cut run settled nothing: it reused the packing), the
    // first piece's time to its saved state and this one's.
    EXPECT_EQ(cut.run.pieces, 1);
    EXPECT_EQ(resumed.run.pieces, 2);
    EXPECT_EQ(first.run.pieces, 1);
    EXPECT_EQ(first.run.particle_steps, first.settle.particle_steps + first.piston.particle_steps +
                                            first.discharge.particle_steps);
    EXPECT_EQ(resumed.run.particle_steps,
              first.piston.particle_steps + first.discharge.particle_steps);
    EXPECT_EQ(cut.run.particle_steps + resumed.discharge.particle_steps,
              resumed.run.particle_steps);
    EXPECT_GE(resumed.run.wall_s - resumed.wall_s, cut.wall_s);  // saved after its summary
    EXPECT_LT(resumed.run.wall_s - resumed.wall_s, cut.wall_s + 5.0);
    EXPECT_GE(resumed.run.cpu_s, cut.run.cpu_s);
    const silotwin::Run a = Series(whole), b = Series(cut_file);
    ExpectSameSeries(a, b, "resumed");
    EXPECT_GT(a.at("W_D_W").values.back(), 0) << "the tallies should run";
    // The discharge's numbers (the fill's differ by design: the cut run reused the first run's
    // settled packing, so it reports no settling of its own).
    for (const char* key :
         {"energy_in_J", "energy_dissipated_J", "energy_delta_kinetic_J", "energy_delta_elastic_J",
          "energy_removed_kinetic_J", "energy_closure_error", "grains_out", "t_end_s"})
      EXPECT_EQ(a.numbers.at(key), b.numbers.at(key)) << key;
  }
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

// A sweep keeps its packings for every build that resumes it (as it keeps its finished rows), a
// cache only for the build that settled them: the two keys differ in the build alone, and
// neither finds the other's packing.
TEST_F(SimulateTest, ASweepsPackingsServeEveryBuildACachesOnlyItsOwn) {
  SceneOptions o;
  o.fill_mm = 6;
  o.duration_s = 0.03;
  const Scene scene = MakeScene(o, "scope");
  const double dt = SceneTimeStep(scene);
  std::string this_build = PackingKeyText(scene, dt, PackingScope::kThisBuild);
  const std::string any_build = PackingKeyText(scene, dt, PackingScope::kAnyBuild);
  EXPECT_NE(this_build.find(VersionDetail()), std::string::npos) << this_build;
  EXPECT_EQ(any_build.find(VersionDetail()), std::string::npos) << any_build;
  this_build.replace(this_build.find(VersionDetail()), std::string(VersionDetail()).size(),
                     "(any build)");
  EXPECT_EQ(this_build, any_build);

  packing_scope_ = PackingScope::kAnyBuild;
  const SimulateSummary sweep = Run(scene, "sweep.h5");
  EXPECT_FALSE(sweep.packing_reused);
  EXPECT_EQ(sweep.packing_file.filename(),
            "packing-" + PackingKey(scene, dt, PackingScope::kAnyBuild) + ".h5");
  EXPECT_TRUE(Run(scene, "sweep2.h5").packing_reused);
  packing_scope_ = PackingScope::kThisBuild;
  const SimulateSummary cache = Run(scene, "cache.h5");
  EXPECT_FALSE(cache.packing_reused);
  EXPECT_NE(cache.packing_file, sweep.packing_file);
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
