// Checkpoints (save_state / restore_state), the memory figure, and queries of the lists.
#include <algorithm>

#include <fmt/format.h>

#include "engine_impl.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::dem {

std::size_t Engine::allocated_bytes() const {
  const Impl& m = *impl_;
  std::size_t b = Bytes(m.x) + Bytes(m.v) + Bytes(m.w) + Bytes(m.f) + Bytes(m.torque) +
                  Bytes(m.x_ref) + Bytes(m.radius) + Bytes(m.inv_mass) + Bytes(m.inv_inertia) +
                  Bytes(m.id) + Bytes(m.material) + Bytes(m.row_start) + Bytes(m.neighbour) +
                  m.history.bytes() + Bytes(m.contact_counts) + Bytes(m.in_stress_region) +
                  Bytes(m.chunk) + Bytes(m.pair);
  for (const auto& wall : m.walls)
    b += Bytes(wall.grain) + wall.history.bytes() + Bytes(wall.constants) + sizeof(WallData);
  for (const auto& s : m.scratch)
    b += Bytes(s.ghost_force) + Bytes(s.ghost_torque) + Bytes(s.wall_force) + Bytes(s.batch) +
         sizeof(ThreadScratch);
  return b + sizeof(Impl);
}

std::vector<std::pair<GrainId, GrainId>> Engine::listed_pair_ids() const {
  const Impl& m = *impl_;
  std::vector<std::pair<GrainId, GrainId>> out;
  for (std::size_t i = 0; i + 1 < m.row_start.size() && i < m.x.size(); ++i)
    for (std::uint32_t k = m.row_start[i]; k < m.row_start[i + 1]; ++k)
      out.emplace_back(m.id[i], m.id[m.neighbour[k]]);
  return out;
}

Vec3 Engine::pair_shear(GrainId a, GrainId b) const {
  const Impl& m = *impl_;
  for (std::size_t i = 0; i + 1 < m.row_start.size() && i < m.x.size(); ++i)
    for (std::uint32_t k = m.row_start[i]; k < m.row_start[i + 1]; ++k) {
      const GrainId p = m.id[i], q = m.id[m.neighbour[k]];
      if (p == a && q == b) return m.history.spring.get(k);
      if (p == b && q == a) return -m.history.spring.get(k);
    }
  return {};
}

std::size_t Engine::contact_count() const {
  const Impl& m = *impl_;
  std::size_t c = 0;
  for (std::size_t i = 0; i + 1 < m.row_start.size() && i < m.x.size(); ++i)
    for (std::uint32_t k = m.row_start[i]; k < m.row_start[i + 1]; ++k) {
      const std::uint32_t j = m.neighbour[k];
      const double rs = m.radius[i] + m.radius[j];
      if (Norm2(m.x[i] - m.x[j]) < rs * rs) ++c;
    }
  return c;
}

EngineState Engine::save_state() const {
  const Impl& m = *impl_;
  EngineState s;
  s.time_s = m.time, s.steps = m.steps, s.next_id = m.next_id, s.rebuilds = m.rebuilds;
  s.x = m.x, s.v = m.v, s.w = m.w, s.f = m.f, s.torque = m.torque, s.x_ref = m.x_ref;
  s.radius = m.radius, s.inv_mass = m.inv_mass, s.inv_inertia = m.inv_inertia;
  s.id = m.id, s.material = m.material;
  const bool has_list = !m.list_dirty && m.listed_grains == m.x.size();
  // The exact tally's memories, when they hold the last step's forces (else the resumed run
  // records them afresh, as this one would).
  const bool memories =
      has_list && m.exact() && m.memory_primed && m.primed_mode == TallyMode::kExact;
  if (has_list) {
    s.row_start = m.row_start, s.neighbour = m.neighbour, s.shear = m.history.spring.values();
    if (memories) s.memory = m.history.memory, s.rolling_memory = m.history.rolling_memory;
  }
  s.tally_memory = memories;
  s.tally_memory_mode = TallyMode::kExact;
  for (const auto& wall : m.walls) {
    s.wall_grain.push_back(wall.grain);
    s.wall_shear.push_back(wall.history.spring.values());
    s.wall_memory.push_back(memories ? wall.history.memory : std::vector<ContactMemory>{});
    s.wall_rolling_memory.push_back(memories ? wall.history.rolling_memory
                                             : std::vector<RollingMemory>{});
    s.wall_enabled.push_back(wall.enabled ? 1 : 0);
    s.wall_off_time_s.push_back(wall.off_time_s);
    s.wall_force.push_back(wall.force);
  }
  for (const auto& b : m.bodies) {
    s.bodies.push_back(b.state);
    s.body_z_at_rebuild.push_back(b.z_at_rebuild);
  }
  s.tallies = m.tallies;
  s.pending_work_gravity_J = m.pending_work_gravity, s.pending_work_load_J = m.pending_work_load;
  s.tallies_current = m.tallies_current;
  s.wall_moved_m = m.wall_moved;
  s.forces_valid = m.forces_valid && has_list;
  // kBalance: its record (kinetic and elastic energy in the tallies) holds while the forces do.
  if (m.balance() && m.memory_primed && m.primed_mode == TallyMode::kBalance && s.forces_valid)
    s.tally_memory = true, s.tally_memory_mode = TallyMode::kBalance;
  return s;
}

