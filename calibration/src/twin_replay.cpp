#include "silotwin/calibration/twin_replay.hpp"

#include <algorithm>
#include <sstream>

#include <fmt/format.h>
#include <toml++/toml.h>
#include <unistd.h>

#include "silotwin/core/error.hpp"
#include "silotwin/core/version.hpp"
#include "silotwin/twin/simulate.hpp"

namespace silotwin::calib {

namespace {

double* MaterialField(twin::Scene& s, const std::string& name) {
  if (name == "friction") return &s.material.friction;
  if (name == "wall_friction") return &s.material.wall_friction;
  if (name == "restitution") return &s.material.restitution;
  if (name == "young_modulus_Pa") return &s.material.young_modulus_Pa;
  return nullptr;
}

}  // namespace

TwinReplay::TwinReplay(twin::Scene scene, std::filesystem::path work_dir, int threads)
    : scene_(std::move(scene)), work_dir_(std::move(work_dir)), threads_(std::max(1, threads)) {
  std::filesystem::create_directories(work_dir_ / "packings");
}

std::string TwinReplay::identity() const {
  // VersionDetail names the git revision the engine was built from: a cached replay of an older
  // engine (or of the exact-tally pair law, see Simulate) is never taken for a new one.
  // A replay's bits depend on its thread count: more than one is part of the identity (one, the
  // default, keeps the caches of earlier calibrations valid).
  const std::string threads = threads_ == 1 ? "" : fmt::format(" on {} threads", threads_);
  return fmt::format("silotwin twin {}; replay without energy tallies{}\n{}\n{}", VersionDetail(),
                     threads, scene_.source_text, scene_.experiment.source_text);
}

bool TwinReplay::has_parameter(const std::string& name) const {
  twin::Scene copy = scene_;
  return MaterialField(copy, name) != nullptr;
}

double TwinReplay::parameter_value(const std::string& name) const {
  twin::Scene copy = scene_;
  const double* field = MaterialField(copy, name);
  if (!field) throw InputError(fmt::format("the scene has no material parameter '{}'", name));
  return *field;
}

bool TwinReplay::WallFrictionFollows(std::span<const std::string> names) const {
  return scene_.material.wall_friction_follows_friction &&
         std::find(names.begin(), names.end(), "wall_friction") == names.end();
}

Run TwinReplay::Simulate(const ReplayCondition& condition, std::span<const std::string> names,
                         std::span<const double> values, const ReplayStop& stop) const {
  twin::Scene s = scene_;
  for (std::size_t i = 0; i < names.size(); ++i) *MaterialField(s, names[i]) = values[i];
  if (WallFrictionFollows(names)) s.material.wall_friction = s.material.friction;
  s.piston.present = condition.piston_present;
  s.piston.overweight_g = condition.overweight_g;
  // The calibration's limit replaces the scene's: a replay at other parameters may flow slower
  // than the measured run did, and must still reach the bottom of the window.
  if (stop.max_time_s > 0) s.run.duration_s = stop.max_time_s;
  s.snapshots.interval_s = 0;
  s.run.threads = threads_;  // the calibration runs replays in parallel besides
  twin::SimulateOptions options;
  options.output = work_dir_ / fmt::format("replay_{}_{}.h5", ::getpid(), ++counter_);
  options.packing_cache = work_dir_ / "packings";
  options.progress = false;
  options.energy_balance = false;  // a replay reads Q, h and P_bottom: the batched pair law
  if (stop.h_below_mm > 0) options.stop_below_h_mm = stop.h_below_mm;
  twin::SimulateSummary summary;
  try {
    summary = twin::Simulate(s, options);
  } catch (...) {
    // A failed replay (the watchdog, say) may leave its series and state behind for a look; a
    // calibration records the failure and has no use for them.
    std::error_code ec;
    std::filesystem::remove(options.output, ec);
    std::filesystem::remove(twin::ResumeFileFor(options.output), ec);
    std::filesystem::remove(twin::WatchdogFileFor(options.output), ec);
    throw;
  }
  if (!summary.finished)
    throw RunError(fmt::format("replay of {} stopped before its end: {}", condition.name,
                               summary.stop_reason));
  std::vector<Run> runs = ReadRuns(options.output);
  std::filesystem::remove(options.output);
  if (runs.empty()) throw RunError(fmt::format("replay of {} wrote no run", condition.name));
  return std::move(runs.front());
}

std::string TwinReplay::SceneWith(std::span<const std::string> names,
                                  std::span<const double> values) const {
  toml::table doc = toml::parse(scene_.source_text);
  toml::table* material = doc["material"].as_table();
  if (!material)
    material = doc.insert_or_assign("material", toml::table{}).first->second.as_table();
  for (std::size_t i = 0; i < names.size(); ++i) material->insert_or_assign(names[i], values[i]);
  std::ostringstream out;
  out << "# " << scene_.name << " with the calibrated material (silotwin calibrate)\n"
      << doc << "\n";
  return out.str();
}

}  // namespace silotwin::calib
