#include "silotwin/calibration/dem_calibration.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>

#include <ceres/ceres.h>
#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <Eigen/Dense>

#include "silotwin/calibration/evaluation_cache.hpp"
#include "silotwin/calibration/fitted_laws.hpp"
#include "silotwin/calibration/replay_jobs.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/progress.hpp"

namespace silotwin::calib {

// ---- parameters --------------------------------------------------------------------------------

ParameterSpec KnownParameter(const std::string& name, double start) {
  ParameterSpec p;
  p.start = start;
  if (name == "friction" || name == "wall_friction") {
    p = {name, "1", start, 0.05, 1.5, ParameterScale::kLinear, 0.05, 0.2, 0.1};
  } else if (name == "restitution") {
    p = {name, "1", start, 0.1, 0.99, ParameterScale::kLinear, 0.05, 0.2, 0.1};
  } else if (name == "young_modulus_Pa" || name == "young") {
    p = {"young_modulus_Pa",   "Pa",          start,         1e5,          1e11,
         ParameterScale::kLog, std::log(1.5), std::log(8.0), std::log(2.0)};
  } else {
    throw InputError(
        fmt::format("--fit: unknown parameter '{}' (known: friction, wall_friction, "
                    "restitution, young)",
                    name));
  }
  return p;
}

namespace {

std::vector<std::string> Split(const std::string& text, char sep) {
  std::vector<std::string> parts;
  std::stringstream in(text);
  std::string part;
  while (std::getline(in, part, sep))
    if (!part.empty()) parts.push_back(part);
  return parts;
}

double ParseNumber(const std::string& text, const std::string& where) {
  try {
    std::size_t used = 0;
    const double v = std::stod(text, &used);
    if (used == text.size() && std::isfinite(v)) return v;
  } catch (const std::exception&) {
  }
  throw InputError(fmt::format("{}: '{}' is not a number", where, text));
}

void CheckSpec(const ParameterSpec& p) {
  if (!(p.lower < p.upper))
    throw InputError(
        fmt::format("--bounds {}: lower {:g} must be below upper {:g}", p.name, p.lower, p.upper));
  if (p.scale == ParameterScale::kLog && !(p.lower > 0))
    throw InputError(fmt::format("--bounds {}: must be > 0 (fitted on a log scale)", p.name));
  if (!(p.start >= p.lower && p.start <= p.upper))
    throw InputError(fmt::format("--bounds {}: the start {:g} lies outside [{:g}, {:g}]", p.name,
                                 p.start, p.lower, p.upper));
  if (!(p.resolution > 0))
    throw InputError(fmt::format("{}: resolution {:g} must be > 0", p.name, p.resolution));
  if (!(p.step > 0) || !(p.max_step >= p.step))
    throw InputError(fmt::format("{}: derivative step {:g} must be > 0 and <= its maximum {:g}",
                                 p.name, p.step, p.max_step));
}

}  // namespace

std::vector<ParameterSpec> ParseParameters(const std::string& fit_list, const std::string& bounds,
                                           const ReplayModel& model, const std::string& starts) {
  std::vector<ParameterSpec> specs;
  std::set<std::string> seen;
  for (const auto& name : Split(fit_list, ',')) {
    ParameterSpec p = KnownParameter(name, 0);
    if (!model.has_parameter(p.name))
      throw InputError(fmt::format("--fit: the scene cannot vary '{}'", p.name));
    if (!seen.insert(p.name).second)
      throw InputError(fmt::format("--fit: '{}' is listed twice", p.name));
    p.start = model.parameter_value(p.name);
    specs.push_back(p);
  }
  if (specs.empty()) throw InputError("--fit: no parameter to fit");
  for (const auto& item : Split(bounds, ',')) {
    const auto eq = item.find('='), colon = item.find(':');
    if (eq == std::string::npos || colon == std::string::npos || colon < eq)
      throw InputError(fmt::format("--bounds: '{}' is not NAME=LOWER:UPPER", item));
    std::string name = item.substr(0, eq);
    if (name == "young") name = "young_modulus_Pa";
    auto it =
        std::find_if(specs.begin(), specs.end(), [&](const auto& s) { return s.name == name; });
    if (it == specs.end())
      throw InputError(fmt::format("--bounds: '{}' is not a fitted parameter", name));
    it->lower = ParseNumber(item.substr(eq + 1, colon - eq - 1), "--bounds " + name);
    it->upper = ParseNumber(item.substr(colon + 1), "--bounds " + name);
  }
  for (const auto& item : Split(starts, ',')) {
    const auto eq = item.find('=');
    if (eq == std::string::npos)
      throw InputError(fmt::format("--start: '{}' is not NAME=VALUE", item));
    std::string name = item.substr(0, eq);
    if (name == "young") name = "young_modulus_Pa";
    auto it =
        std::find_if(specs.begin(), specs.end(), [&](const auto& s) { return s.name == name; });
    if (it == specs.end())
      throw InputError(fmt::format("--start: '{}' is not a fitted parameter", name));
    it->start = ParseNumber(item.substr(eq + 1), "--start " + name);
  }
  for (const auto& p : specs) CheckSpec(p);
  return specs;
}

namespace {

// ---- coordinates: Ceres works in u (theta, or ln theta) ---------------------------------------

double ToInternal(const ParameterSpec& p, double theta) {
  return p.scale == ParameterScale::kLog ? std::log(theta) : theta;
}
double ToPhysical(const ParameterSpec& p, double u) {
  return p.scale == ParameterScale::kLog ? std::exp(u) : u;
}
std::vector<double> ToPhysical(const std::vector<ParameterSpec>& specs,
                               const std::vector<double>& u) {
  std::vector<double> values;
  for (std::size_t i = 0; i < specs.size(); ++i) values.push_back(ToPhysical(specs[i], u[i]));
  return values;
}

enum class Role { kStart = 0, kTrial = 1, kStencil = 2, kFinal = 3, kDesign = 4 };

// One parameter point: the replays of every condition and the residuals they give.
struct PointResult {
  bool ok = false;
  std::string error;
  std::vector<double> residuals;
  std::vector<Run> replays;  // per condition
};

// Runs replays (through the cache, in parallel), turns them into residuals and keeps the history.
class Evaluator {
 public:
  Evaluator(const ReplayModel& model, std::vector<MeasuredTarget>& targets,
            const CalibrationOptions& options)
      : model_(model),
        targets_(targets),
        options_(options),
        own_pool_(options.pool ? nullptr
                               : parallel::MakeLocalJobPool(ReplayJobHandler(model), options.jobs)),
        pool_(options.pool ? *options.pool : *own_pool_),
        cache_(options.cache_file),
        progress_("calibrate", 0) {
    for (const auto& p : options.parameters) names_.push_back(p.name);
    if (cache_.loaded() > 0)
      spdlog::info("evaluation cache {}: {} replays from an earlier calibration",
                   options.cache_file.string(), cache_.loaded());
  }

  std::vector<PointResult> Evaluate(const std::vector<std::vector<double>>& points_u, Role role) {
    const std::size_t conditions = targets_.size();
    struct Task {
      std::size_t point, condition;
    };
    std::vector<Task> tasks;
    for (std::size_t p = 0; p < points_u.size(); ++p)
      for (std::size_t c = 0; c < conditions; ++c) tasks.push_back({p, c});
    std::vector<std::vector<double>> values;
    for (const auto& point : points_u) values.push_back(ToPhysical(options_.parameters, point));

    struct TaskResult {
      std::optional<Run> run;
      std::string error;
      double wall_s = 0;
      bool cached = false;
    };
    std::vector<TaskResult> results(tasks.size());
    // The replays the cache does not hold run on the job pool (threads or MPI ranks), `jobs` or
    // one per rank at a time.
    std::vector<std::string> keys(tasks.size());
    std::vector<parallel::Job> jobs;
    std::vector<std::size_t> job_task;
    for (std::size_t k = 0; k < tasks.size(); ++k) {
      const MeasuredTarget& target = targets_[tasks[k].condition];
      keys[k] = EvaluationCache::Key(model_.identity(), target.condition, values[tasks[k].point],
                                     target.stop);
      if (auto hit = cache_.find(keys[k])) {
        results[k] = {std::move(hit->run), "", hit->wall_s, true};
        continue;
      }
      jobs.push_back(
          {EncodeReplayJob(target.condition, names_, values[tasks[k].point], target.stop),
           std::nullopt});
      job_task.push_back(k);
    }
    pool_.Run(jobs, [&](std::size_t j, parallel::JobResult r) {
      const std::size_t k = job_task[j];
      if (r.status != parallel::JobStatus::kDone) {
        results[k].error = r.output;
        return;
      }
      ReplayOutput replay = DecodeReplayOutput(r.output);
      replay.run.name = targets_[tasks[k].condition].run;
      cache_.store(keys[k], names_, values[tasks[k].point], {replay.run, replay.wall_s});
      results[k] = {std::move(replay.run), "", replay.wall_s, false};
    });

    std::vector<PointResult> out(points_u.size());
    for (std::size_t p = 0; p < points_u.size(); ++p) {
      PointResult& r = out[p];
      r.ok = true;
      double wall = 0;
      std::size_t cached = 0;
      for (std::size_t c = 0; c < conditions; ++c) {
        TaskResult& t = results[p * conditions + c];
        wall += t.wall_s;
        cached += t.cached ? 1 : 0;
        if (!t.cached) {
          ++replays_run_;
          replay_wall_s_ += t.wall_s;
        }
        if (!t.run) {
          r.ok = false;
          r.error = fmt::format("replay of {} failed: {}", targets_[c].run, t.error);
          continue;
        }
        try {
          const auto res = WeightedResiduals(targets_[c], *t.run, options_.residuals);
          r.residuals.insert(r.residuals.end(), res.begin(), res.end());
        } catch (const std::exception& e) {
          r.ok = false;
          r.error = fmt::format("replay of {}: {}", targets_[c].run, e.what());
        }
        r.replays.push_back(std::move(*t.run));
      }
      double cost = 0;
      for (double x : r.residuals) cost += 0.5 * x * x;
      if (!r.ok) {
        cost = std::numeric_limits<double>::quiet_NaN();
        ++failed_;
        spdlog::warn("evaluation at {}: {}", Describe(values[p]), r.error);
      }
      Record(values[p], cost, wall, cached, !r.ok, role);
      if (r.ok) evaluated_.push_back({points_u[p], r.residuals});
    }
    return out;
  }

