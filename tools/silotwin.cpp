// silotwin: video of a silo discharge -> flow-rate curves, DEM replay, calibration, report.
// Git-style subcommands; exit status 0 on success, 2 for bad usage or input, 1 for a run failure.
#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include "commands.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/progress.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/core/version.hpp"

namespace {

using silotwin::cli::CommandRunner;

struct Subcommand {
  const char* name;
  const char* summary;
  CommandRunner (*setup)(CLI::App&);
};

// Every subcommand, in the order `--help` lists them.
const Subcommand kSubcommands[] = {
    {"check", "validate experiment and scene files and print what follows from them",
     silotwin::cli::SetupCheck},
    {"track", "track the piston in videos: h(t) and Q(t) into the time-series format",
     silotwin::cli::SetupTrack},
    {"simulate", "replay an experiment in the DEM engine (scene file -> time series)",
     silotwin::cli::SetupSimulate},
    {"sweep", "run a study: a base scene and its variations, locally or over MPI, resumable",
     silotwin::cli::SetupSweep},
    {"calibrate", "fit DEM friction and stiffness to measured runs with Ceres",
     silotwin::cli::SetupCalibrate},
    {"fit", "fit Beverloo or the dissipation master curve to runs", silotwin::cli::SetupFit},
    {"report", "write the HTML report: experiment and simulation side by side",
     silotwin::cli::SetupReport},
    {"render", "render synthetic experiment videos with exact ground truth",
     silotwin::cli::SetupRender},
    {"calibrate-camera", "fit camera roll, radial distortion and scale to checkerboard views",
     silotwin::cli::SetupCalibrateCamera},
};

}  // namespace

int main(int argc, char** argv) {
  silotwin::SetCommandLine(argc, argv);
  // Thread-safe: sweeps and calibrations log from the runs they run in parallel.
  auto logger = spdlog::stderr_color_mt("silotwin");
  logger->set_pattern("%^silotwin: %v%$");
  spdlog::set_default_logger(logger);

  CLI::App app{
      "silotwin: silo-discharge experiments from video, their DEM twin, calibration and "
      "reports"};
  app.name("silotwin");
  app.set_version_flag("--version", silotwin::VersionDetail());
  bool quiet = false;
  app.add_flag("-q,--quiet", quiet, "only warnings and errors; no progress display");
  app.require_subcommand(1);
  app.footer(
      "Examples:\n"
      "  silotwin check data_samples/reference/experiment.toml\n"
      "  silotwin <command> --help\n"
      "Exit status: 0 success, 2 bad usage or input, 1 failure at run time.");

  std::vector<std::pair<CLI::App*, CommandRunner>> runners;
  for (const auto& sub : kSubcommands) {
    CLI::App* cmd = app.add_subcommand(sub.name, sub.summary);
    cmd->fallthrough();  // --quiet may follow the subcommand
    runners.emplace_back(cmd, sub.setup(*cmd));
  }

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);  // prints help/version (status 0) or the usage error
    return code == 0 ? silotwin::kExitOk : silotwin::kExitBadInput;
  }
  silotwin::SetQuiet(quiet);
  spdlog::set_level(quiet ? spdlog::level::warn : spdlog::level::info);

  try {
    for (auto& [cmd, run] : runners)
      if (cmd->parsed()) return run();
  } catch (const silotwin::InputError& e) {
    spdlog::error("{}", e.what());
    return silotwin::kExitBadInput;
  } catch (const silotwin::RunError& e) {
    spdlog::error("{}", e.what());
    return silotwin::kExitRunFailure;
  } catch (const std::exception& e) {
    spdlog::error("internal error: {}", e.what());
    return silotwin::kExitRunFailure;
  }
  return silotwin::kExitBadInput;
}
