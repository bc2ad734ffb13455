// The DEM calibration's cost in replays and its accuracy, against the replay noise: the number
// that decides how long a real calibration takes (replays x seconds per replay / jobs).
//   build-X/bin/calibration_bench
// Counters per noise level (relative sd of a replay's Q samples, in per cent): replays run,
// evaluations, friction error |fit - truth| and its reported standard error, averaged over seeds.
#include <benchmark/benchmark.h>

#include <cmath>

#include "silotwin/calibration/dem_calibration.hpp"
#include "synthetic_runs.hpp"
#include "toy_replay.hpp"

namespace silotwin::calib {
namespace {

void BM_CalibrateFrictionAndStiffness(benchmark::State& state) {
  const double noise = static_cast<double>(state.range(0)) / 100;
  double replays = 0, evaluations = 0, error = 0, std_error = 0, runs = 0;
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
    replays += r.numbers.at("replays_run");
    evaluations += r.numbers.at("evaluations");
    error += std::abs(r.parameters[0].value - 0.5);
    std_error += r.parameters[0].std_error;
    ++runs;
  }
  state.counters["replays"] = replays / runs;
  state.counters["evaluations"] = evaluations / runs;
  state.counters["friction_abs_error"] = error / runs;
  state.counters["friction_std_error"] = std_error / runs;
}
BENCHMARK(BM_CalibrateFrictionAndStiffness)
    ->Arg(1)
    ->Arg(2)
    ->Arg(5)
    ->Arg(10)
    ->Iterations(10)
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace silotwin::calib

BENCHMARK_MAIN();
