// The report's inputs and analysis on runs whose flow law is known (sample_runs.hpp): the
// comparison figures against their analytic values, and every inconsistent input refused with a
// message that names the file, the run and the rule.
#include "silotwin/report/report.hpp"

#include <cmath>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "sample_runs.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::report {
namespace {

using samples::DischargeOptions;
using samples::FlowLaw;

class ReportTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("silotwin_report_test_" +
            std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path Write(const std::string& name, const std::vector<silotwin::Run>& runs) {
    auto path = dir_ / name;
    WriteRuns(path, runs);
    return path;
  }
  // InputError's message, or "" if loading succeeded.
  static std::string Refusal(const ReportRequest& request) {
    try {
      LoadReportInputs(request);
    } catch (const InputError& e) {
      return e.what();
    }
    return "";
  }
  std::filesystem::path dir_;
};

const Experiment kForced = samples::ParsedExperiment(130);
const double kBeverloo = samples::ParsedExperiment(0).beverloo_flow_per_s();

TEST_F(ReportTest, SimulationFivePercentFasterGivesFivePercentAndTheDischargeTimeRatio) {
  const std::string forced = samples::ExperimentText(130);
  const FlowLaw law{kBeverloo, 1.0, 0.3, 60};
  FlowLaw faster = law;
  faster.factor = 1.05;
  DischargeOptions o;  // no opening transient: Q_sim / Q_meas = 1.05 at every height
  ReportRequest request;
  request.measured = {Write("m.h5", {samples::MeasuredRun("a", forced, law, o),
                                     samples::MeasuredRun("b", forced, law, o)})};
  request.simulated = {Write("s.h5", {samples::SimulatedRun("sim", forced, faster, o, {}, "")})};
  const ReportInputs in = LoadReportInputs(request);
  ASSERT_EQ(in.conditions.size(), 1u);  // two repeats of one condition
  EXPECT_EQ(in.conditions[0].repeats.size(), 2u);
  const ReportAnalysis a = AnalyseReport(in);
  ASSERT_EQ(a.comparisons.size(), 1u);
  const Comparison& c = a.comparisons[0];
  // Within a 5 mm bin Q changes by at most rise w / decay = 2.5 % (at h -> 0); the measured
  // (25 fps, ~1.1 mm apart) and simulated (0.01 s) samples average it over slightly different
  // points, so the binned ratio departs from 1.05 by well under 0.3 %.
  EXPECT_GE(c.flow.bins_compared, 30u);
  EXPECT_NEAR(c.flow.rms_relative, 0.05, 0.003);
  EXPECT_NEAR(c.flow.max_abs_relative, 0.05, 0.003);
  // The compared bins: the flowing part from the start (190 mm) to the stop (12 mm), less the
  // bins it fills only partly ([10, 15) flows down to 12 mm, then holds the run's rest at Q = 0).
  EXPECT_NEAR(c.span.h_top_mm, 190.0, 1e-9);
  EXPECT_NEAR(c.span.h_bottom_mm, 20.0, 1e-9);
  // Discharge time over the span: the integral of (grains per mm) / Q(h); the crossing times are
  // interpolated linearly between samples 1.1 mm apart, good to far better than 1 ms.
  const double t_meas = samples::DischargeTime(kForced, law, c.span.h_bottom_mm, c.span.h_top_mm);
  ASSERT_TRUE(c.measured_time_s && c.simulated_time_s);
  EXPECT_NEAR(*c.measured_time_s, t_meas, 1e-3);
  EXPECT_NEAR(*c.simulated_time_s, t_meas / 1.05, 1e-3);
  EXPECT_EQ(c.measured_time_repeats, 2);
  EXPECT_NEAR(c.measured_time_std_s, 0.0, 1e-9);  // identical repeats
  // The master curve of the simulation: W_D* = 0.45 (4 h/Ds + 2) exactly.
  ASSERT_TRUE(a.master_curve);
  EXPECT_NEAR(a.master_curve->mu_0.value, 0.45, 1e-6);
  EXPECT_NEAR(a.master_curve->alpha.value, 2.0, 1e-5);
}

TEST_F(ReportTest, RepeatSpreadAndMasterCurveFromDissipatedPower) {
  // Repeats 2 % apart in Q; a simulation that stores only W_D_W, so the report computes W_D* as
  // (rho_b/m) W_D / (P Q), which must give back the master curve it was made from.
  const std::string forced = samples::ExperimentText(130);
  DischargeOptions o;
  ReportRequest request;
  request.measured = {Write("m.h5", {samples::MeasuredRun("a", forced, {kBeverloo, 0.98}, o),
                                     samples::MeasuredRun("b", forced, {kBeverloo, 1.02}, o)})};
  samples::SimulationColumns columns;
  columns.W_D_star = false;
  columns.mu_0 = 0.52;
  columns.alpha = 1.3;
  request.simulated = {
      Write("s.h5", {samples::SimulatedRun("sim", forced, {kBeverloo, 1.0}, o, columns,
                                           "[material]\nfriction = 0.6\n")})};
  const ReportInputs in = LoadReportInputs(request);
  ASSERT_TRUE(in.simulated[0].friction);
  EXPECT_DOUBLE_EQ(*in.simulated[0].friction, 0.6);
  const ReportAnalysis a = AnalyseReport(in);
  ASSERT_TRUE(a.master_curve);
  EXPECT_NEAR(a.master_curve->mu_0.value, 0.52, 1e-6);
  EXPECT_NEAR(a.master_curve->alpha.value, 1.3, 1e-5);
  ASSERT_EQ(a.comparisons.size(), 1u);
  // The simulation sits on the mean of the repeats (0.98 and 1.02): it differs from it by the
  // binning effect alone (< 0.3 %, see above).
  EXPECT_LT(a.comparisons[0].flow.rms_relative, 0.003);
  // Discharge times of the repeats: T/0.98 and T/1.02; their sample std is T |1/0.98 - 1/1.02| /
  // sqrt 2.
  const auto& c = a.comparisons[0];
  const double t =
      samples::DischargeTime(kForced, {kBeverloo, 1.0}, c.span.h_bottom_mm, c.span.h_top_mm);
  EXPECT_NEAR(*c.measured_time_s, 0.5 * (t / 0.98 + t / 1.02), 2e-3);
  EXPECT_NEAR(c.measured_time_std_s, t * (1 / 0.98 - 1 / 1.02) / std::sqrt(2.0), 2e-3);
}

TEST_F(ReportTest, ChartsThatTheInputsCannotGiveSayWhy) {
  const std::string forced = samples::ExperimentText(130);
  samples::SimulationColumns columns;
  columns.pressures = false;  // P_mean_Pa only
  ReportRequest request;
  request.simulated = {
      Write("s.h5", {samples::SimulatedRun("sim", forced, {kBeverloo}, {}, columns, "")})};
  const ReportAnalysis a = AnalyseReport(LoadReportInputs(request));
  auto figure = [&](const std::string& id) -> const Figure& {
    for (const auto& f : a.figures)
      if (f.id == id) return f;
    throw std::runtime_error("no figure " + id);
  };
  EXPECT_FALSE(figure("p-bottom").drawn());
  EXPECT_NE(figure("p-bottom").missing.find("P_bottom_Pa"), std::string::npos);
  EXPECT_TRUE(figure("p-mean").drawn());
  EXPECT_FALSE(figure("residual").drawn());
  EXPECT_NE(figure("residual").missing.find("--measured"), std::string::npos);
  // The Beverloo line is the experiment's prediction.
  const auto& q = figure("q-vs-h");
  ASSERT_EQ(q.data.size(), 2u);
  EXPECT_NEAR(q.data[1]["y"][0].get<double>(), kBeverloo, 1e-5 * kBeverloo);
}

TEST_F(ReportTest, DifferentApparatusMixedWithoutSayingSoIsRefused) {
  const FlowLaw law{kBeverloo};
  ReportRequest request;
  request.measured = {
      Write("glass.h5", {samples::MeasuredRun("glass", samples::ExperimentText(0), law, {})})};
  request.simulated = {
      Write("light.h5",
            {samples::SimulatedRun("light", samples::ExperimentText(0, 1000), law, {}, {}, "")})};
  const std::string why = Refusal(request);
  EXPECT_NE(why.find("light.h5: run 'light' was recorded on a different apparatus than"),
            std::string::npos)
      << why;
  EXPECT_NE(why.find("grain density 2500 vs 1000 kg/m^3"), std::string::npos) << why;
  EXPECT_NE(why.find("--allow-different-apparatus"), std::string::npos) << why;

  request.allow_different_apparatus = true;
  const ReportInputs in = LoadReportInputs(request);
  EXPECT_TRUE(in.mixed_apparatus);
  const ReportAnalysis a = AnalyseReport(in);
  EXPECT_TRUE(a.comparisons.empty());  // never compared across apparatus
  ASSERT_GE(a.warnings.size(), 2u);
  EXPECT_NE(a.warnings[0].find("different apparatus"), std::string::npos);
}

TEST_F(ReportTest, OverweightsAreConditionsNotDifferentApparatus) {
  const FlowLaw law{kBeverloo};
  ReportRequest request;
  request.measured = {
      Write("m.h5", {samples::MeasuredRun("ow0", samples::ExperimentText(0), law, {}),
                     samples::MeasuredRun("ow130", samples::ExperimentText(130), law, {})})};
  const ReportInputs in = LoadReportInputs(request);
  EXPECT_FALSE(in.mixed_apparatus);
  ASSERT_EQ(in.conditions.size(), 2u);
  EXPECT_EQ(in.conditions[1].label, "measured, 130 g overweight");
}

TEST_F(ReportTest, EmptyRunsMissingColumnsAndWrongKindsAreRefused) {
  const std::string text = samples::ExperimentText(0);
  const FlowLaw law{kBeverloo};
  silotwin::Run good = samples::MeasuredRun("good", text, law, {});

  silotwin::Run empty = good;
  empty.name = "empty";
  for (auto& c : empty.columns) c.values.clear();
  ReportRequest request;
  request.measured = {Write("empty.h5", {empty})};
  EXPECT_NE(Refusal(request).find("empty.h5: run 'empty': is empty"), std::string::npos)
      << Refusal(request);

  silotwin::Run no_q = good;
  no_q.columns.erase(no_q.columns.begin() + 4);  // Q_per_s
  request.measured = {Write("no_q.h5", {no_q})};
  EXPECT_NE(Refusal(request).find("run 'good': lacks column Q_per_s"), std::string::npos)
      << Refusal(request);

  silotwin::Run nan_h = good;
  for (double& h : nan_h.columns[3].values) h = std::nan("");
  request.measured = {Write("nan_h.h5", {nan_h})};
  EXPECT_NE(Refusal(request).find("column h_mm has no finite value"), std::string::npos);

  silotwin::Run no_experiment = good;
  no_experiment.files.clear();
  request.measured = {Write("no_exp.h5", {no_experiment})};
  EXPECT_NE(Refusal(request).find("has no stored experiment.toml"), std::string::npos);

  silotwin::Run broken = good;
  broken.files["experiment.toml"] = "[silo]\ndiameter_mm = -4\n";
  request.measured = {Write("broken.h5", {broken})};
  EXPECT_NE(Refusal(request).find("broken.h5: run 'good': experiment.toml"), std::string::npos)
      << Refusal(request);

  request.measured = {};
  request.simulated = {Write("meas_as_sim.h5", {good})};
  EXPECT_NE(Refusal(request).find("is of kind 'measurement' but was given as --simulated"),
            std::string::npos)
      << Refusal(request);

  request.simulated = {};
  EXPECT_NE(Refusal(request).find("no runs given"), std::string::npos);
  request.measured = {dir_ / "missing.h5"};
  EXPECT_NE(Refusal(request).find("missing.h5: no such file"), std::string::npos);
}

}  // namespace
}  // namespace silotwin::report
