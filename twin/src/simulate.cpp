#include "silotwin/twin/simulate.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <unordered_set>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "silotwin/core/error.hpp"
#include "silotwin/core/hdf5.hpp"
#include "silotwin/core/paths.hpp"
#include "silotwin/core/progress.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/core/toml_reader.hpp"
#include "silotwin/core/version.hpp"
#include "silotwin/dem/engine.hpp"
#include "silotwin/dem/packing.hpp"
#include "silotwin/twin/series.hpp"
#include "silotwin/twin/snapshot.hpp"
#include "silotwin/twin/state_io.hpp"

namespace silotwin::twin {

namespace {

using dem::Vec3;
using Clock = std::chrono::steady_clock;

constexpr double kG = kStandardGravity_m_s2;
// Loose insertion lattice: spacing 1.1 d leaves a 0.1 d gap that the +-0.04 d jitter cannot close.
constexpr double kLatticeSpacing = 1.1;
constexpr double kJitter = 0.04;
constexpr double kSettleCheck_s = 2e-3;  // kinetic energy checked this often while settling
constexpr double kImportedSettleMin_s = 5e-3;
constexpr double kScan_s = 2e-5;           // crossings looked for this often (interpolated within)
constexpr double kPistonStill_mm_s = 1.0;  // "landed": slower than this for [run] stall_s
// "Landed" also when the piston's face is this many parcel diameters above the base: what is left
// under it is the flat base's dead zone, two or three layers that hardly flow, and the whole load
// presses through the few grains of the last ones (with softened contacts their overlaps soon pass
// the watchdog's limit: seen at h = 2.2-2.5 d in the 12 mm scenes).
constexpr double kLandedLayers = 3.0;

enum class Phase { kSettle = 0, kPiston = 1, kDischarge = 2, kDone = 3 };

std::uint64_t Fnv1a(const std::string& text) {
  std::uint64_t h = 14695981039346656037ull;
  for (unsigned char c : text) h = (h ^ c) * 1099511628211ull;
  return h;
}

double Uniform(std::uint64_t& state) {  // splitmix64 -> [0, 1): the same numbers on every platform
  std::uint64_t z = (state += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  z ^= z >> 31;
  return static_cast<double>(z >> 11) * 0x1.0p-53;
}

dem::Material GrainMaterial(const Scene& s) {
  dem::Material m;
  m.young_Pa = s.young_modulus_used_Pa();
  m.poisson = s.material.poisson_ratio;
  m.restitution = s.material.restitution;
  m.friction = s.material.friction;
  m.rolling_friction = s.material.rolling_friction;
  return m;
}

double MaxRadius(const Scene& s) { return 0.5 * s.parcel_diameter_m() * (1 + s.fill.size_spread); }
double MinRadius(const Scene& s) { return 0.5 * s.parcel_diameter_m() * (1 - s.fill.size_spread); }

// Height of the loose lattice holding `n` parcels in the tube, and the parcels per layer.
struct Lattice {
  double spacing = 0, margin = 0, z0 = 0;
  std::vector<std::pair<double, double>> layer;  // x, y of the sites of one layer
  double height(std::size_t n) const {
    const std::size_t layers = (n + layer.size() - 1) / std::max<std::size_t>(1, layer.size());
    return z0 + spacing * static_cast<double>(layers);
  }
};

Lattice MakeLattice(const Scene& s) {
  Lattice l;
  const double rmax = MaxRadius(s);
  l.spacing = kLatticeSpacing * 2 * rmax;
  const double reach = 0.5e-3 * s.experiment.silo.diameter_mm - 1.15 * rmax;
  const int k = static_cast<int>(std::floor(reach / l.spacing));
  for (int i = -k; i <= k; ++i)
    for (int j = -k; j <= k; ++j) {
      const double x = i * l.spacing, y = j * l.spacing;
      if (x * x + y * y <= reach * reach) l.layer.emplace_back(x, y);
    }
  l.z0 = 1.1 * rmax;
  return l;
}

double ExpectedImpactSpeed(const Scene& s) {
  // The top of the loose lattice falls by about its excess height over the packed column.
  const Lattice l = MakeLattice(s);
  const double drop =
      l.height(static_cast<std::size_t>(s.parcel_count())) - 1e-3 * s.fill_height_mm();
  return std::max(0.5, std::sqrt(2 * kG * std::max(drop, 0.0)));
}

// The engine with the silo's walls and the piston body, set up identically for every phase so that
// a saved state restores onto it.
struct Twin {
  dem::Engine engine;
  int tube = -1, plug = -1, base = -1, face = -1, piston = -1;
  double park_z = 0;
  explicit Twin(const dem::Settings& settings) : engine(settings) {}
};

Twin BuildTwin(const Scene& s, double dt) {
  dem::Settings st;
  st.dt_s = dt;
  st.skin_m = 0.3 * s.parcel_diameter_m();
  st.threads = s.run.thread_count();
  st.springs = s.run.double_springs ? dem::SpringPrecision::kDouble : dem::SpringPrecision::kFloat;
  st.rolling = s.material.rolling_friction > 0 ? dem::RollingModel::kCdt : dem::RollingModel::kNone;
  st.force_step = s.time_step.allow_above_limit;
  st.expected_impact_speed_m_s = ExpectedImpactSpeed(s);
  Twin t(st);
  const dem::Material grain = GrainMaterial(s);
  const int g = t.engine.add_material(grain);
  int wall = g;
  if (s.material.wall_friction != s.material.friction) {  // a second material only when needed
    dem::Material w = grain;
    w.friction = s.material.wall_friction;
    wall = t.engine.add_material(w);
    t.engine.set_pair(g, wall, s.material.restitution, s.material.wall_friction,
                      s.material.rolling_friction);
  }
  const Experiment& e = s.experiment;
  dem::CylinderWall tube;
  tube.radius = 0.5e-3 * e.silo.diameter_mm;
  t.tube = t.engine.add_wall(tube, wall);
  dem::PlaneWall plug;  // the plug: the whole base closed, as LIGGGHTS' zplane
  plug.point = {0, 0, 0};
  plug.normal = {0, 0, 1};
  t.plug = t.engine.add_wall(plug, wall);
  dem::PlateWithHoleWall base;
  base.z = 0;
  base.hole_radius = 0.5e-3 * e.silo.orifice_mm;
  t.base = t.engine.add_wall(base, wall);
  t.engine.set_wall_enabled(t.base, false);
  // The piston body exists in every scene, parked above the tube and held by a load that cancels
  // its weight until it is placed: the same set-up serves forced and unforced runs, so one settled
  // packing serves both.
  t.park_z = 1e-3 * (e.silo.height_mm + e.piston.height_mm) + 10 * s.parcel_diameter_m();
  dem::BodySpec body;
  body.mass_kg = s.piston_total_mass_kg();
  body.z_m = t.park_z;
  body.load_N = -(body.mass_kg * st.gravity.z);
  t.piston = t.engine.add_body(body);
  dem::DiskWall face;
  face.z = t.park_z;
  face.radius = 0.5e-3 * e.piston.diameter_mm;
  t.face = t.engine.add_wall(face, wall, t.piston);
  return t;
}

void InsertGrains(const Scene& s, Twin& t) {
  const double rho = s.experiment.grains.density_kg_m3;
  if (s.fill.packing) {
    const auto spheres = dem::ReadPacking(*s.fill.packing);
    const double unit = s.fill.packing_unit_m;
    const double R = 0.5e-3 * s.experiment.silo.diameter_mm;
    for (std::size_t i = 0; i < spheres.size(); ++i) {
      dem::GrainSpec g;
      g.position = spheres[i].position * unit;
      g.radius_m = spheres[i].radius_m * unit;
      g.density_kg_m3 = rho;
      const double rho_xy = std::hypot(g.position.x, g.position.y);
      // A sphere outside the tube or below the base is a packing from another geometry.
      if (rho_xy + g.radius_m > R * (1 + 1e-3) || g.position.z < 0)
        throw InputError(
            fmt::format("{}: sphere {} at ({:g}, {:g}, {:g}) m, r = {:g} m lies outside the tube "
                        "(radius {:g} m) "
                        "or below the base; check [fill] packing_unit",
                        s.fill.packing->string(), i + 1, g.position.x, g.position.y, g.position.z,
                        g.radius_m, R));
      t.engine.add_grain(g);
    }
    return;
  }
  const Lattice l = MakeLattice(s);
  if (l.layer.empty())
    throw InputError(fmt::format("{}: the grains do not fit in the tube", s.source_path));
  std::uint64_t rng = s.fill.seed;
  const double r0 = 0.5 * s.parcel_diameter_m();
  const double jitter = kJitter * 2 * MaxRadius(s);
  const auto n = static_cast<std::size_t>(s.parcel_count());
  for (std::size_t k = 0; k < n; ++k) {
    const auto& [x, y] = l.layer[k % l.layer.size()];
    const double z = l.z0 + l.spacing * static_cast<double>(k / l.layer.size());
    dem::GrainSpec g;
    g.position = {x + jitter * (2 * Uniform(rng) - 1), y + jitter * (2 * Uniform(rng) - 1),
                  z + jitter * (2 * Uniform(rng) - 1)};
    g.radius_m = s.fill.size_distribution == SizeDistribution::kUniform
                     ? r0 * (1 + s.fill.size_spread * (2 * Uniform(rng) - 1))
                     : r0;
    g.density_kg_m3 = rho;
    t.engine.add_grain(g);
  }
}

double TopOfGrains(const dem::Engine& e) {
  double top = 0;
  const auto x = e.positions();
  const auto r = e.radii();
  for (std::size_t i = 0; i < e.size(); ++i) top = std::max(top, x[i].z + r[i]);
  return top;
}

// The free surface: the mean over a square grid of 2 d cells inside the tube of the highest grain
// top in each cell (0 where a cell holds no grain above the base).
double FreeSurface_m(const dem::Engine& e, double tube_radius, double cell) {
  const int k = static_cast<int>(std::ceil(tube_radius / cell));
  const int side = 2 * k;
  std::vector<double> top(static_cast<std::size_t>(side * side), 0.0);
  const auto x = e.positions();
  const auto r = e.radii();
  for (std::size_t i = 0; i < e.size(); ++i) {
    if (x[i].z <= 0) continue;
    const int cx = std::clamp(static_cast<int>(std::floor(x[i].x / cell)) + k, 0, side - 1);
    const int cy = std::clamp(static_cast<int>(std::floor(x[i].y / cell)) + k, 0, side - 1);
    double& t = top[static_cast<std::size_t>(cy * side + cx)];
    t = std::max(t, x[i].z + r[i]);
  }
  double sum = 0;
  int cells = 0;
  for (int cy = 0; cy < side; ++cy)
    for (int cx = 0; cx < side; ++cx) {
      const double px = (cx - k + 0.5) * cell, py = (cy - k + 0.5) * cell;
      if (px * px + py * py > (tube_radius - 0.5 * cell) * (tube_radius - 0.5 * cell)) continue;
      sum += top[static_cast<std::size_t>(cy * side + cx)];
      ++cells;
    }
  return cells ? sum / cells : 0.0;
}

// The settled column's own packing (Beverloo's rho_b, the experiment file's "mass of the packed
// column over its volume"): the grains whose centre lies in the slab 2 d < z < h - 2 d over the
// slab's volume A_s (h - 4 d), so that the ordered layer on the base and the rough surface do not
// bias it; the whole column below h when it is shorter than 6 d.
struct ColumnPacking {
  double parcels_per_m3 = 0;
  double solid_fraction = 0;
};
ColumnPacking MeasureColumnPacking(const dem::Engine& e, double tube_radius, double h, double d) {
  const bool slab = h > 6 * d;
  const double z0 = slab ? 2 * d : 0.0, z1 = slab ? h - 2 * d : h;
  const auto x = e.positions();
  const auto r = e.radii();
  double count = 0, solid = 0;
  for (std::size_t i = 0; i < e.size(); ++i)
    if (x[i].z > z0 && x[i].z < z1) {
      count += 1;
      solid += 4.0 / 3.0 * kPi * r[i] * r[i] * r[i];
    }
  const double volume = kPi * tube_radius * tube_radius * (z1 - z0);
  return volume > 0 ? ColumnPacking{count / volume, solid / volume} : ColumnPacking{};
}

double ElasticEnergy(const dem::Tallies& t) { return t.elastic_normal_J + t.elastic_tangential_J; }
double WorkIn(const dem::Tallies& t) { return t.work_gravity_J + t.work_load_J; }

// Everything a run carries from step to step besides the engine: saved with the engine state for a
// resume.
struct Bookkeeping {
  Phase phase = Phase::kSettle;
  double phase_start_s = 0;    // engine time when the phase began
  double t_open_s = 0;         // engine time of the opening
  double next_sample_s = 0;    // since the opening
  double next_snapshot_s = 0;  // engine time
  double ke0 = 0, el0 = 0;     // at the opening
  double removed_ke = 0;
  double last_sample_t = 0, last_dissipated = 0, last_work = 0;
  double p_bottom_sum = 0, p_mean_sum = 0, avg_steps = 0;
  double column_h_m = 0;       // current h, the stress region's height
  double last_crossing_s = 0;  // since the opening
  double piston_still_since_s = -1;
  double settle_ke = 0;
  double fill_time_s = 0;
  bool packing_reused = false;
  std::size_t parcels_at_open = 0;
  ColumnPacking packing;              // of the column at the opening
  std::vector<dem::GrainId> counted;  // crossed, not yet removed
};

void WriteBookkeeping(const h5::Group& g, const Bookkeeping& b) {
  auto set = [&](const char* k, double v) { g.set_attr(k, v); };
  set("phase", static_cast<double>(b.phase));
  set("phase_start_s", b.phase_start_s);
  set("t_open_s", b.t_open_s);
  set("next_sample_s", b.next_sample_s);
  set("next_snapshot_s", b.next_snapshot_s);
  set("ke0", b.ke0);
  set("el0", b.el0);
  set("removed_ke", b.removed_ke);
  set("last_sample_t", b.last_sample_t);
  set("last_dissipated", b.last_dissipated);
  set("last_work", b.last_work);
  set("p_bottom_sum", b.p_bottom_sum);
  set("p_mean_sum", b.p_mean_sum);
  set("avg_steps", b.avg_steps);
  set("column_h_m", b.column_h_m);
  set("last_crossing_s", b.last_crossing_s);
  set("piston_still_since_s", b.piston_still_since_s);
  set("settle_ke", b.settle_ke);
  set("fill_time_s", b.fill_time_s);
  set("packing_reused", b.packing_reused ? 1.0 : 0.0);
  set("parcels_at_open", static_cast<double>(b.parcels_at_open));
  set("packing_parcels_per_m3", b.packing.parcels_per_m3);
  set("packing_solid_fraction", b.packing.solid_fraction);
  g.write("counted", std::vector<std::int64_t>(b.counted.begin(), b.counted.end()));
}

Bookkeeping ReadBookkeeping(const h5::Group& g) {
  auto get = [&](const char* k) {
    const auto v = g.double_attr(k);
    if (!v) throw InputError(fmt::format("{}: attribute {} is missing", g.path(), k));
    return *v;
  };
  Bookkeeping b;
  b.phase = static_cast<Phase>(static_cast<int>(get("phase")));
  b.phase_start_s = get("phase_start_s");
  b.t_open_s = get("t_open_s");
  b.next_sample_s = get("next_sample_s");
  b.next_snapshot_s = get("next_snapshot_s");
  b.ke0 = get("ke0");
  b.el0 = get("el0");
  b.removed_ke = get("removed_ke");
  b.last_sample_t = get("last_sample_t");
  b.last_dissipated = get("last_dissipated");
  b.last_work = get("last_work");
  b.p_bottom_sum = get("p_bottom_sum");
  b.p_mean_sum = get("p_mean_sum");
  b.avg_steps = get("avg_steps");
  b.column_h_m = get("column_h_m");
  b.last_crossing_s = get("last_crossing_s");
  b.piston_still_since_s = get("piston_still_since_s");
  b.settle_ke = get("settle_ke");
  b.fill_time_s = get("fill_time_s");
  b.packing_reused = get("packing_reused") != 0;
  b.parcels_at_open = static_cast<std::size_t>(get("parcels_at_open"));
  b.packing.parcels_per_m3 = get("packing_parcels_per_m3");
  b.packing.solid_fraction = get("packing_solid_fraction");
  for (std::int64_t id : g.read_int64("counted"))
    b.counted.push_back(static_cast<dem::GrainId>(id));
  return b;
}

constexpr int kSampleFields = 11;
std::vector<double> FlattenSamples(const std::vector<Sample>& samples) {
  std::vector<double> out;
  for (const Sample& s : samples)
    out.insert(out.end(), {s.t_s, s.h_mm, s.N_in_silo, s.piston_z_mm, s.piston_v_mm_s,
                           s.P_bottom_Pa, s.P_mean_Pa, s.W_D_W, s.W_in_W, s.E_kin_J, s.E_el_J});
  return out;
}
std::vector<Sample> UnflattenSamples(const std::vector<double>& v, std::size_t rows) {
  std::vector<Sample> out;
  for (std::size_t i = 0; i < rows; ++i) {
    const double* p = &v[i * kSampleFields];
    out.push_back({p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10]});
  }
  return out;
}

class Simulation {
 public:
  Simulation(const Scene& scene, const SimulateOptions& options)
      : s_(scene),
        o_(options),
        dt_(SceneTimeStep(scene)),
        t_(BuildTwin(scene, dt_)),
        snapshots_(std::filesystem::path(options.output).replace_extension(".xdmf")),
        area_(scene.experiment.silo_cross_section_m2()),
        tube_radius_(0.5e-3 * scene.experiment.silo.diameter_mm) {}

