// The anchor scene of bench/dem/liggghts (in.discharge) in silotwin: a settled packing in a
// 20 mm silo discharging through a 6 mm orifice; Hertz with tangential history, Y = 70 MPa, nu =
// 0.25, e = 0.95, mu = 0.5 (walls alike), dt = 2e-6 s, skin 0.3 mm. Grains below the box floor (z <
// -5 mm, where LIGGGHTS loses them) are removed every 100 steps, like LIGGGHTS' lost atoms. Prints
// one line: grains, steps, loop seconds, particle-steps/s (initial grains x steps / loop time, as
// the LIGGGHTS figure) and memory per grain:
//   bytes_per_grain       the engine's own arrays at the end (capacities; Engine::allocated_bytes)
//                         per grain present then; the others per grain at the start, of the data
//                         the process holds (RssAnon: the code paged in as the run reaches it,
//                         ~1.1 MB here whatever the grain count, is left out):
//   rss_bytes_per_grain   the growth of the resident data since before the engine was built
//   trimmed_rss_bytes_per_grain  the same after malloc_trim(0) returned the heap's free pages
//   peak_rss_bytes_per_grain  its high-water mark (VmHWM growth less the file-backed growth):
//                         during a list rebuild, when the old and the new list exist together
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <string>

#include <malloc.h>

#include <fmt/format.h>
#include <CLI/CLI.hpp>

#include "silotwin/dem/engine.hpp"
#include "silotwin/dem/packing.hpp"

namespace {
// A field of /proc/self/status in KiB (RssAnon: resident data now, RssFile: resident file-backed
// pages (code), VmHWM: the peak of their sum).
long StatusKiB(const std::string& field) {
  std::ifstream status("/proc/self/status");
  std::string key;
  long value = 0;
  while (status >> key) {
    if (key == field) {
      status >> value;
      return value;
    }
  }
  return 0;
}
long RssKiB() { return StatusKiB("RssAnon:"); }
// Resets VmHWM to the resident set now (Linux >= 4.0), so that the peak is the run's, not the
// packing reader's.
void ResetPeak() { std::ofstream("/proc/self/clear_refs") << "5"; }
}  // namespace

int main(int argc, char** argv) {
  using namespace silotwin::dem;
  CLI::App app{"silotwin side of the DEM benchmark against LIGGGHTS"};
  std::string packing;
  int threads = 1, steps = 10000;
  std::uint64_t balance_interval = 10;
  double orifice_mm = 6.0, mu = 0.5;
  std::string tallies = "none", springs = "float";
  app.add_option("--packing", packing, "x y z r file (metres)")->required();
  app.add_option("--threads", threads, "engine threads");
  app.add_option("--steps", steps, "steps to time");
  app.add_option("--orifice-mm", orifice_mm, "orifice diameter");
  app.add_option("--mu", mu, "friction");
  app.add_option("--tallies", tallies,
                 "energy/stress tallies: none, power (first order), exact (per contact) or balance "
                 "(what `silotwin simulate` uses for W_D)")
      ->check(CLI::IsMember({"none", "power", "exact", "balance"}));
  app.add_option("--balance-interval", balance_interval,
                 "balance: evaluate it every N steps (`silotwin simulate`: 10; 1 = every step)")
      ->check(CLI::PositiveNumber);
  app.add_option("--springs", springs, "tangential springs stored in float or double precision")
      ->check(CLI::IsMember({"float", "double"}));
  CLI11_PARSE(app, argc, argv);

  const auto spheres = ReadPacking(packing);
  malloc_trim(0);
  ResetPeak();
  const long rss_before = RssKiB();
  const long file_before = StatusKiB("RssFile:");
  Settings s;
  s.dt_s = 2e-6;
  s.skin_m = 0.3e-3;
  s.threads = threads;
  s.gravity = {0, 0, -9.81};
  s.expected_impact_speed_m_s = 1.0;
  s.springs = springs == "double" ? SpringPrecision::kDouble : SpringPrecision::kFloat;
  Engine e(s);
  Material glass;
  glass.young_Pa = 70e6;
  glass.poisson = 0.25;
  glass.restitution = 0.95;
  glass.friction = mu;
  const int mat = e.add_material(glass);
  CylinderWall tube;
  tube.radius = 0.010;
  e.add_wall(tube, mat);
  PlateWithHoleWall base;
  base.z = 0;
  base.hole_radius = 0.5e-3 * orifice_mm;
  e.add_wall(base, mat);
  for (const auto& p : spheres) {
    GrainSpec g;
    g.position = p.position;
    g.radius_m = p.radius_m;
    g.density_kg_m3 = 2500;
    g.material = mat;
    e.add_grain(g);
  }
  if (tallies != "none")
    e.enable_tallies(true, tallies == "exact"     ? TallyMode::kExact
                           : tallies == "balance" ? TallyMode::kBalance
                                                  : TallyMode::kPower);
  e.set_balance_interval(balance_interval);
  const std::size_t n0 = e.size();
  auto below_box = [](const GrainView& g) { return g.position.z < -0.005; };
  const auto start = std::chrono::steady_clock::now();
  for (int k = 0; k < steps; ++k) {
    e.step();
    if ((k + 1) % 100 == 0) e.remove_grains_if(below_box);
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const long rss_after = RssKiB();
  const long peak_after = StatusKiB("VmHWM:");
  const long file_growth = StatusKiB("RssFile:") - file_before;
  malloc_trim(0);
  const long rss_trimmed = RssKiB();
  const auto per_grain = [&](long kib) {
    return 1024.0 * static_cast<double>(kib) / static_cast<double>(n0);
  };
  fmt::print(
      "silotwin threads={} grains={} steps={} loop_s={:.4f} particle_steps_per_s={:.4e} "
      "bytes_per_grain={:.1f} rss_bytes_per_grain={:.1f} trimmed_rss_bytes_per_grain={:.1f} "
      "peak_rss_bytes_per_grain={:.1f} grains_left={} rebuilds={} listed_pairs={} contacts={} "
      "dissipated_J={:.9g}\n",
      threads, n0, steps, seconds, static_cast<double>(n0) * steps / seconds,
      static_cast<double>(e.allocated_bytes()) / static_cast<double>(e.size()),
      per_grain(rss_after - rss_before), per_grain(rss_trimmed - rss_before),
      per_grain(peak_after - (rss_before + file_before) - file_growth), e.size(), e.list_rebuilds(),
      e.listed_pairs(), e.contact_count(), e.tallies().total_dissipated_J());
  return 0;
}
