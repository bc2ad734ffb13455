// One job through its handler, its exception turned into a failed result: the same in every
// backend, so a job fails the same way wherever it runs.
#pragma once

#include "silotwin/parallel/job_pool.hpp"

namespace silotwin::parallel {

JobResult RunJob(const JobHandler& handler, const std::string& input, unsigned worker);

}  // namespace silotwin::parallel
