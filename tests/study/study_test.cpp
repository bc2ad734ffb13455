// The study file: the grid and the extra rows it makes, the files each row becomes, and the errors
// that name the study file, the row and the rule (study.hpp).
#include <gtest/gtest.h>

#include <fstream>

#include "silotwin/core/error.hpp"
#include "silotwin/study/study.hpp"
#include "support/cli_runner.hpp"

namespace silotwin::study {
namespace {

using silotwin::testing::TempDir;

const std::filesystem::path kData = std::filesystem::path(SILOTWIN_SOURCE_DIR) / "tests/study/data";

// A study beside the tiny scene: `body` after `scene = ...`.
std::filesystem::path WriteStudy(const TempDir& dir, const std::string& body) {
  const auto file = dir / "study.toml";
  std::ofstream(file) << "scene = \"" << (kData / "tiny_scene.toml").string() << "\"\n" << body;
  return file;
}

std::string LoadError(const std::filesystem::path& file) {
  try {
    LoadStudy(file);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

const StudyRow& Row(const Study& s, const std::string& name) {
  for (const auto& r : s.rows)
    if (r.name == name) return r;
  throw std::runtime_error("no row " + name);
}

TEST(Study, TheGridIsEveryCombinationFirstAxisOutermost) {
  TempDir dir("study_grid");
  const Study s = LoadStudy(WriteStudy(dir, R"(
[[axis]]
name = "mu"
key = "material.friction"
values = [0.3, 1]
[[axis]]
name = "load"
labels = ["unforced", "forced"]
values = [{ piston.present = false }, { piston = { present = true, overweight_g = 2 } }]
)"));
  ASSERT_EQ(s.rows.size(), 4u);
  EXPECT_EQ(s.rows[0].name, "mu0.3_unforced");
  EXPECT_EQ(s.rows[1].name, "mu0.3_forced");
  EXPECT_EQ(s.rows[2].name, "mu1_unforced");
  EXPECT_EQ(s.rows[3].name, "mu1_forced");
  EXPECT_EQ(s.axes, (std::vector<std::string>{"mu", "load"}));
  // Each row's scene is what the settings make of the base, parsed by the scene's own rules.
  const auto& forced = Row(s, "mu1_forced").scene;
  EXPECT_EQ(forced.material.friction, 1.0);
  EXPECT_EQ(forced.material.wall_friction, 1.0);  // the base gives none: it follows
  EXPECT_TRUE(forced.piston.present);
  EXPECT_EQ(forced.piston.overweight_g, 2.0);
  EXPECT_EQ(forced.name, "mu1_forced");
  EXPECT_FALSE(Row(s, "mu0.3_unforced").scene.piston.present);
  // Nested and dotted forms of a setting are one key.
  EXPECT_TRUE(Row(s, "mu1_forced").settings.contains("piston.overweight_g"));
}

TEST(Study, ExperimentKeysChangeTheRowsOwnExperimentFile) {
  TempDir dir("study_experiment");
  const Study s = LoadStudy(WriteStudy(dir, R"(
[set]
"fill.seed" = 7
[[axis]]
name = "rho"
labels = ["glass", "light"]
values = [{ experiment.grains.density_kg_m3 = 2500 },
          { experiment.grains.density_kg_m3 = 1000, experiment.grains.bulk_density_kg_m3 = 590 }]
[[row]]
name = "light_D4"
like = "light"
set = { experiment.silo.orifice_mm = 4 }
)"));
  ASSERT_EQ(s.rows.size(), 3u);
  const auto& d4 = Row(s, "light_D4").scene;
  EXPECT_EQ(d4.experiment.grains.density_kg_m3, 1000.0);
  EXPECT_EQ(d4.experiment.grains.bulk_density_kg_m3, 590.0);
  EXPECT_EQ(d4.experiment.silo.orifice_mm, 4.0);
  EXPECT_EQ(d4.fill.seed, 7u);
  EXPECT_EQ(Row(s, "glass").scene.experiment.silo.orifice_mm, 5.0);
  // Different files, different identities; the same files, the same identity.
  EXPECT_NE(Row(s, "glass").identity, Row(s, "light").identity);
  EXPECT_EQ(LoadStudy(dir / "study.toml").rows[2].identity, Row(s, "light_D4").identity);
  // The row's files, written out, are a scene `silotwin simulate` takes as it is.
  const auto scene_file = WriteRowFiles(Row(s, "light_D4"), dir / "inputs");
  const twin::Scene again = twin::LoadScene(scene_file);
  EXPECT_EQ(again.experiment.silo.orifice_mm, 4.0);
  EXPECT_EQ(again.source_text, Row(s, "light_D4").scene_text);
}

// A row's scene and experiment are checked by their own parsers; the message names the study, the
// row and the key or rule.
TEST(Study, ARowsBadSettingNamesTheStudyTheRowAndTheRule) {
  TempDir dir("study_bad_setting");
  const std::pair<std::string, std::vector<std::string>> cases[] = {
      {"[[axis]]\nname = \"mu\"\nkey = \"material.frction\"\nvalues = [0.3]\n",
       {"study.toml: row mu0.3: [material] frction: unknown key"}},
      {"[[row]]\nname = \"D4\"\nset = { experiment.silo.orifce_mm = 4 }\n",
       {"study.toml: row D4 (experiment): [silo] orifce_mm: unknown key"}},
      {"[[axis]]\nname = \"mu\"\nkey = \"material.friction\"\nvalues = [0.5, -0.1]\n",
       {"study.toml: row mu-0.1: [material] friction: must be >= 0"}},
      {"[[row]]\nname = \"D40\"\nset = { experiment.silo.orifice_mm = 40 }\n",
       {"row D40 (experiment)", "orifice_mm", "diameter_mm"}},
  };
  for (const auto& [body, expected] : cases) {
    const std::string msg = LoadError(WriteStudy(dir, body));
    for (const auto& e : expected) EXPECT_NE(msg.find(e), std::string::npos) << body << msg;
  }
}

TEST(Study, TheStudysOwnMistakesAreErrors) {
  TempDir dir("study_own_errors");
  const std::pair<std::string, std::string> cases[] = {
      {"[[axis]]\nname = \"mu\"\nkey = \"material.friction\"\nvalues = [0.3]\nlables = [\"a\"]\n",
       "[axis[1]] lables: unknown key"},
      {"energy_balanse = true\n[[row]]\nname = \"a\"\nset = { fill.seed = 2 }\n",
       "energy_balanse: unknown key"},
      {"[[axis]]\nname = \"a\"\nkey = \"fill.seed\"\nvalues = [1]\n[[axis]]\nname = \"b\"\n"
       "labels = [\"x\"]\nvalues = [{ fill.seed = 2 }]\n",
       "fill.seed is set by axis 'a' and by axis 'b'"},
      {"[set]\nfill.seed = 3\n[[axis]]\nname = \"a\"\nkey = \"fill.seed\"\nvalues = [1]\n",
       "fill.seed is set by [set] and by axis 'a'"},
      {"[[axis]]\nname = \"load\"\nvalues = [{ piston.present = true }]\n", "labels: missing"},
      {"[[axis]]\nname = \"x\"\nlabels = [\"a/b\"]\nvalues = [{ fill.seed = 2 }]\n",
       "'a/b' must be letters"},
      {"[[row]]\nname = \"a\"\nset = { fill.seed = 2 }\n[[row]]\nname = \"a\"\nset = { fill.seed = "
       "3 }\n",
       "two rows are named a"},
      {"[[row]]\nname = \"a\"\nlike = \"b\"\nset = { fill.seed = 2 }\n",
       "no earlier row is named 'b'"},
      {"name = \"empty\"\n", "the study has no rows"},
  };
  for (const auto& [body, expected] : cases) {
    const std::string msg = LoadError(WriteStudy(dir, body));
    EXPECT_NE(msg.find(expected), std::string::npos) << body << "\n-> " << msg;
    EXPECT_NE(msg.find("study.toml"), std::string::npos) << msg;
  }
}

TEST(Study, LooksLikeAStudyOnlyWithASceneKey) {
  EXPECT_TRUE(LooksLikeStudy(kData / "tiny_study.toml"));
  EXPECT_FALSE(LooksLikeStudy(kData / "tiny_scene.toml"));
  EXPECT_FALSE(LooksLikeStudy(kData / "tiny_experiment.toml"));
}

}  // namespace
}  // namespace silotwin::study
