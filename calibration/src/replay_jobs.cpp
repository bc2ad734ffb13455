#include "silotwin/calibration/replay_jobs.hpp"

#include <chrono>
#include <vector>

#include "silotwin/core/experiment.hpp"
#include "silotwin/parallel/wire.hpp"

namespace silotwin::calib {

using parallel::WireReader;
using parallel::WireWriter;

std::string EncodeReplayJob(const ReplayCondition& condition, std::span<const std::string> names,
                            std::span<const double> values, const ReplayStop& stop) {
  WireWriter w;
  // The experiment travels as its file's text: the worker parses it as the calibration did.
  w.str(condition.name).str(condition.experiment.source_text).str(condition.experiment.source_path);
  w.f64(condition.overweight_g).u64(condition.piston_present ? 1 : 0);
  w.u64(names.size());
  for (std::size_t i = 0; i < names.size(); ++i) w.str(names[i]).f64(values[i]);
  w.f64(stop.h_below_mm).f64(stop.max_time_s);
  return w.take();
}

parallel::JobHandler ReplayJobHandler(const ReplayModel& model) {
  return [&model](const std::string& input) {
    WireReader r(input);
    ReplayCondition condition;
    condition.name = r.str();
    const std::string text = r.str();
    condition.experiment = ParseExperiment(text, r.str());
    condition.overweight_g = r.f64();
    condition.piston_present = r.u64() != 0;
    std::vector<std::string> names(r.u64());
    std::vector<double> values(names.size());
    for (std::size_t i = 0; i < names.size(); ++i) {
      names[i] = r.str();
      values[i] = r.f64();
    }
    ReplayStop stop;
    stop.h_below_mm = r.f64();
    stop.max_time_s = r.f64();
    r.expect_end();
    const auto begin = std::chrono::steady_clock::now();
    const Run run = model.Simulate(condition, names, values, stop);
    WireWriter w;
    WriteRun(w, run);
    w.f64(std::chrono::duration<double>(std::chrono::steady_clock::now() - begin).count());
    return w.take();
  };
}

ReplayOutput DecodeReplayOutput(const std::string& bytes) {
  WireReader r(bytes);
  ReplayOutput out;
  out.run = ReadRun(r);
  out.wall_s = r.f64();
  r.expect_end();
  return out;
}

}  // namespace silotwin::calib
