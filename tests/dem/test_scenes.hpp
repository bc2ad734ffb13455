// Small helpers shared by the DEM tests: glass-like material and grain specs.
#pragma once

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

}  // namespace silotwin::dem::testing
