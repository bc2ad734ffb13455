// CALIB.h5 round trip.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <type_traits>
#include <vector>

#include <fmt/format.h>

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
  r.provenance.command_line = "silotwin calibrate ...";
  r.diagnostics.final_cost = 1.0;
  r.diagnostics.Q.measured.offset = 0.021;
  r.parameters[0].derivative_step = 0.05;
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
  EXPECT_EQ(back.provenance.command_line, "silotwin calibrate ...");
  EXPECT_EQ(back.diagnostics.final_cost, 1.0);
  EXPECT_EQ(back.diagnostics.Q.measured.offset, 0.021);
  EXPECT_EQ(back.parameters[0].derivative_step, 0.05);
  // Not computed stays not computed.
  EXPECT_TRUE(std::isnan(back.diagnostics.start_cost));
  EXPECT_TRUE(std::isnan(back.diagnostics.P_bottom.replay.bend));
  EXPECT_TRUE(std::isnan(back.parameters[1].surface_box));
}

// Every field of the diagnostics and the provenance, each given its own value, comes back as
// written: the one field list (ForEachField) serves both directions.
TEST(CalibrationFile, EveryFieldRoundTrips) {
  CalibrationResult r;
  r.history.name = "history";
  int k = 0;
  ForEachField(r, [&k](const std::string&, auto& field) {
    using T = std::decay_t<decltype(field)>;
    ++k;
    if constexpr (std::is_same_v<T, std::string>)
      field = "text " + std::to_string(k);
    else if constexpr (std::is_same_v<T, bool>)
      field = true;
    else
      field = static_cast<T>(k) + static_cast<T>(std::is_same_v<T, double> ? 0.25 : 0);
  });
  EXPECT_GT(k, 30);
  auto listing = [](const CalibrationResult& result) {
    std::vector<std::string> out;
    ForEachField(result, [&out](const std::string& name, const auto& field) {
      out.push_back(name + " = " + fmt::format("{}", field));
    });
    return out;
  };
  const auto file = std::filesystem::temp_directory_path() /
                    ("silotwin_calib_fields_" + std::to_string(getpid()) + ".h5");
  WriteCalibration(file, r);
  const CalibrationResult back = ReadCalibration(file);
  std::filesystem::remove(file);
  EXPECT_EQ(listing(back), listing(r));
}

TEST(CalibrationFile, RejectsBadCorrelationShape) {
  CalibrationResult r;
  r.parameters = {{"friction", "1", 0.5, 0.01, 0.3, 0, 1, true, ""}};
  r.correlation = {1.0, 0.0};
  EXPECT_THROW(WriteCalibration("/tmp/never.h5", r), RunError);
}

}  // namespace
}  // namespace silotwin
