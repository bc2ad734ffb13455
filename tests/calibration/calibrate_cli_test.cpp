// `silotwin calibrate` on bad input: refused with status 2 and the reason, before any replay runs.
#include <gtest/gtest.h>

#include "silotwin/core/timeseries.hpp"
#include "support/cli_runner.hpp"
#include "synthetic_runs.hpp"
#include "toy_replay.hpp"

namespace silotwin::calib {
namespace {

using silotwin::testing::RunCli;
using silotwin::testing::TempDir;

const std::string kScene =
    std::string(SILOTWIN_SOURCE_DIR) + "/data_samples/scenes/forced_small.toml";

TEST(CalibrateCli, RefusesARunFromAnotherApparatus) {
  const TempDir dir("calibrate_cli_apparatus");
  // A 40 mm silo against the scene's 20 mm one.
  WriteRuns(dir / "other.h5",
            {testing::MeasuredToyRun("other", testing::ExperimentToml(15, 40, 30), 0.5, 70e6, 1)});
  const auto r = RunCli("calibrate --measured " + (dir / "other.h5").string() + " --scene " +
                        kScene + " -o " + (dir / "CALIB.h5").string());
  EXPECT_EQ(r.status, 2) << r.output;
  EXPECT_NE(r.output.find("is not the scene's apparatus"), std::string::npos) << r.output;
}

TEST(CalibrateCli, RefusesBoundsThatExcludeTheStartAndUnknownParameters) {
  const TempDir dir("calibrate_cli_bounds");
  WriteRuns(dir / "m.h5",
            {testing::MeasuredToyRun("m", testing::ExperimentToml(7.5, 20, 30), 0.5, 70e6, 1)});
  const std::string base = "calibrate --measured " + (dir / "m.h5").string() + " --scene " +
                           kScene + " -o " + (dir / "CALIB.h5").string();
  auto r = RunCli(base + " --fit friction --bounds friction=0.6:0.9");  // the scene has 0.5
  EXPECT_EQ(r.status, 2) << r.output;
  EXPECT_NE(r.output.find("outside [0.6, 0.9]"), std::string::npos) << r.output;
  r = RunCli(base + " --fit friction,cohesion");
  EXPECT_EQ(r.status, 2) << r.output;
  EXPECT_NE(r.output.find("unknown parameter 'cohesion'"), std::string::npos) << r.output;
  EXPECT_FALSE(std::filesystem::exists(dir / "CALIB.h5"));
}

}  // namespace
}  // namespace silotwin::calib