namespace {

// The shape rules a state must meet to be restored on an engine with `walls` walls, `bodies`
// bodies and `materials` materials.
void CheckState(const EngineState& s, std::size_t walls, std::size_t bodies,
                std::size_t materials) {
  const std::size_t n = s.x.size();
  for (std::size_t len :
       {s.v.size(), s.w.size(), s.f.size(), s.torque.size(), s.x_ref.size(), s.radius.size(),
        s.inv_mass.size(), s.inv_inertia.size(), s.id.size(), s.material.size()})
    if (len != n) throw InputError("DEM restore_state: grain arrays differ in length");
  if (s.wall_grain.size() != walls || s.bodies.size() != bodies)
    throw InputError(fmt::format(
        "DEM restore_state: the state has {} walls and {} bodies, the engine {} and {} (restore on "
        "an engine set up like the one saved)",
        s.wall_grain.size(), s.bodies.size(), walls, bodies));
  for (auto mat : s.material)
    if (mat >= materials) throw InputError("DEM restore_state: unknown material index");
  if (!s.row_start.empty() &&
      (s.row_start.size() != n + 1 || s.neighbour.size() != s.shear.size() ||
       s.row_start.back() != s.neighbour.size()))
    throw InputError("DEM restore_state: inconsistent neighbour list");
  // Memories: none, or one per list entry (per wall: none at all, or a list per wall).
  auto parallel = [](std::size_t memory, std::size_t list) {
    return memory == 0 || memory == list;
  };
  bool memories_fit = parallel(s.memory.size(), s.neighbour.size()) &&
                      parallel(s.rolling_memory.size(), s.neighbour.size()) &&
                      parallel(s.wall_memory.size(), walls) &&
                      parallel(s.wall_rolling_memory.size(), walls) && s.wall_shear.size() == walls;
  for (std::size_t w = 0; memories_fit && w < walls; ++w)
    memories_fit =
        s.wall_shear[w].size() == s.wall_grain[w].size() &&
        (s.wall_memory.empty() || parallel(s.wall_memory[w].size(), s.wall_grain[w].size())) &&
        (s.wall_rolling_memory.empty() ||
         parallel(s.wall_rolling_memory[w].size(), s.wall_grain[w].size()));
  if (!memories_fit)
    throw InputError("DEM restore_state: contact histories do not match their lists");
}

}  // namespace

void Engine::restore_state(const EngineState& s) {
  Impl& m = *impl_;
  CheckState(s, m.walls.size(), m.bodies.size(), m.materials.size());
  const std::size_t n = s.x.size();
  const bool has_list = !s.row_start.empty();
  m.time = s.time_s, m.steps = s.steps, m.next_id = s.next_id, m.rebuilds = s.rebuilds;
  m.x = s.x, m.v = s.v, m.w = s.w, m.f = s.f, m.torque = s.torque, m.x_ref = s.x_ref;
  m.radius = s.radius, m.inv_mass = s.inv_mass, m.inv_inertia = s.inv_inertia;
  m.id = s.id, m.material = s.material;
  if (m.constants_dirty) m.refresh_constants();  // sets the springs' precision
  for (std::size_t wi = 0; wi < m.walls.size(); ++wi) {
    WallData& wall = m.walls[wi];
    wall.grain = s.wall_grain[wi];
    wall.history.spring.assign(s.wall_shear[wi]);
    wall.history.memory = s.wall_memory.empty() ? std::vector<ContactMemory>{} : s.wall_memory[wi];
    wall.history.rolling_memory =
        s.wall_rolling_memory.empty() ? std::vector<RollingMemory>{} : s.wall_rolling_memory[wi];
    wall.enabled = s.wall_enabled[wi] != 0;
    wall.off_time_s = s.wall_off_time_s[wi];
    wall.force = s.wall_force[wi];
  }
  for (std::size_t b = 0; b < m.bodies.size(); ++b) m.bodies[b].state = s.bodies[b];
  m.tallies = s.tallies;
  m.pending_work_gravity = s.pending_work_gravity_J, m.pending_work_load = s.pending_work_load_J;
  m.tallies_current = s.tallies_current;
  m.max_radius = 0;
  for (double r : m.radius) m.max_radius = std::max(m.max_radius, r);
  if (has_list) {
    m.row_start = s.row_start, m.neighbour = s.neighbour;
    m.history.spring.assign(s.shear);
    m.history.memory = s.memory;
    m.history.rolling_memory = s.rolling_memory;
    m.listed_grains = n;
    m.partition_threads();
    for (std::size_t b = 0; b < m.bodies.size(); ++b)
      m.bodies[b].z_at_rebuild = s.body_z_at_rebuild[b];
    m.wall_moved = s.wall_moved_m;
    m.list_dirty = false;
    m.forces_valid = s.forces_valid;
  } else {
    m.listed_grains = 0;
    m.row_start.assign(1, 0);
    m.neighbour.clear();
    m.history.release();
    m.list_dirty = true;
    m.forces_valid = false;
  }
  // The exact tally resumes exactly when the state holds the memories of the last step (also when
  // the tallies are enabled after the restore); else (saved without the exact tally, or without a
  // list) the first step only records them.
  m.memory_primed = has_list && s.tally_memory;
  m.primed_mode = s.tally_memory_mode;
  m.counts_valid = false;
  m.step_checked = false;
}

}  // namespace silotwin::dem
