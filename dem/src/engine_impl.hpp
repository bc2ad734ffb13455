// The engine's state and the declarations of its parts (private). The parts live in their own
// files:
//   engine.cpp          the public API: set-up, stepping, accessors
//   forces.cpp          pair and wall contacts through the one contact law, per-thread sums
//   neighbour_list.cpp  cell grid, spatial sort, half Verlet list, wall lists, history transfer,
//                       thread chunks
//   integrator.cpp      velocity Verlet, bodies, watchdogs, step check
//   engine_state.cpp    save/restore, memory accounting, list queries
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <type_traits>
#include <vector>

#include "silotwin/dem/engine.hpp"
#include "thread_team.hpp"

namespace silotwin::dem {

constexpr std::uint32_t kNoIndex = 0xffffffffu;

template <class T>
std::size_t Bytes(const std::vector<T>& v) {
  return v.capacity() * sizeof(T);
}

// A spring in single precision (SpringPrecision::kFloat).
struct Vec3f {
  float x = 0, y = 0, z = 0;
};

// The tangential springs of a contact list, in the precision the settings chose. The kernels
// read and write them through data<Real>(); everything else goes through Vec3.
class SpringStore {
 public:
  bool single() const { return single_; }
  void set_precision(SpringPrecision p);  // keeps the values (rounded when going to float)
  std::size_t size() const { return single_ ? f_.size() : d_.size(); }
  Vec3 get(std::size_t k) const {
    if (!single_) return d_[k];
    return {f_[k].x, f_[k].y, f_[k].z};
  }
  void push_back(const Vec3& s) {
    if (single_)
      f_.push_back(Round(s));
    else
      d_.push_back(s);
  }
  void clear() { f_.clear(), d_.clear(); }
  void reserve(std::size_t n) { single_ ? f_.reserve(n) : d_.reserve(n); }
  void shrink_to_fit() { f_.shrink_to_fit(), d_.shrink_to_fit(); }
  void release() { std::vector<Vec3f>().swap(f_), std::vector<Vec3>().swap(d_); }
  void swap(SpringStore& o) { f_.swap(o.f_), d_.swap(o.d_), std::swap(single_, o.single_); }
  std::size_t bytes() const { return Bytes(f_) + Bytes(d_); }
  std::vector<Vec3> values() const;
  void assign(const std::vector<Vec3>& values);
  template <class Real>
  auto* data() {
    if constexpr (std::is_same_v<Real, float>)
      return f_.data();
    else
      return d_.data();
  }

