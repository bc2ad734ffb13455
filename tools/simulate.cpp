// silotwin simulate SCENE -o RUN.h5: replays a scene in the DEM engine, from the fill to the end of
// the discharge, into the shared time-series format (and snapshots, if the scene asks for them).
#include <algorithm>
#include <fstream>
#include <string>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "interrupt.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/twin/scene.hpp"
#include "silotwin/twin/simulate.hpp"

namespace silotwin::cli {

namespace {

// This invocation's share of a phase, when it ran any of it.
void PrintPhase(const char* name, const twin::PhaseCost& c) {
  if (c.steps == 0) return;
  fmt::print(
      "  {:<16} {:.4g} s simulated, {} steps, {:.4g} particle-steps in {:.1f} s wall: "
      "{:.3g} particle-steps/s ({:.1f} CPU-s: {:.3g} per CPU-second)\n",
      name, c.simulated_s, c.steps, c.particle_steps, c.wall_s, c.particle_steps_per_s(), c.cpu_s,
      c.particle_steps_per_cpu_s());
}

// The process's peak resident set (VmHWM), bytes.
double PeakRssBytes() {
  std::ifstream status("/proc/self/status");
  for (std::string key; status >> key;)
    if (key == "VmHWM:") {
      double kib = 0;
      status >> kib;
      return 1024 * kib;
    }
  return 0;
}

struct SimulateArgs {
  std::string scene;
  std::string output;
  std::string csv;
  std::string packings;
  bool resume = false;
  bool no_energy_balance = false;
  bool exact_dissipation = false;
};

}  // namespace

CommandRunner SetupSimulate(CLI::App& cmd) {
  auto a = std::make_shared<SimulateArgs>();
  cmd.add_option("scene", a->scene, "scene file (.toml) naming its experiment file")->required();
  cmd.add_option("-o,--output", a->output, "the run's time series (HDF5, shared format)")
      ->required();
  cmd.add_option("--csv", a->csv, "also export the series as CSV");
  cmd.add_option("--packings", a->packings,
                 "folder of settled packings, reused by runs with the same key (default: "
                 "packings/ beside the output)");
  cmd.add_flag("--resume", a->resume, "continue an interrupted run from RUN.h5.resume");
  cmd.add_flag("--no-energy-balance", a->no_energy_balance,
               "skip the energy tallies (no W_D, P_mean or energy closure; faster): a run read for "
               "Q, h and P_bottom only");
  cmd.add_flag("--exact-dissipation", a->exact_dissipation,
               "W_D from the exact per-contact tally instead of the energy balance (slower): the "
               "energy closure then checks the balance; the default's W_D is its remainder")
      ->excludes("--no-energy-balance");
  cmd.footer(
      "Examples:\n"
      "  silotwin simulate data_samples/scenes/unforced_small.toml -o unforced.h5 --csv "
      "unforced.csv\n"
      "  silotwin simulate data_samples/scenes/forced_small.toml -o forced.h5\n"
      "  silotwin simulate data_samples/scenes/forced_small.toml -o forced.h5 --resume\n"
      "Ctrl-C or SIGTERM saves the state to RUN.h5.resume and the series so far to RUN.h5 (exit "
      "status 1); --resume continues it bit-exactly. A long run also writes that state every few "
      "minutes ([output] checkpoint_min; by default every 5 min for a run projected past 10 min),\n"
      "so that one killed without warning (SIGKILL, out of memory, a lost node) resumes from its "
      "last checkpoint with --resume, bit-exactly too. Snapshots (if the scene asks) go to "
      "RUN.xdmf and RUN.snapshots/.");
  return [a]() {
    const twin::Scene scene = twin::LoadScene(a->scene);
    twin::SimulateOptions o;
    o.output = a->output;
    if (!a->csv.empty()) o.csv = a->csv;
    o.packing_cache = a->packings.empty()
                          ? std::filesystem::absolute(o.output).parent_path() / "packings"
                          : std::filesystem::path(a->packings);
    o.resume = a->resume;
    o.energy_balance = !a->no_energy_balance;
    o.exact_dissipation = a->exact_dissipation;
    const twin::SimulateSummary s = [&] {
      const InterruptGuard interrupt;
      o.interrupt = interrupt.flag();
      return twin::Simulate(scene, o);
    }();
    if (!s.finished) {
      spdlog::warn(
          "interrupted at t = {:.4f} s of discharge: state saved to {}, series so far to {}; "
          "continue with --resume",
          s.t_end_s, s.resume_file.string(), a->output);
      return kExitRunFailure;
    }
    fmt::print("{}: {}\n", scene.name, s.stop_reason);
    fmt::print("  parcels          {} at the opening (dt = {:.3g} s, {} steps, {} threads)\n",
               s.parcels, s.dt_s, s.steps, scene.run.threads);
    fmt::print("  fill             {:.3f} s simulated{}\n", s.fill_time_s,
               s.packing_reused ? fmt::format(" (packing reused: {})", s.packing_file.string())
                                : fmt::format(" (packing saved: {})", s.packing_file.string()));
    fmt::print(
        "  discharge        {:.3f} s, {:.0f} grains out, mean Q = {:.4g} grains/s (20-80 %)\n",
        s.t_end_s, s.grains_out, s.mean_Q_per_s);
    fmt::print("  Beverloo         Q = {:.4g} grains/s (C = {:g}, k = {:g})\n",
               scene.experiment.beverloo_flow_per_s(), scene.experiment.beverloo.C,
               scene.experiment.beverloo.k);
    if (o.exact_dissipation)
      fmt::print("  energy closure   {:.3g} % of the work put in (exact dissipation tally)\n",
                 100 * s.closure_error);
    else if (o.energy_balance)
      fmt::print(
          "  energy balance   W_D is the balance's remainder (closure by construction; "
          "--exact-dissipation checks it)\n");
    fmt::print("  speed            {:.1f} s wall, {:.3g} particle-steps/s\n", s.wall_s,
               s.particle_steps_per_s);
    PrintPhase("settle", s.settle);
    PrintPhase("piston", s.piston);
    PrintPhase("discharge", s.discharge);
    if (s.run.pieces != 1) {  // resumed: what the whole run cost, its earlier pieces included
      if (s.run.pieces == 0)
        fmt::print("  whole run        resumed from a state that did not record its cost\n");
      else
        fmt::print(
            "  whole run        {} pieces: {:.1f} s wall, {:.1f} CPU-s, {:.4g} particle-steps\n",
            s.run.pieces, s.run.wall_s, s.run.cpu_s, s.run.particle_steps);
    }
    const double peak = PeakRssBytes();
    fmt::print("  memory           engine {:.0f} B/parcel; peak RSS {:.0f} MiB ({:.0f} B/parcel)\n",
               s.engine_bytes_per_parcel, peak / (1 << 20),
               peak / static_cast<double>(std::max<std::size_t>(1, s.parcels)));
    if (s.checkpoint_period_s > 0)
      fmt::print("  checkpoints      {} written (every {:g} min, {:.1f} s writing)\n",
                 s.checkpoints, s.checkpoint_period_s / 60, s.checkpoint_wall_s);
    fmt::print("  output           {}{}\n", a->output, a->csv.empty() ? "" : ", " + a->csv);
    return kExitOk;
  };
}

}  // namespace silotwin::cli
