#include "silotwin/twin/cost.hpp"

#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <limits>
#include <thread>
#include <tuple>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "clocks.hpp"
#include "fill.hpp"
#include "silo.hpp"
#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/paths.hpp"
#include "silotwin/core/statistics.hpp"
#include "silotwin/core/toml_reader.hpp"
#include "silotwin/dem/packing.hpp"
#include "silotwin/twin/simulate.hpp"

namespace silotwin::twin {

namespace {

// How long the kinetic energy takes to decay to the criterion once MinimumSettleTime has passed,
// as measured (bench/full_size, and the small scenes of tests/twin): after a lattice's fall its
// rebound dies within about that time again; a deposited column loads its contacts and rings
// down in a few of its own elastic transit times.
constexpr double kLatticeDecayFactor = 0.25;  // x the fall time
// The full reference column (bench/full_size): settled at 0.014 s with 2 quenches; the 16 mm test
// silo at 0.010 s.
constexpr double kPackedDecay_s = 0.01;

std::uint64_t Mix(std::uint64_t h, std::uint64_t word) {
  h ^= word;
  h *= 0x9e3779b97f4a7c15ull;
  return h ^ (h >> 29);
}

std::uint64_t HashText(const std::string& text) {
  std::uint64_t h = 0x243f6a8885a308d3ull;
  for (unsigned char c : text) h = Mix(h, c);
  return h;
}

// The running executable's bytes, hashed once: a rebuilt engine is another build even where the
// version string (set when CMake configured) did not change.
std::string BuildIdentity() {
  static const std::string id = [] {
    std::ifstream exe("/proc/self/exe", std::ios::binary);
    if (!exe) return std::string("unknown executable");
    std::uint64_t h = 0x13198a2e03707344ull, bytes = 0;
    std::array<char, 1 << 16> buf{};
    while (exe.read(buf.data(), buf.size()) || exe.gcount() > 0) {
      const auto n = static_cast<std::size_t>(exe.gcount());
      for (std::size_t i = 0; i + 8 <= n; i += 8) {
        std::uint64_t w = 0;
        std::copy_n(buf.data() + i, 8, reinterpret_cast<char*>(&w));
        h = Mix(h, w);
      }
      for (std::size_t i = n - n % 8; i < n; ++i) h = Mix(h, static_cast<unsigned char>(buf[i]));
      bytes += n;
    }
    return fmt::format("executable {:016x} ({} bytes)", h, bytes);
  }();
  return id;
}

std::string MachineIdentity() {
  std::array<char, 256> host{};
  gethostname(host.data(), host.size() - 1);
  std::string cpu = "unknown CPU";
  std::ifstream info("/proc/cpuinfo");
  for (std::string line; std::getline(info, line);)
    if (line.rfind("model name", 0) == 0) {
      cpu = line.substr(line.find(':') + 2);
      break;
    }
  return fmt::format("host {}, {}, {} logical CPUs", host.data(), cpu,
                     std::thread::hardware_concurrency());
}

std::string SpeedKey(const Scene& s) {
  return fmt::format(
      "silotwin engine speed 4; {}; {}; {} parcels; threads {}; rolling {}; wall material {}; "
      "piston material {}; springs {}; balance every {}",
      BuildIdentity(), MachineIdentity(), CalibrationParcels(s.parcel_count()), s.run.threads,
      s.material.rolling_friction > 0 ? "CDT" : "none",
      s.material.wall_friction != s.material.friction ? "own" : "the grains'",
      s.material.piston_friction_used() != s.material.wall_friction ? "own" : "the wall's",
      s.run.double_springs ? "double" : "float", s.run.balance_every);
}

std::filesystem::path SpeedFile(const std::filesystem::path& dir, const std::string& key) {
  return dir / fmt::format("engine_speed-{:016x}.toml", HashText(key));
}

double LoadAverage() {
  double load = 0;
  return getloadavg(&load, 1) == 1 ? load : 0.0;
}

std::optional<EngineSpeed> ReadCachedSpeed(const std::filesystem::path& file,
                                           const std::string& key) {
  if (!IsRegularFile(file)) return std::nullopt;
  try {
    const TomlDocument doc(ReadTextFile(file), file.string());
    const TomlSection root = doc.root();
    if (root.string("key") != key) return std::nullopt;  // a hash collision: measure
    EngineSpeed sp;
    sp.plain_per_s = root.number("plain_particle_steps_per_s", {Positive()});
    sp.tallied_per_s = root.number("tallied_particle_steps_per_s", {Positive()});
    sp.plain_per_cpu_s = root.number("plain_particle_steps_per_cpu_s", {Positive()});
    sp.tallied_per_cpu_s = root.number("tallied_particle_steps_per_cpu_s", {Positive()});
    sp.load_average = root.number("load_average", {NonNegative()});
    sp.parcels = static_cast<std::size_t>(root.integer("parcels", 1, 1LL << 40));
    sp.threads = static_cast<int>(root.integer("threads", 0, 1024));
    root.optional_string("measured_utc");
    doc.finish();
    if (sp.load_average > LoadAverage() + 1) return std::nullopt;  // calmer now: measure again
    sp.key = key;
    sp.cache_file = file;
    sp.from_cache = true;
    return sp;
  } catch (const InputError& e) {
    spdlog::warn("{}; measuring the engine's speed again", e.what());
    return std::nullopt;
  }
}

void WriteCachedSpeed(const EngineSpeed& sp) {
  std::error_code ec;
  std::filesystem::create_directories(sp.cache_file.parent_path(), ec);
  const std::time_t now = std::time(nullptr);
  std::array<char, 32> utc{};
  std::strftime(utc.data(), utc.size(), "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  try {
    WriteFileAtomically(
        sp.cache_file,
        fmt::format("# silotwin's measured engine speed (twin/cost.hpp); delete it to measure "
                    "again\nkey = \"{}\"\nplain_particle_steps_per_s = {:.17g}\n"
                    "tallied_particle_steps_per_s = {:.17g}\nplain_particle_steps_per_cpu_s = "
                    "{:.17g}\ntallied_particle_steps_per_cpu_s = {:.17g}\nload_average = {:.17g}\n"
                    "parcels = {}\nthreads = {}\nmeasured_utc = \"{}\"\n",
                    sp.key, sp.plain_per_s, sp.tallied_per_s, sp.plain_per_cpu_s,
                    sp.tallied_per_cpu_s, sp.load_average, sp.parcels, sp.threads, utc.data()));
  } catch (const RunError& e) {  // an unwritable cache costs a measurement next time, nothing more
    spdlog::warn("{} (the engine's speed is not cached)", e.what());
  }
}

// Particle-steps per second of wall time and of CPU time, over `steps` steps of the engine.
std::pair<double, double> Rates(dem::Engine& e, int steps) {
  const auto start = Clock::now();
  const double cpu0 = CpuSeconds();
  for (int k = 0; k < steps; ++k) e.step();
  const double wall = std::chrono::duration<double>(Clock::now() - start).count();
  const double cpu = CpuSeconds() - cpu0;
  const double work = static_cast<double>(e.size()) * steps;
  const double huge = std::numeric_limits<double>::max();
  return {wall > 0 ? work / wall : huge, cpu > 0 ? work / cpu : huge};
}

// The calibration column: the scene's walls, material and threads, CalibrationParcels of its
// parcels deposited behind the plug.
Scene CalibrationScene(const Scene& scene) {
  Scene cal = scene;
  cal.fill.packing.reset();
  cal.fill.height_mm.reset();
  cal.fill.method = FillMethod::kDeposition;
  const long long parcels = CalibrationParcels(scene.parcel_count());
  cal.fill.grains = std::llround(static_cast<double>(parcels) * scene.grains_per_parcel());
  return cal;
}

// The discharge's length and its sum of grains x time, from Beverloo's steady drain.
struct Drain {
  double t_s = 0, grain_seconds = 0;
  std::string basis;
};
Drain ProjectDrain(const Scene& s, double parcels, double q_parcels) {
  const double limit = s.run.duration_s;
  Drain d;
  if (q_parcels <= 0) {
    d.t_s = limit;
    d.grain_seconds = parcels * limit;
    d.basis = "no Beverloo flow through this orifice: the whole [run] duration_s";
    return d;
  }
  const double empty = parcels / q_parcels;
  const char* rule = s.run.until == StopRule::kTime ? "until time" : "until empty";
  if (s.run.until == StopRule::kPistonLanded) rule = "until the piston lands";
  d.t_s = s.run.until == StopRule::kTime ? limit : std::min(limit, empty + s.run.stall_s);
  const double flowing = std::min(d.t_s, empty);
  d.grain_seconds = parcels * flowing - 0.5 * q_parcels * flowing * flowing;
  d.basis = fmt::format("Beverloo drain, {}{}", rule,
                        s.piston.present ? " (a forced flow is faster: an upper bound)" : "");
  return d;
}

}  // namespace

long long CalibrationParcels(long long parcels) {
  if (parcels < 100) return std::max(1LL, parcels);
  long long unit = 1;
  while (parcels / unit >= 100) unit *= 10;
  return (parcels + unit / 2) / unit * unit;
}

std::filesystem::path DefaultCostCacheDir() {
  if (const char* dir = std::getenv("SILOTWIN_CACHE_DIR"); dir && *dir) return dir;
  if (const char* xdg = std::getenv("XDG_CACHE_HOME"); xdg && *xdg)
    return std::filesystem::path(xdg) / "silotwin";
  if (const char* home = std::getenv("HOME"); home && *home)
    return std::filesystem::path(home) / ".cache" / "silotwin";
  return std::filesystem::temp_directory_path() / "silotwin";
}

EngineSpeed MeasureEngineSpeed(const Scene& scene, const std::filesystem::path& cache_dir) {
  const std::string key = SpeedKey(scene);
  const std::filesystem::path file = SpeedFile(cache_dir, key);
  if (auto cached = ReadCachedSpeed(file, key)) return *cached;
  const Scene cal = CalibrationScene(scene);
  const auto start = Clock::now();
  Twin t = BuildTwin(cal, SceneTimeStep(scene));
  InsertGrains(cal, t);
  t.engine.run(10);  // the first steps build the neighbour list and the contacts
  EngineSpeed sp;
  sp.load_average = LoadAverage();
  // Plain and tallied passes alternate and each rate is the median of its rounds: with one pass
  // of each in turn, a change of the machine's load between them went into their ratio (the
  // tally once cost 24 % here, where bench/dem measures 9 %).
  std::array<std::vector<double>, 4> rates;  // plain, plain per CPU-s, tallied, tallied per CPU-s
  t.engine.set_balance_interval(scene.run.balance_every);  // as silotwin simulate will
  const int steps = std::clamp(
      static_cast<int>(std::lround(kCalibrationWork / static_cast<double>(t.engine.size()))),
      kCalibrationMinSteps, kCalibrationMaxSteps);
  for (int round = 0; round < kCalibrationRounds; ++round) {
    for (const bool tallied : {false, true}) {
      t.engine.enable_tallies(tallied, dem::TallyMode::kBalance);  // silotwin simulate's W_D
      t.engine.run(2);  // the tally's first step only records
      const auto [wall, cpu] = Rates(t.engine, steps);
      rates[tallied ? 2 : 0].push_back(wall);
      rates[tallied ? 3 : 1].push_back(cpu);
    }
  }
  sp.plain_per_s = Median(rates[0]), sp.plain_per_cpu_s = Median(rates[1]);
  sp.tallied_per_s = Median(rates[2]), sp.tallied_per_cpu_s = Median(rates[3]);
  sp.threads = scene.run.threads;
  sp.parcels = t.engine.size();
  sp.key = key;
  sp.cache_file = file;
  spdlog::info(
      "engine speed measured in {:.1f} s: {:.3g} particle-steps/s ({:.3g} with the energy tally) "
      "on {} parcels, {} threads, load {:.1f}; cached in {}",
      std::chrono::duration<double>(Clock::now() - start).count(), sp.plain_per_s, sp.tallied_per_s,
      sp.parcels, sp.threads, sp.load_average, file.string());
  WriteCachedSpeed(sp);
  return sp;
}

double ExpectedSettleTime(const Scene& s) {
  const bool packed = s.fill.packing || s.fill.method == FillMethod::kDeposition;
  const double min_s = ExpectedMinimumSettleTime(s);
  return std::min(packed ? min_s + kPackedDecay_s : (1 + kLatticeDecayFactor) * min_s,
                  s.fill.settle_max_s);
}

double ReplayCost::particle_steps() const {
  return settle.particle_steps + piston.particle_steps + discharge.particle_steps;
}

double ReplayCost::wall_s() const { return settle.wall_s + piston.wall_s + discharge.wall_s; }

double ReplayCost::cpu_s() const {
  if (!speed) return std::nan("");
  return (settle.particle_steps + piston.particle_steps) / speed->plain_per_cpu_s +
         discharge.particle_steps /
             (energy_balance ? speed->tallied_per_cpu_s : speed->plain_per_cpu_s);
}

ReplayCost EstimateCost(const Scene& scene, const CostOptions& options) {
  ReplayCost c;
  c.dt_s = SceneTimeStep(scene);
  // An imported packing brings its own count (the scene's is the experiment's fill).
  c.parcels = scene.fill.packing
                  ? static_cast<long long>(dem::ReadPacking(*scene.fill.packing).size())
                  : scene.parcel_count();
  const auto n = static_cast<double>(c.parcels);
  c.settle.simulated_s = ExpectedSettleTime(scene);
  c.settle.particle_steps = n * c.settle.simulated_s / c.dt_s;
  if (scene.piston.present) {
    c.piston.simulated_s = scene.piston.settle_s;
    c.piston.particle_steps = n * scene.piston.settle_s / c.dt_s;
  }
  c.beverloo_Q_per_s = scene.experiment.beverloo_flow_per_s();
  const Drain d = ProjectDrain(scene, n, c.beverloo_Q_per_s / scene.grains_per_parcel());
  c.discharge.simulated_s = d.t_s;
  c.discharge.particle_steps = d.grain_seconds / c.dt_s;
  c.discharge_basis = d.basis;
  c.energy_balance = options.energy_balance;
  const double nan = std::nan("");
  c.settle.wall_s = c.piston.wall_s = c.discharge.wall_s = nan;
  if (!options.measure) return c;
  c.speed = MeasureEngineSpeed(scene, options.cache_dir);
  c.settle.wall_s = c.settle.particle_steps / c.speed->plain_per_s;
  c.piston.wall_s = c.piston.particle_steps / c.speed->plain_per_s;
  c.discharge.wall_s = c.discharge.particle_steps /
                       (options.energy_balance ? c.speed->tallied_per_s : c.speed->plain_per_s);
  return c;
}

}  // namespace silotwin::twin
