// The engine's public API: set-up, stepping and accessors (the parts: see engine_impl.hpp).
#include "silotwin/dem/engine.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#ifdef __GLIBC__
#include <malloc.h>
#endif

#include <fmt/format.h>

#include "engine_impl.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::dem {

double Tallies::total_dissipated_J() const {
  double sum = 0;
  VisitTallies(
      [&](const char*, TallyKind kind, const auto& value) {
        if constexpr (std::is_same_v<std::decay_t<decltype(value)>, double>)
          if (kind == TallyKind::kDissipated) sum += value;
      },
      *this);
  return sum;
}

// ------------------------------------------------------------------------------------------------
// Engine

namespace {
// Large arrays (from 128 KiB: the grain arrays and the list of any real scene) straight from the
// system and back. glibc otherwise raises its mmap threshold to the size of the largest array
// freed, after which such arrays come from the heap, whose freed pages stay resident until
// trimmed; a list rebuild frees the old list and grain arrays while it makes the new ones, so the
// process's peak then reached 1.6x the engine's arrays instead of 1.4x (bench/README.md).
// Process-wide and set once: the value is glibc's own default, only its drift is stopped.
void FixMmapThreshold() {
#ifdef __GLIBC__
  static const bool fixed = mallopt(M_MMAP_THRESHOLD, 128 * 1024) == 1;
  (void)fixed;
#endif
}
}  // namespace

Engine::Engine(const Settings& settings) : impl_(std::make_unique<Impl>()) {
  FixMmapThreshold();
  impl_->settings = settings;
  impl_->scratch.resize(1);
}
Engine::~Engine() = default;
Engine::Engine(Engine&&) noexcept = default;
Engine& Engine::operator=(Engine&&) noexcept = default;

int Engine::add_material(const Material& m) {
  ValidateMaterial(m, "DEM material");
  if (impl_->materials.size() >= 255) throw InputError("DEM: at most 255 materials");
  // Keep the per-pair overrides at their (a, b) place when the table grows.
  const std::size_t old = impl_->materials.size();
  std::vector<std::array<double, 4>> grown((old + 1) * (old + 1), {0, 0, 0, 0});
  for (std::size_t a = 0; a < old; ++a)
    for (std::size_t b = 0; b < old; ++b)
      grown[a * (old + 1) + b] = impl_->pair_override[a * old + b];
  impl_->pair_override.swap(grown);
  impl_->materials.push_back(m);
  impl_->constants_dirty = true;
  return static_cast<int>(old);
}

void Engine::set_pair(int a, int b, double restitution, double friction, double rolling_friction) {
  const auto nm = impl_->materials.size();
  if (a < 0 || b < 0 || static_cast<std::size_t>(a) >= nm || static_cast<std::size_t>(b) >= nm)
    throw InputError(fmt::format("DEM set_pair: material {} or {} does not exist", a, b));
  Material check = impl_->materials[static_cast<std::size_t>(a)];
  check.restitution = restitution, check.friction = friction,
  check.rolling_friction = rolling_friction;
  ValidateMaterial(check, "DEM material pair");
  const std::array<double, 4> o{restitution, friction, rolling_friction, 1.0};
  impl_->pair_override[static_cast<std::size_t>(a) * nm + static_cast<std::size_t>(b)] = o;
  impl_->pair_override[static_cast<std::size_t>(b) * nm + static_cast<std::size_t>(a)] = o;
  impl_->constants_dirty = true;
}

int Engine::add_body(const BodySpec& spec) {
  if (!(spec.mass_kg > 0) || !std::isfinite(spec.mass_kg))
    throw InputError(fmt::format("DEM body: mass_kg = {}: must be > 0", spec.mass_kg));
  if (!std::isfinite(spec.z_m) || !std::isfinite(spec.velocity_m_s) || !std::isfinite(spec.load_N))
    throw InputError("DEM body: z_m, velocity_m_s and load_N must be finite");
  BodyData b;
  b.spec = spec;
  b.state.z_m = spec.z_m;
  b.state.velocity_m_s = spec.velocity_m_s;
  b.z_at_rebuild = spec.z_m;
  impl_->bodies.push_back(b);
  return static_cast<int>(impl_->bodies.size() - 1);
}

