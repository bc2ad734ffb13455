// One master-curve fit (calibration/fitted_laws.hpp) for the report and `silotwin fit
// mastercurve`: on the same runs the report's mu_0 and alpha are the command's to the last digit,
// and on clean Gaussian points the robust (Huber) fit they share agrees with the closed-form
// least-squares line within a small fraction of its own standard error.
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>
#include <vector>

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "sample_runs.hpp"
#include "silotwin/calibration/fitted_laws.hpp"
#include "silotwin/report/report.hpp"
#include "support/cli_runner.hpp"

namespace silotwin::report {
namespace {

// A simulation whose W_D* scatters about mu_0 (4 h/Ds + alpha) by `noise`, with a tenfold spike
// every 401 samples (the ends of a real run, where P and Q vanish, give such spikes).
Run NoisySimulation(const std::string& name, double friction, unsigned seed) {
  const std::string text = samples::ExperimentText(130);
  const double q_b = samples::ParsedExperiment(0).beverloo_flow_per_s();
  Run r = samples::SimulatedRun(name, text, {q_b, 1.0, 0.3, 60}, {}, {},
                                fmt::format("[material]\nfriction = {}\n", friction));
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.2);
  for (auto& c : r.columns)
    if (c.name == "W_D_star")
      for (std::size_t i = 0; i < c.values.size(); ++i)
        if (std::isfinite(c.values[i]))
          c.values[i] = (c.values[i] + noise(rng)) * (i % 401 ? 1 : 10);
  return r;
}

TEST(MasterCurve, TheReportFitsWhatFitMastercurveFits) {
  const silotwin::testing::TempDir dir("master_curve");
  const auto fitted = dir / "fitted.h5", soft = dir / "soft.h5";
  WriteRuns(fitted, {NoisySimulation("mu05", 0.5, 1), NoisySimulation("mu08", 0.8, 2)});
  WriteRuns(soft, {NoisySimulation("mu03", 0.3, 3)});  // below 0.4: shown, not fitted

  ReportRequest request;
  request.simulated = {fitted, soft};
  const ReportAnalysis a = AnalyseReport(LoadReportInputs(request));
  ASSERT_TRUE(a.master_curve) << a.master_curve_runs;
  EXPECT_NE(a.master_curve_runs.find("left out (friction < 0.4): mu03"), std::string::npos)
      << a.master_curve_runs;
  EXPECT_GT(a.master_curve->downweighted, 0u);  // the spikes

  const auto json_file = dir / "fit.json";
  const auto cli = silotwin::testing::RunCli(
      fmt::format("fit mastercurve {} -o {}", fitted.string(), json_file.string()));
  ASSERT_EQ(cli.status, 0) << cli.output;
  std::ifstream in(json_file);
  const auto fit = nlohmann::json::parse(in);
  const auto& m = *a.master_curve;
  EXPECT_NEAR(m.mu_0.value, fit["mu_0"]["value"].get<double>(), 1e-12 * m.mu_0.value);
  EXPECT_NEAR(m.alpha.value, fit["alpha"]["value"].get<double>(), 1e-12 * m.alpha.value);
  EXPECT_NEAR(m.mu_0.std_error, fit["mu_0"]["std_error"].get<double>(), 1e-9 * m.mu_0.std_error);
  EXPECT_EQ(m.points, fit["points"].size());
  // The spikes are downweighted, not fitted: mu_0 stays within a few per cent of the 0.45 the runs
  // were made with (how well a robust fit recovers its constants: tests/calibration).
  EXPECT_NEAR(m.mu_0.value, 0.45, 0.05 * 0.45);
}

TEST(MasterCurve, RobustFitAgreesWithLeastSquaresOnCleanPoints) {
  for (unsigned seed : {7u, 8u, 9u}) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> noise(0.0, 0.05);
    std::vector<calib::MasterCurvePoint> points;
    for (int i = 0; i < 60; ++i) {
      const double x = 1.2 + 0.32 * i;  // 4 h / Ds
      points.push_back({"run", x, 0.38 * (x + 1.6) + noise(rng)});
    }
    // Ordinary least squares for w = a + b x: mu_0 = b, alpha = a / b.
    const double n = static_cast<double>(points.size());
    double sx = 0, sw = 0;
    for (const auto& p : points) sx += p.x, sw += p.W_D_star;
    const double mx = sx / n, mw = sw / n;
    double sxx = 0, sxw = 0;
    for (const auto& p : points)
      sxx += (p.x - mx) * (p.x - mx), sxw += (p.x - mx) * (p.W_D_star - mw);
    const double b = sxw / sxx, a = mw - b * mx;
    const calib::MasterCurveFit fit = calib::FitMasterCurve(points);
    // Huber at 1.345 sigma keeps 95 % of the efficiency on Gaussian points: the two estimates of
    // one data set differ by about a quarter of a standard error at most.
    EXPECT_NEAR(fit.mu_0.value, b, 0.3 * fit.mu_0.std_error) << seed;
    EXPECT_NEAR(fit.alpha.value, a / b, 0.3 * fit.alpha.std_error) << seed;
  }
}

}  // namespace
}  // namespace silotwin::report
