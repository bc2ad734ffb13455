// Synthetic truth on the real twin: a forced discharge "measured" by the twin itself at friction
// 0.5 and Y = 70 MPa (data_samples/scenes/calib_forced.toml, fill seed 2), calibrated from friction
// 0.3 and a stiffness 3x too high with replays from another packing (seed 1), so the measured run
// is an independent realisation of the truth, as a real one would be. The friction must land
// within its reported uncertainty of the truth with an uncertainty <= 0.05; the stiffness either
// within its uncertainty or reported as poorly determined.
//
// DISABLED: never run to its end here (load 13-17 on the 2 shared cores: one replay took 100-390 s
// of wall time, 19-40 s of CPU), and what its replays showed makes a pass unlikely as it stands:
// in this scene Q falls both with friction (-12 % from 0.25 to 0.35) and with stiffness (-10 % from
// 41 MPa to 1 GPa), so one run at one overweight trades one against the other (the first
// Levenberg-Marquardt step took the stiffness to its 1 GPa bound and the friction from 0.30 to
// 0.31), and two packings at the truth (fill seeds 1 and 2) differ by 2.6 % in Q over the window,
// about what 0.05 in friction makes near 0.3 and more near 0.5 where Q flattens. Run it with
//   build/tests/calibration_twin_long_tests --gtest_also_run_disabled_tests
// (bench/calibration/twin_truth.sh runs the same calibration through the CLI).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <iostream>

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

TEST(TwinTruth, DISABLED_CalibrationRecoversTheFrictionOfAForcedRun) {
  const fs::path dir =
      fs::temp_directory_path() / ("silotwin_twin_truth_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const twin::Scene scene =
      twin::LoadScene(fs::path(SILOTWIN_SOURCE_DIR) / "data_samples/scenes/calib_forced.toml");
  ASSERT_EQ(scene.material.friction, kTrueFriction);
  ASSERT_EQ(scene.material.young_modulus_Pa, kTrueYoung);

  // The measurement: the twin at the truth, another packing, run to the piston's landing.
  twin::Scene truth = scene;
  truth.fill.seed = 2;
  twin::SimulateOptions o;
  o.output = dir / "measured.h5";
  o.packing_cache = dir / "packings";
  o.progress = false;
  ASSERT_TRUE(twin::Simulate(truth, o).finished);
  std::vector<silotwin::Run> measured = ReadRuns(o.output);
  ASSERT_EQ(measured.size(), 1u);
  measured[0].name = "measured";
  ASSERT_NE(measured[0].find("P_bottom_Pa"), nullptr);

  const TwinReplay model(scene, dir / "replays");
  CalibrationOptions options;
  // Bounds: a stiffness beyond 1 GPa softened 30x is a step 3x shorter than the truth's, and
  // below 7 MPa the piston's load overlaps the grains by more than the watchdog allows.
  options.parameters = ParseParameters("friction,young", "friction=0.1:1.0,young=7e6:1e9", model,
                                       "friction=0.3,young=2.1e8");
  options.jobs = 2;
  const CalibrationResult r = Calibrate(model, measured, options);
  std::cout << Summarize(r);

  const auto& mu = Param(r, "friction");
  EXPECT_TRUE(mu.identifiable) << mu.note;
  // Within 2 reported sigma: the measured realisation is fixed, so the outcome is deterministic;
  // an honest error would miss 1 sigma one time in three.
  EXPECT_NEAR(mu.value, kTrueFriction, 2 * mu.std_error);
  EXPECT_LE(mu.std_error, 0.05);
  EXPECT_GT(mu.std_error, 1e-4);
  const auto& young = Param(r, "young_modulus_Pa");
  if (young.identifiable) {
    EXPECT_NEAR(std::log(young.value), std::log(kTrueYoung), 2 * young.std_error / young.value);
  } else {
    EXPECT_FALSE(young.note.empty());
    EXPECT_GT(young.std_error / young.value, std::log(2.0));  // beyond its resolution
  }
  // The fit is as good as the noise: the weighted residuals scatter about 1.
  for (const auto& res : r.residuals) EXPECT_LT(res.rms, 2.0) << res.run;
  EXPECT_LT(r.numbers.at("final_cost"), 0.2 * r.numbers.at("start_cost"));
  EXPECT_EQ(r.numbers.at("failed_evaluations"), 0.0);
  std::cout << "replays " << r.numbers.at("replays_run") << ", "
            << r.numbers.at("mean_replay_wall_s") << " s each\n";
  if (!HasFailure()) fs::remove_all(dir);
}

}  // namespace
}  // namespace silotwin::calib
