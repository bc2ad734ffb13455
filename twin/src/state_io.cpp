#include "silotwin/twin/state_io.hpp"

#include <fmt/format.h>

#include "silotwin/core/error.hpp"

namespace silotwin::twin {

namespace {

using dem::Vec3;

std::vector<double> Flatten(const std::vector<Vec3>& v) {
  std::vector<double> out;
  out.reserve(3 * v.size());
  for (const Vec3& p : v) out.insert(out.end(), {p.x, p.y, p.z});
  return out;
}

void WriteVec3(const h5::Group& g, const std::string& name, const std::vector<Vec3>& v) {
  g.write_matrix(name, Flatten(v), v.size(), 3);
}

std::vector<Vec3> ReadVec3(const h5::Group& g, const std::string& name) {
  std::size_t rows = 0, cols = 0;
  const std::vector<double> flat = g.read_matrix(name, rows, cols);
  if (rows > 0 && cols != 3)
    throw InputError(fmt::format("{}/{}: expected an N x 3 matrix", g.path(), name));
  std::vector<Vec3> out(rows);
  for (std::size_t i = 0; i < rows; ++i) out[i] = {flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]};
  return out;
}

template <typename T>
void WriteInts(const h5::Group& g, const std::string& name, const std::vector<T>& v) {
  std::vector<std::int64_t> out(v.begin(), v.end());
  g.write(name, out);
}

template <typename T>
std::vector<T> ReadInts(const h5::Group& g, const std::string& name) {
  const std::vector<std::int64_t> in = g.read_int64(name);
  std::vector<T> out;
  out.reserve(in.size());
  for (std::int64_t x : in) out.push_back(static_cast<T>(x));
  return out;
}

// The tallies by name, so that the file says what each number is.
template <typename Visit>
void VisitTallies(dem::Tallies& t, Visit&& visit) {
  visit("dissipated_normal_J", t.dissipated_normal_J);
  visit("dissipated_tangential_J", t.dissipated_tangential_J);
  visit("dissipated_sliding_J", t.dissipated_sliding_J);
  visit("dissipated_rolling_J", t.dissipated_rolling_J);
  visit("wall_dissipated_normal_J", t.wall_dissipated_normal_J);
  visit("wall_dissipated_tangential_J", t.wall_dissipated_tangential_J);
  visit("wall_dissipated_sliding_J", t.wall_dissipated_sliding_J);
  visit("wall_dissipated_rolling_J", t.wall_dissipated_rolling_J);
  visit("work_gravity_J", t.work_gravity_J);
  visit("work_load_J", t.work_load_J);
  visit("work_moving_walls_J", t.work_moving_walls_J);
  visit("elastic_normal_J", t.elastic_normal_J);
  visit("elastic_tangential_J", t.elastic_tangential_J);
}

}  // namespace

void WriteEngineState(const h5::Group& g, const dem::EngineState& s) {
  g.set_attr("time_s", s.time_s);
  WriteInts(g, "counters", std::vector<std::uint64_t>{s.steps, s.next_id, s.rebuilds});
  WriteVec3(g, "x", s.x);
  WriteVec3(g, "v", s.v);
  WriteVec3(g, "w", s.w);
  WriteVec3(g, "f", s.f);
  WriteVec3(g, "torque", s.torque);
  WriteVec3(g, "x_ref", s.x_ref);
  g.write("radius", s.radius);
  g.write("inv_mass", s.inv_mass);
  g.write("inv_inertia", s.inv_inertia);
  WriteInts(g, "id", s.id);
  WriteInts(g, "material", s.material);
  WriteInts(g, "row_start", s.row_start);
  WriteInts(g, "neighbour", s.neighbour);
  WriteVec3(g, "shear", s.shear);
  const h5::Group walls = g.create_group("walls");
  for (std::size_t w = 0; w < s.wall_grain.size(); ++w) {
    const h5::Group wg = walls.create_group(std::to_string(w));
    WriteInts(wg, "grain", s.wall_grain[w]);
    WriteVec3(wg, "shear", s.wall_shear[w]);
  }
  WriteInts(g, "wall_enabled", s.wall_enabled);
  g.write("wall_off_time_s", s.wall_off_time_s);
  WriteVec3(g, "wall_force", s.wall_force);
  std::vector<double> bodies;
  for (const dem::BodyState& b : s.bodies)
    bodies.insert(bodies.end(), {b.z_m, b.velocity_m_s, b.contact_force_N});
  g.write_matrix("bodies", bodies, s.bodies.size(), 3);
  g.write("body_z_at_rebuild", s.body_z_at_rebuild);
  dem::Tallies t = s.tallies;
  const h5::Group tg = g.create_group("tallies");
  VisitTallies(t, [&](const char* name, double& value) { tg.set_attr(name, value); });
  tg.write("stress_sum", std::vector<double>(t.stress_sum.begin(), t.stress_sum.end()));
  g.set_attr("wall_moved_m", s.wall_moved_m);
  g.set_attr("forces_valid", s.forces_valid ? 1.0 : 0.0);
}