  std::string Describe(const std::vector<double>& values) const {
    std::string s;
    for (std::size_t i = 0; i < names_.size(); ++i)
      s += fmt::format("{}{} = {:.4g}", i ? ", " : "", names_[i], values[i]);
    return s;
  }

  Run History() const {
    Run h;
    h.name = "history";
    h.kind = "calibration_history";
    for (std::size_t i = 0; i < names_.size(); ++i)
      h.add(names_[i], history_values_[i], "parameter value of the evaluation",
            options_.parameters[i].unit);
    h.add("cost", history_cost_,
          "0.5 sum of squared weighted residuals over all runs (NaN: failed)", "1");
    h.add("wall_s", history_wall_, "replay wall time summed over the runs (cached: original)", "s");
    h.add("cached_replays", history_cached_, "replays of this point taken from the cache", "1");
    h.add("failed", history_failed_, "1 if a replay failed or did not cover the window", "1");
    h.add("role", history_role_,
          "0 start, 1 trial step, 2 derivative stencil, 3 final, 4 response-surface design", "1");
    return h;
  }

  // Every successful point so far, in Ceres's coordinates: what the response surface is fitted to.
  struct Evaluated {
    std::vector<double> u;
    std::vector<double> residuals;
  };
  const std::vector<Evaluated>& evaluated() const { return evaluated_; }

  void set_iteration(int it) { iteration_ = it; }
  std::size_t evaluations() const { return history_cost_.size(); }
  std::size_t replays_run() const { return replays_run_; }
  std::size_t failed() const { return failed_; }
  double mean_replay_wall_s() const {
    return replays_run_ ? replay_wall_s_ / static_cast<double>(replays_run_) : 0.0;
  }
  std::size_t cache_loaded() const { return cache_.loaded(); }

 private:
  void Record(const std::vector<double>& values, double cost, double wall, std::size_t cached,
              bool failed, Role role) {
    if (history_values_.empty()) history_values_.resize(names_.size());
    for (std::size_t i = 0; i < names_.size(); ++i) history_values_[i].push_back(values[i]);
    history_cost_.push_back(cost);
    history_wall_.push_back(wall);
    history_cached_.push_back(static_cast<double>(cached));
    history_failed_.push_back(failed ? 1.0 : 0.0);
    history_role_.push_back(static_cast<double>(static_cast<int>(role)));
    // Estimated rest: the iterations left, each a stencil of 2n points and a trial, `jobs` at once.
    const double per_replay = mean_replay_wall_s();
    const double n = static_cast<double>(names_.size());
    const double left_iterations = std::max(0, options_.max_iterations - iteration_);
    const double rest = left_iterations * (2 * n + 1) * static_cast<double>(targets_.size()) *
                        per_replay / std::max(1u, pool_.workers());
    progress_.update(
        static_cast<double>(evaluations()),
        fmt::format("eval {} (it {}), cost {:.4g}, {}, {:.2f} s/replay, rest <= {:.0f} s",
                    evaluations(), iteration_, cost, Describe(values), per_replay, rest));
  }

  const ReplayModel& model_;
  std::vector<MeasuredTarget>& targets_;
  const CalibrationOptions& options_;
  std::unique_ptr<parallel::JobPool> own_pool_;
  parallel::JobPool& pool_;
  EvaluationCache cache_;
  Progress progress_;
  std::vector<std::string> names_;
  std::vector<Evaluated> evaluated_;
  std::vector<std::vector<double>> history_values_;
  std::vector<double> history_cost_, history_wall_, history_cached_, history_failed_, history_role_;
  std::size_t replays_run_ = 0, failed_ = 0;
  double replay_wall_s_ = 0;
  int iteration_ = 0;
};

// Computes residuals and (on request) the stencil Jacobian at the point Ceres is about to evaluate;
// the thin per-observation cost functions copy from it.
class ReplayCallback : public ceres::EvaluationCallback {
 public:
  ReplayCallback(Evaluator& evaluator, const CalibrationOptions& options, double* u,
                 std::vector<double> noise, std::vector<double> steps)
      : evaluator_(evaluator),
        options_(options),
        u_(u),
        n_(options.parameters.size()),
        noise_(std::move(noise)),
        steps_(std::move(steps)) {}

  void PrepareForEvaluation(bool evaluate_jacobians, bool /*new_evaluation_point*/) override {
    Prepare(evaluate_jacobians, Role::kTrial);
  }

  void Prepare(bool with_jacobian, Role role) {
    const std::vector<double> u(u_, u_ + n_);
    if (u != centre_u_) {
      centre_u_ = u;
      jacobian_ready_ = false;
      auto result = evaluator_.Evaluate({u}, role);
      centre_ = std::move(result.front());
    }
    if (with_jacobian && centre_.ok && !jacobian_ready_) ComputeJacobian();
  }

  bool ok() const { return centre_.ok; }
  const PointResult& centre() const { return centre_; }
  double residual(std::size_t i) const { return centre_.residuals[i]; }
  double jacobian(std::size_t i, std::size_t j) const {
    return jacobian_(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j));
  }
  const Eigen::MatrixXd& jacobian_matrix() const { return jacobian_; }
  const std::vector<double>& steps() const { return steps_; }
  std::vector<double> signal_to_noise() const { return snr_; }

 private:
  // Central differences on the star stencil, all 2n points at once; a direction whose difference
  // does not stand `min_signal_to_noise` above the replay noise is redone with double the step.
  void ComputeJacobian() {
    const std::size_t m = centre_.residuals.size();
    jacobian_ = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(m), static_cast<Eigen::Index>(n_));
    snr_.assign(n_, 0.0);
    double noise_norm = 0;
    for (double s : noise_) noise_norm += s * s;
    noise_norm = std::sqrt(2 * noise_norm);  // of r(+) - r(-)
    std::vector<std::size_t> pending(n_);
    for (std::size_t i = 0; i < n_; ++i) pending[i] = i;
    for (int round = 0; !pending.empty() && round < 6; ++round) {
      std::vector<std::vector<double>> points;
      std::vector<std::pair<double, double>> span;  // (u-, u+) per pending direction
      for (std::size_t i : pending) {
        const auto& p = options_.parameters[i];
        const double lo = ToInternal(p, p.lower), hi = ToInternal(p, p.upper);
        const double up = std::min(centre_u_[i] + steps_[i], hi);
        const double down = std::max(centre_u_[i] - steps_[i], lo);
        span.emplace_back(down, up);
        for (double v : {down, up}) {
          auto q = centre_u_;
          q[i] = v;
          points.push_back(q);
        }
      }
      const auto results = evaluator_.Evaluate(points, Role::kStencil);
      std::vector<std::size_t> again;
      for (std::size_t k = 0; k < pending.size(); ++k) {
        const std::size_t i = pending[k];
        const PointResult& minus = results[2 * k];
        const PointResult& plus = results[2 * k + 1];
        // A failed side falls back to the one-sided difference with the centre.
        const PointResult* a = minus.ok ? &minus : &centre_;
        const PointResult* b = plus.ok ? &plus : &centre_;
        const double ua = minus.ok ? span[k].first : centre_u_[i];
        const double ub = plus.ok ? span[k].second : centre_u_[i];
        if (a == b || !(ub > ua)) {
          spdlog::warn("derivative in {}: both stencil points failed; treated as flat",
                       options_.parameters[i].name);
          continue;
        }
        double signal = 0;
        for (std::size_t j = 0; j < m; ++j) {
          const double d = b->residuals[j] - a->residuals[j];
          jacobian_(static_cast<Eigen::Index>(j), static_cast<Eigen::Index>(i)) = d / (ub - ua);
          signal += d * d;
        }
        snr_[i] = noise_norm > 0 ? std::sqrt(signal) / noise_norm : INFINITY;
        const double max_step = options_.parameters[i].max_step;
        // Far above the noise, a smaller step measures the local slope better (less curvature
        // in the stencil); it is used from the next derivative on.
        const double min_step = options_.parameters[i].step / 16;
        if (snr_[i] > 4 * options_.min_signal_to_noise && steps_[i] > min_step)
          steps_[i] = std::max(steps_[i] / 2, min_step);
        if (snr_[i] < options_.min_signal_to_noise && steps_[i] < max_step) {
          steps_[i] = std::min(2 * steps_[i], max_step);
          spdlog::info("derivative in {}: signal {:.2g}x the noise; step raised to {:.3g}",
                       options_.parameters[i].name, snr_[i], steps_[i]);
          again.push_back(i);
        }
      }
      pending = again;
    }
    jacobian_ready_ = true;
  }

