// Scene files: each rule of the loader rejects a bad value with a message naming the file, the key
// and the rule; a good file yields the values written and the derived quantities.
#include <gtest/gtest.h>

#include <fstream>
#include <regex>
#include <string>

#include "silotwin/core/error.hpp"
#include "silotwin/twin/scene.hpp"

namespace silotwin::twin {
namespace {

const char* kExperiment = R"(
[silo]
diameter_mm = 20.0
orifice_mm = 6.0
height_mm = 100.0
[grains]
diameter_mm = 1.0
density_kg_m3 = 2500.0
bulk_density_kg_m3 = 1475.0
[piston]
height_mm = 10.0
diameter_mm = 19.0
mass_g = 20.0
overweight_g = 5.0
)";

const char* kScene = R"(experiment = "exp.toml"
[material]
young_modulus_Pa = 70e6
poisson_ratio = 0.25
restitution = 0.95
friction = 0.5
[time_step]
fraction_of_limit = 0.2
[fill]
height_mm = 30.0
seed = 7
[piston]
present = true
overweight_g = 50.0
[run]
duration_s = 0.5
[output]
interval_s = 0.01
Q_window_s = 0.05
)";

class SceneTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("silotwin_scene_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
    std::ofstream(dir_ / "exp.toml") << kExperiment;
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  Scene Parse(const std::string& text) { return ParseScene(text, "scene.toml", dir_); }
  // Replaces the first match of `pattern` (a regex over the scene text) by `with`.
  static std::string Edit(const std::string& pattern, const std::string& with) {
    return std::regex_replace(std::string(kScene), std::regex(pattern), with,
                              std::regex_constants::format_first_only);
  }
  // Expects an InputError whose message contains every fragment.
  void ExpectError(const std::string& text, std::initializer_list<std::string> fragments) {
    try {
      Parse(text);
      ADD_FAILURE() << "accepted:\n" << text;
    } catch (const InputError& e) {
      for (const auto& f : fragments)
        EXPECT_NE(std::string(e.what()).find(f), std::string::npos)
            << "message \"" << e.what() << "\" lacks \"" << f << "\"";
    }
  }
  std::filesystem::path dir_;
};

TEST_F(SceneTest, ReadsValuesAndDerivesCounts) {
  const Scene s = Parse(kScene);
  EXPECT_EQ(s.name, "scene");
  EXPECT_EQ(s.experiment.silo.orifice_mm, 6.0);
  EXPECT_EQ(s.material.young_modulus_Pa, 70e6);
  EXPECT_EQ(s.material.wall_friction, 0.5);  // defaults to the grain friction
  EXPECT_TRUE(s.material.wall_friction_follows_friction);
  EXPECT_FALSE(Parse(Edit("friction = 0.5", "friction = 0.5\nwall_friction = 0.5"))
                   .material.wall_friction_follows_friction);
  EXPECT_FALSE(s.material.piston_friction);  // the piston's follows the wall's
  EXPECT_EQ(s.material.piston_friction_used(), 0.5);
  const Scene walls = Parse(Edit("friction = 0.5", "friction = 0.5\nwall_friction = 0.8"));
  EXPECT_EQ(walls.material.piston_friction_used(), 0.8);
  EXPECT_EQ(Parse(Edit("friction = 0.5", "friction = 0.5\npiston_friction = 0.3"))
                .material.piston_friction_used(),
            0.3);
  EXPECT_EQ(s.material.rolling_friction, 0.0);
  EXPECT_EQ(*s.time_step.fraction_of_limit, 0.2);
  EXPECT_FALSE(s.time_step.step_s);
  EXPECT_EQ(s.fill.seed, 7u);
  EXPECT_EQ(s.fill.settle_ke_per_grain_J, 1e-10);  // the default of docs/physics.md
  EXPECT_TRUE(s.piston.present);
  EXPECT_EQ(s.piston.overweight_g, 50.0);  // the scene overrides the experiment's 5 g
  EXPECT_DOUBLE_EQ(s.piston_total_mass_kg(), 0.070);
  EXPECT_EQ(s.run.until, StopRule::kPistonLanded);  // the default with a piston
  // 30 mm of a 20 mm column at phi = 0.59: 0.59 * pi/4 * 20^2 * 30 / (pi/6 * 1^3) = 10620 grains.
  EXPECT_EQ(s.parcel_count(), 10620);
  EXPECT_EQ(s.young_modulus_used_Pa(), 70e6);
}

