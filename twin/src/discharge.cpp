// The discharge of Simulation (simulation.hpp): the opening, the grains crossing the base and
// leaving, the observables sampled, the snapshots and the stop rule.
#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "silotwin/core/progress.hpp"
#include "simulation.hpp"

namespace silotwin::twin {

namespace {

using dem::Vec3;

constexpr double kScan_s = 2e-5;  // crossings looked for this often (interpolated within)
// Removing grains rebuilds the neighbour list, and through the orifice a grain leaves every few
// steps: removed at once, they rebuilt the list at every scan (38 % of a discharge's time, perf).
// So the fallen grains, free and a diameter below the base, fall on until the list has used this
// much of its skin and would soon be rebuilt anyway (their own fall uses it up within ~100 steps).
constexpr double kRemoveAtSkinUsed = 0.75;
constexpr double kPistonStill_mm_s = 1.0;  // "landed": slower than this for [run] stall_s
// "Landed" also when the piston's face is this many parcel diameters above the base: what is left
// under it is the flat base's dead zone, two or three layers that hardly flow, and the whole load
// presses through the few grains of the last ones (with softened contacts their overlaps soon pass
// the watchdog's limit: seen at h = 2.2-2.5 d in the 12 mm scenes).
constexpr double kLandedLayers = 3.0;

double ElasticEnergy(const dem::Tallies& t) { return t.elastic_normal_J + t.elastic_tangential_J; }
double WorkIn(const dem::Tallies& t) { return t.work_gravity_J + t.work_load_J; }

}  // namespace

bool Simulation::discharge() {
  t_.engine.set_balance_interval(s_.run.balance_every);
  if (b_.t_open_s == 0) open_orifice();
  engine_bytes_ = static_cast<double>(t_.engine.allocated_bytes()) /
                  static_cast<double>(std::max<std::size_t>(1, t_.engine.size()));
  const auto scan_every = static_cast<std::uint64_t>(std::max(1.0, std::round(kScan_s / dt_)));
  Progress progress("discharge", s_.run.duration_s);
  const auto start = Clock::now();
  const double ps_start = cost_[2].particle_steps;
  if (since_open() >= b_.next_sample_s) sample();
  while (true) {
    if (interrupted()) return false;
    checkpoint_if_due();
    if (s_.snapshots.interval_s > 0 && t_.engine.time_s() >= b_.next_snapshot_s) snapshot();
    // A sample after this step reads the energy balance: have the engine evaluate it (the
    // engine's time after the step is time + dt, rounded as here).
    if (t_.engine.time_s() + t_.engine.dt_s() - b_.t_open_s + 1e-12 >= b_.next_sample_s)
      t_.engine.request_balance();
    step();
    accumulate_pressures();
    if (t_.engine.step_count() % scan_every == 0) {
      scan_crossings();
      if (t_.engine.skin_used() >= kRemoveAtSkinUsed) remove_fallen();
    }
    if (since_open() + 1e-12 >= b_.next_sample_s) {
      scan_crossings();
      sample();
      const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
      const double rate = elapsed > 0 ? (cost_[2].particle_steps - ps_start) / elapsed : 0;
      const double t = since_open();
      const double eta = t > 0 ? elapsed * (s_.run.duration_s - t) / t : 0;
      progress.update(
          t, fmt::format("t = {:.3f} s, {:.3g} particle-steps/s, {} grains left, "
                         "ETA <= {:.0f} s",
                         t, rate, static_cast<long long>(rec_.samples().back().N_in_silo), eta));
      if (stop_rule_met()) break;
    }
  }
  progress.finish();
  book_wall_time();
  b_.phase = Phase::kDone;
  return true;
}

// The stress tally's region: the column below h (b_.column_h_m) inside the tube.
void Simulation::set_stress_region() {
  dem::StressRegion region;
  region.radius = tube_radius_;
  region.z_min = 0;
  region.z_max = b_.column_h_m;
  t_.engine.set_stress_region(region);
}

// Swaps the plug for the base plate and takes the energy baseline one step later, so that the
// energy the plug's contacts held (released by removing it, not by the flow) is not counted.
void Simulation::open_orifice() {
  t_.engine.set_wall_enabled(t_.plug, false);
  t_.engine.set_wall_enabled(t_.base, true);
  if (o_.energy_balance) t_.engine.enable_tallies(true, EnergyTally(o_));
  b_.column_h_m = s_.piston.present
                      ? t_.engine.body(t_.piston).z_m
                      : FreeSurface_m(t_.engine, tube_radius_, 2 * s_.parcel_diameter_m());
  set_stress_region();
  step();
  b_.t_open_s = t_.engine.time_s();
  b_.ke0 = t_.engine.verlet_kinetic_energy_J();
  b_.el0 = ElasticEnergy(t_.engine.tallies());
  t_.engine.reset_tallies();
  b_.parcels_at_open = t_.engine.size();
  b_.packing = MeasureColumnPacking(t_.engine, tube_radius_, b_.column_h_m, s_.parcel_diameter_m());
  b_.next_sample_s = 0;
  b_.last_sample_t = 0;
  b_.next_snapshot_s = t_.engine.time_s();
  b_.last_crossing_s = 0;
  spdlog::info("orifice opened: {} parcels, column {:.2f} mm, packing fraction {:.3f}",
               b_.parcels_at_open, 1e3 * b_.column_h_m, b_.packing.solid_fraction);
}

void Simulation::scan_crossings() {
  const auto x = t_.engine.positions();
  const auto v = t_.engine.velocities();
  const auto ids = t_.engine.ids();
  const double now = since_open();
  for (std::size_t i = 0; i < t_.engine.size(); ++i) {
    if (x[i].z >= 0) continue;
    if (std::find(b_.counted.begin(), b_.counted.end(), ids[i]) != b_.counted.end()) continue;
    // Crossed since the last scan: back to the crossing along the current velocity.
    double t_cross = now;
    if (v[i].z < 0) t_cross = std::max(now - kScan_s, now - x[i].z / v[i].z);
    rec_.add_crossing(t_cross);
    b_.counted.push_back(ids[i]);
    b_.last_crossing_s = std::max(b_.last_crossing_s, t_cross);
  }
}

// Grains a diameter below the base that touch nothing have left the silo: removed, their kinetic
// energy booked as carried out. Waiting until a falling grain is free keeps the energy balance
// exact: a removed contact would take its elastic energy and its last step's work with it. A
// grain still touching another ten diameters below the base goes anyway (never seen; the
// leak would be that contact's energy).
void Simulation::remove_fallen() {
  const double depth = -s_.parcel_diameter_m(), last_depth = 10 * depth;
  bool any = false;
  for (const Vec3& p : t_.engine.positions()) any = any || p.z < depth;
  if (!any) return;
  const auto w = t_.engine.angular_velocities();
  const auto f = t_.engine.forces();
  const auto contacts = t_.engine.contact_counts();
  const Vec3 g = t_.engine.settings().gravity;
  const double c = t_.engine.dt_s() * t_.engine.dt_s() / 8;
  double ke = 0;
  std::vector<dem::GrainId> gone;
  t_.engine.remove_grains_if([&](const dem::GrainView& v) {
    if (v.position.z >= depth) return false;
    const bool touching = v.index < contacts.size() && contacts[v.index] > 0;
    if (touching && v.position.z >= last_depth) return false;
    const double m = t_.engine.mass(v.index);
    // Rotational energy of a solid sphere: 1/2 (2/5 m r^2) w^2. The balance counts the kinetic
    // energy velocity Verlet conserves (verlet_kinetic_energy_J): less dt^2/8 |F|^2/m, F the
    // grain's total force (its weight, once free).
    ke += 0.5 * m * dem::Norm2(v.velocity) +
          0.2 * m * v.radius_m * v.radius_m * dem::Norm2(w[v.index]) -
          c * dem::Norm2(f[v.index] + g * m) / m;
    gone.push_back(v.id);
    return true;
  });
  b_.removed_ke += ke;
  std::erase_if(b_.counted, [&](dem::GrainId id) {
    return std::find(gone.begin(), gone.end(), id) != gone.end();
  });
}

// Bottom pressure: the grains' vertical force on the base over A_s. Mean pressure: tr S / (3 V) of
// the contact stress sum S over the grains in the column region, V = A_s h.
void Simulation::accumulate_pressures() {
  const dem::Tallies& tal = t_.engine.tallies();
  b_.p_bottom_sum += -t_.engine.wall_force(t_.base).z / area_;
  b_.avg_steps += 1;
  // The stress sum is a tally, of the steps that evaluate it ([run] balance_every).
  if (o_.energy_balance && t_.engine.tallies_current()) {
    b_.p_mean_sum +=
        (tal.stress_sum[0] + tal.stress_sum[4] + tal.stress_sum[8]) / (3 * area_ * b_.column_h_m);
    b_.mean_steps += 1;
  }
}

void Simulation::sample() {
  const double t = since_open();
  const dem::Tallies& tal = t_.engine.tallies();
  Sample smp;
  smp.t_s = t;
  const bool piston = s_.piston.present;
  const dem::BodyState body = t_.engine.body(t_.piston);
  const double h =
      piston ? body.z_m : FreeSurface_m(t_.engine, tube_radius_, 2 * s_.parcel_diameter_m());
  smp.h_mm = 1e3 * h;
  smp.N_in_silo =
      static_cast<double>(t_.engine.size() - b_.counted.size()) * s_.grains_per_parcel();
  smp.piston_z_mm = piston ? 1e3 * body.z_m : std::nan("");
  smp.piston_v_mm_s = piston ? 1e3 * body.velocity_m_s : std::nan("");
  if (b_.avg_steps == 0) accumulate_pressures();  // the first sample: this step's values
  smp.P_bottom_Pa = b_.p_bottom_sum / b_.avg_steps;
  smp.P_mean_Pa = b_.mean_steps > 0 ? b_.p_mean_sum / b_.mean_steps : 0.0;
  const double span = t - b_.last_sample_t;
  const double dissipated = tal.total_dissipated_J(), work = WorkIn(tal);
  smp.W_D_W = span > 0 ? (dissipated - b_.last_dissipated) / span : 0.0;
  smp.W_in_W = span > 0 ? (work - b_.last_work) / span : 0.0;
  smp.E_kin_J = t_.engine.kinetic_energy_J();
  smp.E_el_J = ElasticEnergy(tal);
  rec_.add_sample(smp);
  b_.last_sample_t = t;
  b_.last_dissipated = dissipated;
  b_.last_work = work;
  b_.p_bottom_sum = b_.p_mean_sum = b_.avg_steps = b_.mean_steps = 0;
  // The column for the next interval's mean pressure.
  b_.column_h_m = std::max(h, s_.parcel_diameter_m());
  set_stress_region();
  b_.next_sample_s += s_.output.interval_s;
}

void Simulation::snapshot() {
  GrainFrame f;
  f.time_s = t_.engine.time_s();
  const auto x = t_.engine.positions();
  const auto v = t_.engine.velocities();
  const auto r = t_.engine.radii();
  const auto ids = t_.engine.ids();
  const auto contacts = t_.engine.contact_counts();
  for (std::size_t i = 0; i < t_.engine.size(); ++i) {
    f.position.insert(f.position.end(), {x[i].x, x[i].y, x[i].z});
    f.velocity.insert(f.velocity.end(), {v[i].x, v[i].y, v[i].z});
    f.radius.push_back(r[i]);
    f.id.push_back(static_cast<std::int64_t>(ids[i]));
    f.contacts.push_back(i < contacts.size() ? contacts[i] : 0);
  }
  if (s_.piston.present) {
    const dem::BodyState b = t_.engine.body(t_.piston);
    f.piston = GrainFrame::Piston{b.z_m, b.velocity_m_s, 0.5e-3 * s_.experiment.piston.diameter_mm};
  }
  snapshots_.write(f);
  b_.next_snapshot_s += s_.snapshots.interval_s;
}

bool Simulation::stop_rule_met() {
  const double t = since_open();
  if (t_.engine.size() == 0) {
    stop_reason_ = "every grain has left the silo";
    return true;
  }
  if (t >= s_.run.duration_s) {
    stop_reason_ = fmt::format("duration reached ({:g} s)", s_.run.duration_s);
    return true;
  }
  if (o_.stop_below_h_mm && !rec_.samples().empty() &&
      rec_.samples().back().h_mm < *o_.stop_below_h_mm) {
    if (b_.below_stop_h_since_s < 0) b_.below_stop_h_since_s = t;
    if (t - b_.below_stop_h_since_s >= 0.5 * s_.output.Q_window_s) {
      stop_reason_ = fmt::format("h below {:g} mm for half a Q window", *o_.stop_below_h_mm);
      return true;
    }
  }
  switch (s_.run.until) {
    case StopRule::kTime:
      return false;
    case StopRule::kEmpty:
      if (t - b_.last_crossing_s >= s_.run.stall_s) {
        stop_reason_ = fmt::format("empty: no grain crossed the base for {:g} s", s_.run.stall_s);
        return true;
      }
      return false;
    case StopRule::kPistonLanded:
      return piston_landed(t);
  }
  return false;
}

bool Simulation::piston_landed(double t) {
  const dem::BodyState piston = t_.engine.body(t_.piston);
  if (piston.z_m < kLandedLayers * s_.parcel_diameter_m()) {
    stop_reason_ = fmt::format(
        "piston landed: its face is {:.2f} mm above the base, under "
        "{:g} grain diameters (the dead zone left)",
        1e3 * piston.z_m, kLandedLayers);
    return true;
  }
  const double v = std::abs(1e3 * piston.velocity_m_s);
  if (v >= kPistonStill_mm_s) {
    b_.piston_still_since_s = -1;
  } else if (b_.piston_still_since_s < 0) {
    b_.piston_still_since_s = t;
  } else if (t - b_.piston_still_since_s >= s_.run.stall_s) {
    stop_reason_ = fmt::format("piston landed: slower than {:g} mm/s for {:g} s", kPistonStill_mm_s,
                               s_.run.stall_s);
    return true;
  }
  return false;
}

EnergyBalance Simulation::balance() const {
  EnergyBalance e;
  if (b_.t_open_s == 0) return e;
  const dem::Tallies& t = t_.engine.tallies();
  e.work_in_J = WorkIn(t);
  e.dissipated_J = t.total_dissipated_J();
  e.delta_kinetic_J = t_.engine.verlet_kinetic_energy_J() - b_.ke0;
  e.delta_elastic_J = ElasticEnergy(t) - b_.el0;
  e.removed_kinetic_J = b_.removed_ke;
  return e;
}

}  // namespace silotwin::twin
