#include "silotwin/dem/engine.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <type_traits>

#include <fmt/format.h>

#include "contact_law.hpp"
#include "silotwin/core/error.hpp"

#ifdef _OPENMP
#include <omp.h>
#endif

namespace silotwin::dem {

namespace {

constexpr std::uint32_t kNone = 0xffffffffu;

int ThreadId() {
#ifdef _OPENMP
  return omp_get_thread_num();
#else
  return 0;
#endif
}

template <class T>
std::size_t Bytes(const std::vector<T>& v) {
  return v.capacity() * sizeof(T);
}

// Gathers v[order[k]] into a new vector (order: new index -> old index).
template <class T>
void Permute(std::vector<T>& v, const std::vector<std::uint32_t>& order) {
  std::vector<T> out(order.size());
  for (std::size_t k = 0; k < order.size(); ++k) out[k] = v[order[k]];
  v.swap(out);
}

double HertzTime(double e_star, double reff, double meff, double speed) {
  return 2.87 * std::pow(meff * meff / (reff * e_star * e_star * speed), 0.2);
}

}  // namespace

double Tallies::total_dissipated_J() const {
  return dissipated_normal_J + dissipated_tangential_J + dissipated_sliding_J +
         dissipated_rolling_J + dissipated_spring_J + wall_dissipated_normal_J +
         wall_dissipated_tangential_J + wall_dissipated_sliding_J + wall_dissipated_rolling_J +
         wall_dissipated_spring_J;
}

double RayleighTime(const Material& m, double radius_m, double density_kg_m3) {
  const double shear_modulus = m.young_Pa / (2.0 * (1.0 + m.poisson));
  return std::numbers::pi * radius_m * std::sqrt(density_kg_m3 / shear_modulus) /
         (0.1631 * m.poisson + 0.8766);
}

double HertzCollisionTime(const Material& m, double radius_m, double density_kg_m3,
                          double impact_speed_m_s) {
  const double mass = density_kg_m3 * 4.0 / 3.0 * std::numbers::pi * radius_m * radius_m * radius_m;
  return HertzTime(MixMaterials(m, m).e_star, radius_m / 2, mass / 2, impact_speed_m_s);
}

double StableStep(const Material& m, double radius_m, double density_kg_m3, double impact_speed_m_s,
                  const Settings& limits) {
  return std::min(limits.max_fraction_of_rayleigh * RayleighTime(m, radius_m, density_kg_m3),
                  limits.max_fraction_of_hertz *
                      HertzCollisionTime(m, radius_m, density_kg_m3, impact_speed_m_s));
}

// ------------------------------------------------------------------------------------------------
struct WallData {
  WallGeometry geometry;
  int material = 0;
  int body = -1;
  bool enabled = true;
  double off_time_s = std::numeric_limits<double>::infinity();
  std::vector<std::uint32_t> grain;  // grains within skin of the wall (its Verlet list)
  std::vector<Vec3> shear;
  std::vector<law::ContactMemory> memory;   // exact tally only: parallel to grain
  std::vector<ContactConstants> constants;  // per grain material
  std::vector<std::uint32_t> thread_begin;  // per thread, its first entry (grains sorted by index)
  Vec3 force;
};

struct BodyData {
  BodySpec spec;
  BodyState state;
  double z_at_rebuild = 0;
};

struct alignas(64) ThreadScratch {
  std::vector<Vec3> ghost_force, ghost_torque;  // forces on grains beyond this thread's chunk
  double overlap_excess = 0;                    // max over contacts of delta - fraction * r_min
  double sum_a = 0, sum_b = 0;                  // integrator partial sums (work)
  double max_disp2 = 0;
  std::uint32_t first_bad = kNone;
  law::TallySums tally;
  std::vector<Vec3> wall_force;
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
  std::vector<Vec3> shear;
  std::vector<law::ContactMemory> memory;  // exact tally only: parallel to neighbour
  std::size_t listed_grains = 0;           // grains the list was built for

  // threads
  std::vector<std::uint32_t> chunk{0, 0};
  std::vector<ThreadScratch> scratch;

  double time = 0;
  std::uint64_t steps = 0, rebuilds = 0;
  double wall_moved = 0;
  bool forces_valid = false;
  bool list_dirty = true;
  bool constants_dirty = true;
  bool step_checked = false;
  bool tallies_on = false;
  TallyMode tally_mode = TallyMode::kPower;
  // Exact tally: the contact memories hold the forces of the last evaluation (else the next
  // evaluation only records them).
  bool memory_primed = false;
  StressRegion region;
  Tallies tallies;
  std::vector<std::uint16_t> contact_counts;
  double max_radius = 0;

  // dt_history: 0 for a set-up pass (forces of the current state, springs untouched); kick: apply
  // the second half kick of velocity Verlet in the same parallel region.
  using ForceFn = void (Impl::*)(double, bool);
  ForceFn force_fn = nullptr;
  ForceFn force_fn_setup = nullptr;

  int threads() const { return std::max(1, settings.threads); }
  bool mixed() const { return materials.size() > 1; }

  // ---------------------------------------------------------------------------------------------
  void refresh_constants() {
    const std::size_t nm = materials.size();
    pair.assign(nm * nm, {});
    pair_override.resize(nm * nm, {0, 0, 0, 0});
    for (std::size_t a = 0; a < nm; ++a)
      for (std::size_t b = 0; b < nm; ++b) {
        const auto& o = pair_override[a * nm + b];
        pair[a * nm + b] = o[3] != 0 ? MixMaterials(materials[a], materials[b], o[0], o[1], o[2])
                                     : MixMaterials(materials[a], materials[b]);
      }
    for (auto& wall : walls) {
      wall.constants.resize(nm);
      for (std::size_t a = 0; a < nm; ++a)
        wall.constants[a] = pair[static_cast<std::size_t>(wall.material) * nm + a];
    }
    select_law();
    constants_dirty = false;
  }

  template <class Rolling, class Tally, bool kMixed>
  void compute_forces(double dt_history, bool kick);

  bool exact() const { return tallies_on && tally_mode == TallyMode::kExact; }