void Engine::set_body_load(int body, double load_N) {
  if (body < 0 || static_cast<std::size_t>(body) >= impl_->bodies.size())
    throw InputError(fmt::format("DEM: body {} does not exist", body));
  impl_->bodies[static_cast<std::size_t>(body)].spec.load_N = load_N;
}

int Engine::add_wall(const WallGeometry& geometry, int material, int body) {
  if (material < 0 || static_cast<std::size_t>(material) >= impl_->materials.size())
    throw InputError(fmt::format("DEM wall: material {} does not exist", material));
  if (body >= static_cast<int>(impl_->bodies.size()))
    throw InputError(fmt::format("DEM wall: body {} does not exist", body));
  if (const auto* p = std::get_if<PlaneWall>(&geometry)) {
    if (std::abs(Norm(p->normal) - 1.0) > 1e-9)
      throw InputError("DEM plane wall: the normal must be a unit vector");
  }
  if (const auto* c = std::get_if<CylinderWall>(&geometry); c && !(c->radius > 0))
    throw InputError("DEM cylinder wall: radius must be > 0");
  if (const auto* h = std::get_if<PlateWithHoleWall>(&geometry); h && !(h->hole_radius >= 0))
    throw InputError("DEM plate wall: hole_radius must be >= 0");
  if (const auto* d = std::get_if<DiskWall>(&geometry); d && !(d->radius > 0))
    throw InputError("DEM disk wall: radius must be > 0");
  WallData wall;
  wall.geometry = geometry;
  wall.material = material;
  wall.body = body;
  impl_->walls.push_back(std::move(wall));
  for (auto& s : impl_->scratch) s.wall_force.assign(impl_->walls.size(), {});
  impl_->constants_dirty = true;
  impl_->list_dirty = true;
  impl_->forces_valid = false;
  impl_->step_checked = false;
  return static_cast<int>(impl_->walls.size() - 1);
}

void Engine::set_wall_enabled(int wall, bool enabled) {
  if (wall < 0 || static_cast<std::size_t>(wall) >= impl_->walls.size())
    throw InputError(fmt::format("DEM: wall {} does not exist", wall));
  WallData& w = impl_->walls[static_cast<std::size_t>(wall)];
  if (w.enabled == enabled) return;
  w.enabled = enabled;
  if (!enabled) {
    w.grain.clear();
    w.history.release();
    w.force = {};
  } else {
    impl_->list_dirty = true;
  }
  impl_->forces_valid = false;
}

void Engine::schedule_wall_off(int wall, double time_s) {
  if (wall < 0 || static_cast<std::size_t>(wall) >= impl_->walls.size())
    throw InputError(fmt::format("DEM: wall {} does not exist", wall));
  impl_->walls[static_cast<std::size_t>(wall)].off_time_s = time_s;
}

bool Engine::wall_enabled(int wall) const {
  return impl_->walls.at(static_cast<std::size_t>(wall)).enabled;
}

