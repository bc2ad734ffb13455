// silotwin::dem::Engine — a DEM engine for spheres with the Hertz–Mindlin law of docs/engine.md
// (LIGGGHTS `model hertz tangential history`), walls, one-DOF bodies, Verlet lists and
// threads (its own team, dem/src/thread_team.hpp).
//
// Contract:
//  * Declare, then step. Add materials, bodies, walls and grains; the first step() validates the
//    set-up, checks the time step against the Rayleigh and Hertz times (refused with the numbers
//    unless Settings::force_step) and computes the initial forces. Grains, walls and tallies may
//    change between steps.
//  * Grains live in structure-of-arrays form with no holes. Their *index* changes whenever the
//    engine re-sorts them (at neighbour-list rebuilds, after insertion or removal); their *id*
//    never does. Read positions(), ids() etc. together after a step.
//  * The contact law variant (rolling resistance or not, one material or several, tallies or not,
//    the springs' precision) is chosen at set-up and compiled for it: an unused feature costs no
//    branch per contact.
//  * Results are bit-reproducible for a given thread count, and save_state()/restore_state()
//    resume a run bit-exactly, tallies included (on an engine with the same set-up and thread
//    count).
//  * A watchdog that fires throws RunError naming the grain, where and when; the state is left as
//    it was at that moment so the caller can save it.
// Units: SI throughout.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "silotwin/dem/material.hpp"
#include "silotwin/dem/vec3.hpp"
#include "silotwin/dem/walls.hpp"

