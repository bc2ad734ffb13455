// Which job of a batch may start next: the first that has not started and whose `after` job has
// finished. Shared by the local and the MPI pool, so both start jobs in the same order.
#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <vector>

#include "silotwin/parallel/job_pool.hpp"

namespace silotwin::parallel {

class Schedule {
 public:
  // InputError for an `after` that is not an earlier job of the batch.
  explicit Schedule(std::span<const Job> jobs);
  // The next job that may start (marked started), or nullopt if none may now.
  std::optional<std::size_t> take();
  void finish(std::size_t job);
  bool all_started() const { return next_unstarted_ == jobs_.size(); }
  std::size_t running() const { return running_; }

 private:
  std::span<const Job> jobs_;
  std::vector<char> started_, finished_;
  std::size_t next_unstarted_ = 0;  // every job before it has started
  std::size_t running_ = 0;
};

}  // namespace silotwin::parallel