dem::EngineState ReadEngineState(const h5::Group& g) {
  auto attr = [&](const h5::Group& from, const char* key) {
    const auto v = from.double_attr(key);
    if (!v) throw InputError(fmt::format("{}: attribute {} is missing", from.path(), key));
    return *v;
  };
  dem::EngineState s;
  s.time_s = attr(g, "time_s");
  const auto counters = ReadInts<std::uint64_t>(g, "counters");
  if (counters.size() != 3)
    throw InputError(fmt::format("{}/counters: expected 3 values", g.path()));
  s.steps = counters[0], s.next_id = counters[1], s.rebuilds = counters[2];
  s.x = ReadVec3(g, "x");
  s.v = ReadVec3(g, "v");
  s.w = ReadVec3(g, "w");
  s.f = ReadVec3(g, "f");
  s.torque = ReadVec3(g, "torque");
  s.x_ref = ReadVec3(g, "x_ref");
  s.radius = g.read_doubles("radius");
  s.inv_mass = g.read_doubles("inv_mass");
  s.inv_inertia = g.read_doubles("inv_inertia");
  s.id = ReadInts<dem::GrainId>(g, "id");
  s.material = ReadInts<std::uint8_t>(g, "material");
  s.row_start = ReadInts<std::uint32_t>(g, "row_start");
  s.neighbour = ReadInts<std::uint32_t>(g, "neighbour");
  s.shear = ReadVec3(g, "shear");
  const h5::Group walls = g.open_group("walls");
  const std::size_t wall_count = walls.children().size();
  for (std::size_t w = 0; w < wall_count; ++w) {
    const h5::Group wg = walls.open_group(std::to_string(w));
    s.wall_grain.push_back(ReadInts<std::uint32_t>(wg, "grain"));
    s.wall_shear.push_back(ReadVec3(wg, "shear"));
  }
  s.wall_enabled = ReadInts<std::uint8_t>(g, "wall_enabled");
  s.wall_off_time_s = g.read_doubles("wall_off_time_s");
  s.wall_force = ReadVec3(g, "wall_force");
  std::size_t rows = 0, cols = 0;
  const std::vector<double> bodies = g.read_matrix("bodies", rows, cols);
  for (std::size_t b = 0; b < rows; ++b)
    s.bodies.push_back({bodies[3 * b], bodies[3 * b + 1], bodies[3 * b + 2]});
  s.body_z_at_rebuild = g.read_doubles("body_z_at_rebuild");
  const h5::Group tg = g.open_group("tallies");
  VisitTallies(s.tallies, [&](const char* name, double& value) { value = attr(tg, name); });
  const std::vector<double> stress = tg.read_doubles("stress_sum");
  if (stress.size() != 9)
    throw InputError(fmt::format("{}/stress_sum: expected 9 values", tg.path()));
  std::copy(stress.begin(), stress.end(), s.tallies.stress_sum.begin());
  s.wall_moved_m = attr(g, "wall_moved_m");
  s.forces_valid = attr(g, "forces_valid") != 0;
  return s;
}

}  // namespace silotwin::twin
