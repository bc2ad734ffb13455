#include "evaluator.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <limits>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "search_space.hpp"

namespace silotwin::calib {

Evaluator::Evaluator(const ReplayModel& model, std::vector<MeasuredTarget>& targets,
                     const CalibrationOptions& options)
    : model_(model),
      targets_(targets),
      options_(options),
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
  std::atomic<std::size_t> next{0};
  auto worker = [&]() {
    for (std::size_t k = next++; k < replays.size(); k = next++) {
      const Replay& task = replays[k];
      const MeasuredTarget& target = targets_[task.condition];
      const std::string key = EvaluationCache::Key(model_.identity(), target.condition,
                                                   values[task.point], target.stop);
      if (auto hit = cache_.find(key)) {
        results[k] = {std::move(hit->run), "", hit->wall_s, true};
        continue;
      }
      const auto begin = std::chrono::steady_clock::now();
      try {
        Run run = model_.Simulate(target.condition, names_, values[task.point], target.stop);
        const double wall =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - begin).count();
        run.name = target.run;
        cache_.store(key, names_, values[task.point], {run, wall});
        results[k] = {std::move(run), "", wall, false};
      } catch (const std::exception& e) {
        results[k].error = e.what();
        results[k].wall_s =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - begin).count();
      }
    }
  };
  const unsigned threads =
      static_cast<unsigned>(std::min<std::size_t>(std::max(1u, options_.jobs), replays.size()));
  std::vector<std::thread> pool;
  for (unsigned t = 1; t < threads; ++t) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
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
  // Estimated rest: the iterations left, each a stencil of 2n points and a trial, `jobs` at once.
  const double per_replay = mean_replay_wall_s();
  const double n = static_cast<double>(names_.size());
  const double left_iterations = std::max(0, options_.max_iterations - iteration_);
  const double rest = left_iterations * (2 * n + 1) * static_cast<double>(targets_.size()) *
                      per_replay / std::max(1u, options_.jobs);
  progress_.update(
      static_cast<double>(evaluations()),
      fmt::format("eval {} (it {}), cost {:.4g}, {}, {:.2f} s/replay, rest <= {:.0f} s",
                  evaluations(), iteration_, cost, Describe(values), per_replay, rest));
}

}  // namespace silotwin::calib
