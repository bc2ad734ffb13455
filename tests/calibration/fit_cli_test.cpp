// `silotwin fit` end to end: synthetic runs written in the shared format, fitted through the CLI.
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "support/cli_runner.hpp"
#include "synthetic_runs.hpp"

namespace silotwin::calib {
namespace {

using silotwin::testing::RunCli;
using silotwin::testing::TempDir;

std::string Write(const TempDir& dir, const std::string& name,
                  const std::vector<silotwin::Run>& runs) {
  WriteRuns(dir / name, runs);
  return (dir / name).string();
}

TEST(FitCli, BeverlooRecoversCAndKFromFiles) {
  const TempDir dir("fit_cli_beverloo");
  std::string files;
  for (double d_mm : {8.0, 10.0, 12.0, 15.0}) {
    const std::string toml = testing::ExperimentToml(d_mm);
    const double q = ParseExperiment(toml, "x").beverloo_flow_per_s(0.6, 2.0);
    files += " " + Write(dir, fmt::format("D{}.h5", d_mm),
                         {testing::BeverlooRun("discharge", toml, q, static_cast<unsigned>(d_mm))});
  }
  const auto json = dir / "fit.json";
  const auto result = RunCli("fit beverloo" + files + " -o " + json.string());
  ASSERT_EQ(result.status, 0) << result.output;
  EXPECT_NE(result.output.find("C = "), std::string::npos) << result.output;
  std::ifstream in(json);
  const auto fit = nlohmann::json::parse(in);
  const double C = fit["C"]["value"], C_err = fit["C"]["std_error"];
  const double k = fit["k"]["value"], k_err = fit["k"]["std_error"];
  EXPECT_NEAR(C, 0.6, 3 * C_err);
  EXPECT_NEAR(k, 2.0, 3 * k_err);
  EXPECT_EQ(fit["runs"].size(), 4u);
}

TEST(FitCli, BadInputsExitWithStatusTwoAndSayWhy) {
  const TempDir dir("fit_cli_bad");
  const std::string two = Write(dir, "two.h5",
                                {testing::BeverlooRun("a", testing::ExperimentToml(10), 900, 1),
                                 testing::BeverlooRun("b", testing::ExperimentToml(12), 1300, 2)});
  auto r = RunCli("fit beverloo " + two);
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.output.find("3 or more different orifice"), std::string::npos) << r.output;
  r = RunCli("fit mastercurve " + two);
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.output.find("W_D_star"), std::string::npos) << r.output;
  EXPECT_EQ(RunCli("fit nonsense " + two).status, 2);
  EXPECT_EQ(RunCli("fit beverloo " + (dir / "missing.h5").string()).status, 2);
}

}  // namespace
}  // namespace silotwin::calib
