// A replay as a job of the job pool (parallel/job_pool.hpp): what the calibration sends (the
// condition, the parameter values, the stop) and what comes back (the simulated run and the wall
// time it took), so that replays run on threads or on MPI ranks alike. Every rank holds the same
// ReplayModel (built from the same scene), and the run comes back bit for bit.
#pragma once

#include <span>
#include <string>

#include "silotwin/calibration/replay_model.hpp"
#include "silotwin/parallel/job_pool.hpp"

namespace silotwin::calib {

std::string EncodeReplayJob(const ReplayCondition& condition, std::span<const std::string> names,
                            std::span<const double> values, const ReplayStop& stop);

// What every worker runs: a replay job on `model` (which must outlive the pool).
parallel::JobHandler ReplayJobHandler(const ReplayModel& model);

struct ReplayOutput {
  Run run;
  double wall_s = 0;
};
ReplayOutput DecodeReplayOutput(const std::string& bytes);

}  // namespace silotwin::calib
