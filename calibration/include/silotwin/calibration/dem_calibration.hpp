// The DEM calibration: Ceres fits material parameters of a ReplayModel so that its replays match
// measured runs (Q(h), optionally h(t); curve_residuals.hpp), jointly over several runs.
//
// A replay is expensive and slightly noisy (two nearby parameter points give different packings'
// worth of fluctuation), so:
// - every replay starts from the model's settled packing; an evaluation of a parameter point runs
//   one replay per measured load (the repeats of a load are averaged into one target and the
//   replay compared with their mean), and the points Ceres needs at once (a derivative stencil)
//   run in parallel on `jobs` threads;
// - derivatives are central differences on a star stencil in the parameters' own scale (linear for
//   friction, logarithmic for stiffness), with steps that start large (0.05 in friction, a factor
//   1.5 in stiffness) and double until the change they produce is `min_signal_to_noise` times the
//   replay noise the stencil would see (the simulated Q's own cell errors), so a derivative never
//   measures noise; the stencil is clamped into the bounds;
// - each replay stops as soon as the window is covered (ReplayStop), and every replay goes into a
//   persistent cache (evaluation_cache.hpp) that a restarted calibration reuses;
// - Ceres (Levenberg-Marquardt, bounds) drives the search over thin per-observation residuals fed
//   by an EvaluationCallback; each observation has a Huber loss at `huber_sigmas` standard errors,
//   so a glitch in a measured curve pulls linearly, not quadratically, while Gaussian scatter is
//   fitted as least squares; the search stops once a step gains less than the replay noise;
// - the answer is the minimum of a local quadratic response surface (cross terms included) fitted
//   to every replay within twice a box (a derivative step, at least the parameter's resolution),
//   its slopes smooth in h (each curve's offset, tilt and bend): a composite design (centre, axes,
//   corners) in the box around the current point each round, then replicate designs at
//   smaller scales until the replays' own noise is at most `max_replay_share` of a parameter's
//   variance (a DEM replay is chaotic, so every replay is an independent realisation, and one
//   replay per coefficient would leave as much noise in the surface as the measurement has);
// - the residuals' covariance is what the replays' scatter about the surface shows: the cells'
//   noise scaled to it, and each curve's offset, tilt and bend; the surface is minimised and its
//   errors propagated by generalised least squares with it (calibration/src/curve_modes.hpp,
//   response_surface.cpp);
// - identifiability comes from the eigen-decomposition of the response surface's J^T W J in
//   coordinates scaled by each parameter's resolution: a parameter whose standard error exceeds its
//   resolution (or that lies along such a flat direction) is reported as not identifiable, with
//   the direction; every error is marginal over the undetermined directions (their spread the
//   smaller of what the data and the bounds allow), so a free stiffness widens the friction it
//   trades with.
// Bad input (no measured runs, a run from another apparatus, unknown parameters, bounds that
// exclude the start, unusable windows) is an InputError; a replay that fails at the start is a
// RunError; a replay that fails later is recorded in the history and its step rejected.
#pragma once

#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include "silotwin/calibration/curve_residuals.hpp"
#include "silotwin/calibration/replay_model.hpp"
#include "silotwin/core/calibration_file.hpp"

namespace silotwin::parallel {
class JobPool;
}

namespace silotwin::calib {

enum class ParameterScale { kLinear, kLog };

struct ParameterSpec {
  std::string name;
  std::string unit;
  double start = 0;
  double lower = 0;
  double upper = 0;
  ParameterScale scale = ParameterScale::kLinear;
  double step = 0;      // initial derivative step in the parameter's scale (ln for kLog)
  double max_step = 0;  // the step never grows beyond this
  // The standard error (in its scale) beyond which the parameter is reported as not identifiable.
  double resolution = 0;
};

// Defaults for a parameter the calibration knows: friction, wall_friction, restitution (linear),
// young_modulus_Pa (log; "young" is accepted as its short name). InputError for any other name.
ParameterSpec KnownParameter(const std::string& name, double start);

// From the CLI: "friction,young", bounds "friction=0.1:1.0,young=1e6:1e9" (optional) and starts
// "friction=0.3,young=2.1e8" (optional; else the model's own values). InputError for unknown
// names, malformed bounds or starts, bounds that exclude the start.
std::vector<ParameterSpec> ParseParameters(const std::string& fit_list, const std::string& bounds,
                                           const ReplayModel& model,
                                           const std::string& starts = "");

struct CalibrationOptions {
  std::vector<ParameterSpec> parameters;
  ResidualOptions residuals;
  unsigned jobs = 2;  // replays at once on the local pool that Calibrate makes without `pool`
  // Where the replays run: a pool built with ReplayJobHandler(model) (replay_jobs.hpp), e.g. over
  // MPI ranks; null: a local pool of `jobs` threads.
  parallel::JobPool* pool = nullptr;
  int max_iterations = 12;
  std::filesystem::path cache_file;  // empty: in memory only
  double huber_sigmas = 3.0;
  double min_signal_to_noise = 3.0;
  // The polish's replicate designs (calibration/src/response_surface.cpp): added while the
  // replays' noise is more than `max_replay_share` of a parameter's variance, at most
  // `replicate_designs` of them.
  int replicate_designs = 2;
  double max_replay_share = 0.25;
};

CalibrationResult Calibrate(const ReplayModel& model, std::span<const Run> measured,
                            const CalibrationOptions& options);

// A human-readable account: parameters with errors (or why they are not identifiable), the
// correlation, the fit per run and the cost of the calibration (evaluations, replays, time).
std::string Summarize(const CalibrationResult& result);

}  // namespace silotwin::calib
