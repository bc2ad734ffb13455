// Small helpers shared by the DEM tests: glass-like material and grain specs.
#pragma once

#include <algorithm>
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "silotwin/dem/engine.hpp"

namespace silotwin::dem::testing {

inline Material Glass(double restitution, double friction = 0.5) {
  Material m;
  m.young_Pa = 70e6;
  m.poisson = 0.25;
  m.restitution = restitution;
  m.friction = friction;
  return m;
}

inline GrainSpec Sphere(const Vec3& position, const Vec3& velocity, double radius_m,
                        double density_kg_m3 = 2500.0, const Vec3& angular_velocity = {}) {
  GrainSpec g;
  g.position = position;
  g.velocity = velocity;
  g.angular_velocity = angular_velocity;
  g.radius_m = radius_m;
  g.density_kg_m3 = density_kg_m3;
  return g;
}

constexpr double kTestRadius = 0.5e-3, kTestDensity = 2500.0;
// The short names the tests use (`using testing::kR, ...`): the test grain's radius and density,
// and gravity.
constexpr double kR = kTestRadius, kRho = kTestDensity, kG = 9.81;

// A closed box [0, L]^3 of six planes.
inline void AddBox(Engine& e, int mat, double L) {
  e.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, mat);
  e.add_wall(PlaneWall{{0, 0, L}, {0, 0, -1}}, mat);
  e.add_wall(PlaneWall{{0, 0, 0}, {1, 0, 0}}, mat);
  e.add_wall(PlaneWall{{L, 0, 0}, {-1, 0, 0}}, mat);
  e.add_wall(PlaneWall{{0, 0, 0}, {0, 1, 0}}, mat);
  e.add_wall(PlaneWall{{0, L, 0}, {0, -1, 0}}, mat);
}

// n grains on a jittered cubic lattice of spacing a (no overlaps), radii in [0.8, 1] kTestRadius,
// random velocities of scale v.
inline void AddLatticeGrains(Engine& e, int n_side, double a, double v, unsigned seed,
                             double origin = 0) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int ix = 0; ix < n_side; ++ix)
    for (int iy = 0; iy < n_side; ++iy)
      for (int iz = 0; iz < n_side; ++iz) {
        const double r = kTestRadius * (0.9 + 0.1 * u(rng));
        const double jitter = 0.5 * (a - 2 * kTestRadius);
        const Vec3 p{origin + a * (ix + 0.5) + jitter * u(rng),
                     origin + a * (iy + 0.5) + jitter * u(rng),
                     origin + a * (iz + 0.5) + jitter * u(rng)};
        e.add_grain(Sphere(p, {v * u(rng), v * u(rng), v * u(rng)}, r, kTestDensity));
      }
}

// n_side^3 lattice grains (AddLatticeGrains) of one material in a closed box (AddBox) of side
// n_side a, the step at 0.15 of the smallest grain's Rayleigh time.
inline Engine LatticeInABox(Settings s, const Material& m, int n_side, double a, double v,
                            unsigned seed) {
  s.dt_s = 0.15 * RayleighTime(m, 0.8 * kTestRadius, kTestDensity);
  Engine e(s);
  const int mat = e.add_material(m);
  AddBox(e, mat, n_side * a);
  AddLatticeGrains(e, n_side, a, v, seed);
  return e;
}

inline double ElasticGasEnergy(const Engine& e) {
  return e.kinetic_energy_J() + e.tallies().elastic_normal_J + e.tallies().elastic_tangential_J;
}

// e = 1, no friction: kinetic plus Hertz elastic energy is conserved; velocity Verlet keeps the
// error bounded (no drift), at the default step (20 % of the Rayleigh time).
inline void CheckEnergyDrift(std::uint64_t steps, double bound) {
  Settings s;
  s.gravity = {};
  s.skin_m = 0.2 * kTestRadius;
  const Material m = Glass(1.0, 0.0);
  s.dt_s = StableStep(m, 0.8 * kTestRadius, kTestDensity, 1.0);
  s.expected_impact_speed_m_s = 1.0;
  Engine e(s);
  const int mat = e.add_material(m);
  const int n_side = 7;  // 343 grains
  const double a = 2.3 * kTestRadius;
  AddBox(e, mat, n_side * a);
  AddLatticeGrains(e, n_side, a, 0.5, 7);
  e.enable_tallies(true);
  e.step();
  const double e0 = ElasticGasEnergy(e);
  double worst = 0;
  for (std::uint64_t k = 0; k < steps; k += 100) {
    e.run(100);
    worst = std::max(worst, std::abs(ElasticGasEnergy(e) - e0) / e0);
  }
  // A collision lasts ~20 steps at this step and speed; each leaves an O(dt^2) energy error of
  // either sign, so the total wanders slowly (measured: 2.4e-4 within 1e4 steps, 2.6e-3 within 1e5;
  // about 5,000 collisions). A force inconsistent with the Hertz potential, or a missed contact,
  // breaks these bounds within a few hundred steps.
  EXPECT_LT(worst, bound) << "over " << steps << " steps";
  EXPECT_GT(e.list_rebuilds(), 10u);
}

}  // namespace silotwin::dem::testing