  template <class Rolling, bool kMixed>
  void select_tally() {
    if (exact()) {
      // The set-up pass records the forces the next step's first kick uses.
      force_fn = &Impl::compute_forces<Rolling, law::ExactTally<false>, kMixed>;
      force_fn_setup = force_fn;
      return;
    }
    if (tallies_on)
      force_fn = &Impl::compute_forces<Rolling, law::EnergyTally<false>, kMixed>;
    else
      force_fn = &Impl::compute_forces<Rolling, law::NoTally, kMixed>;
    force_fn_setup = &Impl::compute_forces<Rolling, law::NoTally, kMixed>;
  }
  // Exact tally: memories sized to the lists (zero, i.e. unprimed, when they were not kept).
  void ensure_memory() {
    if (!exact()) return;
    if (memory.size() != neighbour.size()) {
      memory.assign(neighbour.size(), {});
      memory_primed = false;
    }
    for (auto& wall : walls)
      if (wall.memory.size() != wall.grain.size()) {
        wall.memory.assign(wall.grain.size(), {});
        memory_primed = false;
      }
  }
  template <class Rolling>
  void select_mixed() {
    if (mixed())
      select_tally<Rolling, true>();
    else
      select_tally<Rolling, false>();
  }
  void select_law() {
    if (settings.rolling == RollingModel::kCdt)
      select_mixed<law::CdtRolling>();
    else
      select_mixed<law::NoRolling>();
  }

  template <class Rolling, class Tally, bool kMixed>
  void pair_forces(int t, double dt_history, Tally tally);
  template <class Rolling, class Tally, bool kMixed, class Geometry>
  void wall_forces(WallData& wall, const Geometry& g, double dz, const Vec3& wall_velocity,
                   double dt_history, Tally tally, ThreadScratch& s, std::size_t wall_index, int t);
  void second_kick(int t);

  double body_dz(int body) const {
    if (body < 0) return 0.0;
    const auto& b = bodies[static_cast<std::size_t>(body)];
    return b.state.z_m - b.spec.z_m;
  }
  Vec3 body_velocity(int body) const {
    if (body < 0) return {};
    return {0, 0, bodies[static_cast<std::size_t>(body)].state.velocity_m_s};
  }

