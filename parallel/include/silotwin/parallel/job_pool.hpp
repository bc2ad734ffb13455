// A pool of workers that runs independent jobs: the one way silotwin spreads work (a sweep's runs,
// a calibration's replays) over threads of this process or over the ranks of an MPI job.
//
// A job is bytes in, bytes out (wire.hpp encodes them) through a JobHandler that every process
// holds, so the same job runs in a thread or on another rank. A handler that depends on nothing
// but its input (and files every rank sees) gives the same output wherever it ran: that is what
// makes a run bit-identical whichever worker ran it.
//
// StartJobPool picks the backend:
//   local  (not under an MPI launcher, or a single rank): `local_workers` threads of this process.
//   MPI    (mpirun / srun with N > 1 ranks): N workers, one per rank. Rank 0 coordinates, runs jobs
//          on a thread of its own as worker 0 and alone sees the results (it writes); every other
//          rank serves jobs inside StartJobPool until rank 0's pool is destroyed, and then gets
//          nullptr back (its command has nothing left to do). Only rank 0's main thread calls MPI
//          (MPI_THREAD_FUNNELED); each job may run threads of its own (the engine's team).
// Open MPI without fault tolerance ends the whole job when a rank dies: the results rank 0 had
// received are whatever the caller already wrote (a sweep's summary), so only the jobs running at
// that moment are lost.
#pragma once

#include <atomic>
#include <cstddef>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>

namespace silotwin::parallel {

// Input bytes to output bytes. An InputError or any other exception it throws becomes the job's
// failed result (the message kept); it never stops the pool.
using JobHandler = std::function<std::string(const std::string& input)>;

struct Job {
  std::string input;
  // Starts only once this earlier job (an index into the same batch, below this job's own) has
  // finished, whatever its result: e.g. runs sharing a settled packing wait for the one that
  // settles it, rather than settling it again in parallel.
  std::optional<std::size_t> after;
};

enum class JobStatus {
  kDone,        // the handler returned
  kInputError,  // it threw InputError
  kRunError,    // it threw anything else
};

struct JobResult {
  JobStatus status = JobStatus::kRunError;
  std::string output;   // the handler's output, or the exception's message
  unsigned worker = 0;  // which worker ran it (for the log)
};

using ResultCallback = std::function<void(std::size_t job, JobResult result)>;

class JobPool {
 public:
  virtual ~JobPool() = default;
  // Runs each job once. on_done is called on this thread, in order of completion. Once `stop` reads
  // true no further job starts and Run returns when the running ones have finished (the rest never
  // get a callback). InputError for an `after` that does not point to an earlier job.
  virtual void Run(std::span<const Job> jobs, const ResultCallback& on_done,
                   const std::atomic<bool>* stop = nullptr) = 0;
  virtual unsigned workers() const = 0;
  // "local pool of 2 threads", "MPI, 4 ranks": for the log.
  virtual std::string Describe() const = 0;
};

// The pool for this process (see above). `local_workers` (>= 1) sizes the local pool; under MPI the
// ranks decide. On an MPI worker rank the call returns nullptr after serving.
std::unique_ptr<JobPool> StartJobPool(JobHandler handler, unsigned local_workers);

// A local pool whatever the environment (tests, and commands that must not use MPI).
std::unique_ptr<JobPool> MakeLocalJobPool(JobHandler handler, unsigned workers);

// True when an MPI launcher started this process (Open MPI's mpirun, Slurm's srun with PMI or
// PMIx): the environment variables they set.
bool LaunchedByMpiLauncher();

}  // namespace silotwin::parallel
