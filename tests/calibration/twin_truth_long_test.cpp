// Synthetic truth on the real twin: forced discharges "measured" by the twin itself at friction
// 0.5 and Y = 70 MPa (data_samples/scenes/calib_forced.toml) at two overweights, 3.5 g and 7 g,
// three repeats each from other packings (fill seeds 11, 12 and 13), calibrated from friction 0.3
// and a stiffness 3x too high; each load is replayed once per point from the scene's fill seed 1
// and compared with its repeats' mean: every measured run is an independent realisation of the
// truth, as a real one would be. The criteria, exactly: the friction lands within its
// reported uncertainty of the truth and that uncertainty is <= 0.05; the stiffness is either
// within its uncertainty of the truth or reported as poorly determined.
//
// Why two loads and three repeats (figures in bench/README.md, "The real twin"): Q falls with
// friction and with stiffness alike, but the bottom pressure falls with friction and rises with
// stiffness, the more so under the heavier load, so the two loads' Q(h) and P_bottom(h) separate
// what one run trades; and one realisation's mean Q over the window scatters by ~2 % (the grains
// through the window are ~800: counting noise alone is 3.5 %), about what 0.1 of friction makes,
// so each load is measured three times. With two repeats (seeds 11, 12; each replayed from its
// own packing) the friction came out 0.467 +- 0.051: those two differ by 6 % in mean Q, and the
// measured curves' offset is taken from the repeats' spread.
// The same calibration through the CLI: bench/calibration/twin_truth.sh.
// Figures in bench/README.md ("Repeats averaged"). Run it with
//   ctest --test-dir build -L long
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <iostream>

#include <fmt/format.h>

#include "silotwin/calibration/dem_calibration.hpp"
#include "silotwin/calibration/twin_replay.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/twin/scene.hpp"
#include "silotwin/twin/simulate.hpp"

namespace silotwin::calib {
namespace {

namespace fs = std::filesystem;

constexpr double kTrueFriction = 0.5, kTrueYoung = 70e6;

const FittedParameter& Param(const CalibrationResult& r, const std::string& name) {
  for (const auto& p : r.parameters)
    if (p.name == name) return p;
  throw std::runtime_error("no parameter " + name);
}

TEST(TwinTruth, CalibrationRecoversTheFrictionOfForcedRunsAtTwoOverweights) {
  const fs::path dir =
      fs::temp_directory_path() / ("silotwin_twin_truth_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const twin::Scene scene =
      twin::LoadScene(fs::path(SILOTWIN_SOURCE_DIR) / "data_samples/scenes/calib_forced.toml");
  ASSERT_EQ(scene.material.friction, kTrueFriction);
  ASSERT_EQ(scene.material.young_modulus_Pa, kTrueYoung);

  // The measurements: the twin at the truth, another packing, run to the piston's landing.
  std::vector<silotwin::Run> measured;
  for (const double overweight_g : {3.5, 7.0})
    for (const std::uint64_t seed : {11u, 12u, 13u}) {
      twin::Scene truth = scene;
      truth.fill.seed = seed;
      truth.piston.overweight_g = overweight_g;
      twin::SimulateOptions o;
      o.output = dir / ("measured_" + std::to_string(measured.size()) + ".h5");
      o.packing_cache = dir / "packings";
      o.progress = false;
      o.energy_balance = false;  // a measurement has Q, h and P_bottom
      ASSERT_TRUE(twin::Simulate(truth, o).finished);
      std::vector<silotwin::Run> runs = ReadRuns(o.output);
      ASSERT_EQ(runs.size(), 1u);
      runs[0].name = fmt::format("measured_ow{}_seed{}", overweight_g, seed);
      ASSERT_NE(runs[0].find("P_bottom_Pa"), nullptr);
      measured.push_back(std::move(runs[0]));
    }

  const TwinReplay model(scene, dir / "replays");
  CalibrationOptions options;
  // Bounds: below ~50 MPa (softened 30x) a loaded column overlaps grains by more than the watchdog
  // allows (10.5 g failed at 35-55 MPa with friction 0.3, 7 g passed at 45-55 MPa); above 700 MPa
  // (10x the truth) a step is 3x shorter than the truth's for no gain.
  options.parameters = ParseParameters("friction,young", "friction=0.1:1.0,young=50e6:7e8", model,
                                       "friction=0.3,young=2.1e8");
  options.jobs = 2;
  const CalibrationResult r = Calibrate(model, measured, options);
  std::cout << Summarize(r);

  const auto& mu = Param(r, "friction");
  EXPECT_TRUE(mu.identifiable) << mu.note;
  EXPECT_NEAR(mu.value, kTrueFriction, mu.std_error);
  EXPECT_LE(mu.std_error, 0.05);
  EXPECT_GT(mu.std_error, 1e-4);  // an error, not a zero
  const auto& young = Param(r, "young_modulus_Pa");
  if (young.identifiable) {
    EXPECT_NEAR(std::log(young.value), std::log(kTrueYoung), young.std_error / young.value);
  } else {
    EXPECT_FALSE(young.note.empty());  // says why: poorly determined, or a flat direction
  }
  // Failed evaluations (a replay the watchdog stops, a column that jams above the window at a
  // stencil point) are allowed: the calibration records them and rejects the step.
  std::cout << "replays " << r.diagnostics.replays_run << " (" << r.diagnostics.failed_evaluations
            << " evaluations failed), " << r.diagnostics.mean_replay_wall_s << " s wall each\n";
  if (!HasFailure()) fs::remove_all(dir);
}

}  // namespace
}  // namespace silotwin::calib