  void rebuild(const std::vector<std::uint8_t>* keep);
  void partition_threads();
  void integrate_first();
  void finish_bodies();
  void check_watchdogs_after_forces();
  void compute_contact_counts();
  StepCheck check_step() const;
  std::string where(std::size_t i) const {
    return fmt::format(
        "grain id {} (index {}) at ({:.6g}, {:.6g}, {:.6g}) m, t = {:.9g} s (step {})", id[i], i,
        x[i].x, x[i].y, x[i].z, time, steps);
  }
  bool in_region(const Vec3& p) const {
    const double dx = p.x - region.center_x, dy = p.y - region.center_y;
    return p.z >= region.z_min && p.z <= region.z_max &&
           dx * dx + dy * dy <= region.radius * region.radius;
  }
};

// ------------------------------------------------------------------------------------------------
// Forces

template <class Rolling, class Tally, bool kMixed>
void Engine::Impl::pair_forces(int t, double dt_history, Tally tally) {
  const std::uint32_t begin = chunk[static_cast<std::size_t>(t)];
  const std::uint32_t end = chunk[static_cast<std::size_t>(t) + 1];
  ThreadScratch& s = scratch[static_cast<std::size_t>(t)];
  Vec3* __restrict fo = f.data();
  Vec3* __restrict to = torque.data();
  Vec3* __restrict gf = s.ghost_force.data();
  Vec3* __restrict gt = s.ghost_torque.data();
  const Vec3* __restrict xp = x.data();
  const Vec3* __restrict vp = v.data();
  const Vec3* __restrict wp = w.data();
  const double* __restrict rp = radius.data();
  const double* __restrict imp = inv_mass.data();
  const std::uint32_t* __restrict nb = neighbour.data();
  const std::uint32_t* __restrict rs = row_start.data();
  Vec3* __restrict sh = shear.data();
  law::ContactMemory* mem = Tally::kExact ? memory.data() : nullptr;
  const std::size_t nm = materials.size();
  const double overlap_fraction = settings.max_overlap_fraction;
  const bool stress = Tally::kOn;
  double excess = -std::numeric_limits<double>::infinity();

  for (std::uint32_t i = begin; i < end; ++i) {
    fo[i] = {};
    to[i] = {};
  }
  std::fill(s.ghost_force.begin(), s.ghost_force.end(), Vec3{});
  std::fill(s.ghost_torque.begin(), s.ghost_torque.end(), Vec3{});

  // Rows are scanned in batches: a branch-free pass keeps the touching pairs (and clears the
  // springs of the others), then the contact pass runs over touching pairs only, so the
  // contact/no-contact test costs no mispredicted branch.
  constexpr std::uint32_t kBatch = 32;
  std::uint32_t touching[kBatch];
  for (std::uint32_t i = begin; i < end; ++i) {
    const Vec3 xi = xp[i], vi = vp[i], wi = wp[i];
    const double ri = rp[i], imi = imp[i];
    const ContactConstants* row_constants = kMixed ? &pair[material[i] * nm] : &pair[0];
    const bool i_in = stress && in_region(xi);
    Vec3 fi{}, ti{};
    for (std::uint32_t kb = rs[i]; kb < rs[i + 1]; kb += kBatch) {
      const std::uint32_t ke = std::min(rs[i + 1], kb + kBatch);
      std::uint32_t n_touching = 0;
      for (std::uint32_t k = kb; k < ke; ++k) {
        const std::uint32_t j = nb[k];
        const double rsum = ri + rp[j];
        const bool touch = Norm2(xi - xp[j]) < rsum * rsum;
        touching[n_touching] = k;
        if constexpr (Tally::kExact)  // a contact that just ended still owes its last work
          n_touching += touch || mem[k].active();
        else
          n_touching += touch;
        sh[k] *= touch ? 1.0 : 0.0;
      }
      for (std::uint32_t m = 0; m < n_touching; ++m) {
        const std::uint32_t k = touching[m];
        const std::uint32_t j = nb[k];
        const Vec3 d = xi - xp[j];
        const double rj = rp[j];
        const double rsum = ri + rj;
        const double r = std::sqrt(Norm2(d));
        law::ContactKinematics kin;
        if constexpr (Tally::kExact) {
          if (r >= rsum) {
            kin.vr = vi - vp[j];
            kin.w_sum = ri * wi + rj * wp[j];
            kin.w_rel = wi - wp[j];
            law::EndContact(kin, tally, &mem[k]);
            continue;
          }
        }
        kin.en = d * (1.0 / r);
        kin.deltan = rsum - r;
        excess = std::max(excess, kin.deltan - overlap_fraction * std::min(ri, rj));
        kin.reff = ri * rj / rsum;
        kin.meff = 1.0 / (imi + imp[j]);
        kin.vr = vi - vp[j];
        kin.w_sum = ri * wi + rj * wp[j];
        kin.w_rel = wi - wp[j];
        kin.arm_i = ri;
        kin.arm_j = rj;
        const ContactConstants& c = kMixed ? row_constants[material[j]] : *row_constants;
        const law::ContactOutput out =
            law::Interact<Rolling>(c, kin, sh[k], dt_history, tally, mem ? &mem[k] : nullptr);
        if constexpr (Tally::kOn) {
          const bool j_in = in_region(xp[j]);
          const double arm =
              (i_in ? ri - 0.5 * kin.deltan : 0.0) + (j_in ? rj - 0.5 * kin.deltan : 0.0);
          if (arm != 0) {
            const double* e = &kin.en.x;
            const double* F = &out.force.x;
            for (int a = 0; a < 3; ++a)
              for (int b = 0; b < 3; ++b) tally.sums->stress[3 * a + b] += arm * e[a] * F[b];
          }
        }
        fi += out.force;
        ti += out.torque_i;
        if (j < end) {
          fo[j] -= out.force;
          to[j] += out.torque_j;
        } else {
          gf[j - end] -= out.force;
          gt[j - end] += out.torque_j;
        }
      }
    }
    fo[i] += fi;
    to[i] += ti;
  }
  s.overlap_excess = excess;
}

template <class Rolling, class Tally, bool kMixed, class Geometry>
void Engine::Impl::wall_forces(WallData& wall, const Geometry& g, double dz,
                               const Vec3& wall_velocity, double dt_history, Tally tally,
                               ThreadScratch& s, std::size_t wall_index, int t) {
  const std::size_t k_begin = wall.thread_begin[static_cast<std::size_t>(t)];
  const std::size_t k_end = wall.thread_begin[static_cast<std::size_t>(t) + 1];
  const std::uint32_t* __restrict gi = wall.grain.data();
  Vec3* __restrict sh = wall.shear.data();
  law::ContactMemory* mem = Tally::kExact ? wall.memory.data() : nullptr;
  const ContactConstants* constants = wall.constants.data();
  const double overlap_fraction = settings.max_overlap_fraction;
  Vec3 total{};
  double excess = s.overlap_excess;
  for (std::size_t k = k_begin; k < k_end; ++k) {
    const std::uint32_t i = gi[k];
    const WallDistance wd = Distance(g, x[i], dz);
    const double ri = radius[i];
    const double deltan = ri - wd.distance;
    if (deltan <= 0) {
      sh[k] = {};
      if constexpr (Tally::kExact) {
        if (mem[k].active()) {
          law::ContactKinematics end;
          end.vr = v[i] - wall_velocity;
          end.w_sum = ri * w[i];
          end.w_rel = w[i];
          law::EndContact(end, tally, &mem[k]);
        }
      }
      continue;
    }
    law::ContactKinematics kin;
    kin.en = wd.normal;
    kin.deltan = deltan;
    excess = std::max(excess, deltan - overlap_fraction * ri);
    kin.reff = ri;
    kin.meff = 1.0 / inv_mass[i];
    kin.vr = v[i] - wall_velocity;
    kin.w_sum = ri * w[i];
    kin.w_rel = w[i];
    kin.arm_i = ri;
    kin.arm_j = 0;
    const ContactConstants& c = kMixed ? constants[material[i]] : constants[0];
    const law::ContactOutput out =
        law::Interact<Rolling>(c, kin, sh[k], dt_history, tally, mem ? &mem[k] : nullptr);
    if constexpr (Tally::kOn) {
      if (in_region(x[i])) {
        const double arm = wd.distance;
        const double* e = &kin.en.x;
        const double* F = &out.force.x;
        for (int a = 0; a < 3; ++a)
          for (int b = 0; b < 3; ++b) tally.sums->stress[3 * a + b] += arm * e[a] * F[b];
      }
      // (exact tally: the contact's work already takes the wall's displacement)
      if constexpr (!Tally::kExact)
        tally.sums->work_moving_walls += Dot(out.force, wall_velocity) * tally.dt;
    }
    f[i] += out.force;
    torque[i] += out.torque_i;
    total -= out.force;
  }
  s.overlap_excess = excess;
  s.wall_force[wall_index] += total;
}

template <class Rolling, class Tally, bool kMixed>
void Engine::Impl::compute_forces(double dt_history, bool kick) {
  const int nt = threads();
  // Exact tally: a set-up pass (no step taken) and the first pass after the memories were reset
  // only record the forces.
  [[maybe_unused]] const bool accumulate = dt_history > 0 && memory_primed;
  for (auto& s : scratch) {
    s.tally = {};
    s.wall_force.assign(walls.size(), Vec3{});
    s.overlap_excess = -std::numeric_limits<double>::infinity();
    s.first_bad = kNone;
  }
  // Each thread owns a chunk of grains: it computes the pairs of its rows and the wall contacts of
  // its grains, then (after one barrier) adds the other threads' ghost contributions to its grains
  // in thread order and kicks them. One barrier per force evaluation.
#pragma omp parallel num_threads(nt)
  {
    const int t = ThreadId();
    ThreadScratch& s = scratch[static_cast<std::size_t>(t)];
    using PairTally =
        std::conditional_t<Tally::kExact, law::ExactTally<false>,
                           std::conditional_t<Tally::kOn, law::EnergyTally<false>, law::NoTally>>;
    using WallTally =
        std::conditional_t<Tally::kExact, law::ExactTally<true>,
                           std::conditional_t<Tally::kOn, law::EnergyTally<true>, law::NoTally>>;
    PairTally pair_tally{};
    WallTally wall_tally{};
    if constexpr (Tally::kExact) {
      pair_tally = {&s.tally, settings.dt_s, accumulate};
      wall_tally = {&s.tally, settings.dt_s, accumulate};
    } else if constexpr (Tally::kOn) {
      pair_tally = {&s.tally, settings.dt_s};
      wall_tally = {&s.tally, settings.dt_s};
    }
    pair_forces<Rolling, PairTally, kMixed>(t, dt_history, pair_tally);
    for (std::size_t wi = 0; wi < walls.size(); ++wi) {
      WallData& wall = walls[wi];
      if (!wall.enabled || wall.grain.empty()) continue;
      const double dz = body_dz(wall.body);
      const Vec3 vw = body_velocity(wall.body);
      std::visit(
          [&](const auto& g) {
            wall_forces<Rolling, WallTally, kMixed>(wall, g, dz, vw, dt_history, wall_tally, s, wi,
                                                    t);
          },
          wall.geometry);
    }
#pragma omp barrier
    const std::uint32_t begin = chunk[static_cast<std::size_t>(t)];
    const std::uint32_t end = chunk[static_cast<std::size_t>(t) + 1];
    for (int u = 0; u < t; ++u) {
      const ThreadScratch& g = scratch[static_cast<std::size_t>(u)];
      const std::uint32_t base = chunk[static_cast<std::size_t>(u) + 1];
      const std::uint32_t lo = std::max(begin, base);
      const std::uint32_t hi =
          std::min<std::uint32_t>(end, base + static_cast<std::uint32_t>(g.ghost_force.size()));
      for (std::uint32_t j = lo; j < hi; ++j) {
        f[j] += g.ghost_force[j - base];
        torque[j] += g.ghost_torque[j - base];
      }
    }
    if (kick) second_kick(t);
  }
  // Combine per-thread results in thread order (reproducible for a given thread count).
  for (auto& wall : walls) wall.force = {};
  for (auto& b : bodies) b.state.contact_force_N = 0;
  for (const auto& s : scratch)
    for (std::size_t wi = 0; wi < walls.size(); ++wi) walls[wi].force += s.wall_force[wi];
  for (const auto& wall : walls)
    if (wall.body >= 0)
      bodies[static_cast<std::size_t>(wall.body)].state.contact_force_N += wall.force.z;
  if constexpr (Tally::kOn) {
    law::TallySums sum;
    for (const auto& s : scratch) {
      const auto& a = s.tally;
      sum.normal += a.normal, sum.tangential += a.tangential, sum.sliding += a.sliding;
      sum.rolling += a.rolling, sum.wall_normal += a.wall_normal;
      sum.wall_tangential += a.wall_tangential, sum.wall_sliding += a.wall_sliding;
      sum.wall_rolling += a.wall_rolling, sum.elastic_normal += a.elastic_normal;
      sum.elastic_tangential += a.elastic_tangential;
      sum.wall_elastic_tangential += a.wall_elastic_tangential;
      sum.spring += a.spring, sum.wall_spring += a.wall_spring;
      sum.work_moving_walls += a.work_moving_walls;
      for (int k = 0; k < 9; ++k) sum.stress[k] += a.stress[k];
    }
    tallies.dissipated_normal_J += sum.normal;
    tallies.dissipated_tangential_J += sum.tangential;
    tallies.dissipated_sliding_J += sum.sliding;
    tallies.dissipated_rolling_J += sum.rolling;
    tallies.wall_dissipated_normal_J += sum.wall_normal;
    tallies.wall_dissipated_tangential_J += sum.wall_tangential;
    tallies.wall_dissipated_sliding_J += sum.wall_sliding;
    tallies.wall_dissipated_rolling_J += sum.wall_rolling;
    tallies.work_moving_walls_J += sum.work_moving_walls;
    tallies.dissipated_spring_J += sum.spring;
    tallies.wall_dissipated_spring_J += sum.wall_spring;
    if constexpr (Tally::kExact) memory_primed = true;
    tallies.elastic_normal_J = sum.elastic_normal;
    tallies.elastic_tangential_J = sum.elastic_tangential + sum.wall_elastic_tangential;
    for (int k = 0; k < 9; ++k) tallies.stress_sum[static_cast<std::size_t>(k)] = sum.stress[k];
  }
}

// ------------------------------------------------------------------------------------------------
// Neighbour lists: cell grid, spatial sort, half Verlet list, history transfer

void Engine::Impl::rebuild(const std::vector<std::uint8_t>* keep) {
  const std::size_t n_old = x.size();
  const double skin = settings.skin_m;
  // Grains to keep, their bounding box and the largest radius.
  Vec3 lo{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
          std::numeric_limits<double>::infinity()};
  Vec3 hi = -lo;
  std::size_t n = 0;
  max_radius = 0;
  for (std::size_t i = 0; i < n_old; ++i) {
    if (keep && !(*keep)[i]) continue;
    ++n;
    lo = {std::min(lo.x, x[i].x), std::min(lo.y, x[i].y), std::min(lo.z, x[i].z)};
    hi = {std::max(hi.x, x[i].x), std::max(hi.y, x[i].y), std::max(hi.z, x[i].z)};
    max_radius = std::max(max_radius, radius[i]);
  }
  // Cell grid: cells at least one cut-off wide; no more cells than ~2 per grain (far-flung grains
  // make cells larger, never wrong).
  double cell = 2 * max_radius + skin;
  std::size_t nx = 1, ny = 1, nz = 1;
  if (n > 0) {
    for (;;) {
      auto count = [&](double extent) {
        return std::max<std::size_t>(1, static_cast<std::size_t>(std::floor(extent / cell)));
      };
      nx = count(hi.x - lo.x), ny = count(hi.y - lo.y), nz = count(hi.z - lo.z);
      if (static_cast<double>(nx) * static_cast<double>(ny) * static_cast<double>(nz) <=
          2.0 * static_cast<double>(n) + 64)
        break;
      cell *= 1.25;
    }
  }
  const double sx = static_cast<double>(nx) / std::max(hi.x - lo.x, 1e-300);
  const double sy = static_cast<double>(ny) / std::max(hi.y - lo.y, 1e-300);
  const double sz = static_cast<double>(nz) / std::max(hi.z - lo.z, 1e-300);
  const std::size_t n_cells = nx * ny * nz;
  auto cell_of = [&](const Vec3& p) {
    auto clamp = [](double u, std::size_t m) {
      const auto c = static_cast<std::ptrdiff_t>(u);
      return static_cast<std::size_t>(
          std::clamp<std::ptrdiff_t>(c, 0, static_cast<std::ptrdiff_t>(m) - 1));
    };
    return (clamp((p.z - lo.z) * sz, nz) * ny + clamp((p.y - lo.y) * sy, ny)) * nx +
           clamp((p.x - lo.x) * sx, nx);
  };
  // Counting sort by cell (z slowest: each thread's chunk is a horizontal slab).
  std::vector<std::uint32_t> cell_start(n_cells + 1, 0);
  std::vector<std::uint32_t> cell_index(n_old, kNone);
  for (std::size_t i = 0; i < n_old; ++i) {
    if (keep && !(*keep)[i]) continue;
    cell_index[i] = static_cast<std::uint32_t>(cell_of(x[i]));
    ++cell_start[cell_index[i] + 1];
  }
  for (std::size_t c = 0; c < n_cells; ++c) cell_start[c + 1] += cell_start[c];
  std::vector<std::uint32_t> order(n);  // new index -> old index
  {
    std::vector<std::uint32_t> fill(cell_start.begin(), cell_start.end() - 1);
    for (std::size_t i = 0; i < n_old; ++i)
      if (cell_index[i] != kNone) order[fill[cell_index[i]]++] = static_cast<std::uint32_t>(i);
  }
  for (auto* a : {&x, &v, &w, &f, &torque}) Permute(*a, order);
  Permute(radius, order);
  Permute(inv_mass, order);
  Permute(inv_inertia, order);
  Permute(id, order);
  Permute(material, order);
  x_ref = x;

  // New half list; partners in the own cell after i, and in the 13 forward cells.
  std::vector<std::uint32_t> old_row_start, old_neighbour;
  std::vector<Vec3> old_shear;
  std::vector<law::ContactMemory> old_memory;
  old_row_start.swap(row_start);
  old_neighbour.swap(neighbour);
  old_shear.swap(shear);
  old_memory.swap(memory);
  const bool carry_memory = exact() && old_memory.size() == old_neighbour.size();
  const std::size_t old_listed = listed_grains;
  // The history of the pair (a, b) of old indices, as seen from a: the spring and the exact
  // tally's memory (vectors flip with the pair's order, the normal force parts do not).
  auto carry_history = [&](std::uint32_t a, std::uint32_t b) {
    double sign = 1.0;
    if (a > b) std::swap(a, b), sign = -1.0;
    std::uint32_t slot = kNone;
    if (a < old_listed && b < old_listed)
      for (std::uint32_t k = old_row_start[a]; k < old_row_start[a + 1]; ++k)
        if (old_neighbour[k] == b) slot = k;
    shear.push_back(slot == kNone ? Vec3{} : old_shear[slot] * sign);
    if (!carry_memory) return;
    law::ContactMemory m = slot == kNone ? law::ContactMemory{} : old_memory[slot];
    m.normal *= sign, m.ft_spring *= sign, m.ft_damping *= sign, m.rolling_torque *= sign;
    memory.push_back(m);
  };
  struct Offset {
    std::ptrdiff_t dx, dy, dz;
  };
  std::vector<Offset> forward;
  for (std::ptrdiff_t dz = 0; dz <= 1; ++dz)
    for (std::ptrdiff_t dy = -1; dy <= 1; ++dy)
      for (std::ptrdiff_t dx = -1; dx <= 1; ++dx)
        if (dz > 0 || (dz == 0 && dy > 0) || (dz == 0 && dy == 0 && dx > 0))
          forward.push_back({dx, dy, dz});
  row_start.assign(n + 1, 0);
  neighbour.clear();
  shear.clear();
  neighbour.reserve(old_neighbour.size() + old_neighbour.size() / 8 + 16);
  shear.reserve(neighbour.capacity());
  if (carry_memory) memory.reserve(neighbour.capacity());
  const auto inx = static_cast<std::ptrdiff_t>(nx), iny = static_cast<std::ptrdiff_t>(ny),
             inz = static_cast<std::ptrdiff_t>(nz);
  for (std::ptrdiff_t cz = 0; cz < inz; ++cz)
    for (std::ptrdiff_t cy = 0; cy < iny; ++cy)
      for (std::ptrdiff_t cx = 0; cx < inx; ++cx) {
        const auto c = static_cast<std::size_t>((cz * iny + cy) * inx + cx);
        for (std::uint32_t i = cell_start[c]; i < cell_start[c + 1]; ++i) {
          const Vec3 xi = x[i];
          const double ri = radius[i];
          auto consider = [&](std::uint32_t j) {
            const double cut = ri + radius[j] + skin;
            if (Norm2(xi - x[j]) < cut * cut) {
              neighbour.push_back(j);
              carry_history(order[i], order[j]);
            }
          };
          for (std::uint32_t j = i + 1; j < cell_start[c + 1]; ++j) consider(j);
          for (const Offset& o : forward) {
            const std::ptrdiff_t ox = cx + o.dx, oy = cy + o.dy, oz = cz + o.dz;
            if (ox < 0 || oy < 0 || oz < 0 || ox >= inx || oy >= iny || oz >= inz) continue;
            const auto d = static_cast<std::size_t>((oz * iny + oy) * inx + ox);
            for (std::uint32_t j = cell_start[d]; j < cell_start[d + 1]; ++j) consider(j);
          }
          row_start[i + 1] = static_cast<std::uint32_t>(neighbour.size());
        }
      }
  listed_grains = n;
  std::vector<std::uint32_t>().swap(old_row_start);
  std::vector<std::uint32_t>().swap(old_neighbour);
  std::vector<Vec3>().swap(old_shear);
  std::vector<law::ContactMemory>().swap(old_memory);
  neighbour.shrink_to_fit();
  shear.shrink_to_fit();
  memory.shrink_to_fit();

  // Wall lists, carrying each grain's wall history over.
  std::vector<std::uint32_t> old_slot(n_old, kNone);
  for (WallData& wall : walls) {
    for (std::size_t k = 0; k < wall.grain.size(); ++k)
      old_slot[wall.grain[k]] = static_cast<std::uint32_t>(k);
    std::vector<std::uint32_t> grains;
    std::vector<Vec3> shears;
    std::vector<law::ContactMemory> memories;
    const bool carry_wall_memory = exact() && wall.memory.size() == wall.grain.size();
    if (wall.enabled) {
      const double dz = body_dz(wall.body);
      std::visit(
          [&](const auto& g) {
            for (std::uint32_t i = 0; i < n; ++i)
              if (Distance(g, x[i], dz).distance < radius[i] + skin) {
                grains.push_back(i);
                const std::uint32_t slot = old_slot[order[i]];
                shears.push_back(slot == kNone ? Vec3{} : wall.shear[slot]);
                if (carry_wall_memory)
                  memories.push_back(slot == kNone ? law::ContactMemory{} : wall.memory[slot]);
              }
          },
          wall.geometry);
    }
    for (std::uint32_t g : wall.grain) old_slot[g] = kNone;
    wall.grain.swap(grains);
    wall.shear.swap(shears);
    wall.memory.swap(memories);
  }
  for (auto& b : bodies) b.z_at_rebuild = b.state.z_m;
  wall_moved = 0;

  partition_threads();
  if (tallies_on) contact_counts.assign(n, 0);
  ++rebuilds;
  list_dirty = false;
}

// Thread chunks balanced by work (listed pairs plus a share for the grain itself); a function of
// the list only, so a restored list gives the same chunks. Each thread writes forces on grains of
// its own chunk directly and on later grains into its ghost buffer, summed in thread order
// afterwards.
void Engine::Impl::partition_threads() {
  const std::size_t n = listed_grains;
  const int nt = threads();
  scratch.resize(static_cast<std::size_t>(nt));
  chunk.assign(static_cast<std::size_t>(nt) + 1, static_cast<std::uint32_t>(n));
  chunk[0] = 0;
  const double total = static_cast<double>(neighbour.size()) + 2.0 * static_cast<double>(n);
  std::uint32_t i = 0;
  for (int t = 1; t < nt; ++t) {
    const double target = total * t / nt;
    while (i < n && static_cast<double>(row_start[i]) + 2.0 * i < target) ++i;
    chunk[static_cast<std::size_t>(t)] = i;
  }
  for (int t = 0; t < nt; ++t) {
    const std::uint32_t end = chunk[static_cast<std::size_t>(t) + 1];
    std::uint32_t max_j = 0;
    bool any = false;
    for (std::uint32_t a = chunk[static_cast<std::size_t>(t)]; a < end; ++a)
      for (std::uint32_t k = row_start[a]; k < row_start[a + 1]; ++k)
        if (neighbour[k] >= end) max_j = std::max(max_j, neighbour[k]), any = true;
    const std::size_t ghosts = any ? max_j + 1 - end : 0;
    auto& s = scratch[static_cast<std::size_t>(t)];
    s.ghost_force.assign(ghosts, {});
    s.ghost_torque.assign(ghosts, {});
    s.wall_force.assign(walls.size(), {});
  }
  for (auto& wall : walls) {
    wall.thread_begin.assign(static_cast<std::size_t>(nt) + 1, 0);
    for (int t = 0; t <= nt; ++t)
      wall.thread_begin[static_cast<std::size_t>(t)] =
          static_cast<std::uint32_t>(std::lower_bound(wall.grain.begin(), wall.grain.end(),
                                                      chunk[static_cast<std::size_t>(t)]) -
                                     wall.grain.begin());
    wall.thread_begin[static_cast<std::size_t>(nt)] = static_cast<std::uint32_t>(wall.grain.size());
  }
}

// ------------------------------------------------------------------------------------------------
// Velocity Verlet (LIGGGHTS nve/sphere): half kick, drift, forces, half kick.

void Engine::Impl::integrate_first() {
  const double dt = settings.dt_s, half = 0.5 * dt;
  const Vec3 g = settings.gravity;
  const int nt = threads();
  const bool tally = tallies_on;
#pragma omp parallel num_threads(nt)
  {
    const int t = ThreadId();
    ThreadScratch& s = scratch[static_cast<std::size_t>(t)];
    double max_d2 = 0, work = 0;
    const std::uint32_t end = chunk[static_cast<std::size_t>(t) + 1];
    for (std::uint32_t i = chunk[static_cast<std::size_t>(t)]; i < end; ++i) {
      v[i] += half * (f[i] * inv_mass[i] + g);
      x[i] += dt * v[i];
      w[i] += (half * inv_inertia[i]) * torque[i];
      max_d2 = std::max(max_d2, Norm2(x[i] - x_ref[i]));
      if (tally) work += Dot(g, v[i]) / inv_mass[i];
    }
    s.max_disp2 = max_d2;
    s.sum_a = work * dt;
  }
  double max_d2 = 0;
  for (const auto& s : scratch) {
    max_d2 = std::max(max_d2, s.max_disp2);
    if (tally) tallies.work_gravity_J += s.sum_a;
  }
  for (auto& b : bodies) {
    if (b.spec.fixed) continue;
    const double force = b.state.contact_force_N + b.spec.load_N + b.spec.mass_kg * g.z;
    b.state.velocity_m_s += half * force / b.spec.mass_kg;
    const double dz = dt * b.state.velocity_m_s;
    b.state.z_m += dz;
    if (tally) {
      tallies.work_gravity_J += b.spec.mass_kg * g.z * dz;
      tallies.work_load_J += b.spec.load_N * dz;
    }
    wall_moved = std::max(wall_moved, std::abs(b.state.z_m - b.z_at_rebuild));
  }
  const double max_d = std::sqrt(max_d2);
  if (2 * max_d > settings.skin_m || max_d + wall_moved > settings.skin_m) list_dirty = true;
}

void Engine::Impl::second_kick(int t) {
  const double half = 0.5 * settings.dt_s;
  const Vec3 g = settings.gravity;
  const std::uint32_t begin = chunk[static_cast<std::size_t>(t)];
  const std::uint32_t end = chunk[static_cast<std::size_t>(t) + 1];
  std::uint32_t bad = kNone;
  for (std::uint32_t i = begin; i < end; ++i) {
    v[i] += half * (f[i] * inv_mass[i] + g);
    w[i] += (half * inv_inertia[i]) * torque[i];
    const double probe =
        x[i].x + x[i].y + x[i].z + v[i].x + v[i].y + v[i].z + w[i].x + w[i].y + w[i].z;
    if (!std::isfinite(probe) && bad == kNone) bad = i;
  }
  scratch[static_cast<std::size_t>(t)].first_bad = bad;
}

void Engine::Impl::finish_bodies() {
  const double half = 0.5 * settings.dt_s;
  for (auto& b : bodies) {
    if (b.spec.fixed) continue;
    const double force =
        b.state.contact_force_N + b.spec.load_N + b.spec.mass_kg * settings.gravity.z;
    b.state.velocity_m_s += half * force / b.spec.mass_kg;
  }
}

void Engine::Impl::check_watchdogs_after_forces() {
  double excess = -std::numeric_limits<double>::infinity();
  for (const auto& s : scratch) excess = std::max(excess, s.overlap_excess);
  if (excess > 0) {
    // Rare path: find the pair or wall contact responsible.
    const double frac = settings.max_overlap_fraction;
    for (std::size_t i = 0; i < x.size(); ++i)
      for (std::uint32_t k = row_start[i]; k < row_start[i + 1]; ++k) {
        const std::uint32_t j = neighbour[k];
        const double delta = radius[i] + radius[j] - Norm(x[i] - x[j]);
        if (delta - frac * std::min(radius[i], radius[j]) > 0)
          throw RunError(fmt::format(
              "DEM watchdog: overlap {:.4g} m between {} and grain id {} exceeds {} of the smaller "
              "radius; the step is too large for the impact speeds, or the grains were inserted "
              "overlapping",
              delta, where(i), id[j], frac));
      }
    for (std::size_t wi = 0; wi < walls.size(); ++wi)
      for (std::uint32_t i : walls[wi].grain) {
        const double dz = body_dz(walls[wi].body);
        const double d = std::visit([&](const auto& g) { return Distance(g, x[i], dz).distance; },
                                    walls[wi].geometry);
        if (radius[i] - d - frac * radius[i] > 0)
          throw RunError(fmt::format(
              "DEM watchdog: overlap {:.4g} m of {} with wall {} exceeds {} of its radius",
              radius[i] - d, where(i), wi, frac));
      }
  }
}

void Engine::Impl::compute_contact_counts() {
  contact_counts.assign(x.size(), 0);
  for (std::size_t i = 0; i < x.size(); ++i)
    for (std::uint32_t k = row_start[i]; k < row_start[i + 1]; ++k) {
      const std::uint32_t j = neighbour[k];
      const double rs = radius[i] + radius[j];
      if (Norm2(x[i] - x[j]) < rs * rs) ++contact_counts[i], ++contact_counts[j];
    }
  for (const auto& wall : walls) {
    if (!wall.enabled) continue;
    const double dz = body_dz(wall.body);
    std::visit(
        [&](const auto& g) {
          for (std::uint32_t i : wall.grain)
            if (Distance(g, x[i], dz).distance < radius[i]) ++contact_counts[i];
        },
        wall.geometry);
  }
}

StepCheck Engine::Impl::check_step() const {
  StepCheck c;
  c.rayleigh_time_s = std::numeric_limits<double>::infinity();
  c.hertz_time_s = std::numeric_limits<double>::infinity();
  const double speed = settings.expected_impact_speed_m_s;
  const std::size_t nm = materials.size();
  for (std::size_t i = 0; i < x.size(); ++i) {
    const Material& m = materials[material[i]];
    const double mass = 1.0 / inv_mass[i];
    const double density = mass / (4.0 / 3.0 * std::numbers::pi * std::pow(radius[i], 3));
    c.rayleigh_time_s = std::min(c.rayleigh_time_s, RayleighTime(m, radius[i], density));
    const ContactConstants& same = pair[material[i] * nm + material[i]];
    c.hertz_time_s =
        std::min(c.hertz_time_s, HertzTime(same.e_star, radius[i] / 2, mass / 2, speed));
    for (const auto& wall : walls)
      c.hertz_time_s = std::min(
          c.hertz_time_s, HertzTime(wall.constants[material[i]].e_star, radius[i], mass, speed));
  }
  const double dt = settings.dt_s;
  c.fraction_of_rayleigh = dt / c.rayleigh_time_s;
  c.fraction_of_hertz = dt / c.hertz_time_s;
  c.accepted = c.fraction_of_rayleigh <= settings.max_fraction_of_rayleigh &&
               c.fraction_of_hertz <= settings.max_fraction_of_hertz;
  c.message = fmt::format(
      "time step {:.4g} s is {:.1f} % of the Rayleigh time {:.4g} s (limit {:.0f} %) and {:.1f} % "
      "of "
      "the Hertz collision time {:.4g} s at {:.3g} m/s (limit {:.0f} %)",
      dt, 100 * c.fraction_of_rayleigh, c.rayleigh_time_s, 100 * settings.max_fraction_of_rayleigh,
      100 * c.fraction_of_hertz, c.hertz_time_s, speed, 100 * settings.max_fraction_of_hertz);
  if (!c.accepted) {
    const double limit = std::min(settings.max_fraction_of_rayleigh * c.rayleigh_time_s,
                                  settings.max_fraction_of_hertz * c.hertz_time_s);
    c.message += fmt::format(
        "; refused: use dt <= {:.4g} s (or a softer material / larger grains), or force the step "
        "explicitly",
        limit);
  }
  return c;
}

// ------------------------------------------------------------------------------------------------
// Engine

Engine::Engine(const Settings& settings) : impl_(std::make_unique<Impl>()) {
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
    w.shear.clear();
    w.memory.clear();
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
  if (m.x.size() >= kNone - 1) bad("too many grains");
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
  impl_->settings.threads = std::max(1, threads);
  impl_->list_dirty = true;  // re-partition the chunks
}
void Engine::set_gravity(const Vec3& g) { impl_->settings.gravity = g; }
void Engine::enable_tallies(bool on, TallyMode mode) {
  Impl& m = *impl_;
  const bool was_exact = m.exact();
  m.tallies_on = on;
  m.tally_mode = mode;
  m.constants_dirty = true;
  if (was_exact != m.exact()) {  // memories are allocated (unprimed) or freed
    std::vector<law::ContactMemory>().swap(m.memory);
    for (auto& wall : m.walls) std::vector<law::ContactMemory>().swap(wall.memory);
    m.memory_primed = false;
  }
}
void Engine::reset_tallies() {
  // The state parts (elastic energies, stress sum) describe the last step and stay.
  Tallies kept;
  const Tallies& t = impl_->tallies;
  kept.elastic_normal_J = t.elastic_normal_J;
  kept.elastic_tangential_J = t.elastic_tangential_J;
  kept.stress_sum = t.stress_sum;
  impl_->tallies = kept;
}
void Engine::set_stress_region(const StressRegion& region) { impl_->region = region; }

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
    (m.*m.force_fn_setup)(0.0, false);  // forces of the current state; histories untouched
    m.check_watchdogs_after_forces();
    m.forces_valid = true;
  }
  m.integrate_first();
  m.time += m.settings.dt_s;
  ++m.steps;
  for (std::size_t wi = 0; wi < m.walls.size(); ++wi)
    if (m.walls[wi].enabled && m.time >= m.walls[wi].off_time_s)
      set_wall_enabled(static_cast<int>(wi), false);
  if (m.list_dirty) m.rebuild(nullptr);
  m.ensure_memory();
  (m.*m.force_fn)(m.settings.dt_s, true);
  m.finish_bodies();
  for (const auto& s : m.scratch)
    if (s.first_bad != kNone)
      throw RunError("DEM watchdog: non-finite position or velocity of " + m.where(s.first_bad));
  m.check_watchdogs_after_forces();
  m.forces_valid = true;
  if (m.tallies_on) m.compute_contact_counts();
  if (m.settings.watchdog_every > 0 &&
      m.steps % static_cast<std::uint64_t>(m.settings.watchdog_every) == 0) {
    const double vmax2 = m.settings.max_speed_m_s * m.settings.max_speed_m_s;
    for (std::size_t i = 0; i < m.x.size(); ++i)
      if (Norm2(m.v[i]) > vmax2)
        throw RunError(fmt::format("DEM watchdog: speed {:.4g} m/s of {} exceeds {} m/s",
                                   Norm(m.v[i]), m.where(i), m.settings.max_speed_m_s));
    const double ke = kinetic_energy_J();
    if (ke > m.settings.max_kinetic_energy_J) {
      std::size_t fastest = 0;
      for (std::size_t i = 0; i < m.x.size(); ++i)
        if (Norm2(m.v[i]) > Norm2(m.v[fastest])) fastest = i;
      throw RunError(fmt::format(
          "DEM watchdog: kinetic energy {:.4g} J exceeds {:.4g} J; fastest is {} at {:.4g} m/s", ke,
          m.settings.max_kinetic_energy_J, m.where(fastest), Norm(m.v[fastest])));
    }
  }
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
std::span<const std::uint16_t> Engine::contact_counts() const { return impl_->contact_counts; }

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
  const double c = m.settings.dt_s * m.settings.dt_s / 8.0;
  const Vec3 g = m.settings.gravity;
  double e = kinetic_energy_J();
  for (std::size_t i = 0; i < m.x.size(); ++i) {
    const Vec3 total = m.f[i] + g * (1.0 / m.inv_mass[i]);
    e -= c * (Norm2(total) * m.inv_mass[i] + Norm2(m.torque[i]) * m.inv_inertia[i]);
  }
  for (const auto& b : m.bodies) {
    if (b.spec.fixed) continue;
    const double force = b.state.contact_force_N + b.spec.load_N + b.spec.mass_kg * g.z;
    e -= c * force * force / b.spec.mass_kg;
  }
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
std::uint64_t Engine::list_rebuilds() const { return impl_->rebuilds; }

