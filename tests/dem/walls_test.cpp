// Wall geometries and the optional slots of the law: the orifice rim as a contact edge, a plug
// switched off on schedule, CDT rolling resistance, and per-pair material mixing.
#include <cmath>
#include <numbers>

#include <gtest/gtest.h>

#include "silotwin/dem/engine.hpp"
#include "test_scenes.hpp"

namespace silotwin::dem {
namespace {

using testing::Glass;
using testing::Sphere;

using testing::kR, testing::kRho, testing::kG;

// Runs until a single grain has touched something and left it again.
void RunThroughOneContact(Engine& e, int max_steps = 400000) {
  bool touched = false;
  for (int k = 0; k < max_steps; ++k) {
    e.step();
    const bool touching = std::abs(e.forces()[0].x) + std::abs(e.forces()[0].z) > 0;
    touched = touched || touching;
    if (touched && !touching) return;
  }
  FAIL() << "no contact completed";
}

// A sphere falling onto the rim of the orifice with its centre r/2 inside the hole: elastic and
// frictionless, it reflects about the rim normal n = (-1/2, 0, sqrt(3)/2), leaving with
// v = V (-sqrt(3)/2, 0, 1/2) (the normal turns by about overlap/r during the contact: 1 %
// tolerance).
TEST(Walls, OrificeRimIsAContactEdge) {
  Settings s;
  s.gravity = {};
  s.skin_m = 0.1 * kR;
  s.dt_s = 2e-8;
  s.force_step = true;
  Engine e(s);
  const int mat = e.add_material(Glass(1.0, 0.0));
  const double hole = 3e-3;
  PlateWithHoleWall plate;
  plate.z = 0;
  plate.hole_radius = hole;
  e.add_wall(plate, mat);
  const double V = 0.02;  // slow: the overlap stays 0.4 % of r, so the normal barely turns
  const double z0 = std::sqrt(3.0) / 2 * kR + 2e-7;  // just above first touch
  e.add_grain(Sphere({hole - kR / 2, 0, z0}, {0, 0, -V}, kR, kRho));
  RunThroughOneContact(e);
  const Vec3 v = e.velocities()[0];
  EXPECT_NEAR(v.x / V, -std::sqrt(3.0) / 2, 0.01);
  EXPECT_NEAR(v.z / V, 0.5, 0.01);
  EXPECT_NEAR(Norm(v) / V, 1.0, 1e-4);  // elastic
  // A grain well inside the hole falls through untouched.
  s.dt_s = 1e-6;
  Engine through(s);
  through.add_material(Glass(1.0, 0.0));
  through.add_wall(plate, 0);
  through.add_grain(Sphere({0, 0, 2 * kR}, {0, 0, -V}, kR, kRho));
  through.run(150000);  // 3 mm of fall
  EXPECT_LT(through.positions()[0].z, -2 * kR);
  EXPECT_DOUBLE_EQ(through.velocities()[0].z, -V);
}

// A grain resting on the plug (a disk over the orifice) falls freely once the plug is switched off.
TEST(Walls, PlugSwitchedOffOnSchedule) {
  Settings s;
  s.skin_m = 0.1 * kR;
  s.dt_s = 1e-6;
  Engine e(s);
  const int mat = e.add_material(Glass(0.3, 0.5));
  PlateWithHoleWall plate;
  plate.hole_radius = 3e-3;
  e.add_wall(plate, mat);
  DiskWall plug_disk;
  plug_disk.radius = 3.1e-3;
  const int plug = e.add_wall(plug_disk, mat);
  e.add_grain(Sphere({0, 0, kR}, {}, kR, kRho));
  const double t_open = 0.0195;
  e.schedule_wall_off(plug, t_open);
  e.run(19000);
  EXPECT_TRUE(e.wall_enabled(plug));
  EXPECT_NEAR(e.velocities()[0].z, 0.0, 1e-4);  // resting on the plug
  EXPECT_NEAR(e.wall_force(plug).z / -(e.mass(0) * kG), 1.0, 1e-2);
  e.run(1000);
  EXPECT_FALSE(e.wall_enabled(plug));
  const double z1 = e.positions()[0].z, v1 = e.velocities()[0].z;
  EXPECT_LT(v1, -0.5 * kG * 0.0004);  // falling since t_open
  e.run(10000);  // 10 ms more of free fall (Verlet is exact for a constant force)
  const double t = 0.01;
  EXPECT_NEAR(e.positions()[0].z, z1 + v1 * t - 0.5 * kG * t * t, 1e-12);
}

// CDT rolling resistance: a sphere rolling on a plane feels a torque mu_r Fn R opposing its
// rotation; rolling without slip it decelerates at a = mu_r g / (1 + I/(m R^2)) = 5/7 mu_r g.
TEST(Walls, CdtRollingResistanceDeceleratesAtFiveSeventhsMuRG) {
  Settings s;
  s.skin_m = 0.1 * kR;
  s.dt_s = 1e-6;
  s.rolling = RollingModel::kCdt;
  Engine e(s);
  Material m = Glass(0.5, 0.5);
  m.rolling_friction = 0.05;
  const int mat = e.add_material(m);
  e.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, mat);
  const double e_star = MixMaterials(m, m).e_star;
  const double weight = kRho * 4.0 / 3.0 * std::numbers::pi * kR * kR * kR * kG;
  const double delta = std::pow(3.0 * weight / (4.0 * e_star * std::sqrt(kR)), 2.0 / 3.0);
  const double v0 = 0.05;
  e.add_grain(Sphere({0, 0, kR - delta}, {v0, 0, 0}, kR, kRho, {0, v0 / kR, 0}));
  e.run(2000);
  const double v1 = e.velocities()[0].x, t1 = e.time_s();
  e.run(10000);
  const double a = (v1 - e.velocities()[0].x) / (e.time_s() - t1);
  // The CDT torque uses the elastic normal force kn delta (equal to the weight at rest) and R* = R.
  EXPECT_NEAR(a / (5.0 / 7.0 * 0.05 * kG), 1.0, 0.01);
  // Without the rolling slot the same sphere keeps rolling.
  Settings plain = s;
  plain.rolling = RollingModel::kNone;
  Engine free_roll(plain);
  free_roll.add_material(m);
  free_roll.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, 0);
  free_roll.add_grain(Sphere({0, 0, kR - delta}, {v0, 0, 0}, kR, kRho, {0, v0 / kR, 0}));
  free_roll.run(12000);
  EXPECT_NEAR(free_roll.velocities()[0].x / v0, 1.0, 1e-3);
}

