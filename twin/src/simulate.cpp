#include "silotwin/twin/simulate.hpp"

#include <algorithm>
#include <cmath>
#include <exception>
#include <limits>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "clocks.hpp"
#include "fill.hpp"
#include "silotwin/core/hdf5.hpp"
#include "silotwin/core/paths.hpp"
#include "silotwin/core/progress.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/core/toml_reader.hpp"
#include "silotwin/core/version.hpp"
#include "silotwin/twin/state_io.hpp"
#include "simulation.hpp"

namespace silotwin::twin {

namespace {

constexpr double kSettleCheck_s = 2e-3;  // kinetic energy checked this often while settling
// A run this short in particle-steps cannot last kAutoCheckpointAboveMin even at this speed, far
// below any this engine reaches: it needs no speed calibration to decide against checkpoints.
constexpr double kSlowestSpeed_per_s = 1e6;

std::uint64_t Fnv1a(const std::string& text) {
  std::uint64_t h = 14695981039346656037ull;
  for (unsigned char c : text) h = (h ^ c) * 1099511628211ull;
  return h;
}

// [output] checkpoint_min, or the default: every kAutoCheckpointMin for a run projected past
// kAutoCheckpointAboveMin (from a fresh fill: a conservative bound for a resumed run).
double CheckpointPeriod_s(const Scene& s, const SimulateOptions& o) {
  if (s.output.checkpoint_min) return 60 * *s.output.checkpoint_min;
  CostOptions c;
  c.energy_balance = o.energy_balance;
  c.cache_dir = o.cost_cache;
  c.measure = false;
  if (EstimateCost(s, c).particle_steps() < 60 * kAutoCheckpointAboveMin * kSlowestSpeed_per_s)
    return 0;
  c.measure = true;
  const double projected_s = EstimateCost(s, c).wall_s();
  return projected_s > 60 * kAutoCheckpointAboveMin ? 60 * kAutoCheckpointMin : 0;
}

// What a state file says the run had cost up to it (Simulation::save_resume).
std::optional<RunCost> ReadRunCost(const h5::Group& root) {
  if (!root.has("run_cost")) return std::nullopt;
  const h5::Group g = root.open_group("run_cost");
  const auto pieces = g.double_attr("pieces"), wall = g.double_attr("wall_s"),
             cpu = g.double_attr("cpu_s"), steps = g.double_attr("particle_steps");
  if (!pieces || !wall || !cpu || !steps) return std::nullopt;
  return RunCost{static_cast<int>(*pieces), *wall, *cpu, *steps};
}

}  // namespace

Simulation::Simulation(const Scene& scene, const SimulateOptions& options)
    : s_(scene),
      o_(options),
      dt_(SceneTimeStep(scene)),
      t_(BuildTwin(scene, dt_)),
      snapshots_(std::filesystem::path(options.output).replace_extension(".xdmf")),
      area_(scene.experiment.silo_cross_section_m2()),
      tube_radius_(0.5e-3 * scene.experiment.silo.diameter_mm),
      checkpoint_period_s_(CheckpointPeriod_s(scene, options)) {}

std::filesystem::path Simulation::packing_file() const {
  return o_.packing_cache / ("packing-" + PackingKey(s_, dt_, o_.packing_scope) + ".h5");
}

void Simulation::step() {
  t_.engine.step();
  PhaseCost& c = cost_[std::min(static_cast<int>(b_.phase), 2)];
  ++c.steps;
  c.simulated_s += dt_;
  c.particle_steps += static_cast<double>(t_.engine.size());
}

void Simulation::book_wall_time() {
  const Clock::time_point now = Clock::now();
  const double cpu = cpu_seconds();
  PhaseCost& c = cost_[std::min(static_cast<int>(b_.phase), 2)];
  c.wall_s += std::chrono::duration<double>(now - phase_clock_).count();
  c.cpu_s += cpu - phase_cpu_s_;
  phase_clock_ = now;
  phase_cpu_s_ = cpu;
}

RunCost Simulation::run_cost(double wall_s) const {
  RunCost c = earlier_;
  // 0 (unknown) once any piece before did not record its cost
  c.pieces = !o_.resume ? 1 : earlier_.pieces > 0 ? earlier_.pieces + 1 : 0;
  c.wall_s += wall_s;
  c.cpu_s += cpu_seconds() - start_cpu_s_;
  for (const PhaseCost& p : cost_) c.particle_steps += p.particle_steps;
  return c;
}

void Simulation::start_fresh() {
  const std::filesystem::path file = packing_file();
  if (PathExists(file)) {
    const h5::H5File f = h5::H5File::Open(file);
    const auto key = f.root().string_attr("key");
    if (key && *key == PackingKeyText(s_, dt_, o_.packing_scope)) {
      t_.engine.restore_state(ReadEngineState(f.root().open_group("engine")));
      // The run states the packing's settling as if it had settled it: the same numbers
      // whichever run of a sweep settled the packing.
      b_.settle_ke = f.root().double_attr("ke_per_parcel_J").value_or(std::nan(""));
      b_.packing_reused = true;
      b_.fill_time_s = t_.engine.time_s();
      b_.phase = Phase::kPiston;
      b_.phase_start_s = t_.engine.time_s();
      spdlog::info("settled packing reused: {} ({} parcels)", file.string(), t_.engine.size());
      return;
    }
    spdlog::warn("{}: key text differs from this scene's (hash collision?); settling afresh",
                 file.string());
  }
  const Clock::time_point insertion = Clock::now();
  InsertGrains(s_, t_);
  b_.phase = Phase::kSettle;
  b_.phase_start_s = 0;
  b_.settle_min_s = MinimumSettleTime(s_, t_.engine);
  spdlog::info("{} parcels inserted ({}, up to {:.1f} mm, {:.1f} s), settling to {:g} J per parcel",
               t_.engine.size(), s_.fill.packing ? "imported" : ToString(s_.fill.method),
               1e3 * TopOfGrains(t_.engine),
               std::chrono::duration<double>(Clock::now() - insertion).count(),
               s_.fill.settle_ke_per_grain_J);
}

// Settles the grains behind the plug until the kinetic energy per parcel is below the criterion,
// checked every kSettleCheck_s (on whole multiples of it, so that a resumed run checks on the same
// steps), not before settle_min_s; a deposited column with its quench, kCalmChecks checks in a
// row (fill.hpp). Returns false if interrupted.
bool Simulation::settle() {
  const auto chunk = static_cast<std::uint64_t>(std::max(1.0, std::round(kSettleCheck_s / dt_)));
  const bool quench = SettlesWithQuench(s_);
  const std::size_t calm = quench ? kCalmChecks : 1;
  Progress progress("settling", 0);
  while (true) {
    if (interrupted()) return false;
    checkpoint_if_due();
    if (s_.snapshots.during_fill && t_.engine.time_s() >= b_.next_snapshot_s) snapshot();
    step();
    if (quench && t_.engine.step_count() % kQuenchEvery == 0 && QuenchIfRebounding(t_.engine))
      ++b_.quenches;
    if (t_.engine.step_count() % chunk != 0) continue;
    const double ke = t_.engine.kinetic_energy_J() / static_cast<double>(t_.engine.size());
    b_.settle_ke = ke;
    b_.calm_checks = ke < s_.fill.settle_ke_per_grain_J ? b_.calm_checks + 1 : 0;
    progress.update(t_.engine.time_s(),
                    fmt::format("t = {:.3f} s, KE/parcel = {:.2e} J (target {:.1e})",
                                t_.engine.time_s(), ke, s_.fill.settle_ke_per_grain_J));
    b_.settle_history.insert(b_.settle_history.end(),
                             {t_.engine.time_s(), ke, TopOfGrains(t_.engine)});
    if (t_.engine.time_s() >= b_.settle_min_s && b_.calm_checks >= calm) break;
    if (t_.engine.time_s() > s_.fill.settle_max_s)
      throw RunError(
          fmt::format("{}: the packing did not settle: kinetic energy {:.3g} J per parcel "
                      "after {:.3g} s, criterion {:g} J ([fill] settle_ke_per_grain_J; "
                      "raise [fill] settle_max_s to wait longer)",
                      s_.source_path, ke, t_.engine.time_s(), s_.fill.settle_ke_per_grain_J));
  }
  progress.finish();
  b_.fill_time_s = t_.engine.time_s();
  spdlog::info("settled after {:.3f} s: KE/parcel = {:.2e} J, top of the packing {:.2f} mm{}",
               t_.engine.time_s(), b_.settle_ke, 1e3 * TopOfGrains(t_.engine),
               quench ? fmt::format(", {} quenches", b_.quenches) : "");
  save_packing();
  book_wall_time();
  b_.phase = Phase::kPiston;
  b_.phase_start_s = t_.engine.time_s();
  return true;
}

void Simulation::save_packing() const {
  std::filesystem::create_directories(o_.packing_cache);
  h5::H5File f = h5::H5File::Create(packing_file());
  f.root().set_attr("key", PackingKeyText(s_, dt_, o_.packing_scope));
  f.root().set_attr("silotwin_format", "dem_packing");
  f.root().set_attr("settle_time_s", t_.engine.time_s());
  f.root().set_attr("ke_per_parcel_J", b_.settle_ke);
  f.root().set_attr("quenches", static_cast<double>(b_.quenches));
  const std::size_t checks = b_.settle_history.size() / 3;
  f.root().write_matrix("settle_history", b_.settle_history, checks, 3);
  f.root().set_attr("columns", "t_s ke_per_parcel_J top_m", "settle_history");
  WriteEngineState(f.root().create_group("engine"), t_.engine.save_state());
  f.commit();
  spdlog::info("settled packing saved: {}", packing_file().string());
}

// Places the piston just above the highest grain and lets it settle onto the column, its velocity
// damped by a drag -c v with c = 20 M / settle_s (a time constant of a tenth of the settling time).
bool Simulation::settle_piston() {
  if (!s_.piston.present) {
    b_.phase = Phase::kDischarge;
    return true;
  }
  const double M = s_.piston_total_mass_kg();
  if (t_.engine.body(t_.piston).z_m == t_.park_z) {  // not yet placed
    dem::EngineState st = t_.engine.save_state();
    st.bodies[static_cast<std::size_t>(t_.piston)].z_m =
        TopOfGrains(t_.engine) + 0.02 * s_.parcel_diameter_m();
    st.bodies[static_cast<std::size_t>(t_.piston)].velocity_m_s = 0;
    st.forces_valid = false;
    t_.engine.restore_state(st);
  }
  const double c = 20 * M / s_.piston.settle_s;
  while (t_.engine.time_s() < b_.phase_start_s + s_.piston.settle_s) {
    if (interrupted()) return false;
    checkpoint_if_due();
    t_.engine.set_body_load(t_.piston, -c * t_.engine.body(t_.piston).velocity_m_s);
    step();
  }
  t_.engine.set_body_load(t_.piston, 0.0);
  b_.fill_time_s = t_.engine.time_s();
  spdlog::info("piston settled on the column: bottom at {:.2f} mm, {:.3g} mm/s, {:.4g} kg",
               1e3 * t_.engine.body(t_.piston).z_m, 1e3 * t_.engine.body(t_.piston).velocity_m_s,
               M);
  book_wall_time();
  b_.phase = Phase::kDischarge;
  return true;
}

void Simulation::write_outputs(const std::string& status) const {
  std::optional<EnergyBalance> energies;
  if (o_.energy_balance) energies = balance();
  Run run = rec_.build(s_, b_.t_open_s > 0 ? since_open() : 0.0, energies);
  run.info["status"] = status;
  run.info["stop_reason"] = stop_reason_;
  run.numbers["dt_s"] = dt_;
  run.numbers["parcels_at_opening"] = static_cast<double>(b_.parcels_at_open);
  run.numbers["fill_time_s"] = b_.fill_time_s;
  run.numbers["settle_ke_per_parcel_J"] = b_.settle_ke;
  run.numbers["threads"] = s_.run.threads;
  // The settled column's own bulk density (MeasureColumnPacking), beside the experiment file's.
  run.numbers["packing_number_density_per_m3"] = b_.packing.parcels_per_m3 * s_.grains_per_parcel();
  run.numbers["packing_fraction"] = b_.packing.solid_fraction;
  WriteRuns(o_.output, {run});
  if (o_.csv) WriteCsv(*o_.csv, run);
}

std::optional<RunCost> SavedRunCost(const std::filesystem::path& state_file) {
  if (!PathExists(state_file)) return std::nullopt;
  try {
    return ReadRunCost(h5::H5File::Open(state_file).root());
  } catch (const std::exception&) {
    return std::nullopt;
  }
}

void Simulation::save_resume(const std::filesystem::path& file) const {
  h5::H5File f = h5::H5File::Create(file);
  const h5::Group root = f.root();
  root.set_attr("silotwin_format", "simulate_resume");
  root.set_attr("scene_text", s_.source_text);
  root.set_attr("experiment_text", s_.experiment.source_text);
  root.set_attr("packing_key", PackingKeyText(s_, dt_));
  root.set_attr("stop_reason", stop_reason_);
  WriteEngineState(root.create_group("engine"), t_.engine.save_state());
  WriteBookkeeping(root.create_group("bookkeeping"), b_);
  const RunCost cost = run_cost(std::chrono::duration<double>(Clock::now() - start_).count());
  const h5::Group cost_group = root.create_group("run_cost");
  cost_group.set_attr("pieces", static_cast<double>(cost.pieces));
  cost_group.set_attr("wall_s", cost.wall_s);
  cost_group.set_attr("cpu_s", cost.cpu_s);
  cost_group.set_attr("particle_steps", cost.particle_steps);
  const h5::Group rec = root.create_group("recorder");
  WriteSamples(rec.create_group("samples"), rec_.samples());
  rec.write("crossings", rec_.crossings());
  WriteSnapshotEntries(rec.create_group("snapshots"), snapshots_.entries());
  f.commit();
}

void Simulation::load_resume() {
  const std::filesystem::path file = ResumeFileFor(o_.output);
  if (!PathExists(file))
    throw InputError(fmt::format("--resume: {} not found (no interrupted run of {} to resume)",
                                 file.string(), o_.output.string()));
  const h5::H5File f = h5::H5File::Open(file);
  const h5::Group root = f.root();
  if (root.string_attr("scene_text").value_or("") != s_.source_text ||
      root.string_attr("experiment_text").value_or("") != s_.experiment.source_text)
    throw InputError(
        fmt::format("--resume: {} was made from a different scene or experiment file "
                    "than {}; resume with the same files, or start afresh",
                    file.string(), s_.source_path));
  if (root.string_attr("packing_key").value_or("") != PackingKeyText(s_, dt_))
    throw InputError(
        fmt::format("--resume: {} was run with other settings (time step, threads or "
                    "version); resume with the same ones",
                    file.string()));
  t_.engine.restore_state(ReadEngineState(root.open_group("engine")));
  b_ = ReadBookkeeping(root.open_group("bookkeeping"));
  const double nan = std::numeric_limits<double>::quiet_NaN();
  earlier_ = ReadRunCost(root).value_or(RunCost{0, nan, nan, nan});  // 0: not recorded
  const h5::Group rec = root.open_group("recorder");
  rec_.restore(ReadSamples(rec.open_group("samples")), rec.read_doubles("crossings"));
  snapshots_.restore(ReadSnapshotEntries(rec.open_group("snapshots")));
  // The piston's drag load, the tallies and the stress region are set-up, not state: set them
  // again.
  if (b_.phase == Phase::kDischarge && b_.t_open_s > 0) {
    if (s_.piston.present) t_.engine.set_body_load(t_.piston, 0.0);  // else it stays parked
    if (o_.energy_balance) t_.engine.enable_tallies(true, EnergyTally(o_));
    set_stress_region();
  }
  spdlog::info("resumed {} at t = {:.4f} s ({} parcels)", file.string(), t_.engine.time_s(),
               t_.engine.size());
}

void Simulation::checkpoint_if_due() {
  if (checkpoint_period_s_ <= 0) return;
  const Clock::time_point now = Clock::now();
  if (std::chrono::duration<double>(now - last_checkpoint_).count() < checkpoint_period_s_) return;
  // The series first: once a checkpoint of the discharge exists, so does the series up to it.
  if (b_.t_open_s > 0 && !rec_.samples().empty()) write_outputs("checkpoint");
  save_resume();
  last_checkpoint_ = Clock::now();
  const double took = std::chrono::duration<double>(last_checkpoint_ - now).count();
  ++checkpoints_;
  checkpoint_wall_s_ += took;
  spdlog::debug("checkpoint at t = {:.4f} s: {} ({:.2f} s)", t_.engine.time_s(),
                ResumeFileFor(o_.output).string(), took);
}

SimulateSummary Simulation::run() {
  phase_clock_ = Clock::now();  // the insertion is the fill's, the loading the phase's it resumes
  start_cpu_s_ = phase_cpu_s_ = cpu_seconds();
  if (o_.resume)
    load_resume();
  else
    start_fresh();
  last_checkpoint_ = Clock::now();
  bool done = true;
  try {
    if (done && b_.phase == Phase::kSettle) done = settle();
    if (done && b_.phase == Phase::kPiston) done = settle_piston();
    if (done && b_.phase == Phase::kDischarge) done = discharge();
  } catch (const RunError& err) {
    stop_by_watchdog(err);
  }
  if (!done) book_wall_time();
  SimulateSummary sum = summary(done);
  if (done) {
    write_outputs("finished");
    std::filesystem::remove(ResumeFileFor(o_.output));
  } else {
    save_resume();
    write_outputs("interrupted");
    sum.resume_file = ResumeFileFor(o_.output);
  }
  return sum;
}

SimulateSummary Simulation::summary(bool finished) {
  SimulateSummary sum;
  sum.finished = finished;
  sum.stop_reason = finished ? stop_reason_ : "interrupted";
  sum.parcels = b_.parcels_at_open;
  sum.dt_s = dt_;
  sum.settle = cost_[0];
  sum.piston = cost_[1];
  sum.discharge = cost_[2];
  sum.steps = sum.settle.steps + sum.piston.steps + sum.discharge.steps;
  sum.fill_time_s = b_.fill_time_s;
  sum.t_end_s = b_.t_open_s > 0 ? since_open() : 0;
  sum.grains_out = static_cast<double>(rec_.crossings().size()) * s_.grains_per_parcel();
  // Mean Q over the middle of the discharge: between the 20 % and 80 % crossings.
  std::vector<double> c = rec_.crossings();
  std::sort(c.begin(), c.end());
  if (c.size() >= 10) {
    const std::size_t a = c.size() / 5, z = 4 * c.size() / 5;
    if (c[z] > c[a])
      sum.mean_Q_per_s = static_cast<double>(z - a) * s_.grains_per_parcel() / (c[z] - c[a]);
  }
  sum.closure_error = o_.energy_balance ? balance().closure_error() : std::nan("");
  sum.wall_s = std::chrono::duration<double>(Clock::now() - start_).count();
  sum.run = run_cost(sum.wall_s);
  const double particle_steps =
      sum.settle.particle_steps + sum.piston.particle_steps + sum.discharge.particle_steps;
  sum.particle_steps_per_s = sum.wall_s > 0 ? particle_steps / sum.wall_s : 0;
  sum.engine_bytes_per_parcel = engine_bytes_;
  sum.checkpoint_period_s = checkpoint_period_s_;
  sum.checkpoints = checkpoints_;
  sum.checkpoint_wall_s = checkpoint_wall_s_;
  sum.packing_reused = b_.packing_reused;
  sum.packing_file = packing_file();
  return sum;
}

void Simulation::stop_by_watchdog(const RunError& err) {
  stop_reason_ = fmt::format("stopped: {}", err.what());
  const std::filesystem::path state = WatchdogFileFor(o_.output);
  std::string kept;
  try {
    save_resume(state);
    kept = fmt::format("the state at that moment is in {}", state.string());
    if (b_.t_open_s > 0 && !rec_.samples().empty()) {
      write_outputs("watchdog");
      kept += fmt::format(", the series so far in {}", o_.output.string());
    }
  } catch (const std::exception& save_error) {  // keep the cause; say why nothing more was kept
    kept += fmt::format("{}saving failed: {}", kept.empty() ? "" : "; ", save_error.what());
  }
  throw RunError(fmt::format("{} ({})", err.what(), kept));
}

std::filesystem::path WatchdogFileFor(const std::filesystem::path& output) {
  return std::filesystem::path(output.string() + ".watchdog");
}

std::filesystem::path ResumeFileFor(const std::filesystem::path& output) {
  return std::filesystem::path(output.string() + ".resume");
}

double SceneTimeStep(const Scene& s) {
  if (s.time_step.step_s) return *s.time_step.step_s;
  return *s.time_step.fraction_of_limit * dem::StableStep(GrainMaterial(s), MinRadius(s),
                                                          s.experiment.grains.density_kg_m3,
                                                          ExpectedImpactSpeed(s));
}

std::string PackingKeyText(const Scene& s, double dt_s, PackingScope scope) {
  const Experiment& e = s.experiment;
  std::string packing_hash = "none";
  if (s.fill.packing) packing_hash = fmt::format("{:016x}", Fnv1a(ReadTextFile(*s.fill.packing)));
  return fmt::format(
      "silotwin {}; silo Ds={:.17g} H={:.17g} mm; grains d={:.17g} mm rho={:.17g} "
      "bulk={:.17g}; piston H={:.17g} D={:.17g} mm; parcels={} fill={} dist={} spread={:.17g} "
      "seed={} settle={:.17g} J max={:.17g} s packing={} unit={:.17g}; material Y={:.17g} "
      "nu={:.17g} e={:.17g} mu={:.17g} mu_w={:.17g} mu_r={:.17g}; dt={:.17g} s threads={}; "
      "coarse={:.17g} softening={:.17g} springs={}",
      scope == PackingScope::kThisBuild ? VersionDetail() : "(any build)", e.silo.diameter_mm,
      e.silo.height_mm, e.grains.diameter_mm, e.grains.density_kg_m3, e.grains.bulk_density_kg_m3,
      e.piston.height_mm, e.piston.diameter_mm, s.fill.packing ? -1 : s.parcel_count(),
      ToString(s.fill.method), ToString(s.fill.size_distribution), s.fill.size_spread, s.fill.seed,
      s.fill.settle_ke_per_grain_J, s.fill.settle_max_s, packing_hash, s.fill.packing_unit_m,
      s.material.young_modulus_Pa, s.material.poisson_ratio, s.material.restitution,
      s.material.friction, s.material.wall_friction, s.material.rolling_friction, dt_s,
      s.run.threads, s.scaling.coarse_graining, s.scaling.stiffness_softening,
      s.run.double_springs ? "double" : "float");
}

std::string PackingKey(const Scene& s, double dt_s, PackingScope scope) {
  return fmt::format("{:016x}", Fnv1a(PackingKeyText(s, dt_s, scope)));
}

SimulateSummary Simulate(const Scene& scene, const SimulateOptions& options) {
  Simulation sim(scene, options);
  return sim.run();
}

}  // namespace silotwin::twin
