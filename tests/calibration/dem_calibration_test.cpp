// The DEM calibration machinery against a cheap deterministic-plus-noise replay (toy_replay.hpp):
// recovery of a known friction with an honest uncertainty, identifiability reporting, the cache,
// early stopping, failing replays and bad inputs. The physics of the real twin is tested with it.
#include "silotwin/calibration/dem_calibration.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <iostream>
#include <numeric>
#include <random>

#include <fmt/format.h>
#include <gtest/gtest.h>

#include "silotwin/core/calibration_file.hpp"
#include "silotwin/core/error.hpp"
#include "synthetic_runs.hpp"
#include "toy_replay.hpp"

namespace silotwin::calib {
namespace {

namespace fs = std::filesystem;
using testing::ExperimentToml;
using testing::MeasuredToyRun;
using testing::ToyReplay;

constexpr double kTrueFriction = 0.5, kTrueYoung = 70e6;

std::vector<silotwin::Run> ForcedRuns(unsigned salt = 1) {
  return {MeasuredToyRun("ow100g", ExperimentToml(15, 40, 100), kTrueFriction, kTrueYoung, salt),
          MeasuredToyRun("ow300g", ExperimentToml(15, 40, 300), kTrueFriction, kTrueYoung, salt)};
}

// The scene starts far away: friction 0.3, stiffness 3x too high.
ToyReplay StartModel() { return ToyReplay(ExperimentToml(15), 0.3, 3 * kTrueYoung); }

CalibrationOptions Options(const ReplayModel& model) {
  CalibrationOptions o;
  o.parameters = ParseParameters("friction,young", "", model);
  return o;
}

const FittedParameter& Param(const CalibrationResult& r, const std::string& name) {
  for (const auto& p : r.parameters)
    if (p.name == name) return p;
  throw std::runtime_error("no parameter " + name);
}

class DemCalibrationFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("silotwin_calib_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST(CurveResiduals, AreUnitScatterBetweenTwoRealisationsOfTheSameTruth) {
  // Measured and replayed at the same parameters, independent noise: the weighted residuals must
  // scatter with sd 1 if the cell errors (with the autocorrelation correction) are honest.
  std::vector<double> r;
  for (unsigned salt = 1; salt <= 10; ++salt) {
    const silotwin::Run measured =
        MeasuredToyRun("m", ExperimentToml(15, 40, 200), 0.5, 70e6, salt);
    const silotwin::Run replay =
        MeasuredToyRun("m", ExperimentToml(15, 40, 200), 0.5, 70e6, salt + 100);
    MeasuredTarget target = MakeTarget(measured, {});
    SetReplayNoise(target, replay);
    const auto res = WeightedResiduals(target, replay, {});
    r.insert(r.end(), res.begin(), res.end());
  }
  ASSERT_EQ(r.size(), 200u);
  const double mean = std::accumulate(r.begin(), r.end(), 0.0) / 200.0;
  double ss = 0;
  for (double x : r) ss += (x - mean) * (x - mean);
  const double sd = std::sqrt(ss / 199.0);
  // 200 values: the sd of a unit sd estimate is 0.05; the errors themselves are estimated from
  // ~20 samples per cell. Bounds at about 4 sigma.
  EXPECT_NEAR(mean, 0.0, 0.3);
  EXPECT_GT(sd, 0.8);
  EXPECT_LT(sd, 1.25);
}

// A bottom pressure P = P0 (1 + h / 100 mm) with 3 % white noise, scaled by `scale`.
void AddBottomPressure(silotwin::Run& run, double scale, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 0.03);
  std::vector<double> p;
  for (double h : run.at("h_mm").values)
    p.push_back(scale * 2000.0 * (1 + h / 100) * (1 + normal(rng)));
  run.add("P_bottom_Pa", p);
}

TEST(CurveResiduals, BottomPressureIsComparedWhereMeasured) {
  silotwin::Run measured = MeasuredToyRun("m", ExperimentToml(15, 40, 200), 0.5, 70e6, 1);
  AddBottomPressure(measured, 1.0, 11);
  MeasuredTarget target = MakeTarget(measured, {});
  ASSERT_TRUE(target.measured_P_bottom.has_value());
  EXPECT_EQ(target.residual_count({}), 40u);  // 20 cells of Q, 20 of P_bottom
  // A replay at the same Q law whose pressure is 10 % high: its 20 pressure residuals sit at
  // about 0.1 P / (the cells' error, ~0.03 P / sqrt(n) each) >> 1, while its Q residuals scatter
  // about 0 with sd 1 (CurveResiduals.AreUnitScatter...). Seen: 4.9 and up.
  silotwin::Run replay = MeasuredToyRun("m", ExperimentToml(15, 40, 200), 0.5, 70e6, 2);
  AddBottomPressure(replay, 1.1, 12);
  SetReplayNoise(target, replay);
  const auto r = WeightedResiduals(target, replay, {});
  ASSERT_EQ(r.size(), 40u);
  for (std::size_t i = 20; i < 40; ++i) EXPECT_GT(r[i], 3.0) << i;  // each 3 sd or more
  double q_mean = 0;
  for (std::size_t i = 0; i < 20; ++i) q_mean += r[i] / 20;
  EXPECT_LT(std::abs(q_mean), 1.0);
  // Asked not to, or without the column in the measured run, the pressure is not compared.
  ResidualOptions without;
  without.use_P_bottom = false;
  EXPECT_EQ(MakeTarget(measured, without).residual_count(without), 20u);
  // A replay without P_bottom_Pa cannot be compared with a measured pressure: a RunError.
  const silotwin::Run bare = MeasuredToyRun("m", ExperimentToml(15, 40, 200), 0.5, 70e6, 3);
  EXPECT_THROW(SetReplayNoise(target, bare), RunError);
  EXPECT_THROW(WeightedResiduals(target, bare, {}), RunError);
}

// The run's rows whose column height passes `keep` (a shorter measurement of the same discharge).
silotwin::Run KeepRows(silotwin::Run run, const std::function<bool(double h_mm)>& keep) {
  const std::vector<double> h = run.at("h_mm").values;
  for (auto& column : run.columns) {
    std::vector<double> kept;
    for (std::size_t i = 0; i < h.size(); ++i)
      if (keep(h[i])) kept.push_back(column.values[i]);
    column.values = std::move(kept);
  }
  return run;
}

// Repeats of one load make one target: the mean of their cells over the column height every
// repeat's window covers, each cell's error that of the mean, and each repeat's own cells kept.
TEST(CurveResiduals, RepeatsOfOneLoadAreAveragedOverTheHeightTheyShare) {
  const std::string toml = ExperimentToml(15, 40, 200);
  const silotwin::Run a = MeasuredToyRun("a", toml, 0.5, 70e6, 1);
  const silotwin::Run b = KeepRows(MeasuredToyRun("b", toml, 0.5, 70e6, 2),
                                   [](double h) { return h <= 100; });  // filmed from 100 mm
  const MeasuredTarget only_a = MakeTarget(a, {});
  const MeasuredTarget only_b = MakeTarget(b, {});
  ASSERT_GT(only_a.h_top_mm, only_b.h_top_mm);
  const std::vector<silotwin::Run> both = {a, b};
  const MeasuredTarget t = MakeTarget(both, {});
  EXPECT_EQ(t.run, "a + b");
  EXPECT_EQ(t.h_top_mm, only_b.h_top_mm);
  EXPECT_EQ(t.h_bottom_mm, std::max(only_a.h_bottom_mm, only_b.h_bottom_mm));
  ASSERT_EQ(t.repeats.size(), 2u);
  const CellMeans ca = MeansOverCells(a, t.h_bottom_mm, t.h_top_mm, 20);
  const CellMeans cb = MeansOverCells(b, t.h_bottom_mm, t.h_top_mm, 20);
  for (std::size_t c = 0; c < 20; ++c) {
    EXPECT_DOUBLE_EQ(t.repeats[0].Q.mean[c], ca.mean[c]);
    EXPECT_DOUBLE_EQ(t.measured.mean[c], 0.5 * (ca.mean[c] + cb.mean[c])) << c;
    EXPECT_DOUBLE_EQ(t.measured.error[c], 0.5 * std::hypot(ca.error[c], cb.error[c])) << c;
  }
  // Repeats that share no height, and a bottom pressure measured in one repeat only.
  const std::vector<silotwin::Run> apart = {KeepRows(a, [](double h) { return h > 90; }),
                                            KeepRows(b, [](double h) { return h < 60; })};
  EXPECT_THROW(MakeTarget(apart, {}), InputError);
  silotwin::Run a_with_p = a;
  AddBottomPressure(a_with_p, 1.0, 11);
  const std::vector<silotwin::Run> mixed = {a_with_p, b};
  EXPECT_THROW(MakeTarget(mixed, {}), InputError);
}

TEST_F(DemCalibrationFiles, RecoversFrictionAndReportsStiffnessFromForcedRuns) {
  const ToyReplay model = StartModel();
  CalibrationOptions options = Options(model);
  options.cache_file = dir_ / "cache.jsonl";
  const auto runs = ForcedRuns();
  const CalibrationResult r = Calibrate(model, runs, options);
  std::cout << Summarize(r);
  const auto& mu = Param(r, "friction");
  EXPECT_TRUE(mu.identifiable) << mu.note;
  // Within 2 reported sigma (a 5 % chance to fail for honest errors at a fixed noise realisation;
  // the realisation is fixed, so the outcome is deterministic) and the error is small.
  EXPECT_NEAR(mu.value, kTrueFriction, 2 * mu.std_error);
  EXPECT_LE(mu.std_error, 0.05);
  EXPECT_GT(mu.std_error, 1e-4);  // not a precise-looking number from noise-free arithmetic
  const auto& young = Param(r, "young_modulus_Pa");
  if (young.identifiable) {
    EXPECT_NEAR(std::log(young.value), std::log(kTrueYoung), 2 * young.std_error / young.value);
  } else {
    EXPECT_FALSE(young.note.empty());
    EXPECT_GT(young.std_error / young.value, std::log(2.0));  // beyond its resolution
  }
  // The fit is as good as the noise: rms weighted residual about 1 per run.
  for (const auto& res : r.residuals) {
    EXPECT_LT(res.rms, 2.0) << res.run;
    EXPECT_EQ(res.n_points, 20.0);
  }
  EXPECT_LT(r.diagnostics.final_cost, 0.1 * r.diagnostics.start_cost);
  EXPECT_GE(Param(r, "friction").derivative_signal_to_noise, 3.0);
  const std::string& scene = r.files.at("calibrated_scene.toml");
  const auto at = scene.find("friction = ");
  ASSERT_NE(at, std::string::npos) << scene;
  EXPECT_NEAR(std::stod(scene.substr(at + 11)), mu.value, 1e-5 * mu.value) << scene;
  // The history has every evaluation, and the result survives the CALIB.h5 round trip.
  EXPECT_EQ(r.history.rows(), r.diagnostics.evaluations);
  WriteCalibration(dir_ / "CALIB.h5", r);
  const CalibrationResult back = ReadCalibration(dir_ / "CALIB.h5");
  EXPECT_EQ(Param(back, "friction").value, mu.value);
  EXPECT_EQ(Param(back, "young_modulus_Pa").identifiable, young.identifiable);
  EXPECT_EQ(back.history.rows(), r.history.rows());

  // Replays stop once the window is covered: none emptied the column.
  EXPECT_GT(model.lowest_h_mm(), 1.0);

  // A restarted calibration takes every replay from the cache file and lands on the same point.
  const ToyReplay again = StartModel();
  const CalibrationResult r2 = Calibrate(again, runs, options);
  EXPECT_EQ(again.calls(), 0);
  EXPECT_EQ(Param(r2, "friction").value, mu.value);
  EXPECT_GT(r2.diagnostics.replays_from_cache_file, 0u);
}

TEST(DemCalibration, UnforcedRunsLeaveFrictionUnidentified) {
  const ToyReplay model = StartModel();
  const std::vector<silotwin::Run> runs = {
      MeasuredToyRun("unforced", ExperimentToml(15), kTrueFriction, kTrueYoung, 1)};
  const CalibrationResult r = Calibrate(model, runs, Options(model));
  EXPECT_FALSE(Param(r, "friction").identifiable);
  EXPECT_FALSE(Param(r, "young_modulus_Pa").identifiable);
  EXPECT_FALSE(Param(r, "friction").note.empty());
}

TEST(DemCalibration, NoisyReplaysGetLargerDerivativeSteps) {
  ToyReplay model = StartModel();
  model.rel_noise = 0.3;  // a 30 % noisy replay: a 0.05 step in friction measures noise
  CalibrationOptions options = Options(model);
  options.parameters.resize(1);  // friction only
  options.max_iterations = 3;
  const auto runs = ForcedRuns();
  const CalibrationResult r = Calibrate(model, runs, options);
  EXPECT_GT(Param(r, "friction").derivative_step, 0.05);
}

TEST(DemCalibration, FailingReplaysAreRecordedAndSurvived) {
  ToyReplay model = StartModel();
  model.fails = [](double, int call) { return call % 5 == 0; };  // every fifth replay fails
  const auto runs = ForcedRuns();
  const CalibrationResult r = Calibrate(model, runs, Options(model));
  EXPECT_GT(r.diagnostics.failed_evaluations, 0u);
  const auto& failed = r.history.at("failed").values;
  EXPECT_GT(std::accumulate(failed.begin(), failed.end(), 0.0), 0.0);
  EXPECT_LT(std::abs(Param(r, "friction").value - kTrueFriction), 0.1);
}

TEST(DemCalibration, AReplayFailingAtTheStartIsARunError) {
  ToyReplay model = StartModel();
  model.fails = [](double, int) { return true; };
  const auto runs = ForcedRuns();
  EXPECT_THROW(Calibrate(model, runs, Options(model)), RunError);
}

TEST(DemCalibration, RefusesBadInputs) {
  const ToyReplay model = StartModel();
  const auto runs = ForcedRuns();
  // A measured run from another silo (30 mm) than the scene's (40 mm).
  const std::vector<silotwin::Run> other = {
      MeasuredToyRun("other", ExperimentToml(15, 30, 100), 0.5, 70e6, 1)};
  EXPECT_THROW(Calibrate(model, other, Options(model)), InputError);
  EXPECT_THROW(Calibrate(model, std::span<const silotwin::Run>{}, Options(model)), InputError);
  // Bounds that exclude the start (0.3), malformed bounds, unknown parameters.
  EXPECT_THROW(ParseParameters("friction", "friction=0.4:0.9", model), InputError);
  EXPECT_THROW(ParseParameters("friction", "friction=0.9:0.4", model), InputError);
  EXPECT_THROW(ParseParameters("friction", "friction=0.1", model), InputError);
  EXPECT_THROW(ParseParameters("friction,cohesion", "", model), InputError);
  EXPECT_THROW(ParseParameters("friction,friction", "", model), InputError);
  EXPECT_THROW(ParseParameters("young", "young=0:1e9", model), InputError);
  // Starts: outside the bounds, malformed, or of a parameter not fitted.
  EXPECT_THROW(ParseParameters("friction", "friction=0.2:0.9", model, "friction=0.1"), InputError);
  EXPECT_THROW(ParseParameters("friction", "", model, "friction"), InputError);
  EXPECT_THROW(ParseParameters("friction", "", model, "friction=abc"), InputError);
  EXPECT_THROW(ParseParameters("friction", "", model, "young=1e8"), InputError);
  EXPECT_EQ(ParseParameters("friction,young", "", model, "young=1e8")[1].start, 1e8);
  CalibrationOptions options = Options(model);
  options.parameters[0].lower = 0.35;
  EXPECT_THROW(Calibrate(model, runs, options), InputError);
  // A user window outside the run, and a run that is all transient.
  options = Options(model);
  options.residuals.window.t_begin_s = 100;
  EXPECT_THROW(Calibrate(model, runs, options), InputError);
  ToyReplay short_truth(ExperimentToml(15, 40, 100), 0.5, 70e6, 1);
  short_truth.fill_mm = 8;  // 0.3 s of start-up, then the collapse: nothing steady
  const ReplayCondition c{"short", ParseExperiment(ExperimentToml(15, 40, 100), "short"), 100,
                          true};
  const std::vector<silotwin::Run> transient = {short_truth.Simulate(c, {}, {}, {0, 0})};
  EXPECT_THROW(Calibrate(model, transient, Options(model)), InputError);
  // An empty run, and one without the experiment file it was measured with.
  std::vector<silotwin::Run> empty = {runs[0]};
  for (auto& column : empty[0].columns) column.values.clear();
  EXPECT_THROW(Calibrate(model, empty, Options(model)), InputError);
  std::vector<silotwin::Run> anonymous = {runs[0]};
  anonymous[0].files.clear();
  EXPECT_THROW(Calibrate(model, anonymous, Options(model)), InputError);
}

}  // namespace
}  // namespace silotwin::calib