  SimulateSummary run();

 private:
  bool interrupted() const {
    if (o_.interrupt && o_.interrupt->load()) return true;
    return o_.interrupt_after_s && t_.engine.time_s() >= *o_.interrupt_after_s;
  }
  std::filesystem::path packing_file() const {
    return o_.packing_cache / ("packing-" + PackingKey(s_, dt_) + ".h5");
  }
  void start_fresh();
  bool settle();
  bool settle_piston();
  bool discharge();
  void open_orifice();
  void scan_crossings();
  void remove_fallen();
  void sample();
  void accumulate_pressures();
  void snapshot();
  bool stop_rule_met();
  void save_packing() const;
  // The full state (engine, bookkeeping, series so far) in the resume format, to `file`.
  void save_resume(const std::filesystem::path& file) const;
  void save_resume() const { save_resume(ResumeFileFor(o_.output)); }
  void load_resume();
  EnergyBalance balance() const;
  void write_outputs(const std::string& status) const;  // "finished", "interrupted", "watchdog"
  // A watchdog (or the settle limit) stopped the run: keep what it had (the state at that moment in
  // WatchdogFileFor(output), the series so far) and rethrow, saying where.
  [[noreturn]] void stop_by_watchdog(const RunError& err);
  void step() {
    t_.engine.step();
    ++steps_this_run_;
  }
  double since_open() const { return t_.engine.time_s() - b_.t_open_s; }

