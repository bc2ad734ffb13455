// The silo as the twin builds it (twin/src/silo.hpp): the walls take the frictions the scene
// gives them, measured by the motion they impose.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "silo.hpp"
#include "support/reference_apparatus.hpp"

namespace silotwin::twin {
namespace {

Scene MakeScene(const std::string& walls) {
  const auto dir =
      std::filesystem::temp_directory_path() / ("silotwin_silo_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "exp.toml") << silotwin::testing::ReferenceApparatusToml("silo", 0, "");
  Scene s = ParseScene(R"(experiment = "exp.toml"
[material]
young_modulus_Pa = 70e6
poisson_ratio = 0.25
restitution = 0.95
friction = 0.5
)" + walls + R"(
[time_step]
fraction_of_limit = 0.2
[fill]
height_mm = 30.0
[run]
duration_s = 0.5
)",
                       "scene.toml", dir);
  std::filesystem::remove_all(dir);
  return s;
}

// A grain pressed against the piston's face by gravity turned upwards and launched along it
// slides, decelerating at mu g, until it rolls (after 2 v0 / (7 mu g)); the mean normal force of
// its contact is its weight. Returns the friction coefficient that the deceleration gives.
double FaceFrictionMeasured(const Scene& s) {
  const double g = 9.81, v0 = 0.05, r = 0.5e-3, dt = 1e-6;
  Twin t = BuildTwin(s, dt);
  t.engine.set_gravity({0, 0, g});
  t.engine.set_body_load(t.piston, -s.piston_total_mass_kg() * g);  // the piston stays put
  dem::GrainSpec grain;
  grain.position = {-3e-3, 0, t.park_z - r};  // touching the face, far from the tube
  grain.velocity = {v0, 0, 0};
  grain.radius_m = r;
  grain.density_kg_m3 = 2500;
  t.engine.add_grain(grain);
  const int steps = 1500;  // 1.5 ms, within the slip at mu <= 0.7
  t.engine.run(steps);
  const double mu = (v0 - t.engine.velocities()[0].x) / (g * steps * dt);
  std::printf("face friction measured %.4f (scene: %g)\n", mu, s.material.piston_friction_used());
  return mu;
}

// The face follows the wall's friction unless the scene gives the piston its own (in the
// reference apparatus the piston is Plexiglas, the tube glass).
TEST(Silo, ThePistonFaceSlidesAGrainAtThePistonFriction) {
  // 2 %: the grain starts at zero overlap, and the normal force's oscillation about its weight,
  // damped by e = 0.95, weights the Coulomb limit; measured 1.3 to 1.4 % above mu.
  EXPECT_NEAR(FaceFrictionMeasured(MakeScene("wall_friction = 0.7\npiston_friction = 0.2")), 0.2,
              0.004);
  EXPECT_NEAR(FaceFrictionMeasured(MakeScene("wall_friction = 0.7")), 0.7, 0.014);
  EXPECT_NEAR(FaceFrictionMeasured(MakeScene("piston_friction = 0.5")), 0.5, 0.01);
  EXPECT_NEAR(FaceFrictionMeasured(MakeScene("")), 0.5, 0.01);
}

}  // namespace
}  // namespace silotwin::twin
