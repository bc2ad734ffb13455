// The experiment loader: every rule with a bad file, and the derived quantities against hand
// calculations for the reference experiment of docs/physics.md.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"
#include "support/reference_apparatus.hpp"

namespace silotwin {
namespace {

// The full 190 mm column of the published experiment, with the camera of the bundled sample.
const std::string kReference = testing::ReferenceApparatusToml(
    "reference", 0.0, "mm_per_px = 0.30\nbase_y_px = 980.0\n", 190.0);

// The reference text with one line replaced (or removed when `with` is empty).
std::string Edit(const std::string& line, const std::string& with) {
  std::string text = kReference;
  const auto pos = text.find(line);
  EXPECT_NE(pos, std::string::npos) << line;
  text.replace(pos, line.size(), with);
  return text;
}

std::string ErrorOf(const std::string& text) {
  try {
    ParseExperiment(text, "bad.toml");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(Experiment, ReferenceDerivedQuantities) {
  const Experiment e = ParseExperiment(kReference, "reference.toml");
  EXPECT_EQ(e.name, "reference");
  // m = rho pi d^3 / 6 = 2500 * pi * 1e-9 / 6
  EXPECT_NEAR(e.grain_mass_kg(), 1.3089969e-6, 1e-12);
  EXPECT_NEAR(e.number_density_per_m3(), 1470.0 / 1.3089969e-6, 1e3);
  EXPECT_NEAR(e.silo_cross_section_m2(), kPi * 0.02 * 0.02, 1e-15);
  // docs/physics.md: a 190 mm fill is about 2.7e5 grains.
  ASSERT_TRUE(e.fill_grain_count());
  EXPECT_NEAR(*e.fill_grain_count(), 2.68e5, 0.01e5);
  // Beverloo by hand: 0.58 * n * sqrt(9.81) * (0.015 - 1.9e-3)^2.5 = 4.007e4 grains/s.
  const double by_hand =
      0.58 * e.number_density_per_m3() * std::sqrt(9.81) * std::pow(0.015 - 0.0019, 2.5);
  EXPECT_DOUBLE_EQ(e.beverloo_flow_per_s(), by_hand);
  EXPECT_NEAR(e.beverloo_flow_per_s(), 4.0e4, 0.02e4);
  // 130 g on a 40 mm tube: 0.13 * 9.81 / (pi 0.02^2) = 1015 Pa.
  EXPECT_NEAR(e.piston_pressure_Pa(), 1014.8, 0.1);
  EXPECT_EQ(e.source_text, kReference);
}

TEST(Experiment, IntegersAreAcceptedForFloats) {
  const Experiment e = ParseExperiment(Edit("diameter_mm = 40.0", "diameter_mm = 40"), "x.toml");
  EXPECT_EQ(e.silo.diameter_mm, 40.0);
}

TEST(Experiment, CameraAndOverweightAreOptional) {
  std::string text = kReference.substr(0, kReference.find("[camera]"));
  text = text.substr(0, text.find("overweight_g"));
  const Experiment e = ParseExperiment(text, "x.toml");
  EXPECT_EQ(e.piston.overweight_g, 0.0);
  EXPECT_FALSE(e.camera.fps);
  EXPECT_FALSE(e.camera.mm_per_px);
}

struct BadCase {
  const char* what;
  std::string text;
  const char* must_contain[3];
};

class BadExperiment : public ::testing::TestWithParam<BadCase> {};

TEST_P(BadExperiment, NamesFileKeyAndRule) {
  const BadCase& c = GetParam();
  const std::string msg = ErrorOf(c.text);
  ASSERT_FALSE(msg.empty()) << c.what << ": was accepted";
  EXPECT_NE(msg.find("bad.toml"), std::string::npos) << msg;
  for (const char* part : c.must_contain)
    if (part) {
      EXPECT_NE(msg.find(part), std::string::npos) << c.what << ": " << msg;
    }
}

INSTANTIATE_TEST_SUITE_P(
    EveryRule, BadExperiment,
    ::testing::Values(
        BadCase{"missing table", Edit("[grains]", "[grainz]"), {"[grains]", "missing table"}},
        BadCase{"missing key", Edit("orifice_mm = 15.0", ""), {"[silo] orifice_mm", "missing"}},
        BadCase{"unknown key (typo)",
                Edit("orifice_mm = 15.0", "orifce_mm = 15.0\norifice_mm = 15"),
                {"orifce_mm", "unknown key"}},
        BadCase{"unknown table", kReference + "[extra]\nfoo = 1\n", {"extra", "unknown"}},
        BadCase{"negative diameter",
                Edit("diameter_mm = 40.0", "diameter_mm = -40.0"),
                {"[silo] diameter_mm", "> 0"}},
        BadCase{"zero grain",
                Edit("diameter_mm = 1.0", "diameter_mm = 0.0"),
                {"[grains] diameter_mm", "> 0"}},
        BadCase{"nan", Edit("height_mm = 300.0", "height_mm = nan"), {"height_mm", "finite"}},
        BadCase{"inf",
                Edit("density_kg_m3 = 2500.0", "density_kg_m3 = inf"),
                {"density_kg_m3", "finite"}},
        BadCase{"string for number",
                Edit("mass_g = 130.0", "mass_g = \"130\""),
                {"[piston] mass_g", "number"}},
        BadCase{"orifice >= silo",
                Edit("orifice_mm = 15.0", "orifice_mm = 40.0"),
                {"[silo] orifice_mm", "smaller than"}},
        BadCase{"grain >= orifice",
                Edit("diameter_mm = 1.0", "diameter_mm = 16.0"),
                {"[grains] diameter_mm", "orifice"}},
        BadCase{"piston wider than tube",
                Edit("diameter_mm = 39.5", "diameter_mm = 41.0"),
                {"[piston] diameter_mm", "tube"}},
        BadCase{"packing above close packing",
                Edit("bulk_density_kg_m3 = 1470.0", "bulk_density_kg_m3 = 2400.0"),
                {"bulk_density_kg_m3", "packing fraction"}},
        BadCase{"negative overweight",
                Edit("overweight_g = 0.0", "overweight_g = -5.0"),
                {"[piston] overweight_g", ">= 0"}},
        BadCase{"zero piston mass", Edit("mass_g = 130.0", "mass_g = 0"), {"mass_g", "> 0"}},
        BadCase{"fill does not fit",
                Edit("fill_height_mm = 190.0", "fill_height_mm = 290.0"),
                {"[silo] fill_height_mm", "fit"}},
        BadCase{"non-positive fps", Edit("fps = 25.0", "fps = 0.0"), {"[camera] fps", "> 0"}},
        BadCase{"scale without base",
                Edit("base_y_px = 980.0", ""),
                {"[camera] mm_per_px", "base_y_px"}},
        BadCase{"roll out of range",
                Edit("fps = 25.0", "fps = 25.0\nroll_deg = 45.0"),
                {"[camera] roll_deg", "between"}},
        BadCase{"syntax error", Edit("[piston]", "[piston"), {"TOML syntax error", nullptr}},
        BadCase{"table given as value",
                "camera = 3\n" + kReference.substr(0, kReference.find("[camera]")),
                {"camera", "table"}}));

TEST(Experiment, MissingFileIsNamed) {
  try {
    LoadExperiment("/nonexistent/experiment.toml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/experiment.toml"), std::string::npos);
  }
}

TEST(Experiment, SameApparatusIgnoresOverweight) {
  const Experiment a = ParseExperiment(kReference, "a.toml");
  const Experiment b =
      ParseExperiment(Edit("overweight_g = 0.0", "overweight_g = 200.0"), "b.toml");
  const Experiment c = ParseExperiment(Edit("orifice_mm = 15.0", "orifice_mm = 12.0"), "c.toml");
  EXPECT_TRUE(SameApparatus(a, b));
  EXPECT_FALSE(SameApparatus(a, c));
}

TEST(Experiment, BeverlooNotApplicableBelowKd) {
  // D = 1.5 mm with d = 1 mm and k = 1.9: D - k d < 0, no flow predicted.
  const Experiment e = ParseExperiment(Edit("orifice_mm = 15.0", "orifice_mm = 1.5"), "x.toml");
  EXPECT_EQ(e.beverloo_flow_per_s(), 0.0);
}

}  // namespace
}  // namespace silotwin
