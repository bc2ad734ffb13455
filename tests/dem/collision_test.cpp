// Head-on collisions of two spheres and of a sphere with a wall, against Hertz theory (duration)
// and against the requested restitution, and against LIGGGHTS for the same collisions (golden
// file).
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "silotwin/dem/engine.hpp"
#include "test_scenes.hpp"

namespace silotwin::dem {
namespace {

constexpr double kRadius = 0.5e-3, kDensity = 2500.0;

using testing::Glass;
using testing::Sphere;

struct Collision {
  double duration_s;   // time in contact
  double restitution;  // -v_rel_after / v_rel_before
};

// Exact Hertz contact duration for an elastic impact at relative speed v (Johnson, Contact
// Mechanics, sec. 11.4): t = 2.9432 delta_max / v with delta_max = (15 m* v^2 / (16 E*
// sqrt(R*)))^(2/5), i.e. t = 2.9432 (15/16)^(2/5) (m*^2 / (R* E*^2 v))^(1/5) = 2.8683 (...)^(1/5).
double HertzDuration(double e_star, double reff, double meff, double v) {
  return 2.9432 * std::pow(15.0 / 16.0, 0.4) *
         std::pow(meff * meff / (reff * e_star * e_star * v), 0.2);
}

// Two equal spheres approaching head-on along x, each at speed v/2 (relative speed v).
Collision GrainGrain(double restitution, double v, double steps_per_collision = 2000) {
  const Material m = Glass(restitution);
  const double mass = kDensity * 4.0 / 3.0 * std::numbers::pi * std::pow(kRadius, 3);
  const double e_star = MixMaterials(m, m).e_star;
  const double t_h = HertzDuration(e_star, kRadius / 2, mass / 2, v);
  Settings s;
  s.gravity = {};
  s.skin_m = 0.2 * kRadius;
  s.dt_s = t_h / steps_per_collision;
  Engine e(s);
  e.add_material(m);
  const double gap = 0.05 * kRadius;  // initial surface gap, covered in a few hundred steps
  e.add_grain(Sphere({-kRadius - gap / 2, 0, 0}, {v / 2, 0, 0}, kRadius, kDensity));
  e.add_grain(Sphere({kRadius + gap / 2, 0, 0}, {-v / 2, 0, 0}, kRadius, kDensity));
  int contact_steps = 0;
  bool touched = false;
  for (int k = 0; k < 100000; ++k) {
    e.step();
    const bool touching = e.contact_count() > 0;
    if (touching) ++contact_steps, touched = true;
    if (touched && !touching) break;
  }
  const auto ids = e.ids();
  const auto vel = e.velocities();
  const double v_rel = (ids[0] == 0 ? vel[1].x - vel[0].x : vel[0].x - vel[1].x);
  return {contact_steps * s.dt_s, v_rel / v};
}

// One sphere falling onto a plane wall at speed v (no gravity).
Collision GrainWall(double restitution, double v, double steps_per_collision = 2000) {
  const Material m = Glass(restitution);
  const double mass = kDensity * 4.0 / 3.0 * std::numbers::pi * std::pow(kRadius, 3);
  const double e_star = MixMaterials(m, m).e_star;
  const double t_h = HertzDuration(e_star, kRadius, mass, v);
  Settings s;
  s.gravity = {};
  s.skin_m = 0.2 * kRadius;
  s.dt_s = t_h / steps_per_collision;
  Engine e(s);
  const int mat = e.add_material(m);
  e.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, mat);
  e.add_grain(Sphere({0, 0, kRadius * 1.02}, {0, 0, -v}, kRadius, kDensity));
  int contact_steps = 0;
  bool touched = false;
  for (int k = 0; k < 100000; ++k) {
    e.step();
    const bool touching = e.positions()[0].z < kRadius;
    if (touching) ++contact_steps, touched = true;
    if (touched && !touching) break;
  }
  return {contact_steps * s.dt_s, e.velocities()[0].z / v};
}

TEST(HertzCollision, ElasticDurationMatchesHertzTheory) {
  const Material m = Glass(1.0);
  const double mass = kDensity * 4.0 / 3.0 * std::numbers::pi * std::pow(kRadius, 3);
  const double e_star = MixMaterials(m, m).e_star;
  for (double v : {0.01, 0.1, 1.0, 3.0}) {
    const Collision c = GrainGrain(1.0, v);
    const double theory = HertzDuration(e_star, kRadius / 2, mass / 2, v);
    // 2000 steps per collision: the step count resolves the duration to 0.05 %; 1 % is the issue's
    // bar.
    EXPECT_NEAR(c.duration_s / theory, 1.0, 0.01) << "v = " << v;
    EXPECT_NEAR(c.restitution, 1.0, 1e-6) << "v = " << v;  // elastic: energy returned
    const Collision w = GrainWall(1.0, v);
    EXPECT_NEAR(w.duration_s / HertzDuration(e_star, kRadius, mass, v), 1.0, 0.01) << "v = " << v;
  }
}

struct GoldenRow {
  std::string mode;
  double e, v, e_liggghts;
};

std::vector<GoldenRow> ReadGolden() {
  std::ifstream in(std::string(SILOTWIN_SOURCE_DIR) + "/tests/dem/golden/liggghts_collisions.txt");
  std::vector<GoldenRow> rows;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream f(line);
    GoldenRow r;
    f >> r.mode >> r.e >> r.v >> r.e_liggghts;
    rows.push_back(r);
  }
  return rows;
}

// The measured restitution against the requested one and against LIGGGHTS 3.8 for the same
// collisions (golden file made by tests/dem/golden/make_golden.sh), e = 0.95 and 0.5, 0.01..3 m/s.
TEST(HertzCollision, RestitutionMatchesRequestAndLiggghts) {
  const auto golden = ReadGolden();
  ASSERT_EQ(golden.size(), 24u) << "golden file missing or incomplete";
  double worst_vs_request = 0, worst_vs_liggghts = 0;
  for (const auto& row : golden) {
    const Collision c = row.mode == "pair" ? GrainGrain(row.e, row.v) : GrainWall(row.e, row.v);
    const double measured = c.restitution;
    worst_vs_request = std::max(worst_vs_request, std::abs(measured - row.e));
    worst_vs_liggghts = std::max(worst_vs_liggghts, std::abs(measured - row.e_liggghts));
    std::printf("%s e=%.2f v=%5.2f m/s: silotwin %.6f  LIGGGHTS %.6f\n", row.mode.c_str(), row.e,
                row.v, measured, row.e_liggghts);
    // LIGGGHTS integrates the same law with the same scheme; both resolve the collision with 2000
    // steps, so they agree to the time-discretisation error (1e-4 of e).
    EXPECT_NEAR(measured, row.e_liggghts, 2e-4) << row.mode << " e=" << row.e << " v=" << row.v;
  }
  std::printf("largest deviation from the requested e: %.2e, from LIGGGHTS: %.2e\n",
              worst_vs_request, worst_vs_liggghts);
  // The damping formula (docs/engine.md) makes e independent of the impact speed for Hertz
  // contacts; its deviation from the requested value is what this bound states.
  EXPECT_LT(worst_vs_request, 2e-4);
}

}  // namespace
}  // namespace silotwin::dem