TEST_F(SceneTest, ScalingKnobsChangeWhatIsSimulated) {
  const Scene s =
      Parse(std::string(kScene) + "[scaling]\nstiffness_softening = 10.0\ncoarse_graining = 2.0\n");
  EXPECT_DOUBLE_EQ(s.young_modulus_used_Pa(), 7e6);
  EXPECT_DOUBLE_EQ(s.parcel_diameter_m(), 2e-3);
  EXPECT_DOUBLE_EQ(s.grains_per_parcel(), 8.0);
  EXPECT_EQ(s.parcel_count(), 10620 / 8 + 1);  // 1327.5 rounds to 1328
}

TEST_F(SceneTest, GrainCountInsteadOfHeight) {
  const Scene s = Parse(Edit("height_mm = 30.0", "grains = 5000"));
  EXPECT_EQ(s.parcel_count(), 5000);
  EXPECT_NEAR(s.fill_height_mm(), 30.0 * 5000 / 10620.0, 0.01);
}

TEST_F(SceneTest, UnforcedDefaultsToEmptyRule) {
  const Scene s = Parse(Edit("present = true\noverweight_g = 50.0", "present = false"));
  EXPECT_FALSE(s.piston.present);
  EXPECT_EQ(s.run.until, StopRule::kEmpty);
}

TEST_F(SceneTest, RejectsMissingExperiment) {
  ExpectError(Edit("exp.toml", "nothere.toml"), {"scene.toml", "experiment", "file not found"});
  ExpectError(Edit("experiment = \"exp.toml\"", ""), {"scene.toml", "experiment", "missing"});
  // A name the system refuses to look up (a component over NAME_MAX) is a missing file too, not an
  // exception from std::filesystem that the command would report as an internal error.
  ExpectError(Edit("exp.toml", std::string(300, 'a') + ".toml"),
              {"scene.toml", "experiment", "file not found"});
  ExpectError(Edit("height_mm = 30.0", "packing = \"" + std::string(300, 'p') + "\""),
              {"[fill] packing", "not found"});
}

TEST_F(SceneTest, RejectsUnknownKeys) {
  ExpectError(Edit("friction = 0.5", "friction = 0.5\nfricton = 0.4"), {"fricton", "unknown"});
  ExpectError(std::string(kScene) + "[solver]\nx = 1\n", {"solver", "unknown"});
}

TEST_F(SceneTest, RejectsBadMaterial) {
  ExpectError(Edit("young_modulus_Pa = 70e6", "young_modulus_Pa = -1.0"),
              {"[material] young_modulus_Pa", "must be > 0"});
  ExpectError(Edit("poisson_ratio = 0.25", "poisson_ratio = 0.5"),
              {"[material] poisson_ratio", "strictly between -1 and 0.5"});
  ExpectError(Edit("restitution = 0.95", "restitution = 0.0"),
              {"[material] restitution", "> 0 and <= 1"});
  ExpectError(Edit("restitution = 0.95", "restitution = 1.2"), {"[material] restitution"});
  ExpectError(Edit("friction = 0.5", "friction = -0.1"), {"[material] friction", ">= 0"});
  ExpectError(Edit("friction = 0.5", "friction = 0.5\nwall_friction = nan"),
              {"[material] wall_friction", "finite"});
  ExpectError(Edit("friction = 0.5", "friction = 0.5\npiston_friction = -0.1"),
              {"[material] piston_friction", ">= 0"});
  ExpectError(Edit("friction = 0.5", "friction = 0.5\nrolling_friction = -1.0"),
              {"[material] rolling_friction", ">= 0"});
  ExpectError(Edit("friction = 0.5", "friction = \"high\""), {"[material] friction", "number"});
  ExpectError(Edit("restitution = 0.95\n", ""), {"[material] restitution", "missing"});
}

