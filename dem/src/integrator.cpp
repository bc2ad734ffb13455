// Velocity Verlet (LIGGGHTS nve/sphere): half kick, drift, forces, half kick; the bodies with the
// grains; the watchdogs and the step check.
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <variant>

#include <fmt/format.h>

#include "engine_impl.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::dem {

namespace {
double HertzTime(double e_star, double reff, double meff, double speed) {
  return 2.87 * std::pow(meff * meff / (reff * e_star * e_star * speed), 0.2);
}
}  // namespace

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

// First half kick and drift, grains in parallel (each thread its chunk), then the bodies.
void Engine::Impl::integrate_first() {
  const double dt = settings.dt_s, half = 0.5 * dt;
  const Vec3 g = settings.gravity;
  const bool tally = tallies_on, mark = tally && evaluating;
  if (tally) in_stress_region.resize(x.size());
  team().run([&](int t) {
    ThreadScratch& s = scratch[static_cast<std::size_t>(t)];
    double max_d2 = 0, work = 0;
    const std::uint32_t begin = chunk[static_cast<std::size_t>(t)];
    const std::uint32_t end = chunk[static_cast<std::size_t>(t) + 1];
    for (std::uint32_t i = begin; i < end; ++i) {
      v[i] += half * (f[i] * inv_mass[i] + g);
      x[i] += dt * v[i];
      w[i] += (half * inv_inertia[i]) * torque[i];
      max_d2 = std::max(max_d2, Norm2(x[i] - x_ref[i]));
      if (tally) work += Dot(g, v[i]) / inv_mass[i];
    }
    if (mark) mark_stress_region(begin, end);
    s.max_disp2 = max_d2;
    s.work = work * dt;
  });
  double max_d2 = 0, work_gravity = 0, work_load = 0;
  for (const auto& s : scratch) {
    max_d2 = std::max(max_d2, s.max_disp2);
    work_gravity += s.work;
  }
  for (auto& b : bodies) {
    if (b.spec.fixed) continue;
    const double force = b.state.contact_force_N + b.spec.load_N + b.spec.mass_kg * g.z;
    b.state.velocity_m_s += half * force / b.spec.mass_kg;
    const double dz = dt * b.state.velocity_m_s;
    b.state.z_m += dz;
    work_gravity += b.spec.mass_kg * g.z * dz;
    work_load += b.spec.load_N * dz;
    wall_moved = std::max(wall_moved, std::abs(b.state.z_m - b.z_at_rebuild));
  }
  if (tally) {  // kBalance between evaluations: booked by the next evaluated step
    pending_work_gravity += work_gravity, pending_work_load += work_load;
    if (evaluating) book_pending_work();
  }
  const double max_d = std::sqrt(max_d2);
  if (2 * max_d > settings.skin_m || max_d + wall_moved > settings.skin_m) list_dirty = true;
}

// Second half kick of thread t's chunk (inside the force evaluation's parallel region), with the
// check for non-finite state and, for kBalance, the chunk's velocity-Verlet kinetic energy.
void Engine::Impl::second_kick(int t) {
  const double half = 0.5 * settings.dt_s;
  const Vec3 g = settings.gravity;
  const std::uint32_t begin = chunk[static_cast<std::size_t>(t)];
  const std::uint32_t end = chunk[static_cast<std::size_t>(t) + 1];
  std::uint32_t bad = kNoIndex;
  for (std::uint32_t i = begin; i < end; ++i) {
    v[i] += half * (f[i] * inv_mass[i] + g);
    w[i] += (half * inv_inertia[i]) * torque[i];
    const double probe =
        x[i].x + x[i].y + x[i].z + v[i].x + v[i].y + v[i].z + w[i].x + w[i].y + w[i].z;
    if (!std::isfinite(probe) && bad == kNoIndex) bad = i;
  }
  ThreadScratch& s = scratch[static_cast<std::size_t>(t)];
  s.first_bad = bad;
  if (balance() && evaluating) {
    double kinetic = 0;
    for (std::uint32_t i = begin; i < end; ++i) kinetic += verlet_kinetic(i);
    s.kinetic = kinetic;
  }
}