 private:
  static Vec3f Round(const Vec3& s) {
    return {static_cast<float>(s.x), static_cast<float>(s.y), static_cast<float>(s.z)};
  }
  bool single_ = true;
  std::vector<Vec3f> f_;
  std::vector<Vec3> d_;
};

// A contact list's history: springs, and with the exact tally the kept force parts.
struct History {
  SpringStore spring;
  std::vector<ContactMemory> memory;          // exact tally only
  std::vector<RollingMemory> rolling_memory;  // exact tally with rolling resistance only
  std::size_t bytes() const { return spring.bytes() + Bytes(memory) + Bytes(rolling_memory); }
  void release_memory() {
    std::vector<ContactMemory>().swap(memory);
    std::vector<RollingMemory>().swap(rolling_memory);
  }
  void release() {
    spring.release();
    release_memory();
  }
  // For a list rebuilt from `old`: the same spring precision, room for n entries.
  void reserve_like(const History& old, std::size_t n, bool memories, bool rolling);
  // Appends entry `from` of `old` (kNoIndex: a new contact, no history); with the top bit set it
  // is seen from the other grain (the pair's order flipped). The exact tally's memories come
  // along when `memories` (and the rolling torques when `rolling`).
  void append(const History& old, std::uint32_t from, bool memories, bool rolling);
};

struct WallData {
  WallGeometry geometry;
  int material = 0;
  int body = -1;
  bool enabled = true;
  double off_time_s = std::numeric_limits<double>::infinity();
  std::vector<std::uint32_t> grain;  // grains within skin of the wall (its Verlet list), by index
  History history;                   // parallel to grain
  std::vector<ContactConstants> constants;  // per grain material
  std::vector<std::uint32_t> thread_begin;  // per thread, its first entry
  Vec3 force;
};

struct BodyData {
  BodySpec spec;
  BodyState state;
  double z_at_rebuild = 0;
};

// A batch of contacts in structure-of-arrays form for the SIMD law (forces.cpp); only the arrays
// a variant uses are touched.
constexpr std::uint32_t kLanes = 64;

struct alignas(64) ContactBatch {
  std::uint32_t k[kLanes], i[kLanes], j[kLanes];  // list slot, grain, partner (pairs)
  double dx[kLanes], dy[kLanes], dz[kLanes];      // pairs: x_i - x_j; walls: the unit normal
  double delta[kLanes];                           // walls: overlap
  double ri[kLanes], rj[kLanes], im[kLanes];      // im: 1/m_i + 1/m_j (walls: 1/m_i)
  double vx[kLanes], vy[kLanes], vz[kLanes];      // v_i - v_partner
  double wx[kLanes], wy[kLanes], wz[kLanes];      // r_i w_i + r_j w_j
  double qx[kLanes], qy[kLanes], qz[kLanes];      // w_i - w_j (rolling)
  double sx[kLanes], sy[kLanes], sz[kLanes];      // spring: in, the last step's; out, the new one
  double kn[kLanes], kt[kLanes], gn[kLanes], gt[kLanes], mu[kLanes], mur[kLanes];  // mixed
  double in_i[kLanes], in_j[kLanes];  // tallies: 1 if the grain is in the stress region
  double ox[kLanes], oy[kLanes], oz[kLanes], odelta[kLanes];  // walls, exact: one step back
  double mfn[kLanes], mfx[kLanes], mfy[kLanes], mfz[kLanes];  // exact: kept damping parts
  double mrx[kLanes], mry[kLanes], mrz[kLanes];               // exact: kept rolling torque
  double fx[kLanes], fy[kLanes], fz[kLanes];                  // force on i
  double lx[kLanes], ly[kLanes], lz[kLanes];                  // n x F_t
  double rx[kLanes], ry[kLanes], rz[kLanes];                  // rolling torque m
  // Accumulators per lane slot over a pass (forces.cpp: RunBatch, Collect): the largest overlap
  // beyond the watchdog's limit, and the tallies (dissipation by mechanism, elastic energies,
  // stress sum).
  static constexpr std::size_t kSums = 16;
  double acc_excess[kLanes];
  double acc[kSums][kLanes];
};

struct alignas(64) ThreadScratch {
  std::vector<Vec3> ghost_force, ghost_torque;  // forces on grains beyond this thread's chunk
  double overlap_excess = 0;                    // max over contacts of delta - fraction * r_min
  double work = 0;                              // integrator partial sum (work of gravity)
  double kinetic = 0;  // kBalance: the chunk's velocity-Verlet kinetic energy after the kick
  double max_disp2 = 0;
  std::uint32_t first_bad = kNoIndex;
  Tallies tally;  // this step's sums of the thread's contacts
  std::vector<Vec3> wall_force;
  std::vector<ContactBatch> batch;  // one, allocated on first use
};

struct Engine::Impl {
  Settings settings;
  std::vector<Material> materials;
  std::vector<ContactConstants> pair;                // materials^2
  std::vector<std::array<double, 4>> pair_override;  // e, mu, mu_r, set? per pair
  std::vector<WallData> walls;
  std::vector<BodyData> bodies;

  // grains (structure of arrays)
  std::vector<Vec3> x, v, w, f, torque, x_ref;
  std::vector<double> radius, inv_mass, inv_inertia;
  std::vector<GrainId> id;
  std::vector<std::uint8_t> material;
  GrainId next_id = 0;

  // half Verlet list, rows by grain index, partners j > i
  std::vector<std::uint32_t> row_start{0}, neighbour;
  History history;                // parallel to neighbour
  std::size_t listed_grains = 0;  // grains the list was built for

  // threads
  std::vector<std::uint32_t> chunk{0, 0};
  std::vector<ThreadScratch> scratch;
  std::unique_ptr<ThreadTeam> team_;

  double time = 0;
  std::uint64_t steps = 0, rebuilds = 0;
  double wall_moved = 0;
  bool forces_valid = false;
  bool list_dirty = true;
  bool constants_dirty = true;
  bool step_checked = false;
  bool tallies_on = false;
  TallyMode tally_mode = TallyMode::kPower;
  // The tally's record of the last step is valid for primed_mode (kExact: the contact memories
  // hold the last evaluation's force parts; kBalance: the kinetic and elastic energies in
  // `tallies` are those of the state now); else the next evaluation only records it.
  bool memory_primed = false;
  TallyMode primed_mode = TallyMode::kExact;
  StressRegion region;
  std::vector<std::uint8_t> in_stress_region;  // tallies on: per grain, at the positions now
  Tallies tallies;
  // kBalance between evaluations (Engine::set_balance_interval): the interval, a request for the
  // next step, whether the step under way is evaluated and the last one was, and the work not
  // yet booked into `tallies`.
  std::uint64_t balance_interval = 1;
  bool balance_requested = false;
  bool evaluating = true, tallies_current = true;
  double pending_work_gravity = 0, pending_work_load = 0;
  void book_pending_work() {  // the work waiting for an evaluation, into the tallies
    tallies.work_gravity_J += pending_work_gravity, tallies.work_load_J += pending_work_load;
    pending_work_gravity = pending_work_load = 0;
  }
  // Computed when asked for (contact_counts()), valid until the next step or list change.
  mutable std::vector<std::uint16_t> contact_counts;
  mutable bool counts_valid = false;
  double max_radius = 0;