  Evaluator& evaluator_;
  const CalibrationOptions& options_;
  double* u_;
  std::size_t n_;
  std::vector<double> noise_;  // replay noise per residual, weighted units
  std::vector<double> steps_;
  std::vector<double> centre_u_;
  PointResult centre_;
  Eigen::MatrixXd jacobian_;
  bool jacobian_ready_ = false;
  std::vector<double> snr_;
};

// One observation: residual i of the callback's current point.
class ThinResidual : public ceres::CostFunction {
 public:
  ThinResidual(const ReplayCallback& callback, std::size_t index, int parameters)
      : callback_(callback), index_(index) {
    set_num_residuals(1);
    mutable_parameter_block_sizes()->push_back(parameters);
  }
  bool Evaluate(double const* const* /*parameters*/, double* residuals,
                double** jacobians) const override {
    if (!callback_.ok()) return false;  // the replay failed: Ceres rejects the step
    residuals[0] = callback_.residual(index_);
    if (jacobians && jacobians[0])
      for (int j = 0; j < parameter_block_sizes()[0]; ++j)
        jacobians[0][j] = callback_.jacobian(index_, static_cast<std::size_t>(j));
    return true;
  }

 private:
  const ReplayCallback& callback_;
  std::size_t index_;
};

// Counts iterations for the progress display, and ends the search once a successful step gains
// less than the replay noise can fake: twice the standard deviation of the cost difference between
// two replays at the current point, sqrt(2 sum_j noise_j^2 r_j^2). Beyond that Ceres would be
// chasing noise; the response-surface polish takes over.
class IterationCounter : public ceres::IterationCallback {
 public:
  IterationCounter(Evaluator& e, const ReplayCallback& callback, const std::vector<double>& noise)
      : evaluator_(e), callback_(callback), noise_(noise) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    evaluator_.set_iteration(s.iteration + 1);
    if (s.iteration == 0 || !s.step_is_successful || !callback_.ok()) return ceres::SOLVER_CONTINUE;
    double var = 0;
    for (std::size_t j = 0; j < noise_.size(); ++j) {
      const double r = callback_.residual(j);
      var += 2 * noise_[j] * noise_[j] * r * r;
    }
    if (s.cost_change < 2 * std::sqrt(var)) {
      spdlog::info("iteration {}: cost gain {:.3g} is within the replay noise ({:.3g}); stopping",
                   s.iteration, s.cost_change, 2 * std::sqrt(var));
      return ceres::SOLVER_TERMINATE_SUCCESSFULLY;
    }
    return ceres::SOLVER_CONTINUE;
  }

 private:
  Evaluator& evaluator_;
  const ReplayCallback& callback_;
  const std::vector<double>& noise_;
};

// A realisation shifts a whole curve: two replays differ in Q(h) (and P_bottom(h)) mostly by a
// common relative offset of a few per cent, far beyond the cells' own scatter, and so does a
// measured run. On the forced twin scene one replay's mean Q and mean P_bottom over the window
// scatter by 2 % each, uncorrelated (r = -0.01 and 0.03 at the two loads, 339 replays), and a
// replay from the same packing at nearby parameters is no closer (0.3 %): the flow is chaotic, so
// the offset is the realisation's, not the packing's. Cells taken as independent average that
// offset away, and the error comes out several times too small (0.450 +- 0.005 for a truth of
// 0.5 on the twin). So each curve carries common modes: a relative offset epsilon of all its
// cells, whose direction in the weighted residuals is w_j = d r_j / d epsilon = mean_j / error_j,
// and, since a realisation's slow fluctuations also tilt and bend a curve over the window (on the
// twin, Q's tilt and bend scatter by 2.8 and 3.4 % against the 1.8 % its cells' own noise would
// give them), the same with a relative change linear and quadratic along the window (Legendre
// P1, P2 over the cells): w_j P_k(x_j).
constexpr int kCurveModes = 3;
constexpr const char* kCurveModeName[kCurveModes] = {"offset", "tilt", "bend"};
struct CurveOffset {
  std::size_t target = 0;             // the measured run
  std::size_t offset = 0, count = 0;  // its residuals
  int kind = 0;                       // 0: Q(h), 1: P_bottom(h)
  double repeats = 1;                 // the measured runs the target's curve is the mean of
  Eigen::MatrixXd modes;              // count x kCurveModes: w_j P_k(x_j)
  // Least squares of a misfit on the modes: amplitudes = projector * misfit.
  Eigen::MatrixXd projector;  // kCurveModes x count
  // The variance the cells' independent replay noise alone gives each fitted amplitude, so that
  // it is not counted twice: diag(P diag(v^2) P^T).
  Eigen::VectorXd independent_var;
  // The leverage of each cell on the modes (the hat matrix' diagonal): the share of its
  // independent noise the modes absorb.
  Eigen::VectorXd leverage;
};
constexpr int kCurveKinds = 2;
constexpr const char* kCurveKindName[kCurveKinds] = {"Q", "P_bottom"};

// The variances of a curve's common modes per kind: what one measured run's realisation gives
// (its repeats' spread, at least what the twin's own replays give; a target that is the mean of N
// repeats has 1 / N of it) and one replay's (the scatter of the replays about the response
// surface, beyond the cells' own noise).
struct OffsetVariances {
  // Per kind and mode (offset, tilt, bend), relative, squared; a measured run's tilt and bend are
  // taken to be the replays' (its repeats estimate only the offset).
  std::array<std::array<double, kCurveModes>, kCurveKinds> measured{};
  std::array<std::array<double, kCurveModes>, kCurveKinds> replay{};
  // The cells' own noise as the replays scatter, over what their samples' scatter says (squared):
  // a sliding-window Q is correlated over more samples than a cell holds, so its cells' errors
  // from the scatter within them come out ~3x too small on the forced twin, while the spiky
  // P_bottom's come out too large. Applied to the measured cells too: the same estimate made them.
  std::array<double, kCurveKinds> cell_scale_sq{1.0, 1.0};
};

// The spread of the measured repeats' offsets about their target's mean, pooled over the targets
// per kind: one run's offset e_k is the precision-weighted mean of its relative difference from
// the mean over the cells (weights w_j = mean_j^2 / sigma_j^2, sigma_j^2 the repeats' mean cell
// variance). E[sum_k e_k^2] = (N - 1) (var_offset + cell_scale^2 / sum_j w_j), so the offset
// variance is (squares - cell_scale^2 * cells) / dof, once the replays have said what the cells'
// noise scale is.
struct RepeatSpread {
  double squares = 0;  // sum of e_k^2 over every target's repeats
  double cells = 0;    // sum over the targets of (N - 1) / sum_j w_j
  double dof = 0;      // sum over the targets of N - 1
  double OffsetVariance(double cell_scale_sq) const {
    return dof > 0 ? std::max(0.0, (squares - cell_scale_sq * cells) / dof) : 0.0;
  }
};

// A local model of every residual, r(u) = a + G (u - u0) + a full quadratic (the curvatures and
// the cross terms), fitted by least squares to the distinct successful replays within the box
// around u0 (half-widths `steps`). Each replay is an independent realisation (a DEM replay is
// chaotic: two replays from one packing at nearby parameters differ as much as two packings do), so
// the more replays the box holds, the less of their noise is left in a and G.
struct ResponseSurface {
  Eigen::VectorXd a;                // residuals at u0
  Eigen::MatrixXd G;                // m x n, per unit of u
  Eigen::MatrixXd information;      // G^T W G less the part the replay noise in G contributes
  Eigen::MatrixXd raw_information;  // G^T W G as fitted, the noise's part included
  Eigen::MatrixXd meat;             // G^T W V W G, V the variance of a
  Eigen::MatrixXd replay_meat;      // the replays' part of the meat (the rest is the measurement's)
  Eigen::MatrixXd W;                // m x m, the inverse covariance of a (GLS weights)
  std::size_t points = 0;
  OffsetVariances offsets;  // the curves' common modes that went into V