GrainId Engine::add_grain(const GrainSpec& s) {
  Impl& m = *impl_;
  auto bad = [&](const char* rule) {
    throw InputError(fmt::format("DEM grain at ({}, {}, {}): {}", s.position.x, s.position.y,
                                 s.position.z, rule));
  };
  if (!(s.radius_m > 0) || !std::isfinite(s.radius_m)) bad("radius_m must be > 0");
  const double mass = s.mass_kg > 0 ? s.mass_kg
                                    : s.density_kg_m3 * 4.0 / 3.0 * std::numbers::pi * s.radius_m *
                                          s.radius_m * s.radius_m;
  if (!(mass > 0) || !std::isfinite(mass)) bad("mass_kg or density_kg_m3 must be > 0");
  if (s.material < 0 || static_cast<std::size_t>(s.material) >= m.materials.size())
    bad("material does not exist (add_material first)");
  for (double c : {s.position.x, s.position.y, s.position.z, s.velocity.x, s.velocity.y,
                   s.velocity.z, s.angular_velocity.x, s.angular_velocity.y, s.angular_velocity.z})
    if (!std::isfinite(c)) bad("position and velocities must be finite");
  if (m.x.size() >= kNoIndex - 1) bad("too many grains");
  m.x.push_back(s.position);
  m.v.push_back(s.velocity);
  m.w.push_back(s.angular_velocity);
  m.f.push_back({});
  m.torque.push_back({});
  m.x_ref.push_back(s.position);
  m.radius.push_back(s.radius_m);
  m.inv_mass.push_back(1.0 / mass);
  m.inv_inertia.push_back(1.0 / (0.4 * mass * s.radius_m * s.radius_m));
  m.id.push_back(m.next_id);
  m.material.push_back(static_cast<std::uint8_t>(s.material));
  m.list_dirty = true;
  m.forces_valid = false;
  m.step_checked = false;
  return m.next_id++;
}

void Engine::set_dt(double dt_s) {
  impl_->settings.dt_s = dt_s;
  impl_->step_checked = false;
}
void Engine::set_threads(int threads) {
  impl_->settings.threads = std::max(0, threads);
  impl_->list_dirty = true;  // re-partition the chunks
}
void Engine::set_gravity(const Vec3& g) { impl_->settings.gravity = g; }
void Engine::enable_tallies(bool on, TallyMode mode) {
  Impl& m = *impl_;
  const bool was_exact = m.exact();
  m.tallies_on = on;
  m.tally_mode = mode;
  m.constants_dirty = true;
  // The tally's record of the last step carries on when it is for this mode (also one restored
  // with a state: restore_state, then enable_tallies); otherwise the tally starts afresh, its
  // first step only recording.
  const bool kept = on && m.memory_primed && m.primed_mode == mode &&
                    (mode != TallyMode::kExact || m.history.memory.size() == m.neighbour.size());
  if (!kept) {
    m.memory_primed = false;
    // kBalance's work not yet booked is work done all the same; the balance starts afresh.
    m.book_pending_work();
  }
  if (was_exact && !m.exact()) {
    m.history.release_memory();
    for (auto& wall : m.walls) wall.history.release_memory();
  }
}
void Engine::reset_tallies() {
  // The state parts (elastic energies, stress sum) describe the last step and stay.
  VisitTallies(
      [](const char*, TallyKind kind, auto& value) {
        if (kind != TallyKind::kState) value = {};
      },
      impl_->tallies);
}
void Engine::set_stress_region(const StressRegion& region) { impl_->region = region; }
void Engine::set_balance_interval(std::uint64_t steps) {
  impl_->balance_interval = std::max<std::uint64_t>(1, steps);
}
void Engine::request_balance() { impl_->balance_requested = true; }
bool Engine::tallies_current() const { return impl_->tallies_current; }

std::size_t Engine::remove_grains_if(const std::function<bool(const GrainView&)>& remove,
                                     const RemovalHook& on_removed) {
  Impl& m = *impl_;
  std::vector<std::size_t> indices;
  for (std::size_t i = 0; i < m.x.size(); ++i)
    if (remove(GrainView{i, m.id[i], m.x[i], m.v[i], m.radius[i]})) indices.push_back(i);
  return remove_grains(indices, on_removed);
}

