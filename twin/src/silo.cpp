#include "silo.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include "fill.hpp"

namespace silotwin::twin {

dem::Material GrainMaterial(const Scene& s) {
  dem::Material m;
  m.young_Pa = s.young_modulus_used_Pa();
  m.poisson = s.material.poisson_ratio;
  m.restitution = s.material.restitution;
  m.friction = s.material.friction;
  m.rolling_friction = s.material.rolling_friction;
  return m;
}

double MaxRadius(const Scene& s) { return 0.5 * s.parcel_diameter_m() * (1 + s.fill.size_spread); }
double MinRadius(const Scene& s) { return 0.5 * s.parcel_diameter_m() * (1 - s.fill.size_spread); }

Twin BuildTwin(const Scene& s, double dt) {
  dem::Settings st;
  st.dt_s = dt;
  st.skin_m = 0.3 * s.parcel_diameter_m();
  st.threads = s.run.threads;
  st.springs = s.run.double_springs ? dem::SpringPrecision::kDouble : dem::SpringPrecision::kFloat;
  st.rolling = s.material.rolling_friction > 0 ? dem::RollingModel::kCdt : dem::RollingModel::kNone;
  st.force_step = s.time_step.allow_above_limit;
  st.expected_impact_speed_m_s = ExpectedImpactSpeed(s);
  Twin t(st);
  const dem::Material grain = GrainMaterial(s);
  const int g = t.engine.add_material(grain);
  // A wall material of its own only for a friction that neither the grains nor the walls so far
  // have: with one friction throughout, the single-material law is compiled.
  const auto wall_material = [&](double friction, int walls_so_far) {
    if (friction == s.material.friction) return g;
    if (walls_so_far != g && friction == s.material.wall_friction) return walls_so_far;
    dem::Material w = grain;
    w.friction = friction;
    const int m = t.engine.add_material(w);
    t.engine.set_pair(g, m, s.material.restitution, friction, s.material.rolling_friction);
    return m;
  };
  const int wall = wall_material(s.material.wall_friction, g);
  const int piston_face = wall_material(s.material.piston_friction_used(), wall);
  const Experiment& e = s.experiment;
  dem::CylinderWall tube;
  tube.radius = 0.5e-3 * e.silo.diameter_mm;
  t.tube = t.engine.add_wall(tube, wall);
  dem::PlaneWall plug;  // the plug: the whole base closed, as LIGGGHTS' zplane
  plug.point = {0, 0, 0};
  plug.normal = {0, 0, 1};
  t.plug = t.engine.add_wall(plug, wall);
  dem::PlateWithHoleWall base;
  base.z = 0;
  base.hole_radius = 0.5e-3 * e.silo.orifice_mm;
  t.base = t.engine.add_wall(base, wall);
  t.engine.set_wall_enabled(t.base, false);
  // The piston body exists in every scene, parked above the tube and held by a load that cancels
  // its weight until it is placed: the same set-up serves forced and unforced runs, so one settled
  // packing serves both.
  t.park_z = 1e-3 * (e.silo.height_mm + e.piston.height_mm) + 10 * s.parcel_diameter_m();
  dem::BodySpec body;
  body.mass_kg = s.piston_total_mass_kg();
  body.z_m = t.park_z;
  body.load_N = -(body.mass_kg * st.gravity.z);
  t.piston = t.engine.add_body(body);
  dem::DiskWall face;
  face.z = t.park_z;
  face.radius = 0.5e-3 * e.piston.diameter_mm;
  t.face = t.engine.add_wall(face, piston_face, t.piston);
  return t;
}

double TopOfGrains(const dem::Engine& e) {
  double top = 0;
  const auto x = e.positions();
  const auto r = e.radii();
  for (std::size_t i = 0; i < e.size(); ++i) top = std::max(top, x[i].z + r[i]);
  return top;
}

double FreeSurface_m(const dem::Engine& e, double tube_radius, double cell) {
  const int k = static_cast<int>(std::ceil(tube_radius / cell));
  const int side = 2 * k;
  std::vector<double> top(static_cast<std::size_t>(side * side), 0.0);
  const auto x = e.positions();
  const auto r = e.radii();
  for (std::size_t i = 0; i < e.size(); ++i) {
    if (x[i].z <= 0) continue;
    const int cx = std::clamp(static_cast<int>(std::floor(x[i].x / cell)) + k, 0, side - 1);
    const int cy = std::clamp(static_cast<int>(std::floor(x[i].y / cell)) + k, 0, side - 1);
    double& t = top[static_cast<std::size_t>(cy * side + cx)];
    t = std::max(t, x[i].z + r[i]);
  }
  double sum = 0;
  int cells = 0;
  for (int cy = 0; cy < side; ++cy)
    for (int cx = 0; cx < side; ++cx) {
      const double px = (cx - k + 0.5) * cell, py = (cy - k + 0.5) * cell;
      if (px * px + py * py > (tube_radius - 0.5 * cell) * (tube_radius - 0.5 * cell)) continue;
      sum += top[static_cast<std::size_t>(cy * side + cx)];
      ++cells;
    }
  return cells ? sum / cells : 0.0;
}

ColumnPacking MeasureColumnPacking(const dem::Engine& e, double tube_radius, double h, double d) {
  const bool slab = h > 6 * d;
  const double z0 = slab ? 2 * d : 0.0, z1 = slab ? h - 2 * d : h;
  const auto x = e.positions();
  const auto r = e.radii();
  double count = 0, solid = 0;
  for (std::size_t i = 0; i < e.size(); ++i)
    if (x[i].z > z0 && x[i].z < z1) {
      count += 1;
      solid += 4.0 / 3.0 * kPi * r[i] * r[i] * r[i];
    }
  const double volume = kPi * tube_radius * tube_radius * (z1 - z0);
  return volume > 0 ? ColumnPacking{count / volume, solid / volume} : ColumnPacking{};
}

}  // namespace silotwin::twin
