#include "schedule.hpp"

#include <fmt/format.h>

#include "silotwin/core/error.hpp"

namespace silotwin::parallel {

Schedule::Schedule(std::span<const Job> jobs)
    : jobs_(jobs), started_(jobs.size(), 0), finished_(jobs.size(), 0) {
  for (std::size_t k = 0; k < jobs.size(); ++k)
    if (jobs[k].after && *jobs[k].after >= k)
      throw InputError(
          fmt::format("job {} waits for job {}, which is not an earlier job", k, *jobs[k].after));
}

std::optional<std::size_t> Schedule::take() {
  // Dependencies point backwards, so the first unstarted job waits only on started ones: whenever
  // nothing runs, it is ready, and a batch never deadlocks.
  for (std::size_t k = next_unstarted_; k < jobs_.size(); ++k) {
    if (started_[k]) continue;
    const auto& after = jobs_[k].after;
    if (after && !finished_[*after]) continue;
    started_[k] = 1;
    ++running_;
    while (next_unstarted_ < jobs_.size() && started_[next_unstarted_]) ++next_unstarted_;
    return k;
  }
  return std::nullopt;
}

void Schedule::finish(std::size_t job) {
  finished_[job] = 1;
  --running_;
}

}  // namespace silotwin::parallel