std::size_t Engine::allocated_bytes() const {
  const Impl& m = *impl_;
  std::size_t b = Bytes(m.x) + Bytes(m.v) + Bytes(m.w) + Bytes(m.f) + Bytes(m.torque) +
                  Bytes(m.x_ref) + Bytes(m.radius) + Bytes(m.inv_mass) + Bytes(m.inv_inertia) +
                  Bytes(m.id) + Bytes(m.material) + Bytes(m.row_start) + Bytes(m.neighbour) +
                  Bytes(m.shear) + Bytes(m.memory) + Bytes(m.contact_counts) + Bytes(m.chunk) +
                  Bytes(m.pair);
  for (const auto& wall : m.walls)
    b += Bytes(wall.grain) + Bytes(wall.shear) + Bytes(wall.memory) + Bytes(wall.constants) +
         sizeof(WallData);
  for (const auto& s : m.scratch)
    b += Bytes(s.ghost_force) + Bytes(s.ghost_torque) + Bytes(s.wall_force) + sizeof(ThreadScratch);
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
      if (p == a && q == b) return m.shear[k];
      if (p == b && q == a) return -m.shear[k];
    }
  return {};
}

EngineState Engine::save_state() const {
  const Impl& m = *impl_;
  EngineState s;
  s.time_s = m.time, s.steps = m.steps, s.next_id = m.next_id, s.rebuilds = m.rebuilds;
  s.x = m.x, s.v = m.v, s.w = m.w, s.f = m.f, s.torque = m.torque, s.x_ref = m.x_ref;
  s.radius = m.radius, s.inv_mass = m.inv_mass, s.inv_inertia = m.inv_inertia;
  s.id = m.id, s.material = m.material;
  if (!m.list_dirty && m.listed_grains == m.x.size()) {
    s.row_start = m.row_start, s.neighbour = m.neighbour, s.shear = m.shear;
  }
  for (const auto& wall : m.walls) {
    s.wall_grain.push_back(wall.grain);
    s.wall_shear.push_back(wall.shear);
    s.wall_enabled.push_back(wall.enabled ? 1 : 0);
    s.wall_off_time_s.push_back(wall.off_time_s);
    s.wall_force.push_back(wall.force);
  }
  for (const auto& b : m.bodies) {
    s.bodies.push_back(b.state);
    s.body_z_at_rebuild.push_back(b.z_at_rebuild);
  }
  s.tallies = m.tallies;
  s.wall_moved_m = m.wall_moved;
  s.forces_valid = m.forces_valid && !s.row_start.empty();
  return s;
}

