// CALIB.h5 round trip.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "silotwin/core/calibration_file.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin {
namespace {

TEST(CalibrationFile, RoundTrip) {
  CalibrationResult r;
  r.parameters = {{"friction", "1", 0.51, 0.02, 0.3, 0.1, 1.0, true, ""},
                  {"young_modulus_Pa", "Pa", 7.1e7, 5e7, 2.1e8, 1e6, 1e9, false,
                   "flat direction: cost changes < noise over the bounds"}};
  r.correlation = {1.0, -0.3, -0.3, 1.0};
  r.history.name = "history";
  r.history.add("friction", {0.3, 0.45, 0.51});
  r.history.add("young_modulus_Pa", {2.1e8, 1e8, 7.1e7}, "", "Pa");
  r.history.add("cost", {10.0, 2.0, 1.0});
  r.history.add("wall_s", {30.0, 31.0, 29.5});
  // The CLI names a run "FILE.h5:RUN", slashes included.
  r.residuals = {{"forced_130g", 0.8, 0.04, 120},
                 {"/tmp/m/ow7_s11.h5:calib_forced", 1.1, 0.05, 40}};
  r.files["calibrated_scene.toml"] = "experiment = \"experiment.toml\"\n";
  r.info["command_line"] = "silotwin calibrate ...";
  r.numbers["final_cost"] = 1.0;
  const auto file = std::filesystem::temp_directory_path() /
                    ("silotwin_calib_" + std::to_string(getpid()) + ".h5");
  WriteCalibration(file, r);
  const CalibrationResult back = ReadCalibration(file);
  std::filesystem::remove(file);
  ASSERT_EQ(back.parameters.size(), 2u);
  EXPECT_EQ(back.parameters[0].name, "friction");
  EXPECT_EQ(back.parameters[0].value, 0.51);
  EXPECT_EQ(back.parameters[1].identifiable, false);
  EXPECT_EQ(back.parameters[1].note, r.parameters[1].note);
  EXPECT_EQ(back.correlation, r.correlation);
  EXPECT_EQ(back.history.at("cost").values, r.history.at("cost").values);
  EXPECT_EQ(back.history.at("young_modulus_Pa").unit, "Pa");
  ASSERT_EQ(back.residuals.size(), 2u);
  EXPECT_EQ(back.residuals[0].max_rel, 0.04);
  EXPECT_EQ(back.residuals[0].run, "forced_130g");
  EXPECT_EQ(back.residuals[1].run, "/tmp/m/ow7_s11.h5:calib_forced");
  EXPECT_EQ(back.files, r.files);
  EXPECT_EQ(back.info.at("command_line"), "silotwin calibrate ...");
  EXPECT_EQ(back.numbers.at("final_cost"), 1.0);
}

TEST(CalibrationFile, RejectsBadCorrelationShape) {
  CalibrationResult r;
  r.parameters = {{"friction", "1", 0.5, 0.01, 0.3, 0, 1, true, ""}};
  r.correlation = {1.0, 0.0};
  EXPECT_THROW(WriteCalibration("/tmp/never.h5", r), RunError);
}

}  // namespace
}  // namespace silotwin
