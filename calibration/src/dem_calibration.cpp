// Calibrate: a short pipeline over named stages. The targets per load, the start replay that
// fixes the replays' noise, the Ceres search (ceres_search.hpp), the response-surface polish
// (response_surface.hpp), the errors (parameter_errors.hpp), the fit per measured run and the
// result; the replays themselves run in the evaluator's pool (evaluator.hpp).
#include "silotwin/calibration/dem_calibration.hpp"

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include <ceres/ceres.h>
#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <Eigen/Dense>

#include "ceres_search.hpp"
#include "curve_modes.hpp"
#include "evaluator.hpp"
#include "parameter_errors.hpp"
#include "response_surface.hpp"
#include "search_space.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::calib {

namespace {

// weighted residuals r of the target's mean (where the replay at the answer failed).
SimulatedCells SimulatedFromSurface(const MeasuredTarget& t, const std::vector<double>& r,
                                    const ResidualOptions& o) {
  const std::size_t cells = t.cells.count;
  const double grains_per_mm = t.condition.experiment.grains_per_mm();
  SimulatedCells sim;
  std::size_t i = 0;
  for (std::size_t k = 0; k < cells && o.use_Q_of_h; ++k, ++i)
    sim.Q.push_back(t.measured.mean[k] + r[i] * std::hypot(t.measured.error[k], t.sim_Q_err[k]));
  for (std::size_t k = 0; k < cells && o.use_h_of_t; ++k, ++i)
    sim.dt.push_back(t.measured.t_s[k] - t.measured.t_s[cells - 1] +
                     r[i] * std::sqrt(2.0) * t.h_err_mm / (t.measured.mean[k] / grains_per_mm));
  for (std::size_t k = 0; k < cells && t.measured_P_bottom; ++k, ++i)
    sim.P.push_back(t.measured_P_bottom->mean[k] +
                    r[i] * std::hypot(t.measured_P_bottom->error[k], t.sim_P_err[k]));
  return sim;
}

// One measured run's fit: its own cells against its load's simulation (its h error the mean's
// times sqrt(N)); the largest relative Q difference where the simulation's Q is known.
RunResidual FitOfRun(const MeasuredTarget& t, const MeasuredRun& run, const SimulatedCells& sim,
                     const ResidualOptions& o) {
  const double h_err = t.h_err_mm * std::sqrt(static_cast<double>(t.repeats.size()));
  const std::vector<double> r = WeightedResiduals(t, run.Q, run.P_bottom, h_err, sim, o);
  RunResidual rr;
  rr.run = run.run;
  rr.n_points = static_cast<double>(r.size());
  double ss = 0;
  for (double x : r) ss += x * x;
  rr.rms = std::sqrt(ss / rr.n_points);
  for (std::size_t k = 0; k < sim.Q.size(); ++k)
    rr.max_rel = std::max(rr.max_rel, std::abs(sim.Q[k] - run.Q.mean[k]) / run.Q.mean[k]);
  return rr;
}

// Runs of the same experiment under the same load are repeats of one measurement.
bool SameLoad(const ReplayCondition& a, const ReplayCondition& b) {
  return a.overweight_g == b.overweight_g && a.piston_present == b.piston_present &&
         a.experiment.source_text == b.experiment.source_text;
}

void CheckRequest(const ReplayModel& model, std::span<const Run> measured,
                  const CalibrationOptions& options) {
  if (measured.empty()) throw InputError("no measured runs to calibrate against");
  if (options.parameters.empty()) throw InputError("no parameter to fit");
  for (const auto& p : options.parameters) {
    CheckSpec(p);
    if (!model.has_parameter(p.name))
      throw InputError(fmt::format("the scene cannot vary '{}'", p.name));
  }
}

// One target per load: the repeats of a load (same experiment, overweight and piston) are
// averaged and replayed once per point (curve_residuals.hpp).
std::vector<MeasuredTarget> TargetsPerLoad(const ReplayModel& model, std::span<const Run> measured,
                                           const ResidualOptions& options) {
  std::vector<std::vector<Run>> loads;
  std::vector<ReplayCondition> load_conditions;
  for (const auto& run : measured) {
    const ReplayCondition condition = MeasuredCondition(run);
    if (!SameApparatus(condition.experiment, model.experiment()))
      throw InputError(
          fmt::format("{}: its experiment ({}) is not the scene's apparatus ({}): silo, "
                      "grains and piston must match",
                      run.name, condition.experiment.source_path, model.experiment().source_path));
    std::size_t k = 0;
    while (k < loads.size() && !SameLoad(load_conditions[k], condition)) ++k;
    if (k == loads.size()) {
      loads.emplace_back();
      load_conditions.push_back(condition);
    }
    loads[k].push_back(run);
  }
  std::vector<MeasuredTarget> targets;
  for (const auto& repeats : loads) {
    targets.push_back(MakeTarget(repeats, options));
    if (repeats.size() > 1)
      spdlog::info("{} repeats of {:g} g averaged over h = {:.4g} .. {:.4g} mm: {}", repeats.size(),
                   targets.back().condition.overweight_g, targets.back().h_bottom_mm,
                   targets.back().h_top_mm, targets.back().run);
  }
  return targets;
}

// The start point: its replays fix the simulation's own noise per cell (the weights' second
// part). RunError if a replay there fails.
void ReplayTheStart(Evaluator& evaluator, std::vector<MeasuredTarget>& targets,
                    const std::vector<double>& u) {
  const auto start = evaluator.Evaluate({u}, Role::kStart);
  if (start.front().replays.size() != targets.size())
    throw RunError(fmt::format("the replay at the start point failed: {}", start.front().error));
  for (std::size_t c = 0; c < targets.size(); ++c) {
    try {
      SetReplayNoise(targets[c], start.front().replays[c]);
    } catch (const RunError& e) {
      throw RunError(fmt::format("the replay at the start point: {}", e.what()));
    }
  }
}

double CostOf(const std::vector<double>& residuals) {
  double cost = 0;
  for (double x : residuals) cost += 0.5 * x * x;
  return cost;
}

// Fit quality per measured run: each repeat's own cells against what the answer simulates for its
// load (the replay there, else the response surface's prediction). Adds each run's experiment file
// to `files`; returns the cost at the answer.
double FitPerRun(const std::vector<MeasuredTarget>& targets, const ReplayCallback& callback,
                 const ResponseSurface& surface, const ResidualOptions& options,
                 CalibrationResult& result) {
  const bool replayed = callback.ok();
  std::size_t offset = 0;
  double final_cost = 0;
  for (std::size_t c = 0; c < targets.size(); ++c) {
    const auto& t = targets[c];
    const std::size_t count = t.residual_count(options);
    std::vector<double> r(count);
    for (std::size_t i = 0; i < count; ++i)
      r[i] = replayed ? callback.residual(offset + i)
                      : surface.a(static_cast<Eigen::Index>(offset + i));
    for (double x : r) final_cost += 0.5 * x * x;
    const SimulatedCells sim = replayed ? SimulatedOverCells(t, callback.centre().replays[c])
                                        : SimulatedFromSurface(t, r, options);
    for (const MeasuredRun& run : t.repeats) {
      result.residuals.push_back(FitOfRun(t, run, sim, options));
      std::string file = "measured_" + run.run + "_experiment.toml";
      std::replace_if(
          file.begin(), file.end(), [](char ch) { return ch == '/' || ch == ':'; }, '_');
      result.files[file] = t.condition.experiment.source_text;
    }
    offset += count;
  }
  return final_cost;
}

// The search's diagnostics: its effort, the surface it ended on and the curves' noise model.
CalibrationDiagnostics Diagnose(const Evaluator& evaluator, const ceres::Solver::Summary& summary,
                                const Polish& polish, const ParameterErrors& errors,
                                std::size_t residuals) {
  CalibrationDiagnostics d;
  d.evaluations = evaluator.evaluations();
  d.replays_run = evaluator.replays_run();
  d.replays_from_cache_file = evaluator.cache_loaded();
  d.failed_evaluations = evaluator.failed();
  d.mean_replay_wall_s = evaluator.mean_replay_wall_s();
  d.ceres_iterations = summary.iterations.size();
  d.residuals = residuals;
  const OffsetVariances& o = polish.surface.offsets;
  for (int k = 0; k < kCurveKinds; ++k) {
    CurveNoise& curve = k == 0 ? d.Q : d.P_bottom;
    curve.measured = {std::sqrt(o.measured[k][0]), std::sqrt(o.measured[k][1]),
                      std::sqrt(o.measured[k][2])};
    curve.replay = {std::sqrt(o.replay[k][0]), std::sqrt(o.replay[k][1]),
                    std::sqrt(o.replay[k][2])};
    curve.cell_noise_scale = std::sqrt(o.cell_scale_sq[k]);
  }
  d.smallest_eigenvalue_scaled = errors.smallest_eigenvalue;
  d.largest_eigenvalue_scaled = errors.largest_eigenvalue;
  d.surface_points = polish.surface.points;
  d.surface_designs = static_cast<std::size_t>(polish.designs);
  d.replay_share_of_variance = polish.replay_share;
  d.ceres_message = summary.message;
  d.ceres_termination = ceres::TerminationTypeToString(summary.termination_type);
  return d;
}

}  // namespace