void Engine::restore_state(const EngineState& s) {
  Impl& m = *impl_;
  const std::size_t n = s.x.size();
  for (std::size_t len :
       {s.v.size(), s.w.size(), s.f.size(), s.torque.size(), s.x_ref.size(), s.radius.size(),
        s.inv_mass.size(), s.inv_inertia.size(), s.id.size(), s.material.size()})
    if (len != n) throw InputError("DEM restore_state: grain arrays differ in length");
  if (s.wall_grain.size() != m.walls.size() || s.bodies.size() != m.bodies.size())
    throw InputError(fmt::format(
        "DEM restore_state: the state has {} walls and {} bodies, the engine {} and {} (restore on "
        "an engine set up like the one saved)",
        s.wall_grain.size(), s.bodies.size(), m.walls.size(), m.bodies.size()));
  for (auto mat : s.material)
    if (mat >= m.materials.size()) throw InputError("DEM restore_state: unknown material index");
  const bool has_list = !s.row_start.empty();
  if (has_list && (s.row_start.size() != n + 1 || s.neighbour.size() != s.shear.size() ||
                   s.row_start.back() != s.neighbour.size()))
    throw InputError("DEM restore_state: inconsistent neighbour list");
  m.time = s.time_s, m.steps = s.steps, m.next_id = s.next_id, m.rebuilds = s.rebuilds;
  m.x = s.x, m.v = s.v, m.w = s.w, m.f = s.f, m.torque = s.torque, m.x_ref = s.x_ref;
  m.radius = s.radius, m.inv_mass = s.inv_mass, m.inv_inertia = s.inv_inertia;
  m.id = s.id, m.material = s.material;
  for (std::size_t wi = 0; wi < m.walls.size(); ++wi) {
    m.walls[wi].grain = s.wall_grain[wi];
    m.walls[wi].shear = s.wall_shear[wi];
    m.walls[wi].enabled = s.wall_enabled[wi] != 0;
    m.walls[wi].off_time_s = s.wall_off_time_s[wi];
    m.walls[wi].force = s.wall_force[wi];
  }
  for (std::size_t b = 0; b < m.bodies.size(); ++b) m.bodies[b].state = s.bodies[b];
  m.tallies = s.tallies;
  // The exact tally's memories are not part of the state: the first step after a restore only
  // records the forces (its work is not tallied).
  std::vector<law::ContactMemory>().swap(m.memory);
  for (auto& wall : m.walls) std::vector<law::ContactMemory>().swap(wall.memory);
  m.memory_primed = false;
  m.max_radius = 0;
  for (double r : m.radius) m.max_radius = std::max(m.max_radius, r);
  if (m.constants_dirty) m.refresh_constants();
  if (has_list) {
    m.row_start = s.row_start, m.neighbour = s.neighbour, m.shear = s.shear;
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
    m.shear.clear();
    m.list_dirty = true;
    m.forces_valid = false;
  }
  if (m.tallies_on) m.compute_contact_counts();
  m.step_checked = false;
}

}  // namespace silotwin::dem