TEST_F(SceneTest, RejectsBadTimeStep) {
  ExpectError(Edit("fraction_of_limit = 0.2", "fraction_of_limit = 0.2\nstep_s = 1e-6"),
              {"[time_step] step_s", "not both"});
  ExpectError(Edit("fraction_of_limit = 0.2", ""), {"[time_step] step_s", "missing"});
  ExpectError(Edit("fraction_of_limit = 0.2", "fraction_of_limit = 1.5"),
              {"[time_step] fraction_of_limit", "allow_above_limit"});
  EXPECT_NO_THROW(
      Parse(Edit("fraction_of_limit = 0.2", "fraction_of_limit = 1.5\nallow_above_limit = true")));
  ExpectError(Edit("fraction_of_limit = 0.2", "step_s = 0"), {"[time_step] step_s", "> 0"});
}

TEST_F(SceneTest, RejectsBadFill) {
  ExpectError(Edit("height_mm = 30.0", "height_mm = 30.0\ngrains = 100"),
              {"[fill] grains", "not both"});
  ExpectError(Edit("height_mm = 30.0", "height_mm = 150.0"),
              {"[fill] height_mm", "below the tube height"});
  // 85 mm fits the 100 mm tube, but not with the 10 mm piston on top.
  ExpectError(Edit("height_mm = 30.0", "height_mm = 95.0"), {"[fill] height_mm", "piston"});
  ExpectError(Edit("height_mm = 30.0", "height_mm = 30.0\nsize_spread = 0.1"),
              {"[fill] size_spread", "uniform"});
  ExpectError(Edit("height_mm = 30.0", "height_mm = 30.0\nsize_distribution = \"uniform\""),
              {"[fill] size_spread", "missing"});
  ExpectError(Edit("height_mm = 30.0",
                   "height_mm = 30.0\nsize_distribution = \"uniform\"\nsize_spread = 0.7"),
              {"[fill] size_spread", "between 0 and 0.5"});
  ExpectError(Edit("height_mm = 30.0", "height_mm = 30.0\nsize_distribution = \"gaussian\""),
              {"[fill] size_distribution", "monodisperse, uniform"});
  ExpectError(Edit("seed = 7", "seed = -3"), {"[fill] seed"});
  ExpectError(Edit("seed = 7", "seed = 1.5"), {"[fill] seed", "integer"});
  ExpectError(Edit("seed = 7", "settle_ke_per_grain_J = 0.0"),
              {"[fill] settle_ke_per_grain_J", "> 0"});
  ExpectError(Edit("height_mm = 30.0", "packing = \"none.txt\""), {"[fill] packing", "not found"});
  std::ofstream(dir_ / "pack.txt") << "0 0 0.001 0.0005\n";
  ExpectError(Edit("seed = 7", "packing = \"pack.txt\""), {"[fill] packing", "drop height_mm"});
  EXPECT_NO_THROW(Parse(Edit("height_mm = 30.0", "packing = \"pack.txt\"\npacking_unit = \"m\"")));
  ExpectError(Edit("seed = 7", "packing_unit = \"mm\""), {"[fill] packing_unit", "packing file"});
  ExpectError(Edit("seed = 7", "method = \"pour\""), {"[fill] method", "lattice, deposition"});
  ExpectError(Edit("height_mm = 30.0", "packing = \"pack.txt\"\nmethod = \"deposition\""),
              {"[fill] method", "its own fill"});
  EXPECT_EQ(Parse(kScene).fill.method, FillMethod::kLattice);
  EXPECT_EQ(Parse(Edit("seed = 7", "method = \"deposition\"")).fill.method,
            FillMethod::kDeposition);
}