std::size_t Engine::remove_grains(std::span<const std::size_t> indices,
                                  const RemovalHook& on_removed) {
  Impl& m = *impl_;
  if (indices.empty()) return 0;
  std::vector<std::uint8_t> keep(m.x.size(), 1);
  std::size_t removed = 0;
  for (std::size_t i : indices) {
    if (i >= m.x.size())
      throw InputError(fmt::format("DEM remove_grains: index {} out of range", i));
    if (!keep[i]) continue;
    keep[i] = 0;
    ++removed;
    if (on_removed)
      on_removed(RemovedGrain{m.id[i], m.x[i], m.v[i], m.radius[i], 1.0 / m.inv_mass[i], m.time});
  }
  // Make sure the list exists for the grains present (history transfer needs it), then compact.
  if (m.constants_dirty) m.refresh_constants();
  if (m.balance() && m.memory_primed) m.unbook_removed(keep);
  // The forces move with the grains, so the next step's first kick uses the forces its
  // predecessor's second kick used (velocity Verlet stays consistent, and so does the exact
  // tally); contacts of a removed grain act on their partners for that half kick.
  m.rebuild(&keep);
  return removed;
}

void Engine::step() {
  Impl& m = *impl_;
  if (!(m.settings.dt_s > 0) || !std::isfinite(m.settings.dt_s))
    throw InputError(fmt::format("DEM: time step dt_s = {}: must be > 0", m.settings.dt_s));
  if (!(m.settings.skin_m > 0))
    throw InputError(fmt::format("DEM: skin_m = {}: must be > 0", m.settings.skin_m));
  if (m.materials.empty()) throw InputError("DEM: no material (add_material first)");
  if (m.constants_dirty) m.refresh_constants();
  if (!m.step_checked) {
    const StepCheck c = m.check_step();
    if (!c.accepted && !m.settings.force_step) throw InputError("DEM: " + c.message);
    m.step_checked = true;
  }
  if (m.scratch.size() != static_cast<std::size_t>(m.threads())) m.rebuild(nullptr);
  if (!m.forces_valid) {
    if (m.list_dirty) m.rebuild(nullptr);
    m.ensure_memory();
    if (m.tallies_on) m.in_stress_region.resize(m.x.size()), m.mark_stress_region(0, m.x.size());
    (m.*m.force_fn)(0.0, false);  // forces of the current state; springs not advanced
    m.check_watchdogs_after_forces();
    if (m.balance()) m.book_balance(0, 0, false);
    m.forces_valid = true;
  }
  // kBalance: the work put in and the energy at the last evaluation (the force pass replaces the
  // latter); between evaluations the plain law runs and the work waits in pending_work_*.
  m.evaluating = m.evaluation_due();
  m.balance_requested = false;
  const double work_before = m.tallies.work_gravity_J + m.tallies.work_load_J;
  const double energy_before =
      m.tallies.verlet_kinetic_J + m.tallies.elastic_normal_J + m.tallies.elastic_tangential_J;
  m.integrate_first();
  m.time += m.settings.dt_s;
  ++m.steps;
  for (std::size_t wi = 0; wi < m.walls.size(); ++wi)
    if (m.walls[wi].enabled && m.time >= m.walls[wi].off_time_s)
      set_wall_enabled(static_cast<int>(wi), false);
  if (m.list_dirty) m.rebuild(nullptr);
  m.ensure_memory();
  (m.*(m.evaluating ? m.force_fn : m.force_fn_untallied))(m.settings.dt_s, true);
  m.finish_bodies();
  m.check_watchdogs_after_forces();
  if (m.balance() && m.evaluating) m.book_balance(work_before, energy_before, true);
  m.tallies_current = m.evaluating;
  m.forces_valid = true;
  if (m.settings.watchdog_every > 0 &&
      m.steps % static_cast<std::uint64_t>(m.settings.watchdog_every) == 0)
    m.check_speed_and_energy();
}

void Engine::run(std::uint64_t steps) {
  for (std::uint64_t k = 0; k < steps; ++k) step();
}

StepCheck Engine::check_step() const {
  if (impl_->constants_dirty) const_cast<Impl&>(*impl_).refresh_constants();
  return impl_->check_step();
}

