// A replay as a pool job (replay_jobs.hpp): through the bytes it comes back as the model made it,
// a failing replay is a failed job, and a calibration gives the same answer bit for bit whatever
// pool (and how many workers) ran its replays.
#include <gtest/gtest.h>

#include <bit>

#include "silotwin/calibration/dem_calibration.hpp"
#include "silotwin/calibration/replay_jobs.hpp"
#include "silotwin/parallel/job_pool.hpp"
#include "synthetic_runs.hpp"
#include "toy_replay.hpp"

namespace silotwin::calib {
namespace {

using testing::MeasuredToyRun;
using testing::ToyReplay;

TEST(ReplayJobs, AReplayThroughTheBytesIsTheModelsOwn) {
  const ToyReplay model(testing::ExperimentToml(15, 40, 100), 0.4, 70e6);
  const Experiment e = ParseExperiment(testing::ExperimentToml(15, 40, 100), "ow100.toml");
  const ReplayCondition c{"ow100", e, 100, true};
  const std::vector<std::string> names = {"friction"};
  const std::vector<double> values = {0.45};
  const ReplayStop stop{20, 5};
  const silotwin::Run direct = model.Simulate(c, names, values, stop);
  const ReplayOutput via =
      DecodeReplayOutput(ReplayJobHandler(model)(EncodeReplayJob(c, names, values, stop)));
  ASSERT_EQ(via.run.columns.size(), direct.columns.size());
  for (std::size_t k = 0; k < direct.columns.size(); ++k) {
    ASSERT_EQ(via.run.columns[k].values.size(), direct.columns[k].values.size());
    for (std::size_t i = 0; i < direct.columns[k].values.size(); ++i)
      EXPECT_EQ(std::bit_cast<std::uint64_t>(via.run.columns[k].values[i]),
                std::bit_cast<std::uint64_t>(direct.columns[k].values[i]));
  }
  EXPECT_EQ(via.run.files, direct.files);
  EXPECT_GE(via.wall_s, 0.0);
}

TEST(ReplayJobs, AFailingReplayIsAFailedJobWithItsMessage) {
  ToyReplay model(testing::ExperimentToml(15, 40, 100), 0.4, 70e6);
  model.fails = [](double mu, int) { return mu > 0.9; };
  const Experiment e = ParseExperiment(testing::ExperimentToml(15, 40, 100), "ow100.toml");
  const std::vector<std::string> names = {"friction"};
  std::vector<parallel::Job> jobs;
  for (double mu : {0.5, 1.0})
    jobs.push_back({EncodeReplayJob({"ow100", e, 100, true}, names, std::vector<double>{mu},
                                    ReplayStop{20, 5}),
                    std::nullopt});
  std::map<std::size_t, parallel::JobResult> results;
  parallel::MakeLocalJobPool(ReplayJobHandler(model), 2)
      ->Run(jobs, [&](std::size_t k, parallel::JobResult r) { results[k] = r; });
  EXPECT_EQ(results.at(0).status, parallel::JobStatus::kDone);
  EXPECT_EQ(results.at(1).status, parallel::JobStatus::kRunError);
  EXPECT_NE(results.at(1).output.find("blew up at mu = 1"), std::string::npos);
}

TEST(ReplayJobs, ACalibrationIsTheSameWhateverPoolRanItsReplays) {
  const ToyReplay model(testing::ExperimentToml(15), 0.3, 70e6);
  const std::vector<silotwin::Run> runs = {
      MeasuredToyRun("ow100g", testing::ExperimentToml(15, 40, 100), 0.5, 70e6, 1),
      MeasuredToyRun("ow300g", testing::ExperimentToml(15, 40, 300), 0.5, 70e6, 1)};
  CalibrationOptions one;
  one.parameters = ParseParameters("friction", "", model);
  one.max_iterations = 4;
  one.jobs = 1;
  const CalibrationResult a = Calibrate(model, runs, one);
  const auto pool = parallel::MakeLocalJobPool(ReplayJobHandler(model), 3);
  CalibrationOptions three = one;
  three.pool = pool.get();
  const CalibrationResult b = Calibrate(model, runs, three);
  ASSERT_EQ(a.parameters.size(), 1u);
  EXPECT_EQ(std::bit_cast<std::uint64_t>(a.parameters[0].value),
            std::bit_cast<std::uint64_t>(b.parameters[0].value));
  EXPECT_EQ(std::bit_cast<std::uint64_t>(a.parameters[0].std_error),
            std::bit_cast<std::uint64_t>(b.parameters[0].std_error));
  EXPECT_EQ(a.diagnostics.evaluations, b.diagnostics.evaluations);
  EXPECT_NEAR(a.parameters[0].value, 0.5, 0.1);  // and it is a calibration that found the truth
}

}  // namespace
}  // namespace silotwin::calib