  const Scene& s_;
  const SimulateOptions& o_;
  double dt_;
  Twin t_;
  Bookkeeping b_;
  DischargeRecorder rec_;
  SnapshotWriter snapshots_;
  double area_, tube_radius_;
  std::string stop_reason_;
  std::uint64_t steps_this_run_ = 0;
  double particle_steps_ = 0;
  double below_stop_h_since_s_ = -1;  // options' stop_below_h_mm: when h first fell below it
  Clock::time_point start_ = Clock::now();
};

void Simulation::start_fresh() {
  const std::filesystem::path file = packing_file();
  if (PathExists(file)) {
    const h5::H5File f = h5::H5File::Open(file);
    const auto key = f.root().string_attr("key");
    if (key && *key == PackingKeyText(s_, dt_)) {
      t_.engine.restore_state(ReadEngineState(f.root().open_group("engine")));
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
  InsertGrains(s_, t_);
  b_.phase = Phase::kSettle;
  b_.phase_start_s = 0;
  spdlog::info("{} parcels inserted (loose lattice up to {:.1f} mm), settling to {:g} J per parcel",
               t_.engine.size(), 1e3 * TopOfGrains(t_.engine), s_.fill.settle_ke_per_grain_J);
}

// Settles the grains behind the plug until the kinetic energy per parcel is below the criterion,
// not before they had time to fall the lattice's height. Returns false if interrupted.
bool Simulation::settle() {
  // A lattice must fall its height before it can be at rest; an imported packing is already
  // packed and only needs its contacts to come back (many collision times).
  const double fall = s_.fill.packing ? kImportedSettleMin_s
                                      : std::sqrt(2 * std::max(TopOfGrains(t_.engine), 1e-3) / kG);
  const auto chunk = static_cast<std::uint64_t>(std::max(1.0, std::round(kSettleCheck_s / dt_)));
  Progress progress("settling", 0);
  while (true) {
    for (std::uint64_t k = 0; k < chunk; ++k) {
      if (interrupted()) return false;
      if (s_.snapshots.during_fill && t_.engine.time_s() >= b_.next_snapshot_s) snapshot();
      step();
      particle_steps_ += static_cast<double>(t_.engine.size());
    }
    const double ke = t_.engine.kinetic_energy_J() / static_cast<double>(t_.engine.size());
    b_.settle_ke = ke;
    progress.update(t_.engine.time_s(),
                    fmt::format("t = {:.3f} s, KE/parcel = {:.2e} J (target {:.1e})",
                                t_.engine.time_s(), ke, s_.fill.settle_ke_per_grain_J));
    if (t_.engine.time_s() >= fall && ke < s_.fill.settle_ke_per_grain_J) break;
    if (t_.engine.time_s() > s_.fill.settle_max_s)
      throw RunError(
          fmt::format("{}: the packing did not settle: kinetic energy {:.3g} J per parcel "
                      "after {:.3g} s, criterion {:g} J ([fill] settle_ke_per_grain_J; "
                      "raise [fill] settle_max_s to wait longer)",
                      s_.source_path, ke, t_.engine.time_s(), s_.fill.settle_ke_per_grain_J));
  }
  progress.finish();
  b_.fill_time_s = t_.engine.time_s();
  spdlog::info("settled after {:.3f} s: KE/parcel = {:.2e} J, top of the packing {:.2f} mm",
               t_.engine.time_s(), b_.settle_ke, 1e3 * TopOfGrains(t_.engine));
  save_packing();
  b_.phase = Phase::kPiston;
  b_.phase_start_s = t_.engine.time_s();
  return true;
}

void Simulation::save_packing() const {
  std::filesystem::create_directories(o_.packing_cache);
  h5::H5File f = h5::H5File::Create(packing_file());
  f.root().set_attr("key", PackingKeyText(s_, dt_));
  f.root().set_attr("silotwin_format", "dem_packing");
  f.root().set_attr("settle_time_s", t_.engine.time_s());
  f.root().set_attr("ke_per_parcel_J", b_.settle_ke);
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
    t_.engine.set_body_load(t_.piston, -c * t_.engine.body(t_.piston).velocity_m_s);
    step();
    particle_steps_ += static_cast<double>(t_.engine.size());
  }
  t_.engine.set_body_load(t_.piston, 0.0);
  b_.fill_time_s = t_.engine.time_s();
  spdlog::info("piston settled on the column: bottom at {:.2f} mm, {:.4g} kg",
               1e3 * t_.engine.body(t_.piston).z_m, M);
  b_.phase = Phase::kDischarge;
  return true;
}

// Swaps the plug for the base plate and takes the energy baseline one step later, so that the
// energy the plug's contacts held (released by removing it, not by the flow) is not counted.
void Simulation::open_orifice() {
  t_.engine.set_wall_enabled(t_.plug, false);
  t_.engine.set_wall_enabled(t_.base, true);
  if (o_.energy_balance)
    t_.engine.enable_tallies(
        true, o_.exact_dissipation ? dem::TallyMode::kExact : dem::TallyMode::kBalance);
  b_.column_h_m = s_.piston.present
                      ? t_.engine.body(t_.piston).z_m
                      : FreeSurface_m(t_.engine, tube_radius_, 2 * s_.parcel_diameter_m());
  dem::StressRegion region;
  region.radius = tube_radius_;
  region.z_min = 0;
  region.z_max = b_.column_h_m;
  t_.engine.set_stress_region(region);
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
  if (o_.energy_balance)  // the stress sum is a tally
    b_.p_mean_sum +=
        (tal.stress_sum[0] + tal.stress_sum[4] + tal.stress_sum[8]) / (3 * area_ * b_.column_h_m);
  b_.avg_steps += 1;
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
  smp.P_mean_Pa = b_.p_mean_sum / b_.avg_steps;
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
  b_.p_bottom_sum = b_.p_mean_sum = b_.avg_steps = 0;
  // The column for the next interval's mean pressure.
  b_.column_h_m = std::max(h, s_.parcel_diameter_m());
  dem::StressRegion region;
  region.radius = tube_radius_;
  region.z_min = 0;
  region.z_max = b_.column_h_m;
  t_.engine.set_stress_region(region);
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
    if (below_stop_h_since_s_ < 0) below_stop_h_since_s_ = t;
    if (t - below_stop_h_since_s_ >= 0.5 * s_.output.Q_window_s) {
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
    case StopRule::kPistonLanded: {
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
        stop_reason_ = fmt::format("piston landed: slower than {:g} mm/s for {:g} s",
                                   kPistonStill_mm_s, s_.run.stall_s);
        return true;
      }
      return false;
    }
  }
  return false;
}

bool Simulation::discharge() {
  if (b_.t_open_s == 0) open_orifice();
  const auto scan_every = static_cast<std::uint64_t>(std::max(1.0, std::round(kScan_s / dt_)));
  Progress progress("discharge", s_.run.duration_s);
  const auto start = Clock::now();
  double ps_start = particle_steps_;
  if (since_open() >= b_.next_sample_s) sample();
  while (true) {
    if (interrupted()) return false;
    if (s_.snapshots.interval_s > 0 && t_.engine.time_s() >= b_.next_snapshot_s) snapshot();
    step();
    particle_steps_ += static_cast<double>(t_.engine.size());
    accumulate_pressures();
    if (t_.engine.step_count() % scan_every == 0) {
      scan_crossings();
      remove_fallen();
    }
    if (since_open() + 1e-12 >= b_.next_sample_s) {
      scan_crossings();
      sample();
      const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
      const double rate = elapsed > 0 ? (particle_steps_ - ps_start) / elapsed : 0;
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
  b_.phase = Phase::kDone;
  return true;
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
  run.numbers["threads"] = s_.run.thread_count();
  // The settled column's own bulk density (MeasureColumnPacking), beside the experiment file's.
  run.numbers["packing_number_density_per_m3"] = b_.packing.parcels_per_m3 * s_.grains_per_parcel();
  run.numbers["packing_fraction"] = b_.packing.solid_fraction;
  WriteRuns(o_.output, {run});
  if (o_.csv) WriteCsv(*o_.csv, run);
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
  const h5::Group rec = root.create_group("recorder");
  rec.write_matrix("samples", FlattenSamples(rec_.samples()), rec_.samples().size(), kSampleFields);
  rec.write("crossings", rec_.crossings());
  std::vector<double> snaps;
  for (const auto& e : snapshots_.entries())
    snaps.insert(snaps.end(), {e.time_s, static_cast<double>(e.grains), e.piston ? 1.0 : 0.0});
  rec.write_matrix("snapshots", snaps, snapshots_.entries().size(), 3);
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
  const h5::Group rec = root.open_group("recorder");
  std::size_t rows = 0, cols = 0;
  const std::vector<double> samples = rec.read_matrix("samples", rows, cols);
  rec_.restore(UnflattenSamples(samples, rows), rec.read_doubles("crossings"));
  const std::vector<double> snaps = rec.read_matrix("snapshots", rows, cols);
  std::vector<SnapshotWriter::Entry> entries;
  for (std::size_t i = 0; i < rows; ++i)
    entries.push_back(
        {snaps[3 * i], static_cast<std::size_t>(snaps[3 * i + 1]), snaps[3 * i + 2] != 0});
  snapshots_.restore(std::move(entries));
  // The piston's drag load and the stress region are set-up, not state: set them again.
  if (b_.phase == Phase::kDischarge && b_.t_open_s > 0) {
    if (s_.piston.present) t_.engine.set_body_load(t_.piston, 0.0);  // else it stays parked
    if (o_.energy_balance)
      t_.engine.enable_tallies(
          true, o_.exact_dissipation ? dem::TallyMode::kExact : dem::TallyMode::kBalance);
    dem::StressRegion region;
    region.radius = tube_radius_;
    region.z_min = 0;
    region.z_max = b_.column_h_m;
    t_.engine.set_stress_region(region);
  }
  spdlog::info("resumed {} at t = {:.4f} s ({} parcels)", file.string(), t_.engine.time_s(),
               t_.engine.size());
}

SimulateSummary Simulation::run() {
  if (o_.resume)
    load_resume();
  else
    start_fresh();
  bool done = true;
  try {
    if (done && b_.phase == Phase::kSettle) done = settle();
    if (done && b_.phase == Phase::kPiston) done = settle_piston();
    if (done && b_.phase == Phase::kDischarge) done = discharge();
  } catch (const RunError& err) {
    stop_by_watchdog(err);
  }

  SimulateSummary sum;
  sum.finished = done;
  sum.stop_reason = done ? stop_reason_ : "interrupted";
  sum.parcels = b_.parcels_at_open;
  sum.dt_s = dt_;
  sum.steps = steps_this_run_;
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
  sum.particle_steps_per_s = sum.wall_s > 0 ? particle_steps_ / sum.wall_s : 0;
  sum.packing_reused = b_.packing_reused;
  sum.packing_file = packing_file();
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

}  // namespace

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

std::string PackingKeyText(const Scene& s, double dt_s) {
  const Experiment& e = s.experiment;
  std::string packing_hash = "none";
  if (s.fill.packing) packing_hash = fmt::format("{:016x}", Fnv1a(ReadTextFile(*s.fill.packing)));
  return fmt::format(
      "silotwin {}; silo Ds={:.17g} H={:.17g} mm; grains d={:.17g} mm rho={:.17g} "
      "bulk={:.17g}; piston H={:.17g} D={:.17g} mm; parcels={} dist={} spread={:.17g} seed={} "
      "settle={:.17g} J max={:.17g} s packing={} unit={:.17g}; material Y={:.17g} nu={:.17g} "
      "e={:.17g} mu={:.17g} mu_w={:.17g} mu_r={:.17g}; dt={:.17g} s threads={}; coarse={:.17g} "
      "softening={:.17g} springs={}",
      VersionDetail(), e.silo.diameter_mm, e.silo.height_mm, e.grains.diameter_mm,
      e.grains.density_kg_m3, e.grains.bulk_density_kg_m3, e.piston.height_mm, e.piston.diameter_mm,
      s.fill.packing ? -1 : s.parcel_count(), ToString(s.fill.size_distribution),
      s.fill.size_spread, s.fill.seed, s.fill.settle_ke_per_grain_J, s.fill.settle_max_s,
      packing_hash, s.fill.packing_unit_m, s.material.young_modulus_Pa, s.material.poisson_ratio,
      s.material.restitution, s.material.friction, s.material.wall_friction,
      s.material.rolling_friction, dt_s, s.run.thread_count(), s.scaling.coarse_graining,
      s.scaling.stiffness_softening, s.run.double_springs ? "double" : "float");
}

std::string PackingKey(const Scene& s, double dt_s) {
  return fmt::format("{:016x}", Fnv1a(PackingKeyText(s, dt_s)));
}

SimulateSummary Simulate(const Scene& scene, const SimulateOptions& options) {
  Simulation sim(scene, options);
  return sim.run();
}

}  // namespace silotwin::twin