namespace silotwin::dem {

using GrainId = std::uint64_t;

enum class RollingModel { kNone, kCdt };

// How the tallies take the energy dissipated at the contacts (see Tallies).
//  kPower: each contact's dissipative power at the step's mid-step velocities times dt; cheap, but
//    the energy balance closes only to first order in dt (~1.5 % at 0.1 T_Rayleigh).
//  kExact: each force part's work over the step by the trapezoid rule on the contact's relative
//    displacement, as velocity Verlet's kicks add it up; the balance
//      work_gravity + work_load = d(verlet_kinetic_energy_J) + d(elastic) + total_dissipated_J
//    (plus -d(gravitational potential) = work_gravity) closes to rounding plus the trapezoid rule's
//    O(dt^2) error on the Hertz potential. Keeps the damping forces of every listed contact's last
//    step (16 bytes per listed pair, single precision; 28 with rolling resistance); the rest of
//    the previous force follows from the positions, velocities and springs. Each contact's
//    dissipation by mechanism; the validation of kBalance (it costs ~1.4x the CPU time of a step).
//  kBalance: the dissipation from that balance itself, at each evaluation (every step, or every
//    few: Engine::set_balance_interval): the work of gravity and of the loads less the change of
//    the velocity-Verlet kinetic energy and of the elastic energy (dissipated_balance_J, no split
//    by mechanism). Equals kExact's total to the trapezoid error (tested within 0.1 %), at the
//    cost of the elastic energies and the stress sum on the evaluated steps only.
//    Grains removed carry their kinetic energy and their contacts' elastic energy out of the
//    balance; a change that invalidates the forces (insertion, a wall switched, a velocity set, a
//    restore without forces) starts it afresh, uncounted.
enum class TallyMode { kPower, kExact, kBalance };

// How the tangential springs are stored between steps (the law itself always computes in double).
//  kFloat: single precision (12 bytes per listed pair): the spring is rounded to float each step
//    and the force uses the rounded spring, so forces, stored energies and tallies stay
//    consistent; the relative rounding, 6e-8 per step, is far below the model's error (see
//    bench/README.md, the run-time-against-error study).
//  kDouble: double precision (24 bytes per listed pair).
enum class SpringPrecision { kFloat, kDouble };

struct Settings {
  double dt_s = 0.0;          // time step; required (> 0)
  Vec3 gravity{0, 0, -9.81};  // m/s^2
  double skin_m = 0.0;        // Verlet skin; required (> 0). Rebuild when a grain moved > skin/2
  // Threads of the engine's team (0: one per core); results are reproducible for a given count.
  int threads = 1;
  RollingModel rolling = RollingModel::kNone;
  SpringPrecision springs = SpringPrecision::kFloat;
  // Step check: dt must not exceed these fractions of the Rayleigh time of the smallest grain and
  // of the Hertz collision time at the fastest expected impact (LIGGGHTS check/timestep/gran:
  // 0.2, 0.2).
  double max_fraction_of_rayleigh = 0.2;
  double max_fraction_of_hertz = 0.2;
  double expected_impact_speed_m_s = 1.0;
  bool force_step = false;  // run a step that the check refuses (at your own risk)
  // Watchdogs. Non-finite state and overlap are checked every step; speed and kinetic energy every
  // `watchdog_every` steps.
  double max_overlap_fraction = 0.25;  // overlap / smaller radius of the pair
  double max_speed_m_s = 100.0;
  double max_kinetic_energy_J = std::numeric_limits<double>::infinity();
  int watchdog_every = 100;
};

struct GrainSpec {
  Vec3 position;
  Vec3 velocity;
  Vec3 angular_velocity;
  double radius_m = 0.0;
  double density_kg_m3 = 0.0;  // used when mass_kg is 0
  double mass_kg = 0.0;
  int material = 0;
};

// A rigid body with one vertical degree of freedom (the piston). Walls attached to it move with it:
// their z is their declared z plus (z_m - initial z_m).
struct BodySpec {
  double mass_kg = 0.0;
  double z_m = 0.0;           // reference height (the attached walls' geometry is declared at it)
  double velocity_m_s = 0.0;  // vertical
  double load_N = 0.0;  // external vertical force (e.g. -overweight*g); gravity acts on mass_kg
  bool fixed = false;   // a fixed body does not move (its walls still report forces)
};

struct BodyState {
  double z_m = 0.0;
  double velocity_m_s = 0.0;
  double contact_force_N = 0.0;  // vertical sum of the grains' contact forces on its walls
};

// The stress region of the contact stress tally: a vertical cylinder slab (a grain counts if its
// centre is inside).
struct StressRegion {
  double center_x = 0, center_y = 0;
  double radius = std::numeric_limits<double>::infinity();
  double z_min = -std::numeric_limits<double>::infinity();
  double z_max = std::numeric_limits<double>::infinity();
};

// Tallies (only when enabled with enable_tallies(true); otherwise the law is compiled without
// them). Energies dissipated and works are accumulated since enable/reset; elastic energies, the
// stress sum and the contact counts describe the last step. VisitTallies below lists the fields
// by name; merging, resetting, saving and loading go through it.
//
// Definitions, kPower: normal damping sum gamma_n vn^2 dt, tangential damping (sticking) sum
// gamma_t |vt|^2 dt, Coulomb sliding sum mu |Fn| |slip|, rolling sum m . w_rel dt, at the
// mid-step velocities.
// kExact, per contact and step (dt, relative displacement of the contact as above):
//   normal damping      -(trapezoid work of the damping force -gamma_n vn n)
//   tangential damping  -(trapezoid work of -gamma_t vt, sticking steps)
//   rolling             -(trapezoid work of the CDT torque on the relative rotation)
//   sliding             on steps that end at the Coulomb limit: -(trapezoid work of the
//                       tangential spring/Coulomb force) - d(1/2 kt |s|^2), the work the spring
//                       did not store
//   spring              the same on sticking steps (and as a contact ends): the incremental
//                       Mindlin spring is not a potential (kt grows with the overlap under a
//                       stored s, s is re-projected as the contact turns), so its force's work
//                       and its stored energy differ; signed, small.
// The Hertz normal force's elastic part is conservative: its energy is the potential
// 2/5 kn delta^2 and its trapezoid work differs from it by O(dt^2), the only term not closed.
struct Tallies {
  // dissipated at grain-grain contacts
  double dissipated_normal_J = 0;      // normal damping
  double dissipated_tangential_J = 0;  // tangential damping while sticking
  double dissipated_sliding_J = 0;     // Coulomb sliding
  double dissipated_rolling_J = 0;     // CDT rolling resistance
  double dissipated_spring_J = 0;      // kExact only: the spring's non-potential work
  double dissipated_balance_J = 0;     // kBalance only: all of it, from the energy balance
  // the same at grain-wall contacts
  double wall_dissipated_normal_J = 0;
  double wall_dissipated_tangential_J = 0;
  double wall_dissipated_sliding_J = 0;
  double wall_dissipated_rolling_J = 0;
  double wall_dissipated_spring_J = 0;
  double work_gravity_J = 0;  // on grains and bodies (= -d gravitational_potential_J)
  double work_load_J = 0;     // by the bodies' external loads
  // by walls moving with bodies on the grains (kPower only: with kExact a contact's work takes
  // both sides' displacement, and the bodies' kinetic energy is in the balance)
  double work_moving_walls_J = 0;
  // state of the last step
  double elastic_normal_J = 0;      // sum 2/5 kn delta^2 (grain-grain and grain-wall)
  double elastic_tangential_J = 0;  // sum 1/2 kt |s|^2
  double verlet_kinetic_J = 0;      // kBalance only: Engine::verlet_kinetic_energy_J() now
  // sum over grains whose centre is in the stress region, over their contacts c, of l_c (x) f_c,
  // with l_c from the contact point to the centre and f_c the force on the grain (row-major 3x3, N
  // m). Compressive stress sigma = -S / V; mean pressure P = trace(S) / (3 V).
  std::array<double, 9> stress_sum{};
  double total_dissipated_J() const;
};

// What a tally is: energy dissipated (summed by total_dissipated_J), work done on the system (both
// accumulate over steps until reset_tallies), or a property of the last step's state.
enum class TallyKind { kDissipated, kWork, kState };

// Calls visit(name, kind, field...) for every field, taking that field of each of `t...` (Tallies
// or const Tallies) in turn; a field is a double, or std::array<double, 9> for stress_sum. The one
// list of the tallies: a field added here is merged across threads, reset, saved and restored.
template <class Visit, class... SelfT>
void VisitTallies(Visit&& visit, SelfT&... t) {
  using K = TallyKind;
  visit("dissipated_normal_J", K::kDissipated, t.dissipated_normal_J...);
  visit("dissipated_tangential_J", K::kDissipated, t.dissipated_tangential_J...);
  visit("dissipated_sliding_J", K::kDissipated, t.dissipated_sliding_J...);
  visit("dissipated_rolling_J", K::kDissipated, t.dissipated_rolling_J...);
  visit("dissipated_spring_J", K::kDissipated, t.dissipated_spring_J...);
  visit("dissipated_balance_J", K::kDissipated, t.dissipated_balance_J...);
  visit("wall_dissipated_normal_J", K::kDissipated, t.wall_dissipated_normal_J...);
  visit("wall_dissipated_tangential_J", K::kDissipated, t.wall_dissipated_tangential_J...);
  visit("wall_dissipated_sliding_J", K::kDissipated, t.wall_dissipated_sliding_J...);
  visit("wall_dissipated_rolling_J", K::kDissipated, t.wall_dissipated_rolling_J...);
  visit("wall_dissipated_spring_J", K::kDissipated, t.wall_dissipated_spring_J...);
  visit("work_gravity_J", K::kWork, t.work_gravity_J...);
  visit("work_load_J", K::kWork, t.work_load_J...);
  visit("work_moving_walls_J", K::kWork, t.work_moving_walls_J...);
  visit("elastic_normal_J", K::kState, t.elastic_normal_J...);
  visit("elastic_tangential_J", K::kState, t.elastic_tangential_J...);
  visit("verlet_kinetic_J", K::kState, t.verlet_kinetic_J...);
  visit("stress_sum", K::kState, t.stress_sum...);
}

struct RemovedGrain {
  GrainId id;
  Vec3 position, velocity;
  double radius_m, mass_kg;
  double time_s;
};
using RemovalHook = std::function<void(const RemovedGrain&)>;

struct GrainView {
  std::size_t index;
  GrainId id;
  const Vec3& position;
  const Vec3& velocity;
  double radius_m;
};

// Step-check figures: the times and the fraction of each that dt is.
struct StepCheck {
  double rayleigh_time_s = 0, hertz_time_s = 0;
  double fraction_of_rayleigh = 0, fraction_of_hertz = 0;
  bool accepted = true;
  std::string message;  // the numbers and the advice
};

// Rayleigh time pi r sqrt(rho/G) / (0.1631 nu + 0.8766) of a grain of the material, and the Hertz
// collision time 2.87 (m*^2 / (R* E*^2 v))^(1/5) of two such grains meeting at speed v.
double RayleighTime(const Material& m, double radius_m, double density_kg_m3);
double HertzCollisionTime(const Material& m, double radius_m, double density_kg_m3,
                          double impact_speed_m_s);
// The largest step the default check accepts for such grains: min(0.2 T_Rayleigh, 0.2 T_Hertz).
double StableStep(const Material& m, double radius_m, double density_kg_m3, double impact_speed_m_s,
                  const Settings& limits = {});

// What the exact tally keeps of a contact's last step (see TallyMode::kExact): the normal damping
// force along the normal, the tangential damping force and the CDT rolling torque, on the first
// grain of the pair (zero: no contact).
struct ContactMemory {
  float fn_damping = 0;
  std::array<float, 3> ft_damping{};
  friend bool operator==(const ContactMemory&, const ContactMemory&) = default;
};
using RollingMemory = std::array<float, 3>;

// Everything that evolves, for checkpoints; restore on an engine with the same set-up.
struct EngineState {
  double time_s = 0;
  std::uint64_t steps = 0, next_id = 0, rebuilds = 0;
  std::vector<Vec3> x, v, w, f, torque, x_ref;
  std::vector<double> radius, inv_mass, inv_inertia;
  std::vector<GrainId> id;
  std::vector<std::uint8_t> material;
  std::vector<std::uint32_t> row_start, neighbour;     // half Verlet list, CSR
  std::vector<Vec3> shear;                             // tangential spring per listed pair
  std::vector<std::vector<std::uint32_t>> wall_grain;  // per wall: listed grains
  std::vector<std::vector<Vec3>> wall_shear;
  // With tally_memory the tally's record of the last step is valid for tally_memory_mode: kExact,
  // the memories below (per listed pair and per wall entry, parallel to the lists); kBalance, the
  // kinetic and elastic energies in `tallies`. Without, the next step only records them.
  bool tally_memory = false;
  TallyMode tally_memory_mode = TallyMode::kExact;
  std::vector<ContactMemory> memory;
  std::vector<RollingMemory> rolling_memory;  // with CDT rolling resistance
  std::vector<std::vector<ContactMemory>> wall_memory;
  std::vector<std::vector<RollingMemory>> wall_rolling_memory;
  std::vector<std::uint8_t> wall_enabled;
  std::vector<double> wall_off_time_s;
  std::vector<Vec3> wall_force;
  std::vector<BodyState> bodies;
  std::vector<double> body_z_at_rebuild;
  Tallies tallies;
  // kBalance: the work of gravity and of the loads since the last evaluation (not yet in
  // `tallies`), and whether the last step was evaluated (Engine::set_balance_interval).
  double pending_work_gravity_J = 0, pending_work_load_J = 0;
  bool tallies_current = true;
  double wall_moved_m = 0;
  bool forces_valid = false;
};

class Engine {
 public:
  explicit Engine(const Settings& settings);
  ~Engine();
  Engine(Engine&&) noexcept;
  Engine& operator=(Engine&&) noexcept;
  Engine(const Engine&) = delete;
  Engine& operator=(const Engine&) = delete;