  // The Gauss-Newton step to the surface's minimum, within a stencil step and the bounds, taken
  // only along directions the noise-corrected information determines to better than the
  // parameters' resolution: along the others the surface's slope is replay noise.
  Eigen::VectorXd Step(const std::vector<ParameterSpec>& specs, const std::vector<double>& u,
                       const std::vector<double>& steps) const {
    const auto n = static_cast<Eigen::Index>(u.size());
    Eigen::VectorXd res(n);
    for (Eigen::Index i = 0; i < n; ++i) res(i) = specs[static_cast<std::size_t>(i)].resolution;
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(res.asDiagonal() * information *
                                                       res.asDiagonal());
    Eigen::MatrixXd pinv = Eigen::MatrixXd::Zero(n, n);
    for (Eigen::Index k = 0; k < n; ++k)
      if (eig.eigenvalues()(k) > 1)  // 1 sigma below one resolution unit
        pinv += eig.eigenvectors().col(k) * eig.eigenvectors().col(k).transpose() /
                eig.eigenvalues()(k);
    pinv = res.asDiagonal() * pinv * res.asDiagonal();
    const Eigen::VectorXd gradient = G.transpose() * W * a;  // of half the GLS cost, per unit u
    Eigen::VectorXd delta = -pinv * gradient;
    // Along a direction the information leaves undetermined the slope can still say, beyond its
    // noise (3 sigma, the meat), which way is down: far from the minimum, where a failure boundary
    // thins the replays, or at a bound. There the step is the Newton step of the curvature as
    // fitted (the noise's part kept: it only shortens the step), within the box.
    for (Eigen::Index k = 0; k < n; ++k) {
      if (eig.eigenvalues()(k) > 1) continue;
      const Eigen::VectorXd d = res.asDiagonal() * eig.eigenvectors().col(k);
      const double slope = d.dot(gradient), noise = std::sqrt(std::max(0.0, d.dot(meat * d)));
      const double curvature = d.dot(raw_information * d);
      if (!(std::abs(slope) > 3 * noise) || !(curvature > 0)) continue;
      delta -= slope / curvature * d;
    }
    for (Eigen::Index i = 0; i < n; ++i) {
      const auto& p = specs[static_cast<std::size_t>(i)];
      const double s = steps[static_cast<std::size_t>(i)];
      const double ui = u[static_cast<std::size_t>(i)];
      delta(i) = std::clamp(delta(i), -s, s);
      delta(i) = std::clamp(ui + delta(i), ToInternal(p, p.lower), ToInternal(p, p.upper)) - ui;
    }
    return delta;
  }
  void Shift(const Eigen::VectorXd& delta) { a += G * delta; }
};

ResponseSurface FitResponseSurface(const std::vector<Evaluator::Evaluated>& evaluated,
                                   const std::vector<double>& u0, const std::vector<double>& steps,
                                   const std::vector<double>& noise,
                                   const std::vector<CurveOffset>& curves,
                                   const std::array<RepeatSpread, kCurveKinds>& repeat_spread,
                                   const ReplayCallback& fallback) {
  const auto n = static_cast<Eigen::Index>(u0.size());
  const auto m = static_cast<Eigen::Index>(noise.size());
  std::vector<const Evaluator::Evaluated*> near;
  for (const auto& e : evaluated) {
    bool inside = static_cast<Eigen::Index>(e.residuals.size()) == m;
    for (std::size_t i = 0; i < u0.size() && inside; ++i)
      inside = std::abs(e.u[i] - u0[i]) <= 1.001 * steps[i];
    // A point met twice (Ceres revisiting it, the design reusing a stencil point) is one replay,
    // not two realisations.
    if (inside &&
        std::none_of(near.begin(), near.end(), [&](const auto* o) { return o->u == e.u; }))
      near.push_back(&e);
  }
  // Design in units of the steps, so that X^T X is well scaled: intercept, slopes, the diagonal
  // curvatures and (where the replays span them) the cross terms. Without the curvature the
  // intercept of a symmetric stencil would be biased by (step^2 / 3) r'' — with steps kept above
  // the noise, larger than the error it is meant to have; without the cross terms a corner of the
  // box, where friction and stiffness trade, would bend the slopes.
  const Eigen::Index pairs = n * (n - 1) / 2;
  auto design_matrix = [&](bool cross) {
    Eigen::MatrixXd X(static_cast<Eigen::Index>(near.size()), 2 * n + 1 + (cross ? pairs : 0));
    for (std::size_t k = 0; k < near.size(); ++k) {
      const auto kk = static_cast<Eigen::Index>(k);
      Eigen::VectorXd x(n);
      for (Eigen::Index i = 0; i < n; ++i)
        x(i) = (near[k]->u[static_cast<std::size_t>(i)] - u0[static_cast<std::size_t>(i)]) /
               steps[static_cast<std::size_t>(i)];
      X(kk, 0) = 1;
      X.block(kk, 1, 1, n) = x.transpose();
      X.block(kk, n + 1, 1, n) = x.cwiseAbs2().transpose();
      Eigen::Index c = 2 * n + 1;
      for (Eigen::Index i = 0; cross && i < n; ++i)
        for (Eigen::Index j = i + 1; j < n; ++j) X(kk, c++) = x(i) * x(j);
    }
    return X;
  };
  Eigen::MatrixXd R(static_cast<Eigen::Index>(near.size()), m);
  for (std::size_t k = 0; k < near.size(); ++k)
    for (Eigen::Index j = 0; j < m; ++j)
      R(static_cast<Eigen::Index>(k), j) = near[k]->residuals[static_cast<std::size_t>(j)];
  // The full quadratic where the replays determine it, else the curvatures alone (no corners yet,
  // or their replays failed).
  Eigen::MatrixXd X;
  bool full_rank = false;
  for (const bool cross : {true, false}) {
    if (cross && pairs == 0) continue;
    X = design_matrix(cross);
    full_rank = X.rows() >= X.cols() &&
                Eigen::FullPivLU<Eigen::MatrixXd>(X.transpose() * X).rank() == X.cols();
    if (full_rank) break;
  }
  const Eigen::Index cols = X.cols();
  ResponseSurface s;
  s.points = near.size();
  Eigen::VectorXd inv_steps(n);
  for (Eigen::Index i = 0; i < n; ++i) inv_steps(i) = 1 / steps[static_cast<std::size_t>(i)];
  Eigen::MatrixXd XtX_inv;
  if (full_rank) {
    XtX_inv = (X.transpose() * X).inverse();
    const Eigen::MatrixXd B = XtX_inv * X.transpose() * R;  // cols x m
    s.a = B.row(0).transpose();
    s.G = B.middleRows(1, n).transpose() * inv_steps.asDiagonal();
    // Each replay's misfit to the surface, per curve: its projection on w is the replay's common
    // offset, the rest its cells' own noise. The rest's scatter over what the cells' errors predict
    // for it (N - cols degrees of freedom per curve) scales the cells' noise; the offsets' scatter,
    // less what the scaled cell noise gives it, is one replay's offset variance.
    const Eigen::MatrixXd E = R - X * B;
    const double dof = static_cast<double>(static_cast<Eigen::Index>(near.size()) - cols);
    std::array<double, kCurveKinds> rest_ss{}, rest_expected{};
    std::vector<Eigen::VectorXd> amplitude_ss(curves.size(), Eigen::VectorXd::Zero(kCurveModes));
    for (std::size_t ci = 0; ci < curves.size() && dof > 0; ++ci) {
      const CurveOffset& c = curves[ci];
      const auto off = static_cast<Eigen::Index>(c.offset),
                 len = static_cast<Eigen::Index>(c.count);
      for (Eigen::Index k = 0; k < E.rows(); ++k) {
        const Eigen::VectorXd e = E.row(k).segment(off, len).transpose();
        const Eigen::VectorXd amplitudes = c.projector * e;
        amplitude_ss[ci] += amplitudes.cwiseAbs2();
        rest_ss[c.kind] += (e - c.modes * amplitudes).squaredNorm();
      }
      for (Eigen::Index j = 0; j < len; ++j) {
        const double v = noise[static_cast<std::size_t>(off + j)];
        rest_expected[c.kind] += dof * v * v * (1 - c.leverage(j));
      }
    }
    for (int k = 0; k < kCurveKinds; ++k)
      if (rest_expected[k] > 0) s.offsets.cell_scale_sq[k] = rest_ss[k] / rest_expected[k];
    std::array<std::array<double, kCurveModes>, kCurveKinds> sum{};
    std::array<double, kCurveKinds> count{};
    for (std::size_t ci = 0; ci < curves.size() && dof > 0; ++ci) {
      const CurveOffset& c = curves[ci];
      for (int mode = 0; mode < kCurveModes; ++mode)
        sum[c.kind][mode] += amplitude_ss[ci](mode) -
                             dof * s.offsets.cell_scale_sq[c.kind] * c.independent_var(mode);
      count[c.kind] += dof;
    }
    for (int k = 0; k < kCurveKinds; ++k)
      for (int mode = 0; mode < kCurveModes; ++mode)
        s.offsets.replay[k][mode] = count[k] > 0 ? std::max(0.0, sum[k][mode] / count[k]) : 0.0;
  } else {
    // Not enough distinct replays (failed stencil points): the centre and its differences.
    spdlog::warn("response surface: only {} usable replays near the solution; using the stencil",
                 near.size());
    s.a = Eigen::Map<const Eigen::VectorXd>(fallback.centre().residuals.data(), m);
    s.G = fallback.jacobian_matrix();
    XtX_inv = Eigen::MatrixXd::Zero(cols, cols);
    XtX_inv(0, 0) = 1;
    for (Eigen::Index i = 1; i <= n; ++i) XtX_inv(i, i) = 0.5;  // a central difference
  }
  // Each replay residual carries the replay noise noise_j (independent between replays); the
  // measured part of the weighted error, sqrt(1 - noise_j^2), is common to all replays.
  const Eigen::MatrixXd slope_cov =
      inv_steps.asDiagonal() * XtX_inv.block(1, 1, n, n) * inv_steps.asDiagonal();
  // The residuals' covariance in weighted units: each cell's own noise (the measurement's part,
  // sqrt(1 - noise_j^2), common to all replays; the replays' part as the surface averages it) and
  // every curve's common modes (the measured run's, and the replays' as averaged). A measured
  // run's offset is taken to vary at least as much as the twin's (its
  // repeats, when there are any, may say more): a run that is itself an average of repeats is then
  // given a conservative error.
  for (int k = 0; k < kCurveKinds; ++k) {
    s.offsets.measured[k] = s.offsets.replay[k];
    s.offsets.measured[k][0] = std::max(repeat_spread[k].OffsetVariance(s.offsets.cell_scale_sq[k]),
                                        s.offsets.replay[k][0]);
  }
  Eigen::MatrixXd V_measured = Eigen::MatrixXd::Zero(m, m);
  Eigen::MatrixXd V_replay = Eigen::MatrixXd::Zero(m, m);
  Eigen::MatrixXd slope_noise = Eigen::MatrixXd::Zero(m, m);  // Cov(G_j, G_k) / slope_cov
  Eigen::VectorXd cell_scale_sq = Eigen::VectorXd::Ones(m);
  for (const auto& c : curves)
    cell_scale_sq.segment(static_cast<Eigen::Index>(c.offset), static_cast<Eigen::Index>(c.count))
        .setConstant(s.offsets.cell_scale_sq[c.kind]);
  for (Eigen::Index j = 0; j < m; ++j) {
    const double v2 = noise[static_cast<std::size_t>(j)] * noise[static_cast<std::size_t>(j)];
    V_measured(j, j) = cell_scale_sq(j) * (1 - v2);
    V_replay(j, j) = cell_scale_sq(j) * v2 * XtX_inv(0, 0);
    slope_noise(j, j) = cell_scale_sq(j) * v2;
  }
  for (const auto& c : curves) {
    const auto off = static_cast<Eigen::Index>(c.offset), len = static_cast<Eigen::Index>(c.count);
    for (int mode = 0; mode < kCurveModes; ++mode) {
      const Eigen::MatrixXd mm = c.modes.col(mode) * c.modes.col(mode).transpose();
      V_measured.block(off, off, len, len) += s.offsets.measured[c.kind][mode] / c.repeats * mm;
      V_replay.block(off, off, len, len) += s.offsets.replay[c.kind][mode] * XtX_inv(0, 0) * mm;
      slope_noise.block(off, off, len, len) += s.offsets.replay[c.kind][mode] * mm;
    }
  }
  // A parameter moves a whole curve smoothly in h: its slopes are projected on the curve's modes
  // (offset, tilt, bend), so that each of the twenty cells' own replay noise does not enter
  // G^T W G on its own. Fitted cell by cell, that noise made up 62 % of the friction's G^T W G
  // and 40 % of the stiffness's (the twin, seeds 11 and 12, every replay in the surface), and the
  // noise correction below left too little to resolve friction from stiffness; projected, 12 %
  // and 15 %.
  for (const auto& c : curves) {
    const auto off = static_cast<Eigen::Index>(c.offset), len = static_cast<Eigen::Index>(c.count);
    const Eigen::MatrixXd hat = c.modes * c.projector;
    s.G.middleRows(off, len) = hat * s.G.middleRows(off, len);
    slope_noise.block(off, off, len, len) =
        hat * slope_noise.block(off, off, len, len) * hat.transpose();
  }
  // Generalised least squares, W = V^-1: the cells of a curve that move together carry one
  // offset's worth of information, not their number's; the plain sum of squares would let the
  // smooth Q(h) cells (small independent errors, a common offset far beyond them) outweigh the
  // bottom pressure that separates friction from stiffness, and pull the minimum with them.
  const Eigen::MatrixXd V = V_measured + V_replay;
  s.W = V.ldlt().solve(Eigen::MatrixXd::Identity(m, m));
  const Eigen::MatrixXd WG = s.W * s.G;
  s.information = s.G.transpose() * WG;
  s.raw_information = s.information;
  s.meat = WG.transpose() * V * WG;
  s.replay_meat = WG.transpose() * V_replay * WG;
  // E[G^T W G] = G0^T W G0 + sum_jk W_jk Cov(G_j, G_k): remove the noise's share, keeping the
  // matrix >= 0.
  const double noise_sq = s.W.cwiseProduct(slope_noise).sum();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(s.information - noise_sq * slope_cov);
  const Eigen::VectorXd clipped = eig.eigenvalues().cwiseMax(0.0);
  s.information = eig.eigenvectors() * clipped.asDiagonal() * eig.eigenvectors().transpose();
  return s;
}