  // dt_history: 0 for a set-up pass (forces of the current state, springs not advanced); kick:
  // apply the second half kick of velocity Verlet in the same parallel region.
  using ForceFn = void (Impl::*)(double, bool);
  ForceFn force_fn = nullptr;
  ForceFn force_fn_untallied = nullptr;  // kBalance, the steps between evaluations

  int threads() const {
    if (settings.threads > 0) return settings.threads;
    return std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  }
  ThreadTeam& team() {  // started on first use, and again when the thread count changes
    if (!team_ || team_->size() != threads()) team_ = std::make_unique<ThreadTeam>(threads());
    return *team_;
  }
  bool mixed() const { return materials.size() > 1; }
  bool exact() const { return tallies_on && tally_mode == TallyMode::kExact; }
  bool balance() const { return tallies_on && tally_mode == TallyMode::kBalance; }
  // Whether the next step evaluates the tallies: always, but for kBalance between evaluations.
  bool evaluation_due() const {
    return !balance() || balance_requested || !memory_primed ||
           primed_mode != TallyMode::kBalance || (steps + 1) % balance_interval == 0;
  }
  bool rolling() const { return settings.rolling == RollingModel::kCdt; }

  // ---- forces.cpp ----
  void refresh_constants();
  void select_law();
  template <class Variant>
  void compute_forces(double dt_history, bool kick);
  template <class Variant>
  void pair_forces(int t, double dt_history);
  template <class Variant, class Geometry>
  void wall_forces(WallData& wall, const Geometry& g, double dt_history, ThreadScratch& s,
                   std::size_t wall_index, int t);
  void merge_thread_sums(bool accumulate);
  void ensure_memory();

  // ---- neighbour_list.cpp ----
  void rebuild(const std::vector<std::uint8_t>* keep);
  std::vector<std::uint32_t> sort_grains(const std::vector<std::uint8_t>* keep);
  void build_pair_list(const std::vector<std::uint32_t>& order);
  void build_wall_lists(const std::vector<std::uint32_t>& order);
  void partition_threads();
  void compute_contact_counts() const;

  // ---- integrator.cpp ----
  void integrate_first();
  void second_kick(int t);
  void finish_bodies();
  // Grain i's part of verlet_kinetic_energy_J: 1/2 m v^2 + 1/2 I w^2 - dt^2/8 (|F|^2/m + |T|^2/I),
  // F and T the total force and torque of the last evaluation: the kinetic energy velocity Verlet
  // changes by exactly the trapezoid work of the forces.
  double verlet_kinetic(std::size_t i) const {
    const double c = settings.dt_s * settings.dt_s / 8.0;
    const Vec3 total = f[i] + settings.gravity * (1.0 / inv_mass[i]);
    return 0.5 * Norm2(v[i]) / inv_mass[i] + 0.5 * Norm2(w[i]) / inv_inertia[i] -
           c * (Norm2(total) * inv_mass[i] + Norm2(torque[i]) * inv_inertia[i]);
  }
  double verlet_kinetic_of_bodies() const;
  void book_balance(double work_before, double energy_before, bool step_taken);
  void unbook_removed(const std::vector<std::uint8_t>& keep);
  void check_watchdogs_after_forces();
  void check_speed_and_energy();
  StepCheck check_step() const;

  double body_dz(int body) const {
    if (body < 0) return 0.0;
    const auto& b = bodies[static_cast<std::size_t>(body)];
    return b.state.z_m - b.spec.z_m;
  }
  Vec3 body_velocity(int body) const {
    if (body < 0) return {};
    return {0, 0, bodies[static_cast<std::size_t>(body)].state.velocity_m_s};
  }
  std::string where(std::size_t i) const;
  void mark_stress_region(std::size_t begin, std::size_t end) {  // branch-free: vectorisable
    const double r2 = region.radius * region.radius;
    for (std::size_t i = begin; i < end; ++i) {
      const double dx = x[i].x - region.center_x, dy = x[i].y - region.center_y;
      in_stress_region[i] = static_cast<std::uint8_t>(
          (x[i].z >= region.z_min) & (x[i].z <= region.z_max) & (dx * dx + dy * dy <= r2));
    }
  }
  bool in_region(const Vec3& p) const {
    const double dx = p.x - region.center_x, dy = p.y - region.center_y;
    return p.z >= region.z_min && p.z <= region.z_max &&
           dx * dx + dy * dy <= region.radius * region.radius;
  }
};

}  // namespace silotwin::dem