double Engine::Impl::verlet_kinetic_of_bodies() const {
  const double c = settings.dt_s * settings.dt_s / 8.0;
  double e = 0;
  for (const auto& b : bodies) {
    e += 0.5 * b.spec.mass_kg * b.state.velocity_m_s * b.state.velocity_m_s;
    if (b.spec.fixed) continue;
    const double force =
        b.state.contact_force_N + b.spec.load_N + b.spec.mass_kg * settings.gravity.z;
    e -= c * force * force / b.spec.mass_kg;
  }
  return e;
}

// kBalance: the step's dissipation is its work in less the change of the kinetic and elastic
// energy (energy_before: both before the step; the kernel has just replaced the elastic energies,
// the kinetic energy comes from the kick). After a set-up pass (no step taken) the energies are
// only recorded.
void Engine::Impl::book_balance(double work_before, double energy_before, bool step_taken) {
  if (!step_taken) {  // a fresh start: the work not yet booked is booked, uncounted, as work
    book_pending_work();
  }
  double kinetic = verlet_kinetic_of_bodies();
  if (step_taken) {
    for (const auto& s : scratch) kinetic += s.kinetic;
  } else {
    for (std::size_t i = 0; i < x.size(); ++i) kinetic += verlet_kinetic(i);
  }
  const double energy = kinetic + tallies.elastic_normal_J + tallies.elastic_tangential_J;
  if (step_taken && memory_primed && primed_mode == TallyMode::kBalance)
    tallies.dissipated_balance_J +=
        (tallies.work_gravity_J + tallies.work_load_J - work_before) - (energy - energy_before);
  tallies.verlet_kinetic_J = kinetic;
  memory_primed = true;
  primed_mode = TallyMode::kBalance;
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

std::string Engine::Impl::where(std::size_t i) const {
  return fmt::format("grain id {} (index {}) at ({:.6g}, {:.6g}, {:.6g}) m, t = {:.9g} s (step {})",
                     id[i], i, x[i].x, x[i].y, x[i].z, time, steps);
}

// Non-finite state (from the kick) and overlaps beyond the limit (from the force pass); the rare
// path names the contact.
void Engine::Impl::check_watchdogs_after_forces() {
  for (const auto& s : scratch)
    if (s.first_bad != kNoIndex)
      throw RunError("DEM watchdog: non-finite position or velocity of " + where(s.first_bad));
  double excess = -std::numeric_limits<double>::infinity();
  for (const auto& s : scratch) excess = std::max(excess, s.overlap_excess);
  if (!(excess > 0)) return;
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

// Speed and total kinetic energy, every Settings::watchdog_every steps.
void Engine::Impl::check_speed_and_energy() {
  const double vmax2 = settings.max_speed_m_s * settings.max_speed_m_s;
  double ke = 0;
  std::size_t fastest = 0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    if (Norm2(v[i]) > vmax2)
      throw RunError(fmt::format("DEM watchdog: speed {:.4g} m/s of {} exceeds {} m/s", Norm(v[i]),
                                 where(i), settings.max_speed_m_s));
    if (Norm2(v[i]) > Norm2(v[fastest])) fastest = i;
    ke += 0.5 * Norm2(v[i]) / inv_mass[i] + 0.5 * Norm2(w[i]) / inv_inertia[i];
  }
  for (const auto& b : bodies)
    ke += 0.5 * b.spec.mass_kg * b.state.velocity_m_s * b.state.velocity_m_s;
  if (ke > settings.max_kinetic_energy_J)
    throw RunError(fmt::format(
        "DEM watchdog: kinetic energy {:.4g} J exceeds {:.4g} J; fastest is {} at {:.4g} m/s", ke,
        settings.max_kinetic_energy_J, where(fastest), Norm(v[fastest])));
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
      "of the Hertz collision time {:.4g} s at {:.3g} m/s (limit {:.0f} %)",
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

}  // namespace silotwin::dem
