// A persistent cache of replays, so that a restarted calibration reuses every evaluation it has
// already paid for.
//
// The file holds one JSON object per line: the key (a hash of the model's identity, the condition's
// experiment, the stop rule and the parameter values to 17 digits), the parameters for humans, the
// simulated run's t_s, h_mm, Q_per_s and P_bottom_Pa (with their errors where given), and the
// wall time it took. Lines are appended and flushed
// as evaluations finish, so an interrupted calibration loses at most the replays still running; a
// torn last line is skipped on load. Thread-safe.
#pragma once

#include <filesystem>
#include <map>
#include <mutex>
#include <optional>
#include <span>
#include <string>

#include "silotwin/calibration/replay_model.hpp"
#include "silotwin/core/timeseries.hpp"

namespace silotwin::calib {

struct CachedReplay {
  Run run;
  double wall_s = 0;
};

class EvaluationCache {
 public:
  // An empty path keeps the cache in memory only.
  explicit EvaluationCache(std::filesystem::path file = {});
  static std::string Key(const std::string& model_identity, const ReplayCondition& condition,
                         std::span<const double> values, const ReplayStop& stop);
  std::optional<CachedReplay> find(const std::string& key) const;
  void store(const std::string& key, std::span<const std::string> names,
             std::span<const double> values, const CachedReplay& replay);
  std::size_t size() const;
  std::size_t loaded() const { return loaded_; }  // entries read from the file at start

 private:
  std::filesystem::path file_;
  mutable std::mutex mutex_;
  std::map<std::string, CachedReplay> entries_;
  std::size_t loaded_ = 0;
};

}  // namespace silotwin::calib
