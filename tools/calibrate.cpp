// silotwin calibrate --measured RUN.h5... --scene SCENE.toml --fit friction,young -o CALIB.h5:
// fits the twin's material parameters to measured runs with Ceres
// (calibration/dem_calibration.hpp).
#include <algorithm>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "silotwin/calibration/dem_calibration.hpp"
#include "silotwin/calibration/replay_jobs.hpp"
#include "silotwin/calibration/twin_replay.hpp"
#include "silotwin/core/calibration_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/parallel/job_pool.hpp"
#include "silotwin/twin/scene.hpp"

namespace silotwin::cli {

namespace {

struct CalibrateArgs {
  std::vector<std::string> measured;
  std::string scene;
  std::string fit = "friction,young";
  std::string bounds;
  std::string start;
  std::string output;
  std::string cache;     // default: <output>.cache.jsonl
  std::string work_dir;  // default: <output>.replays
  std::string residuals = "Q";
  unsigned jobs = 2;
  int threads_per_rank = 1;
  int max_iterations = 12;
  int replicate_designs = 2;
  std::size_t cells = 20;
  std::optional<double> t_begin, t_end, h_low, h_high;
  double transient = 0.15;
};

int RunCalibrate(const CalibrateArgs& a) {
  const twin::Scene scene = twin::LoadScene(a.scene);
  const calib::TwinReplay model(scene, a.work_dir.empty() ? a.output + ".replays" : a.work_dir,
                                a.threads_per_rank);
  // Under mpirun or srun every rank holds the model; rank 0 calibrates, the others replay.
  const auto pool = parallel::StartJobPool(calib::ReplayJobHandler(model), a.jobs);
  if (!pool) return kExitOk;
  std::vector<Run> measured;
  for (const auto& file : a.measured)
    for (auto& run : ReadRuns(file)) {
      run.name = fmt::format("{}:{}", file, run.name);
      measured.push_back(std::move(run));
    }
  calib::CalibrationOptions options;
  options.parameters = calib::ParseParameters(a.fit, a.bounds, model, a.start);
  options.jobs = a.jobs;
  options.pool = pool.get();
  options.max_iterations = a.max_iterations;
  options.replicate_designs = a.replicate_designs;
  options.cache_file = a.cache.empty() ? a.output + ".cache.jsonl" : a.cache;
  options.residuals.h_cells = a.cells;
  options.residuals.use_Q_of_h = a.residuals.find('Q') != std::string::npos;
  options.residuals.use_h_of_t = a.residuals.find('h') != std::string::npos;
  auto& w = options.residuals.window;
  w.t_begin_s = a.t_begin;
  w.t_end_s = a.t_end;
  w.h_low_mm = a.h_low;
  w.h_high_mm = a.h_high;
  w.transient_fraction = a.transient;

  std::vector<std::string> names;
  for (const auto& spec : options.parameters) names.push_back(spec.name);
  const bool walls_follow = std::find(names.begin(), names.end(), "friction") != names.end() &&
                            model.WallFrictionFollows(names);
  if (walls_follow)
    spdlog::info("{} gives no wall_friction: the fitted friction is the walls' too", a.scene);
  CalibrationResult result = calib::Calibrate(model, measured, options);
  if (walls_follow) result.provenance.wall_friction = "the fitted friction (the scene gives none)";
  const Provenance p = Provenance::Current();
  result.provenance.tool_version = p.tool_version;
  result.provenance.command_line = p.command_line;
  result.provenance.created_utc = p.created_utc;
  result.provenance.scene_file = a.scene;
  result.files["scene.toml"] = scene.source_text;
  result.files["experiment.toml"] = scene.experiment.source_text;
  WriteCalibration(a.output, result);
  fmt::print("calibration of {} against {} measured run(s):\n{}", scene.name, measured.size(),
             calib::Summarize(result));
  spdlog::info("wrote {} (calibrated scene in /files/calibrated_scene.toml)", a.output);
  return kExitOk;
}

}  // namespace

CommandRunner SetupCalibrate(CLI::App& cmd) {
  auto a = std::make_shared<CalibrateArgs>();
  cmd.add_option("--measured", a->measured,
                 "measured runs (.h5); every run in them is fitted, repeats of one load (same "
                 "experiment and overweight) as their mean")
      ->required()
      ->check(CLI::ExistingFile);
  cmd.add_option("--scene", a->scene, "the scene the twin replays")
      ->required()
      ->check(CLI::ExistingFile);
  cmd.add_option("--fit", a->fit, "parameters: friction, wall_friction, restitution, young")
      ->capture_default_str();
  cmd.add_option("--bounds", a->bounds, "NAME=LOWER:UPPER,... (defaults per parameter)");
  cmd.add_option("--start", a->start, "NAME=VALUE,... (default: the scene's own values)");
  cmd.add_option("-o,--output", a->output, "CALIB.h5")->required();
  cmd.add_option("--cache", a->cache, "evaluation cache (default OUTPUT.cache.jsonl)");
  cmd.add_option("--work-dir", a->work_dir,
                 "scratch replays and packings (default OUTPUT.replays)");
  cmd.add_option("--residuals", a->residuals, "Q (Q on an h grid), h (h(t)) or Q,h")
      ->check(CLI::IsMember({"Q", "h", "Q,h", "h,Q"}))
      ->capture_default_str();
  cmd.add_option("-j,--jobs", a->jobs,
                 "replays run in parallel without MPI; under mpirun or srun one per rank")
      ->check(CLI::Range(1, 256));
  cmd.add_option("--threads-per-rank", a->threads_per_rank,
                 "engine threads of each replay, in a rank or a local job")
      ->check(CLI::Range(1, 1024))
      ->capture_default_str();
  cmd.add_option("--max-iterations", a->max_iterations, "Ceres iterations")
      ->check(CLI::Range(1, 1000));
  cmd.add_option("--replicate-designs", a->replicate_designs,
                 "at most this many extra response-surface designs at the solution, added while "
                 "the replays' noise is over a quarter of a parameter's variance")
      ->check(CLI::Range(0, 8))
      ->capture_default_str();
  cmd.add_option("--cells", a->cells, "cells of the h grid")->check(CLI::Range(2, 1000));
  cmd.add_option("--t-begin", a->t_begin, "window start, s (replaces the default window)");
  cmd.add_option("--t-end", a->t_end, "window end, s");
  cmd.add_option("--h-low", a->h_low, "window: lowest column height, mm");
  cmd.add_option("--h-high", a->h_high, "window: highest column height, mm");
  cmd.add_option("--transient", a->transient, "fraction cut at each end of the flowing part")
      ->check(CLI::Range(0.0, 0.45));
  cmd.footer(
      "Examples:\n"
      "  silotwin calibrate --measured ow30.h5 ow60.h5 --scene forced_small.toml -o CALIB.h5\n"
      "  silotwin calibrate --measured run.h5 --scene s.toml --fit friction "
      "--bounds friction=0.2:1.0 -o CALIB.h5\n"
      "  silotwin calibrate --measured run.h5 --scene s.toml --start friction=0.3,young=2.1e8 "
      "-o CALIB.h5\n"
      "  mpirun -np 8 silotwin calibrate --measured ow30.h5 ow60.h5 --scene s.toml -o CALIB.h5\n"
      "A restarted calibration with the same -o reuses every replay in OUTPUT.cache.jsonl.\n"
      "Parameters the data cannot determine are reported as such, with the flat direction.");
  return [a]() { return RunCalibrate(*a); };
}

}  // namespace silotwin::cli
