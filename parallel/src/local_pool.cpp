// The local backend: worker threads of this process, results handed to the caller's thread.
#include <condition_variable>
#include <cstdlib>
#include <deque>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

#include <fmt/format.h>

#include "run_job.hpp"
#include "schedule.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/parallel/job_pool.hpp"

namespace silotwin::parallel {

JobResult RunJob(const JobHandler& handler, const std::string& input, unsigned worker) {
  JobResult r;
  r.worker = worker;
  try {
    r.output = handler(input);
    r.status = JobStatus::kDone;
  } catch (const InputError& e) {
    r.status = JobStatus::kInputError;
    r.output = e.what();
  } catch (const std::exception& e) {
    r.status = JobStatus::kRunError;
    r.output = e.what();
  }
  return r;
}

namespace {

class LocalJobPool : public JobPool {
 public:
  LocalJobPool(JobHandler handler, unsigned workers)
      : handler_(std::move(handler)), workers_(std::max(1u, workers)) {}

  void Run(std::span<const Job> jobs, const ResultCallback& on_done,
           const std::atomic<bool>* stop) override {
    Schedule schedule(jobs);
    std::mutex mutex;
    std::condition_variable changed;
    std::deque<std::pair<std::size_t, JobResult>> done;
    bool aborted = false;  // guarded by mutex
    auto stopping = [&] { return aborted || (stop && stop->load()); };
    auto worker = [&](unsigned id) {
      std::unique_lock lock(mutex);
      while (true) {
        std::optional<std::size_t> k;
        // Wait for a job that may start, or for the end: everything started, or a stop.
        changed.wait(lock, [&] {
          if (stopping() || schedule.all_started()) return true;
          return (k = schedule.take()).has_value();
        });
        if (!k) return;
        lock.unlock();
        JobResult r = RunJob(handler_, jobs[*k].input, id);
        lock.lock();
        done.emplace_back(*k, std::move(r));
        changed.notify_all();
      }
    };
    std::vector<std::thread> threads;
    const auto n = static_cast<unsigned>(std::min<std::size_t>(workers_, jobs.size()));
    for (unsigned id = 0; id < n; ++id) threads.emplace_back(worker, id);
    std::unique_lock lock(mutex);
    try {
      while (true) {
        // A stop is polled: the flag is set by a signal handler, which cannot notify.
        changed.wait_for(lock, std::chrono::milliseconds(50), [&] { return !done.empty(); });
        while (!done.empty()) {
          auto [k, r] = std::move(done.front());
          done.pop_front();
          schedule.finish(k);
          changed.notify_all();  // a job waiting on k may start now
          lock.unlock();
          on_done(k, std::move(r));
          lock.lock();
        }
        if (schedule.running() == 0 && (schedule.all_started() || stopping())) break;
        if (stopping()) changed.notify_all();  // idle workers see the stop and leave
      }
    } catch (...) {
      // The caller's callback failed: start nothing more, let the running jobs end, then rethrow.
      if (!lock.owns_lock()) lock.lock();
      aborted = true;
      changed.notify_all();
      lock.unlock();
      for (auto& t : threads) t.join();
      throw;
    }
    changed.notify_all();
    lock.unlock();
    for (auto& t : threads) t.join();
  }

  unsigned workers() const override { return workers_; }
  std::string Describe() const override {
    return fmt::format("local pool of {} worker thread{}", workers_, workers_ == 1 ? "" : "s");
  }

 private:
  JobHandler handler_;
  unsigned workers_;
};

}  // namespace

std::unique_ptr<JobPool> MakeLocalJobPool(JobHandler handler, unsigned workers) {
  return std::make_unique<LocalJobPool>(std::move(handler), workers);
}

bool LaunchedByMpiLauncher() {
  for (const char* name : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"})
    if (const char* v = std::getenv(name); v && *v) return true;
  return false;
}

}  // namespace silotwin::parallel