// The points of a central composite design around u: the centre, +-scale * step along each axis
// and the 2^n corners, clamped into the bounds (duplicates the clamping makes dropped). The
// corners let the surface fit the cross terms; a replicate design at another scale adds
// independent replays inside the same box.
std::vector<std::vector<double>> CompositeDesign(const std::vector<ParameterSpec>& specs,
                                                 const std::vector<double>& u,
                                                 const std::vector<double>& steps, double scale) {
  const std::size_t n = u.size();
  std::vector<std::vector<double>> points{u};
  auto add = [&](std::vector<double> q) {
    for (std::size_t i = 0; i < n; ++i)
      q[i] = std::clamp(q[i], ToInternal(specs[i], specs[i].lower),
                        ToInternal(specs[i], specs[i].upper));
    if (std::find(points.begin(), points.end(), q) == points.end()) points.push_back(q);
  };
  for (std::size_t i = 0; i < n; ++i)
    for (const double sign : {-1.0, 1.0}) {
      auto q = u;
      q[i] += sign * scale * steps[i];
      add(q);
    }
  for (std::size_t corner = 0; n > 1 && corner < (std::size_t{1} << n); ++corner) {
    auto q = u;
    for (std::size_t i = 0; i < n; ++i) q[i] += ((corner >> i) & 1 ? 1.0 : -1.0) * scale * steps[i];
    add(q);
  }
  return points;
}

// A direction of an information matrix with information at all: the errors invert the
// information along such directions only.
bool IsInformative(double eigenvalue, double largest) {
  return eigenvalue > 1e-9 * largest && eigenvalue > 0;
}

// The information's pseudo-inverse over its informative directions.
Eigen::MatrixXd InformativePseudoInverse(
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>& eig) {
  const Eigen::VectorXd& lambda = eig.eigenvalues();
  const double top = std::max(lambda.maxCoeff(), 0.0);
  Eigen::MatrixXd pinv = Eigen::MatrixXd::Zero(lambda.size(), lambda.size());
  for (Eigen::Index k = 0; k < lambda.size(); ++k)
    if (IsInformative(lambda(k), top))
      pinv += eig.eigenvectors().col(k) * eig.eigenvectors().col(k).transpose() / lambda(k);
  return pinv;
}

// The largest share, over the parameters, of a variance that the replays' noise (rather than the
// measurement's) contributes: H^+ M_replay H^+ against H^+ M H^+, in resolution units.
double ReplayShareOfVariance(const ResponseSurface& s, const Eigen::VectorXd& resolution) {
  const Eigen::MatrixXd Hz = resolution.asDiagonal() * s.information * resolution.asDiagonal();
  const Eigen::MatrixXd pinv =
      InformativePseudoInverse(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(Hz));
  const Eigen::MatrixXd full =
      pinv * (resolution.asDiagonal() * s.meat * resolution.asDiagonal()) * pinv;
  const Eigen::MatrixXd replay =
      pinv * (resolution.asDiagonal() * s.replay_meat * resolution.asDiagonal()) * pinv;
  double share = 0;
  for (Eigen::Index i = 0; i < Hz.rows(); ++i)
    if (full(i, i) > 0) share = std::max(share, replay(i, i) / full(i, i));
  return share;
}

