// silotwin simulate SCENE -o RUN.h5: replays a scene in the DEM engine, from the fill to the end of
// the discharge, into the shared time-series format (and snapshots, if the scene asks for them).
#include <atomic>
#include <csignal>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/twin/scene.hpp"
#include "silotwin/twin/simulate.hpp"

namespace silotwin::cli {

namespace {

std::atomic<bool> g_interrupt{false};
extern "C" void OnSignal(int) { g_interrupt.store(true); }

struct SimulateArgs {
  std::string scene;
  std::string output;
  std::string csv;
  std::string packings;
  bool resume = false;
  bool no_energy_balance = false;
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
  cmd.footer(
      "Examples:\n"
      "  silotwin simulate data_samples/scenes/unforced_small.toml -o unforced.h5 --csv "
      "unforced.csv\n"
      "  silotwin simulate data_samples/scenes/forced_small.toml -o forced.h5\n"
      "  silotwin simulate data_samples/scenes/forced_small.toml -o forced.h5 --resume\n"
      "Ctrl-C or SIGTERM saves the state to RUN.h5.resume and the series so far to RUN.h5 (exit "
      "status 1); --resume continues it bit-exactly. Snapshots (if the scene asks) go to RUN.xdmf "
      "and RUN.snapshots/.");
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
    o.interrupt = &g_interrupt;
    std::signal(SIGINT, OnSignal);
    std::signal(SIGTERM, OnSignal);
    const twin::SimulateSummary s = twin::Simulate(scene, o);
    std::signal(SIGINT, SIG_DFL);
    std::signal(SIGTERM, SIG_DFL);
    if (!s.finished) {
      spdlog::warn(
          "interrupted at t = {:.4f} s of discharge: state saved to {}, series so far to {}; "
          "continue with --resume",
          s.t_end_s, s.resume_file.string(), a->output);
      return kExitRunFailure;
    }
    fmt::print("{}: {}\n", scene.name, s.stop_reason);
    fmt::print("  parcels          {} at the opening (dt = {:.3g} s, {} steps, {} threads)\n",
               s.parcels, s.dt_s, s.steps, scene.run.thread_count());
    fmt::print("  fill             {:.3f} s simulated{}\n", s.fill_time_s,
               s.packing_reused ? fmt::format(" (packing reused: {})", s.packing_file.string())
                                : fmt::format(" (packing saved: {})", s.packing_file.string()));
    fmt::print(
        "  discharge        {:.3f} s, {:.0f} grains out, mean Q = {:.4g} grains/s (20-80 %)\n",
        s.t_end_s, s.grains_out, s.mean_Q_per_s);
    fmt::print("  Beverloo         Q = {:.4g} grains/s (C = {:g}, k = {:g})\n",
               scene.experiment.beverloo_flow_per_s(), scene.experiment.beverloo.C,
               scene.experiment.beverloo.k);
    if (o.energy_balance)
      fmt::print("  energy closure   {:.3g} % of the work put in\n", 100 * s.closure_error);
    fmt::print("  speed            {:.1f} s wall, {:.3g} particle-steps/s\n", s.wall_s,
               s.particle_steps_per_s);
    fmt::print("  output           {}{}\n", a->output, a->csv.empty() ? "" : ", " + a->csv);
    return kExitOk;
  };
}

}  // namespace silotwin::cli