namespace silotwin::calib {
namespace {

// Over 30 independent "measured" noise realisations, the friction pulls (fit - truth) / error.
// The stiffness is free and undetermined (the toy's Q changes by 0.2 % per e-fold of it), and the
// friction compensates what little it does, so the friction's error must be marginal over it:
// conditional on the stiffness the pulls had rms 1.7 (Release) to 2.0 (ASan build, other noise
// realisations: the toy seeds its noise with the printed parameter values, which the last bits of
// the search change); with the stiffness spread over its bounds 0.49; with the spread the data
// allow (parameter_errors.cpp) 1.06-1.32 (mean +0.52) while the polish's surface was fitted to a
// stencil's few replays. Fitted to composite designs (more replays, their noise averaged), the
// bias went and the pulls have rms 0.55-0.60 (mean -0.1): the friction found moves less than the
// error allows, since the polish does not step along the undetermined stiffness (1 sigma 2-4
// e-folds) that the marginal error lets the friction trade with. Conservative, by design, where a
// parameter is undetermined. Bounds: [0.45, 1.5], 30 pulls estimate an rms to about +-0.13; no
// single pull beyond 4.
TEST(DemCalibration, FrictionErrorIsHonestOverNoiseRealisations) {
  std::vector<double> pulls;
  for (unsigned salt = 1; salt <= 30; ++salt) {
    const ToyReplay model = StartModel();
    const auto runs = ForcedRuns(salt);
    const CalibrationResult r = Calibrate(model, runs, Options(model));
    const auto& mu = Param(r, "friction");
    ASSERT_TRUE(mu.identifiable) << "salt " << salt << ": " << mu.note;
    pulls.push_back((mu.value - kTrueFriction) / mu.std_error);
    EXPECT_LT(std::abs(pulls.back()), 4.0) << "salt " << salt;
  }
  double ss = 0, sum = 0;
  for (double p : pulls) {
    ss += p * p;
    sum += p;
  }
  const double rms = std::sqrt(ss / static_cast<double>(pulls.size()));
  std::cout << "friction pulls over " << pulls.size() << " realisations: rms " << rms << ", mean "
            << sum / static_cast<double>(pulls.size()) << "\n";
  EXPECT_GT(rms, 0.45);
  EXPECT_LT(rms, 1.5);
}

// The DEM's own noise: a realisation shifts a whole curve by a few per cent (2 % sd in mean Q
// between replays of the forced twin scene, up to 12 % apart), in the measured runs and in every
// replay. Here 3 % per curve on top of the 2 % sample noise, two repeats at each of two loads
// (averaged, one replay per load and point: pulls rms 0.93, median error 0.011; with a replay per
// repeat, twice the replays, rms 0.76). Without the curves' common mode in the error
// (curve_modes.hpp, CurveOffset) the cells were taken as independent: here the pulls had rms
// 19 (median error 0.002 against 0.035 with it), and on the real twin the friction came out
// 0.450 +- 0.005 for a truth of 0.5. With it, and the polish's plain least squares: rms 1.03, 2 of
// 30 reported as not determined. With generalised least squares (the common mode in the weights
// too, not only in the error): rms 0.91-0.93, all 30 identified, and the median error 0.009, a
// quarter of least squares' 0.035: a curve's cells that move together now count as one offset.
// Bounds as above, the lower at 0.6: the curves' offsets, not the stiffness's trade, make the
// friction's error here.
TEST(DemCalibration, FrictionErrorIsHonestWhenAPackingShiftsAWholeCurve) {
  constexpr double kCurveNoise = 0.03;
  std::vector<double> pulls, errors;
  int unidentified = 0;
  for (unsigned salt = 1; salt <= 30; ++salt) {
    ToyReplay model = StartModel();
    model.curve_noise = kCurveNoise;
    std::vector<silotwin::Run> runs;
    for (double ow : {100.0, 300.0})
      for (unsigned repeat = 0; repeat < 2; ++repeat)
        runs.push_back(MeasuredToyRun(fmt::format("ow{}g_{}", ow, repeat),
                                      ExperimentToml(15, 40, ow), kTrueFriction, kTrueYoung,
                                      1000 * salt + repeat, kCurveNoise));
    const CalibrationResult r = Calibrate(model, runs, Options(model));
    const auto& mu = Param(r, "friction");
    if (!mu.identifiable) {  // honest too, if rare: slopes this noisy can look flat
      std::cout << "salt " << salt << ": friction " << mu.note << "\n";
      ++unidentified;
      continue;
    }
    pulls.push_back((mu.value - kTrueFriction) / mu.std_error);
    errors.push_back(mu.std_error);
    EXPECT_LT(std::abs(pulls.back()), 4.0) << "salt " << salt;
    // The curves' offsets the calibration estimated: the measured ones at least the replays'.
    EXPECT_GE(r.diagnostics.Q.measured.offset, r.diagnostics.Q.replay.offset);
  }
  double ss = 0, sum = 0;
  for (double p : pulls) {
    ss += p * p;
    sum += p;
  }
  const double rms = std::sqrt(ss / static_cast<double>(pulls.size()));
  std::cout << "friction pulls with a 3 % offset per curve, over " << pulls.size()
            << " realisations: rms " << rms << ", mean " << sum / static_cast<double>(pulls.size())
            << ", median error " <<
      [&] {
        std::sort(errors.begin(), errors.end());
        return errors[errors.size() / 2];
      }() << ", friction not identified in "
            << unidentified << "\n";
  EXPECT_LE(unidentified, 3);
  EXPECT_GT(rms, 0.6);
  EXPECT_LT(rms, 1.5);
}

// Three repeats at each of two loads: one replay per load and point (the repeats' mean is the
// target), a fit row and an experiment file per measured run, and a smaller error than one repeat
// per load gives (the measurement's part falls as 1 / sqrt(3); the replays' does not).
TEST(DemCalibration, RepeatsOfALoadAreReplayedOnceAndReportedPerRun) {
  constexpr double kCurveNoise = 0.03;
  std::vector<silotwin::Run> runs, first_only;
  for (double ow : {100.0, 300.0})
    for (unsigned repeat = 0; repeat < 3; ++repeat) {
      runs.push_back(MeasuredToyRun(fmt::format("ow{}g_{}", ow, repeat), ExperimentToml(15, 40, ow),
                                    kTrueFriction, kTrueYoung, 7000 + repeat, kCurveNoise));
      if (repeat == 0) first_only.push_back(runs.back());
    }
  ToyReplay model = StartModel();
  model.curve_noise = kCurveNoise;
  const CalibrationResult r = Calibrate(model, runs, Options(model));
  EXPECT_LE(model.calls(), 2 * r.diagnostics.evaluations);
  ASSERT_EQ(r.residuals.size(), runs.size());
  for (std::size_t i = 0; i < runs.size(); ++i) {
    EXPECT_EQ(r.residuals[i].run, runs[i].name);
    // The run's own cells against its load's replay: both shifted by a 3 % offset (4.2 % sd
    // apart), far beyond the cells' errors, so the rms is several; the largest cell difference is
    // within 4 sd of that.
    EXPECT_GT(r.residuals[i].rms, 0.0) << runs[i].name;
    EXPECT_LT(r.residuals[i].max_rel, 4 * std::hypot(kCurveNoise, kCurveNoise)) << runs[i].name;
    EXPECT_TRUE(r.files.contains("measured_" + runs[i].name + "_experiment.toml"));
  }
  const auto& mu = Param(r, "friction");
  ASSERT_TRUE(mu.identifiable) << mu.note;
  EXPECT_NEAR(mu.value, kTrueFriction, 3 * mu.std_error);
  ToyReplay model1 = StartModel();
  model1.curve_noise = kCurveNoise;
  const CalibrationResult r1 = Calibrate(model1, first_only, Options(model1));
  const auto& mu1 = Param(r1, "friction");
  std::cout << "friction error: " << mu.std_error << " from three repeats per load, "
            << mu1.std_error << " from one\n";
  EXPECT_LT(mu.std_error, mu1.std_error);
}

// Noise slower than a cell: a DEM's sliding-window Q is correlated over more samples than a cell
// holds, so the scatter within a cell (even corrected by its lag-one autocorrelation) says its
// mean is ~3x more precise than replays show (the forced twin scene: 1.6 % against 5.0 % per cell),
// and the slow part also tilts and bends whole curves. Here AR(1) noise with phi = 0.95. The
// calibration must see it in the replays' scatter about the response surface (cell_noise_scale_Q
// above 1; at phi = 0.5 it is 1.0) and keep the friction's error honest. Seen: scale 1.7-2.0,
// pulls rms 1.10. At phi = 0.98 (slower than three modes describe): with the curves' offset alone
// and no scale rms 6.6, with the scale 1.67, with tilt and bend too 1.47. Bounds as above.
TEST(DemCalibration, CellErrorsTooSmallForSlowNoiseAreScaledFromTheReplays) {
  constexpr double kPhi = 0.95;
  std::vector<double> pulls, scales;
  for (unsigned salt = 1; salt <= 30; ++salt) {
    ToyReplay model = StartModel();
    model.noise_phi = kPhi;
    std::vector<silotwin::Run> runs;
    for (double ow : {100.0, 300.0})
      runs.push_back(MeasuredToyRun(fmt::format("ow{}g", ow), ExperimentToml(15, 40, ow),
                                    kTrueFriction, kTrueYoung, 2000 * salt, 0.0, kPhi));
    CalibrationOptions options = Options(model);
    options.parameters.resize(1);  // friction alone: the stiffness's trade is tested above
    const CalibrationResult r = Calibrate(model, runs, options);
    const auto& mu = Param(r, "friction");
    ASSERT_TRUE(mu.identifiable) << "salt " << salt << ": " << mu.note;
    pulls.push_back((mu.value - kTrueFriction) / mu.std_error);
    scales.push_back(r.diagnostics.Q.cell_noise_scale);
    EXPECT_LT(std::abs(pulls.back()), 4.0) << "salt " << salt;
  }
  double ss = 0;
  for (double p : pulls) ss += p * p;
  const double rms = std::sqrt(ss / static_cast<double>(pulls.size()));
  std::sort(scales.begin(), scales.end());
  std::cout << "slow noise: friction pulls rms " << rms << " over " << pulls.size()
            << " realisations; the cells' noise scaled by " << scales.front() << " .. "
            << scales.back() << "\n";
  EXPECT_GT(scales[scales.size() / 2], 1.4);
  EXPECT_GT(rms, 0.6);
  EXPECT_LT(rms, 1.5);
}

}  // namespace
}  // namespace silotwin::calib
