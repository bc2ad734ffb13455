#include "silotwin/twin/state_io.hpp"

#include <array>
#include <tuple>
#include <type_traits>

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

// The exact tally's kept force parts: fn, ft (4 columns) or the rolling torque (3), written as
// doubles (exact for the floats they hold).
std::array<float, 4> Columns(const dem::ContactMemory& m) {
  return {m.fn_damping, m.ft_damping[0], m.ft_damping[1], m.ft_damping[2]};
}
std::array<float, 3> Columns(const dem::RollingMemory& r) { return r; }
void FromColumns(const double* c, dem::ContactMemory& m) {
  m.fn_damping = static_cast<float>(c[0]);
  for (std::size_t k = 0; k < 3; ++k) m.ft_damping[k] = static_cast<float>(c[k + 1]);
}
void FromColumns(const double* c, dem::RollingMemory& r) {
  for (std::size_t k = 0; k < 3; ++k) r[k] = static_cast<float>(c[k]);
}

template <class Row>
void WriteFloatRows(const h5::Group& g, const std::string& name, const std::vector<Row>& rows) {
  constexpr std::size_t kColumns = std::tuple_size_v<decltype(Columns(Row{}))>;
  std::vector<double> flat;
  flat.reserve(kColumns * rows.size());
  for (const Row& r : rows)
    for (float c : Columns(r)) flat.push_back(c);
  g.write_matrix(name, flat, rows.size(), kColumns);
}

template <class Row>
std::vector<Row> ReadFloatRows(const h5::Group& g, const std::string& name) {
  constexpr std::size_t kColumns = std::tuple_size_v<decltype(Columns(Row{}))>;
  std::size_t rows = 0, cols = 0;
  const std::vector<double> flat = g.read_matrix(name, rows, cols);
  if (rows > 0 && cols != kColumns)
    throw InputError(fmt::format("{}/{}: expected an N x {} matrix", g.path(), name, kColumns));
  std::vector<Row> out(rows);
  for (std::size_t i = 0; i < rows; ++i) FromColumns(&flat[kColumns * i], out[i]);
  return out;
}

// Contact histories of a list: springs and, with the exact tally, its kept force parts.
void WriteHistory(const h5::Group& g, const std::vector<Vec3>& shear,
                  const std::vector<dem::ContactMemory>& memory,
                  const std::vector<dem::RollingMemory>& rolling) {
  WriteVec3(g, "shear", shear);
  WriteFloatRows(g, "tally_memory", memory);
  WriteFloatRows(g, "tally_rolling_memory", rolling);
}

void ReadHistory(const h5::Group& g, std::vector<Vec3>& shear,
                 std::vector<dem::ContactMemory>& memory,
                 std::vector<dem::RollingMemory>& rolling) {
  shear = ReadVec3(g, "shear");
  memory = ReadFloatRows<dem::ContactMemory>(g, "tally_memory");
  rolling = ReadFloatRows<dem::RollingMemory>(g, "tally_rolling_memory");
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
  WriteHistory(g, s.shear, s.memory, s.rolling_memory);
  g.set_attr("tally_memory_primed", s.tally_memory ? 1.0 : 0.0);
  g.set_attr("tally_memory_mode", static_cast<double>(s.tally_memory_mode));
  const h5::Group walls = g.create_group("walls");
  for (std::size_t w = 0; w < s.wall_grain.size(); ++w) {
    const h5::Group wg = walls.create_group(std::to_string(w));
    WriteInts(wg, "grain", s.wall_grain[w]);
    WriteHistory(wg, s.wall_shear[w], s.wall_memory[w], s.wall_rolling_memory[w]);
  }
  WriteInts(g, "wall_enabled", s.wall_enabled);
  g.write("wall_off_time_s", s.wall_off_time_s);
  WriteVec3(g, "wall_force", s.wall_force);
  std::vector<double> bodies;
  for (const dem::BodyState& b : s.bodies)
    bodies.insert(bodies.end(), {b.z_m, b.velocity_m_s, b.contact_force_N});
  g.write_matrix("bodies", bodies, s.bodies.size(), 3);
  g.write("body_z_at_rebuild", s.body_z_at_rebuild);
  // Every tally by name (the engine's one list of them), so that the file says what each is.
  const h5::Group tg = g.create_group("tallies");
  dem::VisitTallies(
      [&](const char* name, dem::TallyKind, const auto& value) {
        if constexpr (std::is_same_v<std::decay_t<decltype(value)>, double>)
          tg.set_attr(name, value);
        else
          tg.write(name, std::vector<double>(value.begin(), value.end()));
      },
      s.tallies);
  g.set_attr("pending_work_gravity_J", s.pending_work_gravity_J);
  g.set_attr("pending_work_load_J", s.pending_work_load_J);
  g.set_attr("tallies_current", s.tallies_current ? 1.0 : 0.0);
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
  ReadHistory(g, s.shear, s.memory, s.rolling_memory);
  s.tally_memory = attr(g, "tally_memory_primed") != 0;
  const double mode = attr(g, "tally_memory_mode");
  if (mode != 0 && mode != 1 && mode != 2)
    throw InputError(fmt::format("{}: tally_memory_mode = {}: not a tally mode", g.path(), mode));
  s.tally_memory_mode = static_cast<dem::TallyMode>(static_cast<int>(mode));
  const h5::Group walls = g.open_group("walls");
  const std::size_t wall_count = walls.children().size();
  s.wall_shear.resize(wall_count);
  s.wall_memory.resize(wall_count);
  s.wall_rolling_memory.resize(wall_count);
  for (std::size_t w = 0; w < wall_count; ++w) {
    const h5::Group wg = walls.open_group(std::to_string(w));
    s.wall_grain.push_back(ReadInts<std::uint32_t>(wg, "grain"));
    ReadHistory(wg, s.wall_shear[w], s.wall_memory[w], s.wall_rolling_memory[w]);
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
  dem::VisitTallies(
      [&](const char* name, dem::TallyKind, auto& value) {
        if constexpr (std::is_same_v<std::decay_t<decltype(value)>, double>) {
          value = attr(tg, name);
        } else {
          const std::vector<double> read = tg.read_doubles(name);
          if (read.size() != value.size())
            throw InputError(
                fmt::format("{}/{}: expected {} values", tg.path(), name, value.size()));
          std::copy(read.begin(), read.end(), value.begin());
        }
      },
      s.tallies);
  // States written before the balance could skip steps lack these: it then booked every step.
  s.pending_work_gravity_J = g.double_attr("pending_work_gravity_J").value_or(0.0);
  s.pending_work_load_J = g.double_attr("pending_work_load_J").value_or(0.0);
  s.tallies_current = g.double_attr("tallies_current").value_or(1.0) != 0;
  s.wall_moved_m = attr(g, "wall_moved_m");
  s.forces_valid = attr(g, "forces_valid") != 0;
  return s;
}

}  // namespace silotwin::twin