double Engine::time_s() const { return impl_->time; }
std::uint64_t Engine::step_count() const { return impl_->steps; }
double Engine::dt_s() const { return impl_->settings.dt_s; }
const Settings& Engine::settings() const { return impl_->settings; }
std::size_t Engine::size() const { return impl_->x.size(); }
std::span<const Vec3> Engine::positions() const { return impl_->x; }
std::span<const Vec3> Engine::velocities() const { return impl_->v; }
std::span<const Vec3> Engine::angular_velocities() const { return impl_->w; }
std::span<const Vec3> Engine::forces() const { return impl_->f; }
std::span<const double> Engine::radii() const { return impl_->radius; }
std::span<const GrainId> Engine::ids() const { return impl_->id; }
double Engine::mass(std::size_t index) const { return 1.0 / impl_->inv_mass.at(index); }

void Engine::set_velocity(std::size_t index, const Vec3& v, const Vec3& angular_velocity) {
  impl_->v.at(index) = v;
  impl_->w.at(index) = angular_velocity;
  impl_->forces_valid = false;
}

BodyState Engine::body(int body) const {
  return impl_->bodies.at(static_cast<std::size_t>(body)).state;
}
Vec3 Engine::wall_force(int wall) const {
  return impl_->walls.at(static_cast<std::size_t>(wall)).force;
}
std::size_t Engine::wall_count() const { return impl_->walls.size(); }
const Tallies& Engine::tallies() const { return impl_->tallies; }
std::span<const std::uint16_t> Engine::contact_counts() const {
  const Impl& m = *impl_;
  if (!m.tallies_on) return {};
  if (!m.counts_valid) m.compute_contact_counts();
  return m.contact_counts;
}

double Engine::translational_kinetic_energy_J() const {
  const Impl& m = *impl_;
  double e = 0;
  for (std::size_t i = 0; i < m.x.size(); ++i) e += 0.5 * Norm2(m.v[i]) / m.inv_mass[i];
  for (const auto& b : m.bodies)
    e += 0.5 * b.spec.mass_kg * b.state.velocity_m_s * b.state.velocity_m_s;
  return e;
}
double Engine::rotational_kinetic_energy_J() const {
  const Impl& m = *impl_;
  double e = 0;
  for (std::size_t i = 0; i < m.x.size(); ++i) e += 0.5 * Norm2(m.w[i]) / m.inv_inertia[i];
  return e;
}
double Engine::kinetic_energy_J() const {
  return translational_kinetic_energy_J() + rotational_kinetic_energy_J();
}
double Engine::verlet_kinetic_energy_J() const {
  const Impl& m = *impl_;
  double e = m.verlet_kinetic_of_bodies();
  for (std::size_t i = 0; i < m.x.size(); ++i) e += m.verlet_kinetic(i);
  return e;
}

double Engine::gravitational_potential_J() const {
  const Impl& m = *impl_;
  double e = 0;
  for (std::size_t i = 0; i < m.x.size(); ++i) e -= Dot(m.settings.gravity, m.x[i]) / m.inv_mass[i];
  for (const auto& b : m.bodies) e -= m.settings.gravity.z * b.state.z_m * b.spec.mass_kg;
  return e;
}
std::size_t Engine::listed_pairs() const { return impl_->neighbour.size(); }
std::uint64_t Engine::list_rebuilds() const { return impl_->rebuilds; }

double Engine::skin_used() const {
  const Impl& m = *impl_;
  if (m.list_dirty) return 1.0;
  double max_d2 = 0;
  for (std::size_t i = 0; i < m.x.size(); ++i)
    max_d2 = std::max(max_d2, Norm2(m.x[i] - m.x_ref[i]));
  const double max_d = std::sqrt(max_d2);
  return std::max(2 * max_d, max_d + m.wall_moved) / m.settings.skin_m;
}

}  // namespace silotwin::dem