// The common modes of every measured curve, in the residuals' order (Q(h), h(t), P_bottom(h) per
// run): w from the measured means over the residuals' own errors.
std::vector<CurveOffset> CurveOffsets(const std::vector<MeasuredTarget>& targets,
                                      const ResidualOptions& o, const std::vector<double>& noise) {
  std::vector<CurveOffset> curves;
  std::size_t offset = 0;
  auto add = [&](std::size_t t, int kind, const CellMeans& measured,
                 const std::vector<double>& sim_err) {
    CurveOffset c;
    c.target = t;
    c.offset = offset;
    c.count = measured.mean.size();
    c.kind = kind;
    c.repeats = static_cast<double>(targets[t].repeats.size());
    const auto len = static_cast<Eigen::Index>(c.count);
    c.modes.resize(len, kCurveModes);
    Eigen::VectorXd v2(len);
    for (Eigen::Index j = 0; j < len; ++j) {
      const auto jj = static_cast<std::size_t>(j);
      const double w = measured.mean[jj] / std::hypot(measured.error[jj], sim_err[jj]);
      const double x =
          len > 1 ? 2.0 * static_cast<double>(j) / static_cast<double>(len - 1) - 1 : 0;
      c.modes(j, 0) = w;
      c.modes(j, 1) = w * x;
      c.modes(j, 2) = w * (1.5 * x * x - 0.5);
      v2(j) = noise[offset + jj] * noise[offset + jj];
    }
    const Eigen::MatrixXd MtM = c.modes.transpose() * c.modes;
    c.projector = MtM.ldlt().solve(c.modes.transpose());
    c.independent_var = (c.projector * v2.asDiagonal() * c.projector.transpose()).diagonal();
    c.leverage = (c.modes * c.projector).diagonal();
    curves.push_back(std::move(c));
  };
  for (std::size_t t = 0; t < targets.size(); ++t) {
    const MeasuredTarget& target = targets[t];
    const std::size_t cells = target.h_cell_mm.size();
    if (o.use_Q_of_h) add(t, 0, target.measured, target.sim_Q_err);
    offset += o.use_Q_of_h ? cells : 0;
    offset += o.use_h_of_t ? cells : 0;
    if (target.measured_P_bottom) add(t, 1, *target.measured_P_bottom, target.sim_P_err);
    offset += target.measured_P_bottom ? cells : 0;
  }
  return curves;
}

std::array<RepeatSpread, kCurveKinds> MeasuredRepeatSpread(
    const std::vector<MeasuredTarget>& targets) {
  std::array<RepeatSpread, kCurveKinds> spread{};
  for (const MeasuredTarget& target : targets) {
    const std::size_t n = target.repeats.size();
    if (n < 2) continue;
    for (int kind = 0; kind < kCurveKinds; ++kind) {
      if (kind == 1 && !target.measured_P_bottom) continue;
      const CellMeans& mean = kind == 0 ? target.measured : *target.measured_P_bottom;
      auto curve = [&](const MeasuredRun& r) -> const CellMeans& {
        return kind == 0 ? r.Q : *r.P_bottom;
      };
      std::vector<double> w(mean.mean.size());
      double W = 0;
      for (std::size_t j = 0; j < w.size(); ++j) {
        double var = 0;
        for (const MeasuredRun& r : target.repeats) var += std::pow(curve(r).error[j], 2);
        w[j] = mean.mean[j] * mean.mean[j] / (var / static_cast<double>(n));
        W += w[j];
      }
      for (const MeasuredRun& r : target.repeats) {
        double e = 0;
        for (std::size_t j = 0; j < w.size(); ++j)
          e += w[j] * (curve(r).mean[j] - mean.mean[j]) / mean.mean[j];
        spread[kind].squares += std::pow(e / W, 2);
      }
      spread[kind].cells += static_cast<double>(n - 1) / W;
      spread[kind].dof += static_cast<double>(n - 1);
    }
  }
  return spread;
}

