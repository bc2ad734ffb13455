// The ReplayModel of the real silo twin (silotwin/twin/simulate.hpp): each replay is the scene
// with the fitted material parameters and the measured run's load (overweight, piston), run by
// twin::Simulate into a scratch file and read back. Settled packings go into a packing cache
// folder, so that replays whose parameters do not change the settling share one packing (the twin
// keys it by everything that determines it: a change of friction or stiffness re-settles).
// ReplayStop: a replay stops once h has fallen below the stop's h_below_mm (half a Q window later,
// so that Q there is complete), or at its max_time_s (which replaces the scene's own [run]
// duration_s: a replay may flow slower than the measured run), or by the scene's own stop rule,
// whichever comes first. Snapshots are off, and so are the energy tallies (a replay reads Q, h and
// P_bottom). Repeat k of a condition (ReplayCondition::repeat) is replayed from fill seed + k: the
// measured repeats should come from other seeds. A scene that gives no wall_friction has one
// friction for grain-grain and grain-wall contacts, and a replay at another friction moves both
// (unless wall_friction is fitted too); the calibrated scene keeps it that way.
// Safe for concurrent calls: each writes its own scratch file; twin::Simulate keeps no shared
// mutable state (tested: two concurrent replays equal two sequential ones bit for bit).
#pragma once

#include <atomic>
#include <filesystem>

#include "silotwin/calibration/replay_model.hpp"
#include "silotwin/twin/scene.hpp"

namespace silotwin::calib {

class TwinReplay : public ReplayModel {
 public:
  // `work_dir` holds the scratch runs and the packing cache; created if missing. Each replay runs
  // `threads` engine threads (the calibration runs replays in parallel besides).
  TwinReplay(twin::Scene scene, std::filesystem::path work_dir, int threads = 1);

  const Experiment& experiment() const override { return scene_.experiment; }
  std::string identity() const override;
  bool has_parameter(const std::string& name) const override;
  double parameter_value(const std::string& name) const override;
  Run Simulate(const ReplayCondition& condition, std::span<const std::string> names,
               std::span<const double> values, const ReplayStop& stop) const override;
  // Whether a replay that sets `names` moves the walls' friction with the grains': the scene gives
  // no wall_friction and `names` do not set it.
  bool WallFrictionFollows(std::span<const std::string> names) const;
  // The scene text with [material] values replaced (comments are not kept).
  std::string SceneWith(std::span<const std::string> names,
                        std::span<const double> values) const override;

 private:
  twin::Scene scene_;
  std::filesystem::path work_dir_;
  int threads_ = 1;
  mutable std::atomic<int> counter_{0};
};

}  // namespace silotwin::calib