// Two materials: a soft grain on a stiff wall collides with the mixed E*, and set_pair() sets the
// pair's restitution.
TEST(Walls, MaterialsMixPerPair) {
  Material soft = Glass(1.0, 0.0);
  soft.young_Pa = 10e6;
  Material stiff = Glass(1.0, 0.0);
  stiff.young_Pa = 1e9;
  stiff.poisson = 0.3;
  const ContactConstants mixed = MixMaterials(soft, stiff);
  const double expected_e_star = 1.0 / ((1 - 0.25 * 0.25) / 10e6 + (1 - 0.3 * 0.3) / 1e9);
  EXPECT_NEAR(mixed.e_star / expected_e_star, 1.0, 1e-12);
  const double v = 0.5;
  const double mass = kRho * 4.0 / 3.0 * std::numbers::pi * kR * kR * kR;
  const double t_hertz =
      2.8683 * std::pow(mass * mass / (kR * mixed.e_star * mixed.e_star * v), 0.2);
  for (double e_pair : {1.0, 0.7}) {
    Settings s;
    s.gravity = {};
    s.skin_m = 0.1 * kR;
    s.dt_s = t_hertz / 2000;
    Engine e(s);
    const int a = e.add_material(soft);
    const int b = e.add_material(stiff);
    e.set_pair(a, b, e_pair, 0.0);
    e.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, b);
    GrainSpec g = Sphere({0, 0, kR * 1.001}, {0, 0, -v}, kR, kRho);
    g.material = a;
    e.add_grain(g);
    int contact_steps = 0;
    bool touched = false;
    for (int k = 0; k < 100000; ++k) {
      e.step();
      const bool touching = e.positions()[0].z < kR;
      if (touching) ++contact_steps, touched = true;
      if (touched && !touching) break;
    }
    if (e_pair == 1.0) {
      EXPECT_NEAR(contact_steps * s.dt_s / t_hertz, 1.0, 0.01);
    }
    EXPECT_NEAR(e.velocities()[0].z / v, e_pair, 2e-4);
  }
}

}  // namespace
}  // namespace silotwin::dem