  // ---- set-up ----
  int add_material(const Material& m);  // returns its index (at most 255 materials)
  // Restitution, friction, rolling friction of a pair of materials (default: the smaller of the
  // two).
  void set_pair(int material_a, int material_b, double restitution, double friction,
                double rolling_friction = 0.0);
  int add_body(const BodySpec& spec);
  void set_body_load(int body, double load_N);
  int add_wall(const WallGeometry& geometry, int material, int body = -1);
  void set_wall_enabled(int wall, bool enabled);
  void schedule_wall_off(int wall, double time_s);  // switched off at the first step at or after t
  bool wall_enabled(int wall) const;
  GrainId add_grain(const GrainSpec& spec);
  void set_dt(double dt_s);
  void set_threads(int threads);
  void set_gravity(const Vec3& g);
  // Tallies on or off, and how dissipation is taken; compiled for the choice (off costs nothing,
  // kPower nothing beyond its sums). Energies dissipated accumulate from the next step on.
  void enable_tallies(bool on, TallyMode mode = TallyMode::kPower);
  void reset_tallies();  // zeroes the energies dissipated and the works (not the state parts)
  void set_stress_region(const StressRegion& region);
  // kBalance: the energies (kinetic, elastic), the stress sum and the balance's dissipation are
  // evaluated every `steps` steps (1, the default: every step), on the step after
  // request_balance() and on the tally's first step; the steps between run the law without the
  // tally and only add up the work of gravity and the loads, which the next evaluation books.
  // The dissipation telescopes, so an evaluated step's tallies do not depend on the interval
  // (beyond rounding); between evaluations the tallies are those of the last evaluated step.
  void set_balance_interval(std::uint64_t steps);
  void request_balance();
  bool tallies_current() const;  // the last step evaluated the tallies (always, but for kBalance)

