// Coulomb friction and the Mindlin spring against rigid-body mechanics: a sphere launched sliding
// on a plane, a sphere on an incline below and above the friction limit, oblique impacts on a wall.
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

double Mass() { return kRho * 4.0 / 3.0 * std::numbers::pi * kR * kR * kR; }

// Static Hertz overlap of a sphere of weight W on a plane: W = 4/3 E* sqrt(R) delta^(3/2).
double RestingOverlap(const Material& m, double weight) {
  const double e_star = MixMaterials(m, m).e_star;
  return std::pow(3.0 * weight / (4.0 * e_star * std::sqrt(kR)), 2.0 / 3.0);
}

// A sphere on the plane z = 0 under gravity g (a vector: tilt it for an incline), resting at its
// static overlap, launched with velocity v0 along x.
Engine SphereOnPlane(const Material& m, const Vec3& g, double v0) {
  Settings s;
  s.gravity = g;
  s.skin_m = 0.1 * kR;
  s.dt_s = 1e-6;
  Engine e(s);
  const int mat = e.add_material(m);
  e.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, mat);
  const double delta = RestingOverlap(m, Mass() * std::abs(g.z));
  e.add_grain(Sphere({0, 0, kR - delta}, {v0, 0, 0}, kR, kRho));
  return e;
}

TEST(Friction, SlidingSphereDeceleratesAtMuGAndRollsAtFiveSevenths) {
  const double mu = 0.3, v0 = 0.1;
  Engine e = SphereOnPlane(Glass(0.5, mu), {0, 0, -kG}, v0);
  // Sliding lasts t_s = 2 v0 / (7 mu g); sample the velocity inside that phase.
  const double t_slide = 2 * v0 / (7 * mu * kG);
  const auto steps = [&](double t) { return static_cast<std::uint64_t>(t / e.dt_s()); };
  e.run(steps(0.2 * t_slide));
  const double v1 = e.velocities()[0].x, t1 = e.time_s();
  e.run(steps(0.6 * t_slide));
  const double v2 = e.velocities()[0].x, t2 = e.time_s();
  const double deceleration = (v1 - v2) / (t2 - t1);
  // The normal force equals the weight to the static overlap's precision; 0.5 % covers the small
  // tangential-spring oscillation that rides on the sliding phase.
  EXPECT_NEAR(deceleration / (mu * kG), 1.0, 0.005);
  e.run(steps(2.0 * t_slide));
  const double v_end = e.velocities()[0].x;
  const double w_end = e.angular_velocities()[0].y;
  EXPECT_NEAR(v_end / (5.0 / 7.0 * v0), 1.0, 0.002);
  EXPECT_NEAR(w_end * kR / v_end, 1.0, 0.002);  // rolling without slip: v = w R
}

// Measured acceleration along x between t = 2 ms and 6 ms on an incline of angle theta.
double InclineAcceleration(double theta_deg, double mu) {
  const double th = theta_deg * std::numbers::pi / 180;
  Engine e = SphereOnPlane(Glass(0.5, mu), {kG * std::sin(th), 0, -kG * std::cos(th)}, 0.0);
  e.run(2000);
  const double v1 = e.velocities()[0].x, t1 = e.time_s();
  e.run(4000);
  return (e.velocities()[0].x - v1) / (e.time_s() - t1);
}

TEST(Friction, InclineRollsBelowTheFrictionLimitAndSlidesAbove) {
  const double mu = 0.3;  // rolling without slip needs tan(theta) <= 7/2 mu = 1.05 (46.4 deg)
  for (double theta : {10.0, 25.0, 40.0}) {
    const double a = InclineAcceleration(theta, mu);
    const double rolling = 5.0 / 7.0 * kG * std::sin(theta * std::numbers::pi / 180);
    // The Mindlin spring carries the static friction; after its start-up it adds < 0.5 %.
    EXPECT_NEAR(a / rolling, 1.0, 0.005) << "theta = " << theta;
  }
  for (double theta : {50.0, 60.0, 75.0}) {
    const double th = theta * std::numbers::pi / 180;
    const double a = InclineAcceleration(theta, mu);
    const double sliding = kG * (std::sin(th) - mu * std::cos(th));
    EXPECT_NEAR(a / sliding, 1.0, 0.005) << "theta = " << theta;
  }
}

// Oblique impacts on a wall at speed 0.5 m/s for angles from the normal between 5 and 85 degrees.
// Coulomb bounds the tangential impulse by mu times the normal one, (1 + e) m vn, and in the gross
// sliding regime (vt/vn >= 7/2 mu (1 + e), Maw-Barber-Fawcett / Walton) it equals it.
TEST(Friction, ObliqueWallImpactFollowsTheCoulombLimit) {
  const double mu = 0.3, e_req = 0.9, speed = 0.5;
  const Material m = Glass(e_req, mu);
  int sliding_cases = 0;
  for (double angle = 5; angle <= 85; angle += 5) {
    const double a = angle * std::numbers::pi / 180;
    const double vn = speed * std::cos(a), vt = speed * std::sin(a);
    Settings s;
    s.gravity = {};
    s.skin_m = 0.1 * kR;
    s.dt_s = 5e-8;
    Engine e(s);
    const int mat = e.add_material(m);
    e.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, mat);
    e.add_grain(Sphere({0, 0, kR * 1.001}, {vt, 0, -vn}, kR, kRho));
    bool touched = false;
    for (int k = 0; k < 200000; ++k) {
      e.step();
      const bool touching = e.positions()[0].z < kR;
      touched = touched || touching;
      if (touched && !touching) break;
    }
    ASSERT_TRUE(touched);
    const Vec3 v_out = e.velocities()[0];
    const double normal_impulse = v_out.z + vn;      // per unit mass
    const double tangential_impulse = vt - v_out.x;  // per unit mass, opposing the slip
    EXPECT_NEAR(normal_impulse / ((1 + e_req) * vn), 1.0, 1e-3) << "angle " << angle;
    // Coulomb acts on |Fn|, and the damped Hertz force turns slightly attractive as the overlap
    // vanishes, so mu times the integral of |Fn| exceeds mu times the net normal impulse by 0.4 %
    // for e = 0.9 (the same in LIGGGHTS): allow 0.6 % above the bound, nothing more.
    const double ratio = tangential_impulse / (mu * normal_impulse);
    EXPECT_LE(ratio, 1.006) << "angle " << angle;
    if (vt / vn >= 3.5 * mu * (1 + e_req) * 1.05) {
      ++sliding_cases;
      EXPECT_GE(ratio, 1.0) << "angle " << angle;
      // The friction impulse spins the sphere: w R = 5/2 (tangential impulse) per unit mass.
      EXPECT_NEAR(e.angular_velocities()[0].y * kR / (2.5 * tangential_impulse), 1.0, 1e-3);
    } else {
      EXPECT_LT(ratio, 1.0) << "angle " << angle;  // sticking part of the time: below the limit
    }
  }
  EXPECT_GE(sliding_cases, 5);
}

}  // namespace
}  // namespace silotwin::dem