TEST_F(SceneTest, FillNeedsAHeightSomewhere) {
  ExpectError(Edit("height_mm = 30.0", ""), {"[fill] height_mm", "missing"});
}

TEST_F(SceneTest, RejectsBadPistonAndRun) {
  ExpectError(Edit("present = true", "present = false"),
              {"[piston] overweight_g", "present = true"});
  ExpectError(Edit("overweight_g = 50.0", "overweight_g = -5.0"),
              {"[piston] overweight_g", ">= 0"});
  ExpectError(Edit("present = true", "present = 1"), {"[piston] present", "true or false"});
  ExpectError(Edit("\\[run\\]", "[run_]\nx = 1\n[run]"), {"run_", "unknown"});
  std::string unforced = Edit("present = true\noverweight_g = 50.0", "present = false");
  unforced = std::regex_replace(unforced, std::regex("duration_s = 0.5"),
                                "duration_s = 0.5\nuntil = \"piston_landed\"");
  ExpectError(unforced, {"[run] until", "needs a piston"});
  ExpectError(Edit("duration_s = 0.5", "duration_s = 0.5\nuntil = \"never\""),
              {"[run] until", "empty, piston_landed, time"});
  ExpectError(Edit("duration_s = 0.5", ""), {"[run] duration_s", "missing"});
  ExpectError(Edit("duration_s = 0.5", "duration_s = 0.5\nstall_s = 0.6"),
              {"[run] stall_s", "shorter than duration_s"});
  ExpectError(Edit("duration_s = 0.5", "duration_s = 0.5\nthreads = -1"), {"[run] threads"});
  // 0 is every CPU the machine has, resolved when the file is read.
  EXPECT_GE(Parse(Edit("duration_s = 0.5", "duration_s = 0.5\nthreads = 0")).run.threads, 1);
  // The energy balance every N >= 1 steps; every 10 unless the file says otherwise.
  ExpectError(Edit("duration_s = 0.5", "duration_s = 0.5\nbalance_every = 0"),
              {"[run] balance_every"});
  EXPECT_EQ(Parse(Edit("duration_s = 0.5", "duration_s = 0.5")).run.balance_every, 10u);
  EXPECT_EQ(
      Parse(Edit("duration_s = 0.5", "duration_s = 0.5\nbalance_every = 1")).run.balance_every, 1u);
}

TEST_F(SceneTest, RejectsBadOutputSnapshotsScaling) {
  ExpectError(Edit("interval_s = 0.01", "interval_s = 1.0"), {"[output] interval_s", "duration_s"});
  ExpectError(Edit("Q_window_s = 0.05", "Q_window_s = 0.001"),
              {"[output] Q_window_s", "at least interval_s"});
  ExpectError(Edit("Q_window_s = 0.05", "Q_window_s = 0.05\ncheckpoint_min = -1"),
              {"[output] checkpoint_min", ">= 0"});
  EXPECT_FALSE(Parse(kScene).output.checkpoint_min);  // the default: decided by the cost
  EXPECT_EQ(Parse(Edit("Q_window_s = 0.05", "Q_window_s = 0.05\ncheckpoint_min = 0.5"))
                .output.checkpoint_min,
            0.5);
  ExpectError(std::string(kScene) + "[snapshots]\ninterval_s = -1.0\n",
              {"[snapshots] interval_s", ">= 0"});
  ExpectError(std::string(kScene) + "[snapshots]\nduring_fill = true\n",
              {"[snapshots] during_fill", "interval_s > 0"});
  ExpectError(std::string(kScene) + "[scaling]\nstiffness_softening = 0.5\n",
              {"[scaling] stiffness_softening", "between 1 and"});
  ExpectError(std::string(kScene) + "[scaling]\ncoarse_graining = 7.0\n",
              {"[scaling] coarse_graining", "orifice"});
}

TEST_F(SceneTest, SyntaxErrorNamesFileAndLine) {
  ExpectError("experiment = \"exp.toml\n", {"scene.toml:1", "syntax"});
}

}  // namespace
}  // namespace silotwin::twin