CalibrationResult Calibrate(const ReplayModel& model, std::span<const Run> measured,
                            const CalibrationOptions& options) {
  CheckRequest(model, measured, options);
  std::vector<MeasuredTarget> targets = TargetsPerLoad(model, measured, options.residuals);
  const std::size_t n = options.parameters.size();
  std::vector<double> u(n), steps(n);
  for (std::size_t i = 0; i < n; ++i) {
    u[i] = ToInternal(options.parameters[i], options.parameters[i].start);
    steps[i] = options.parameters[i].step;
  }
  Evaluator evaluator(model, targets, options);
  ReplayTheStart(evaluator, targets, u);
  const NoiseModel noise = MakeNoiseModel(targets, options.residuals);

  ReplayCallback callback(evaluator, options, u.data(), noise.noise, steps);
  callback.Prepare(false, Role::kStart);  // from the cache: the start was just run
  if (!callback.ok()) throw RunError(fmt::format("the start point: {}", callback.centre().error));
  const double start_cost = CostOf(callback.centre().residuals);
  const ceres::Solver::Summary summary =
      SearchWithCeres(evaluator, callback, options, u, noise.noise);

  callback.Prepare(true, Role::kFinal);  // a stencil Jacobian: the surface's fallback
  if (!callback.ok()) throw RunError(fmt::format("the final point: {}", callback.centre().error));
  const std::vector<double> derivative_steps = callback.steps();
  const std::vector<double> snr = callback.signal_to_noise();
  const Polish polish = PolishOnResponseSurface(evaluator, callback, options, noise, u);

  // The answer itself, replayed for the per-run report; where that replay fails (a stochastic model
  // near a failure boundary can), the report is the response surface's prediction there instead.
  callback.Prepare(false, Role::kFinal);
  if (!callback.ok())
    spdlog::warn("the replay at the answer failed ({}); the fit per run is the response surface's",
                 callback.centre().error);
  const ParameterErrors errors = EstimateErrors(polish.surface, options.parameters, u);

  CalibrationResult result;
  result.parameters = errors.parameters;
  result.correlation = errors.correlation;
  for (std::size_t i = 0; i < n; ++i) {
    result.parameters[i].derivative_step = derivative_steps[i];
    result.parameters[i].derivative_signal_to_noise = snr[i];
    result.parameters[i].surface_box = polish.box[i];
  }
  const double final_cost = FitPerRun(targets, callback, polish.surface, options.residuals, result);
  std::vector<std::string> names;
  std::vector<double> values;
  for (const auto& p : result.parameters) {
    names.push_back(p.name);
    values.push_back(p.value);
  }
  result.files["calibrated_scene.toml"] = model.SceneWith(names, values);
  result.history = evaluator.History();
  result.diagnostics = Diagnose(evaluator, summary, polish, errors, noise.noise.size());
  result.diagnostics.start_cost = start_cost;
  result.diagnostics.final_cost = final_cost;
  result.diagnostics.final_point_replayed = callback.ok();
  result.diagnostics.derivatives = fmt::format(
      "central differences on a star stencil in each parameter's scale, steps doubled until the "
      "difference is {:g}x the replay noise; Huber loss at {:g} sigma; Levenberg-Marquardt",
      options.min_signal_to_noise, options.huber_sigmas);
  result.diagnostics.model = model.identity().substr(0, 200);
  return result;
}