// What the response surface predicts a target's load simulates, per cell, by inverting its
// weighted residuals r of the target's mean (where the replay at the answer failed).
SimulatedCells SimulatedFromSurface(const MeasuredTarget& t, const std::vector<double>& r,
                                    const ResidualOptions& o) {
  const std::size_t cells = t.h_cell_mm.size();
  const double grains_per_mm = t.condition.experiment.grains_per_mm();
  SimulatedCells sim;
  std::size_t i = 0;
  for (std::size_t k = 0; k < cells && o.use_Q_of_h; ++k, ++i)
    sim.Q.push_back(t.measured.mean[k] + r[i] * std::hypot(t.measured.error[k], t.sim_Q_err[k]));
  for (std::size_t k = 0; k < cells && o.use_h_of_t; ++k, ++i)
    sim.dt.push_back(t.measured.t_s[k] - t.measured.t_s[0] +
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

}  // namespace

CalibrationResult Calibrate(const ReplayModel& model, std::span<const Run> measured,
                            const CalibrationOptions& options) {
  if (measured.empty()) throw InputError("no measured runs to calibrate against");
  if (options.parameters.empty()) throw InputError("no parameter to fit");
  for (const auto& p : options.parameters) {
    CheckSpec(p);
    if (!model.has_parameter(p.name))
      throw InputError(fmt::format("the scene cannot vary '{}'", p.name));
  }
  // One target per load: the repeats of a load (same experiment, overweight and piston) are
  // averaged and replayed once per point (curve_residuals.hpp).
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
    targets.push_back(MakeTarget(repeats, options.residuals));
    if (repeats.size() > 1)
      spdlog::info("{} repeats of {:g} g averaged over h = {:.4g} .. {:.4g} mm: {}", repeats.size(),
                   targets.back().condition.overweight_g, targets.back().h_bottom_mm,
                   targets.back().h_top_mm, targets.back().run);
  }
  const std::size_t n = options.parameters.size();
  std::vector<double> u(n), steps(n);
  for (std::size_t i = 0; i < n; ++i) {
    u[i] = ToInternal(options.parameters[i], options.parameters[i].start);
    steps[i] = options.parameters[i].step;
  }

  Evaluator evaluator(model, targets, options);
  // The start point: its replays fix the simulation's own noise per cell (the weights' second
  // part).
  {
    const auto start = evaluator.Evaluate({u}, Role::kStart);
    if (!start.front().replays.empty() && start.front().replays.size() != targets.size())
      throw RunError(fmt::format("the replay at the start point failed: {}", start.front().error));
    if (start.front().replays.empty())
      throw RunError(fmt::format("the replay at the start point failed: {}", start.front().error));
    for (std::size_t c = 0; c < targets.size(); ++c) {
      try {
        SetReplayNoise(targets[c], start.front().replays[c]);
      } catch (const RunError& e) {
        throw RunError(fmt::format("the replay at the start point: {}", e.what()));
      }
    }
  }
  std::vector<double> noise;  // replay noise of each residual in weighted units (Q(h) part)
  for (const auto& t : targets) {
    for (std::size_t c = 0; c < t.h_cell_mm.size() && options.residuals.use_Q_of_h; ++c)
      noise.push_back(t.sim_Q_err[c] / std::hypot(t.measured.error[c], t.sim_Q_err[c]));
    for (std::size_t c = 0; c < t.h_cell_mm.size() && options.residuals.use_h_of_t; ++c)
      noise.push_back(0.0);
    for (std::size_t c = 0; c < t.h_cell_mm.size() && t.measured_P_bottom; ++c)
      noise.push_back(t.sim_P_err[c] / std::hypot(t.measured_P_bottom->error[c], t.sim_P_err[c]));
  }
  const std::size_t m = noise.size();
  const std::vector<CurveOffset> curves = CurveOffsets(targets, options.residuals, noise);
  const std::array<RepeatSpread, kCurveKinds> repeat_spread = MeasuredRepeatSpread(targets);

  ReplayCallback callback(evaluator, options, u.data(), noise, steps);
  callback.Prepare(false, Role::kStart);  // from the cache: the start was just run
  if (!callback.ok()) throw RunError(fmt::format("the start point: {}", callback.centre().error));
  double start_cost = 0;
  for (std::size_t i = 0; i < m; ++i)
    start_cost += 0.5 * callback.residual(i) * callback.residual(i);

  ceres::Problem::Options problem_options;
  problem_options.evaluation_callback = &callback;
  ceres::Problem problem(problem_options);
  for (std::size_t i = 0; i < m; ++i)
    problem.AddResidualBlock(new ThinResidual(callback, i, static_cast<int>(n)),
                             new ceres::HuberLoss(options.huber_sigmas), u.data());
  for (std::size_t i = 0; i < n; ++i) {
    const auto& p = options.parameters[i];
    problem.SetParameterLowerBound(u.data(), static_cast<int>(i), ToInternal(p, p.lower));
    problem.SetParameterUpperBound(u.data(), static_cast<int>(i), ToInternal(p, p.upper));
  }
  ceres::Solver::Options solver;
  solver.linear_solver_type = ceres::DENSE_QR;
  solver.max_num_iterations = options.max_iterations;
  solver.function_tolerance = 1e-4;  // the cost is noisy: resolving it further chases noise
  solver.parameter_tolerance = 1e-4;
  solver.num_threads = 1;  // replays are the parallel part
  solver.logging_type = ceres::SILENT;
  IterationCounter counter(evaluator, callback, noise);
  solver.callbacks.push_back(&counter);
  solver.update_state_every_iteration = true;
  ceres::Solver::Summary summary;
  ceres::Solve(solver, &problem, &summary);
  if (!summary.IsSolutionUsable())
    throw RunError(fmt::format("Ceres found no usable solution: {}", summary.message));

  // Response-surface polish. Ceres walked on single replays, and its last point can sit on a
  // replay's noise; a local quadratic response surface fitted to every replay within a box around
  // the current point averages that noise out, and its generalised-least-squares minimum (no robust
  // loss) is the answer. Each round evaluates a composite design in the box (centre, axes, corners)
  // and moves at most a box's half-width; once the minimum stays put, replicate designs at smaller
  // scales add replays inside the box until the replays' noise is at most `max_replay_share` of a
  // parameter's variance (or `replicate_designs` were added): with one replay per coefficient it
  // is as large as the measurement's own.
  // The box's half-width is the stencil's step, but at least the parameter's resolution: far from
  // the minimum a stencil shrinks its steps (the slope is strong there), and a box that small
  // would see nothing but the replays' common offsets, which the stencil's noise estimate (the
  // cells' own scatter) does not count.
  Eigen::VectorXd resolution(static_cast<Eigen::Index>(n));
  for (std::size_t i = 0; i < n; ++i)
    resolution(static_cast<Eigen::Index>(i)) = options.parameters[i].resolution;
  constexpr std::array<double, 4> kDesignScales = {1.0, 0.5, 0.75, 0.25};
  callback.Prepare(true, Role::kFinal);  // a stencil Jacobian: the surface's fallback
  if (!callback.ok()) throw RunError(fmt::format("the final point: {}", callback.centre().error));
  std::vector<double> box = callback.steps();
  for (std::size_t i = 0; i < n; ++i)
    box[i] = std::max(box[i],
                      std::min(options.parameters[i].resolution, options.parameters[i].max_step));
  // The surface is fitted to every replay within twice the box, not the design's points alone:
  // nine points (fewer where the bounds clamp them) leave a six-coefficient quadratic per cell
  // little to average, and its minimum follows the replays' noise. On the twin (216 cached
  // replays of one calibration, offline) boxes one step apart put the minimum at friction
  // 0.48-0.56; twice the box, at 0.485-0.49 from every centre. Where the quadratic fits the
  // wider region less well, the replays' scatter about it grows, and so does the error.
  constexpr double kSurfaceReach = 2;
  std::vector<double> region = box;
  for (double& x : region) x *= kSurfaceReach;
  ResponseSurface surface;
  double replay_share = 1;
  int replicates = 0, designs = 0;
  for (int round = 0; round < 6 + options.replicate_designs; ++round) {
    const double scale = kDesignScales[static_cast<std::size_t>(replicates) % kDesignScales.size()];
    evaluator.Evaluate(CompositeDesign(options.parameters, u, box, scale), Role::kDesign);
    ++designs;
    surface = FitResponseSurface(evaluator.evaluated(), u, region, noise, curves, repeat_spread,
                                 callback);
    const Eigen::VectorXd delta = surface.Step(options.parameters, u, box);
    bool converged = true;
    for (std::size_t i = 0; i < n; ++i) {
      converged = converged && std::abs(delta(static_cast<Eigen::Index>(i))) < 0.2 * box[i];
      u[i] += delta(static_cast<Eigen::Index>(i));
    }
    surface.Shift(delta);
    replay_share = ReplayShareOfVariance(surface, resolution);
    spdlog::info(
        "response surface over {} replays: {}; the replays' share of the variance {:.0f} %",
        surface.points, evaluator.Describe(ToPhysical(options.parameters, u)), 100 * replay_share);
    if (!converged) {
      replicates = 0;  // moved: a fresh design around the new point
      continue;
    }
    if (replay_share <= options.max_replay_share || replicates >= options.replicate_designs) break;
    ++replicates;
  }
  // The answer itself, replayed for the per-run report; where that replay fails (a stochastic model
  // near a failure boundary can), the report is the response surface's prediction there instead.
  callback.Prepare(false, Role::kFinal);
  const bool final_replayed = callback.ok();
  if (!final_replayed)
    spdlog::warn("the replay at the answer failed ({}); the fit per run is the response surface's",
                 callback.centre().error);
  auto final_residual = [&](std::size_t i) {
    return final_replayed ? callback.residual(i) : surface.a(static_cast<Eigen::Index>(i));
  };

  // Uncertainty: the surface's minimum moves with the measured noise (common to every replay) and
  // with the replay noise left after averaging; sandwich H^-1 (G^T V G) H^-1 with H the
  // noise-corrected information G^T G.
  // Identifiability in coordinates scaled by each parameter's resolution (1 = the uncertainty at
  // which the parameter stops being useful): a direction whose 1 sigma exceeds 1 is flat.
  const Eigen::MatrixXd Hz =
      resolution.asDiagonal() * surface.information * resolution.asDiagonal();
  const Eigen::MatrixXd Mz = resolution.asDiagonal() * surface.meat * resolution.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(Hz);
  const Eigen::VectorXd lambda = eig.eigenvalues();  // ascending
  const Eigen::MatrixXd V = eig.eigenvectors();
  const double lambda_max = std::max(lambda.maxCoeff(), 0.0);
  const auto N = static_cast<Eigen::Index>(n);
  // Directions with information at all, and those determined to better than one resolution unit.
  const Eigen::MatrixXd Hz_pinv = InformativePseudoInverse(eig);
  std::vector<bool> informative(n), determined(n);
  for (Eigen::Index k = 0; k < N; ++k) {
    const auto kk = static_cast<std::size_t>(k);
    informative[kk] = IsInformative(lambda(k), lambda_max);
    determined[kk] = lambda(k) > 1;
  }
  const Eigen::MatrixXd cov_z = Hz_pinv * Mz * Hz_pinv;
  // The error of every parameter is marginal over the directions the data leave undetermined: a
  // free stiffness ends anywhere the data allow, and the friction that compensates it moves with
  // it. Along such a direction k the data allow the variance the sandwich gives (unbounded without
  // information), the bounds at most that of a uniform spread over the box's extent L_k along it
  // (L_k^2 / 12, a flat prior); the smaller of the two is kept, the direction's correlations with
  // the others scaled alike. Conditioning on the undetermined direction instead (the error as if
  // it were known) gave friction pulls of rms 1.7-2.0 on the toy replay; the bounds alone (a
  // flat prior over 1e5 .. 1e11 Pa) 0.49.
  Eigen::VectorXd half_width(N);
  for (std::size_t i = 0; i < n; ++i) {
    const auto& p = options.parameters[i];
    half_width(static_cast<Eigen::Index>(i)) =
        (ToInternal(p, p.upper) - ToInternal(p, p.lower)) / (2 * p.resolution);
  }
  const Eigen::MatrixXd Hz_raw =
      resolution.asDiagonal() * surface.raw_information * resolution.asDiagonal();
  Eigen::MatrixXd cov_eig = V.transpose() * cov_z * V;
  for (Eigen::Index k = 0; k < N; ++k) {
    if (determined[static_cast<std::size_t>(k)]) continue;
    double extent = INFINITY;
    for (Eigen::Index i = 0; i < N; ++i)
      if (std::abs(V(i, k)) > 1e-12)
        extent = std::min(extent, 2 * half_width(i) / std::abs(V(i, k)));
    const double prior = extent * extent / 12;
    // What the data allow: the sandwich's variance where the direction has information beyond the
    // replay noise; where it has none, the slope as fitted (noise included) is all the data say,
    // and 1 / (v^T G^T G v) is the spread over which the measured cost rises by a half.
    const double raw = V.col(k).dot(Hz_raw * V.col(k));
    const double data = informative[static_cast<std::size_t>(k)] ? cov_eig(k, k)
                        : raw > 0                                ? 1 / raw
                                                                 : INFINITY;
    const double kept = std::min(data, prior);
    const double scale =
        cov_eig(k, k) > 0 && std::isfinite(cov_eig(k, k)) ? std::sqrt(kept / cov_eig(k, k)) : 0.0;
    cov_eig.row(k) *= scale;
    cov_eig.col(k) *= scale;
    cov_eig(k, k) = kept;
  }
  const Eigen::MatrixXd cov_z_marginal = V * cov_eig * V.transpose();

  CalibrationResult result;
  for (std::size_t i = 0; i < n; ++i) {
    const auto ii = static_cast<Eigen::Index>(i);
    const auto& spec = options.parameters[i];
    FittedParameter fp;
    fp.name = spec.name;
    fp.unit = spec.unit;
    fp.start = spec.start;
    fp.lower = spec.lower;
    fp.upper = spec.upper;
    fp.value = ToPhysical(spec, u[i]);
    // A parameter that is a large part of a direction without information has no error the data
    // bound: it is reported as not determined, not with the bounds' spread.
    bool unbounded = false;
    for (Eigen::Index k = 0; k < N; ++k)
      if (!informative[static_cast<std::size_t>(k)] && std::abs(V(ii, k)) > 0.3) unbounded = true;
    const double sz = unbounded ? INFINITY : std::sqrt(std::max(cov_z_marginal(ii, ii), 0.0));
    const double sigma_u = sz * resolution(ii);
    fp.std_error = spec.scale == ParameterScale::kLog ? fp.value * sigma_u : sigma_u;
    std::string why;
    if (sz > 1)
      why = std::isfinite(sz)
                ? fmt::format(
                      "poorly determined: 1 sigma is {:.3g}{} ({:.1f}x the resolution {:.3g}{})",
                      sigma_u, spec.scale == ParameterScale::kLog ? " in ln" : "", sz,
                      spec.resolution, spec.scale == ParameterScale::kLog ? " in ln" : "")
                : "not determined: the data do not change with it";
    for (Eigen::Index k = 0; k < N && n > 1; ++k) {
      if (determined[static_cast<std::size_t>(k)] || std::abs(V(ii, k)) < 0.3) continue;
      std::string direction;
      for (std::size_t j = 0; j < n; ++j)
        if (std::abs(V(static_cast<Eigen::Index>(j), k)) > 0.05)
          direction += fmt::format("{}{:+.2f} {}{}", direction.empty() ? "" : " ",
                                   V(static_cast<Eigen::Index>(j), k),
                                   options.parameters[j].scale == ParameterScale::kLog ? "ln " : "",
                                   options.parameters[j].name);
      why += fmt::format("{}flat direction ({}, in resolution units): 1 sigma = {}",
                         why.empty() ? "" : "; ", direction,
                         informative[static_cast<std::size_t>(k)]
                             ? fmt::format("{:.2f}", 1 / std::sqrt(lambda(k)))
                             : std::string("unbounded"));
    }
    // A parameter the search left on a bound is where the data would push it further: the
    // curvature there describes the box, not the data, so no error is a confidence interval.
    const double span = ToInternal(spec, spec.upper) - ToInternal(spec, spec.lower);
    for (const auto& [bound, side] : {std::pair{spec.lower, "lower"}, {spec.upper, "upper"}})
      if (std::abs(u[i] - ToInternal(spec, bound)) < 1e-6 * span)
        why += fmt::format("{}at its {} bound {:g}: the data would take it beyond",
                           why.empty() ? "" : "; ", side, bound);
    fp.identifiable = why.empty();
    fp.note = why;
    result.parameters.push_back(fp);
  }
  result.correlation.assign(n * n, 0.0);
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < n; ++j) {
      const auto ii = static_cast<Eigen::Index>(i), jj = static_cast<Eigen::Index>(j);
      const double d = std::sqrt(cov_z_marginal(ii, ii) * cov_z_marginal(jj, jj));
      const bool defined =
          result.parameters[i].identifiable && result.parameters[j].identifiable && d > 0;
      // Undefined (NaN) where either parameter is not identifiable.
      result.correlation[i * n + j] = i == j ? 1.0
                                             : (defined ? cov_z_marginal(ii, jj) / d
                                                        : std::numeric_limits<double>::quiet_NaN());
    }

  // Fit quality per measured run: each repeat's own cells against what the answer simulates for
  // its load (the replay there, else the response surface's prediction).
  std::size_t offset = 0;
  double final_cost = 0;
  for (std::size_t c = 0; c < targets.size(); ++c) {
    const auto& t = targets[c];
    const std::size_t count = t.residual_count(options.residuals);
    std::vector<double> r(count);
    for (std::size_t i = 0; i < count; ++i) r[i] = final_residual(offset + i);
    for (double x : r) final_cost += 0.5 * x * x;
    const SimulatedCells sim = final_replayed ? SimulatedOverCells(t, callback.centre().replays[c])
                                              : SimulatedFromSurface(t, r, options.residuals);
    for (const MeasuredRun& run : t.repeats) {
      result.residuals.push_back(FitOfRun(t, run, sim, options.residuals));
      std::string file = "measured_" + run.run + "_experiment.toml";
      std::replace_if(
          file.begin(), file.end(), [](char ch) { return ch == '/' || ch == ':'; }, '_');
      result.files[file] = t.condition.experiment.source_text;
    }
    offset += count;
  }

  std::vector<std::string> names;
  std::vector<double> values;
  for (const auto& p : result.parameters) {
    names.push_back(p.name);
    values.push_back(p.value);
  }
  result.files["calibrated_scene.toml"] = model.SceneWith(names, values);
  result.history = evaluator.History();
  result.numbers["final_cost"] = final_cost;
  result.numbers["start_cost"] = start_cost;
  result.numbers["evaluations"] = static_cast<double>(evaluator.evaluations());
  result.numbers["replays_run"] = static_cast<double>(evaluator.replays_run());
  result.numbers["replays_from_cache_file"] = static_cast<double>(evaluator.cache_loaded());
  result.numbers["failed_evaluations"] = static_cast<double>(evaluator.failed());
  result.numbers["mean_replay_wall_s"] = evaluator.mean_replay_wall_s();
  result.numbers["ceres_iterations"] = static_cast<double>(summary.iterations.size());
  result.numbers["residuals"] = static_cast<double>(m);
  for (int k = 0; k < kCurveKinds; ++k) {
    for (int mode = 0; mode < kCurveModes; ++mode) {
      result.numbers[fmt::format("curve_{}_{}_measured", kCurveModeName[mode], kCurveKindName[k])] =
          std::sqrt(surface.offsets.measured[k][mode]);
      result.numbers[fmt::format("curve_{}_{}_replay", kCurveModeName[mode], kCurveKindName[k])] =
          std::sqrt(surface.offsets.replay[k][mode]);
    }
    result.numbers[fmt::format("cell_noise_scale_{}", kCurveKindName[k])] =
        std::sqrt(surface.offsets.cell_scale_sq[k]);
  }
  const auto snr = callback.signal_to_noise();
  for (std::size_t i = 0; i < n; ++i) {
    result.numbers["derivative_step_" + names[i]] = callback.steps()[i];
    result.numbers["derivative_signal_to_noise_" + names[i]] = snr[i];
    result.numbers["surface_box_" + names[i]] = box[i];
  }
  result.numbers["smallest_eigenvalue_scaled"] = lambda(0);
  result.numbers["largest_eigenvalue_scaled"] = lambda_max;
  result.numbers["surface_points"] = static_cast<double>(surface.points);
  result.numbers["surface_designs"] = static_cast<double>(designs);
  result.numbers["final_point_replayed"] = final_replayed ? 1.0 : 0.0;
  result.numbers["replay_share_of_variance"] = replay_share;
  result.info["ceres_message"] = summary.message;
  result.info["ceres_termination"] = ceres::TerminationTypeToString(summary.termination_type);
  result.info["derivatives"] = fmt::format(
      "central differences on a star stencil in each parameter's scale, steps doubled until the "
      "difference is {:g}x the replay noise; Huber loss at {:g} sigma; Levenberg-Marquardt",
      options.min_signal_to_noise, options.huber_sigmas);
  result.info["model"] = model.identity().substr(0, 200);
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
  auto offset = [&](const std::string& key) -> std::string {
    const auto it = r.numbers.find(key);
    return it == r.numbers.end() ? std::string("-") : fmt::format("{:.2g} %", 100 * it->second);
  };
  out += fmt::format(
      "  a realisation's offset of a whole curve (1 sigma): Q(h) {} measured, {} per replay; "
      "P_bottom(h) {} measured, {} per replay; its tilt and bend per replay: Q(h) {} and {}, "
      "P_bottom(h) {} and {}\n",
      offset("curve_offset_Q_measured"), offset("curve_offset_Q_replay"),
      offset("curve_offset_P_bottom_measured"), offset("curve_offset_P_bottom_replay"),
      offset("curve_tilt_Q_replay"), offset("curve_bend_Q_replay"),
      offset("curve_tilt_P_bottom_replay"), offset("curve_bend_P_bottom_replay"));
  auto scale = [&](const std::string& key) -> std::string {
    const auto it = r.numbers.find(key);
    return it == r.numbers.end() ? std::string("-") : fmt::format("{:.2g}x", it->second);
  };
  out += fmt::format(
      "  the cells' own noise as the replays scatter, against their samples' scatter: Q(h) {}, "
      "P_bottom(h) {}\n",
      scale("cell_noise_scale_Q"), scale("cell_noise_scale_P_bottom"));
  for (const auto& res : r.residuals)
    out +=
        fmt::format("  run {}: rms weighted residual {:.3g} over {:g} points, max |dQ|/Q {:.3g}\n",
                    res.run, res.rms, res.n_points, res.max_rel);
  auto num = [&](const char* key) {
    const auto it = r.numbers.find(key);
    return it == r.numbers.end() ? 0.0 : it->second;
  };
  out += fmt::format(
      "  cost {:.4g} (start {:.4g}); {:g} evaluations, {:g} replays run ({:.3g} s each on "
      "average), {:g} failed, {:g} Ceres iterations, response surface over {:g} replays ({:g} "
      "designs; the replays' noise {:.0f} % of the largest variance)\n",
      num("final_cost"), num("start_cost"), num("evaluations"), num("replays_run"),
      num("mean_replay_wall_s"), num("failed_evaluations"), num("ceres_iterations"),
      num("surface_points"), num("surface_designs"), 100 * num("replay_share_of_variance"));
  return out;
}

}  // namespace silotwin::calib
