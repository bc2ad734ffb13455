// `silotwin fit` end to end: synthetic runs written in the shared format, fitted through the CLI.
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "synthetic_runs.hpp"

namespace silotwin::calib {
namespace {

namespace fs = std::filesystem;

int RunCli(const std::string& args) {
  const std::string command = std::string(SILOTWIN_BINARY) + " --quiet " + args + " 2>/dev/null";
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

class FitCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("silotwin_fit_cli_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string Write(const std::string& name, const std::vector<silotwin::Run>& runs) {
    const fs::path p = dir_ / name;
    WriteRuns(p, runs);
    return p.string();
  }
  fs::path dir_;
};

TEST_F(FitCli, BeverlooRecoversCAndKFromFiles) {
  std::string files;
  for (double d_mm : {8.0, 10.0, 12.0, 15.0}) {
    const std::string toml = testing::ExperimentToml(d_mm);
    const double q = ParseExperiment(toml, "x").beverloo_flow_per_s(0.6, 2.0);
    files += " " + Write(fmt::format("D{}.h5", d_mm),
                         {testing::BeverlooRun("discharge", toml, q, static_cast<unsigned>(d_mm))});
  }
  const fs::path json = dir_ / "fit.json";
  ASSERT_EQ(RunCli("fit beverloo" + files + " -o " + json.string()), 0);
  std::ifstream in(json);
  const auto result = nlohmann::json::parse(in);
  const double C = result["C"]["value"], C_err = result["C"]["std_error"];
  const double k = result["k"]["value"], k_err = result["k"]["std_error"];
  EXPECT_NEAR(C, 0.6, 3 * C_err);
  EXPECT_NEAR(k, 2.0, 3 * k_err);
  EXPECT_EQ(result["runs"].size(), 4u);
}

TEST_F(FitCli, BadInputsExitWithStatusTwo) {
  const std::string two =
      Write("two.h5", {testing::BeverlooRun("a", testing::ExperimentToml(10), 900, 1),
                       testing::BeverlooRun("b", testing::ExperimentToml(12), 1300, 2)});
  EXPECT_EQ(RunCli("fit beverloo " + two), 2);     // two orifices only
  EXPECT_EQ(RunCli("fit mastercurve " + two), 2);  // no W_D_star or power columns
  EXPECT_EQ(RunCli("fit nonsense " + two), 2);
  EXPECT_EQ(RunCli("fit beverloo " + (dir_ / "missing.h5").string()), 2);
}

}  // namespace
}  // namespace silotwin::calib