std::string Summarize(const CalibrationResult& r) {
  std::string out;
  for (const auto& p : r.parameters) {
    out += fmt::format(
        "  {:<18} = {:<11.5g} +- {:<10.3g} {:<3} (start {:g}, bounds {:g} .. {:g})\n", p.name,
        p.value, p.std_error, p.unit == "1" ? "" : p.unit, p.start, p.lower, p.upper);
    if (!p.identifiable) out += fmt::format("  {:<18}   NOT IDENTIFIABLE: {}\n", "", p.note);
  }
  const std::size_t n = r.parameters.size();
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i + 1; j < n; ++j)
      out += fmt::format("  corr({}, {}) = {:+.3f}\n", r.parameters[i].name, r.parameters[j].name,
                         r.correlation[i * n + j]);
  const CalibrationDiagnostics& d = r.diagnostics;
  auto percent = [](double x) {
    return std::isfinite(x) ? fmt::format("{:.2g} %", 100 * x) : std::string("-");
  };
  out += fmt::format(
      "  a realisation's offset of a whole curve (1 sigma): Q(h) {} measured, {} per replay; "
      "P_bottom(h) {} measured, {} per replay; its tilt and bend per replay: Q(h) {} and {}, "
      "P_bottom(h) {} and {}\n",
      percent(d.Q.measured.offset), percent(d.Q.replay.offset), percent(d.P_bottom.measured.offset),
      percent(d.P_bottom.replay.offset), percent(d.Q.replay.tilt), percent(d.Q.replay.bend),
      percent(d.P_bottom.replay.tilt), percent(d.P_bottom.replay.bend));
  auto times = [](double x) {
    return std::isfinite(x) ? fmt::format("{:.2g}x", x) : std::string("-");
  };
  out += fmt::format(
      "  the cells' own noise as the replays scatter, against their samples' scatter: Q(h) {}, "
      "P_bottom(h) {}\n",
      times(d.Q.cell_noise_scale), times(d.P_bottom.cell_noise_scale));
  for (const auto& res : r.residuals)
    out +=
        fmt::format("  run {}: rms weighted residual {:.3g} over {:g} points, max |dQ|/Q {:.3g}\n",
                    res.run, res.rms, res.n_points, res.max_rel);
  out += "  " + DescribeSearch(d) + "\n";
  return out;
}

}  // namespace silotwin::calib
