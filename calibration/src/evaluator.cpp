#include "evaluator.hpp"

#include <algorithm>
#include <limits>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "search_space.hpp"
#include "silotwin/calibration/replay_jobs.hpp"

namespace silotwin::calib {

Evaluator::Evaluator(const ReplayModel& model, std::vector<MeasuredTarget>& targets,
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

std::vector<PointResult> Evaluator::Evaluate(const std::vector<std::vector<double>>& points_u,
                                             Role role) {
  const std::size_t conditions = targets_.size();
  std::vector<Replay> replays;
  for (std::size_t p = 0; p < points_u.size(); ++p)
    for (std::size_t c = 0; c < conditions; ++c) replays.push_back({p, c});
  std::vector<std::vector<double>> values;
  for (const auto& point : points_u) values.push_back(ToPhysical(options_.parameters, point));
  std::vector<ReplayOutcome> outcomes = RunReplays(replays, values);
  std::vector<PointResult> out;
  for (std::size_t p = 0; p < points_u.size(); ++p)
    out.push_back(Score(points_u[p], values[p],
                        outcomes.begin() + static_cast<std::ptrdiff_t>(p * conditions), role));
  return out;
}

std::vector<Evaluator::ReplayOutcome> Evaluator::RunReplays(
    const std::vector<Replay>& replays, const std::vector<std::vector<double>>& values) {
  std::vector<ReplayOutcome> results(replays.size());
  // The replays the cache does not hold run on the job pool (threads or MPI ranks), `jobs` or
  // one per rank at a time.
  std::vector<std::string> keys(replays.size());
  std::vector<parallel::Job> jobs;
  std::vector<std::size_t> job_replay;
  for (std::size_t k = 0; k < replays.size(); ++k) {
    const MeasuredTarget& target = targets_[replays[k].condition];
    keys[k] = EvaluationCache::Key(model_.identity(), target.condition, values[replays[k].point],
                                   target.stop);
    if (auto hit = cache_.find(keys[k])) {
      results[k] = {std::move(hit->run), "", hit->wall_s, true};
      continue;
    }
    jobs.push_back(
        {EncodeReplayJob(target.condition, names_, values[replays[k].point], target.stop),
         std::nullopt});
    job_replay.push_back(k);
  }
  pool_.Run(jobs, [&](std::size_t j, parallel::JobResult r) {
    const std::size_t k = job_replay[j];
    if (r.status != parallel::JobStatus::kDone) {
      results[k].error = r.output;
      return;
    }
    ReplayOutput replay = DecodeReplayOutput(r.output);
    replay.run.name = targets_[replays[k].condition].run;
    cache_.store(keys[k], names_, values[replays[k].point], {replay.run, replay.wall_s});
    results[k] = {std::move(replay.run), "", replay.wall_s, false};
  });
  return results;
}

PointResult Evaluator::Score(const std::vector<double>& u, const std::vector<double>& values,
                             std::vector<ReplayOutcome>::iterator outcomes, Role role) {
  PointResult r;
  r.ok = true;
  double wall = 0;
  std::size_t cached = 0;
  for (std::size_t c = 0; c < targets_.size(); ++c) {
    ReplayOutcome& t = outcomes[static_cast<std::ptrdiff_t>(c)];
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
    spdlog::warn("evaluation at {}: {}", Describe(values), r.error);
  }
  Record(values, cost, wall, cached, !r.ok, role);
  if (r.ok) evaluated_.push_back({u, r.residuals});
  return r;
}

std::string Evaluator::Describe(const std::vector<double>& values) const {
  std::string s;
  for (std::size_t i = 0; i < names_.size(); ++i)
    s += fmt::format("{}{} = {:.4g}", i ? ", " : "", names_[i], values[i]);
  return s;
}

Run Evaluator::History() const {
  Run h;
  h.name = "history";
  h.kind = "calibration_history";
  for (std::size_t i = 0; i < names_.size(); ++i)
    h.add(names_[i], history_values_[i], "parameter value of the evaluation",
          options_.parameters[i].unit);
  h.add("cost", history_cost_, "0.5 sum of squared weighted residuals over all runs (NaN: failed)",
        "1");
  h.add("wall_s", history_wall_, "replay wall time summed over the runs (cached: original)", "s");
  h.add("cached_replays", history_cached_, "replays of this point taken from the cache", "1");
  h.add("failed", history_failed_, "1 if a replay failed or did not cover the window", "1");
  h.add("role", history_role_,
        "0 start, 1 trial step, 2 derivative stencil, 3 final, 4 response-surface design", "1");
  return h;
}

void Evaluator::Record(const std::vector<double>& values, double cost, double wall,
                       std::size_t cached, bool failed, Role role) {
  if (history_values_.empty()) history_values_.resize(names_.size());
  for (std::size_t i = 0; i < names_.size(); ++i) history_values_[i].push_back(values[i]);
  history_cost_.push_back(cost);
  history_wall_.push_back(wall);
  history_cached_.push_back(static_cast<double>(cached));
  history_failed_.push_back(failed ? 1.0 : 0.0);
  history_role_.push_back(static_cast<double>(static_cast<int>(role)));
  // Estimated rest: the iterations left, each a stencil of 2n points and a trial, the pool's workers at once.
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

}  // namespace silotwin::calib
