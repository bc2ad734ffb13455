// The DEM calibration's cost in replays and its accuracy, against the replay noise: the number
// that decides how long a real calibration takes (replays x seconds per replay / jobs).
//   build-X/bin/calibration_bench
// Counters per noise level (relative sd of a replay's Q samples, in per cent), over the iterations
// (one "measured" noise realisation each): replays run and evaluations (means), the friction's rms
// error |fit - truth| and mean reported standard error, the rms of the pulls (fit - truth) / error
// (1 for honest errors), and how often the stiffness was reported not identifiable.
//   build/bin/calibration_bench --benchmark_out=bench.json --benchmark_out_format=json
#include <benchmark/benchmark.h>

#include <cmath>

#include "silotwin/calibration/dem_calibration.hpp"
#include "synthetic_runs.hpp"
#include "toy_replay.hpp"

namespace silotwin::calib {
namespace {

void BM_CalibrateFrictionAndStiffness(benchmark::State& state) {
  const double noise = static_cast<double>(state.range(0)) / 100;
  double replays = 0, evaluations = 0, error_sq = 0, std_error = 0, pull_sq = 0, flat = 0, runs = 0;
  unsigned salt = 1;
  for (auto _ : state) {
    testing::ToyReplay model(testing::ExperimentToml(15), 0.3, 210e6);
    model.rel_noise = noise;
    const std::vector<Run> measured = {
        testing::MeasuredToyRun("ow100g", testing::ExperimentToml(15, 40, 100), 0.5, 70e6, salt),
        testing::MeasuredToyRun("ow300g", testing::ExperimentToml(15, 40, 300), 0.5, 70e6, salt)};
    ++salt;
    CalibrationOptions options;
    options.parameters = ParseParameters("friction,young", "", model);
    const CalibrationResult r = Calibrate(model, measured, options);
    replays += static_cast<double>(r.diagnostics.replays_run);
    evaluations += static_cast<double>(r.diagnostics.evaluations);
    const double error = r.parameters[0].value - 0.5;
    error_sq += error * error;
    std_error += r.parameters[0].std_error;
    pull_sq += error * error / (r.parameters[0].std_error * r.parameters[0].std_error);
    flat += r.parameters[1].identifiable ? 0 : 1;
    ++runs;
  }
  state.counters["replays"] = replays / runs;
  state.counters["evaluations"] = evaluations / runs;
  state.counters["friction_rms_error"] = std::sqrt(error_sq / runs);
  state.counters["friction_std_error"] = std_error / runs;
  state.counters["friction_pull_rms"] = std::sqrt(pull_sq / runs);
  state.counters["young_not_identified"] = flat / runs;
}
BENCHMARK(BM_CalibrateFrictionAndStiffness)
    ->Arg(1)
    ->Arg(2)
    ->Arg(5)
    ->Arg(10)
    ->Iterations(20)
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace silotwin::calib

BENCHMARK_MAIN();
