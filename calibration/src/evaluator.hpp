// The calibration's evaluations: a parameter point is replayed once per measured load (through the
// persistent cache, the points of a stage in parallel), scored against the targets
// (curve_residuals.hpp) and recorded in the history that CALIB.h5 keeps.
#pragma once

#include <cstddef>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "silotwin/calibration/dem_calibration.hpp"
#include "silotwin/calibration/evaluation_cache.hpp"
#include "silotwin/core/progress.hpp"
#include "silotwin/parallel/job_pool.hpp"

namespace silotwin::calib {

// Which stage asked for an evaluation (the history's `role` column).
enum class Role { kStart = 0, kTrial = 1, kStencil = 2, kFinal = 3, kDesign = 4 };

// One parameter point: the replays of every condition and the residuals they give.
struct PointResult {
  bool ok = false;
  std::string error;
  std::vector<double> residuals;
  std::vector<Run> replays;  // per condition
};

class Evaluator {
 public:
  Evaluator(const ReplayModel& model, std::vector<MeasuredTarget>& targets,
            const CalibrationOptions& options);

  // The points (in u) evaluated as one batch: their replays run side by side.
  std::vector<PointResult> Evaluate(const std::vector<std::vector<double>>& points_u, Role role);

  std::string Describe(const std::vector<double>& values) const;
  Run History() const;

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
  // One replay: a point's parameter values under one measured load.
  struct Replay {
    std::size_t point, condition;
  };
  struct ReplayOutcome {
    std::optional<Run> run;
    std::string error;
    double wall_s = 0;
    bool cached = false;
  };
  // Every replay through the cache; those it lacks on the job pool.
  std::vector<ReplayOutcome> RunReplays(const std::vector<Replay>& replays,
                                        const std::vector<std::vector<double>>& values);
  // A point's replays turned into its residuals, counted and recorded.
  PointResult Score(const std::vector<double>& u, const std::vector<double>& values,
                    std::vector<ReplayOutcome>::iterator outcomes, Role role);
  void Record(const std::vector<double>& values, double cost, double wall, std::size_t cached,
              bool failed, Role role);

  const ReplayModel& model_;
  std::vector<MeasuredTarget>& targets_;
  const CalibrationOptions& options_;
  std::unique_ptr<parallel::JobPool> own_pool_;  // when options.pool is null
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

}  // namespace silotwin::calib