  // ---- removal (stable compaction; others keep their contact histories) ----
  std::size_t remove_grains_if(const std::function<bool(const GrainView&)>& remove,
                               const RemovalHook& on_removed = {});
  std::size_t remove_grains(std::span<const std::size_t> indices,
                            const RemovalHook& on_removed = {});

  // ---- stepping ----
  void step();
  void run(std::uint64_t steps);
  StepCheck check_step() const;  // against the grains present now

  // ---- state ----
  double time_s() const;
  std::uint64_t step_count() const;
  double dt_s() const;
  const Settings& settings() const;
  std::size_t size() const;
  std::span<const Vec3> positions() const;
  std::span<const Vec3> velocities() const;
  std::span<const Vec3> angular_velocities() const;
  std::span<const Vec3> forces() const;  // contact forces of the last step (no gravity)
  std::span<const double> radii() const;
  std::span<const GrainId> ids() const;
  double mass(std::size_t index) const;
  // Set a grain's velocity (e.g. a test launching a sphere); allowed between steps.
  void set_velocity(std::size_t index, const Vec3& v, const Vec3& angular_velocity);
  BodyState body(int body) const;
  Vec3 wall_force(int wall) const;  // total contact force of the grains on the wall, last step
  std::size_t wall_count() const;
  const Tallies& tallies() const;
  std::span<const std::uint16_t> contact_counts() const;  // per grain, with tallies on
  double translational_kinetic_energy_J() const;
  double rotational_kinetic_energy_J() const;
  double kinetic_energy_J() const;
  // kinetic_energy_J() - dt^2/8 sum (|F|^2/m + |T|^2/I) over grains and bodies (F, T: total force
  // and torque of the last step): velocity Verlet changes it over a step by exactly the trapezoid
  // work of the forces, so it is the kinetic energy that closes the kExact balance.
  double verlet_kinetic_energy_J() const;
  double gravitational_potential_J() const;  // -sum m g.x over grains and bodies (zero at origin)
  std::size_t listed_pairs() const;          // pairs in the Verlet list
  std::size_t contact_count() const;         // grain-grain pairs touching now
  std::uint64_t list_rebuilds() const;
  // How much of the Verlet skin the motion since the last rebuild has used, as a fraction of what
  // makes a step rebuild the list (the grains' largest displacement against half the skin, and
  // with a moving wall the two together against the whole): 1 or more, the next step rebuilds.
  // Removing grains rebuilds the list too, so a caller can wait with it until this is near 1.
  double skin_used() const;
  // Bytes held by the engine's arrays (capacity), for the memory-per-grain figure.
  std::size_t allocated_bytes() const;
  // The Verlet list as pairs of ids (i < j by index order of the list), for tests.
  std::vector<std::pair<GrainId, GrainId>> listed_pair_ids() const;
  // Tangential spring of the pair (zero vector if not listed), sign as seen from grain a.
  Vec3 pair_shear(GrainId a, GrainId b) const;

  EngineState save_state() const;
  void restore_state(const EngineState& state);

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace silotwin::dem
