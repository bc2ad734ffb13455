// The MPI backend (job_pool.hpp): rank 0 hands jobs to the ranks and to a thread of its own.
//
// Messages, all between rank 0 and one worker rank:
//   kJobTag     0 -> w   u64 job index, input bytes
//   kResultTag  w -> 0   u64 job index, u64 JobStatus, output bytes
//   kStopTag    0 -> w   empty: leave the serving loop
// A worker rank handles one job at a time, so rank 0 knows which job each rank holds and a rank
// never has more than one result in flight.
#include <mpi.h>

#include <chrono>
#include <climits>
#include <condition_variable>
#include <mutex>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "run_job.hpp"
#include "schedule.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/parallel/job_pool.hpp"
#include "silotwin/parallel/wire.hpp"

namespace silotwin::parallel {

namespace {

constexpr int kJobTag = 1, kResultTag = 2, kStopTag = 3;

// MPI for the life of the process: initialised on first use, finalised at exit (after every pool,
// which lives inside a command).
class MpiSession {
 public:
  static MpiSession& Get() {
    static MpiSession session;
    return session;
  }
  int rank() const { return rank_; }
  int size() const { return size_; }
  ~MpiSession() {
    int finalized = 0;
    MPI_Finalized(&finalized);
    if (!finalized) MPI_Finalize();
  }

 private:
  MpiSession() {
    int provided = 0;
    if (MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS)
      throw RunError("MPI_Init_thread failed");
    if (provided < MPI_THREAD_FUNNELED)
      throw RunError("the MPI library cannot run threads beside MPI (MPI_THREAD_FUNNELED)");
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
  }
  int rank_ = 0, size_ = 1;
};

void Send(const std::string& bytes, int to, int tag) {
  if (bytes.size() > static_cast<std::size_t>(INT_MAX))
    throw RunError(fmt::format("a job's message of {} bytes exceeds MPI's limit", bytes.size()));
  MPI_Send(bytes.data(), static_cast<int>(bytes.size()), MPI_BYTE, to, tag, MPI_COMM_WORLD);
}

std::string Receive(const MPI_Status& probed) {
  int count = 0;
  MPI_Get_count(&probed, MPI_BYTE, &count);
  std::string bytes(static_cast<std::size_t>(count), '\0');
  MPI_Recv(bytes.data(), count, MPI_BYTE, probed.MPI_SOURCE, probed.MPI_TAG, MPI_COMM_WORLD,
           MPI_STATUS_IGNORE);
  return bytes;
}

// Every rank but 0: run what rank 0 sends until it says stop.
void Serve(const JobHandler& handler, int rank) {
  while (true) {
    MPI_Status st;
    MPI_Probe(0, MPI_ANY_TAG, MPI_COMM_WORLD, &st);
    const std::string message = Receive(st);
    if (st.MPI_TAG == kStopTag) return;
    WireReader in(message);
    const std::uint64_t job = in.u64();
    const std::string input = in.str();
    const JobResult r = RunJob(handler, input, static_cast<unsigned>(rank));
    WireWriter out;
    out.u64(job).u64(static_cast<std::uint64_t>(r.status)).str(r.output);
    Send(out.bytes(), 0, kResultTag);
  }
}

// Worker 0: a thread on rank 0 that runs one job at a time for the coordinating main thread.
class LocalWorker {
 public:
  explicit LocalWorker(const JobHandler& handler)
      : handler_(handler), thread_([this] { Loop(); }) {}
  ~LocalWorker() {
    {
      std::lock_guard lock(mutex_);
      quit_ = true;
    }
    changed_.notify_all();
    thread_.join();
  }
  void start(std::size_t job, const std::string& input) {
    std::lock_guard lock(mutex_);
    task_ = {job, input};
    changed_.notify_all();
  }
  // The finished job, waiting at most `wait` for it.
  std::optional<std::pair<std::size_t, JobResult>> poll(std::chrono::milliseconds wait) {
    std::unique_lock lock(mutex_);
    changed_.wait_for(lock, wait, [&] { return done_.has_value(); });
    return std::exchange(done_, std::nullopt);
  }

 private:
  void Loop() {
    std::unique_lock lock(mutex_);
    while (true) {
      changed_.wait(lock, [&] { return quit_ || task_.has_value(); });
      if (!task_) return;
      auto [job, input] = std::move(*task_);
      task_.reset();
      lock.unlock();
      JobResult r = RunJob(handler_, input, 0);
      lock.lock();
      done_.emplace(job, std::move(r));
      changed_.notify_all();
    }
  }
  const JobHandler& handler_;
  std::mutex mutex_;
  std::condition_variable changed_;
  std::optional<std::pair<std::size_t, std::string>> task_;
  std::optional<std::pair<std::size_t, JobResult>> done_;
  bool quit_ = false;
  std::thread thread_;
};

class MpiJobPool : public JobPool {
 public:
  MpiJobPool(JobHandler handler, int size)
      : handler_(std::move(handler)), size_(size), busy_(static_cast<std::size_t>(size)) {
    local_.emplace(handler_);
  }
  // Collects what the ranks still compute (a rank blocked in sending its result would never see
  // the stop), then releases them.
  ~MpiJobPool() override {
    while (Busy() > 0) Collect(nullptr, nullptr);
    local_.reset();
    for (int w = 1; w < size_; ++w) Send(std::string(), w, kStopTag);
  }

  void Run(std::span<const Job> jobs, const ResultCallback& on_done,
           const std::atomic<bool>* stop) override {
    Schedule schedule(jobs);
    while (true) {
      for (std::size_t w = 0; w < busy_.size() && !(stop && stop->load()); ++w) {
        if (busy_[w]) continue;
        const std::optional<std::size_t> k = schedule.take();
        if (!k) break;
        busy_[w] = *k;
        if (w == 0) {
          local_->start(*k, jobs[*k].input);
        } else {
          WireWriter out;
          out.u64(*k).str(jobs[*k].input);
          Send(out.bytes(), static_cast<int>(w), kJobTag);
        }
      }
      if (Busy() == 0) return;  // everything done, or stopped with nothing running
      Collect(&schedule, &on_done);
    }
  }

  unsigned workers() const override { return static_cast<unsigned>(size_); }
  std::string Describe() const override {
    return fmt::format("MPI pool of {} ranks (rank 0 also runs jobs)", size_);
  }

 private:
  std::size_t Busy() const {
    std::size_t n = 0;
    for (const auto& b : busy_) n += b.has_value();
    return n;
  }

  // Waits for one result (polling rank 0's thread and the ranks in turn) and reports it.
  void Collect(Schedule* schedule, const ResultCallback* on_done) {
    while (true) {
      if (busy_[0]) {
        if (auto r = local_->poll(std::chrono::milliseconds(2))) {
          Finish(0, r->first, std::move(r->second), schedule, on_done);
          return;
        }
      } else {
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
      int flag = 0;
      MPI_Status st;
      MPI_Iprobe(MPI_ANY_SOURCE, kResultTag, MPI_COMM_WORLD, &flag, &st);
      if (!flag) continue;
      const std::string message = Receive(st);
      WireReader in(message);
      const std::size_t job = in.u64();
      JobResult r;
      r.status = static_cast<JobStatus>(in.u64());
      r.output = in.str();
      r.worker = static_cast<unsigned>(st.MPI_SOURCE);
      Finish(static_cast<std::size_t>(st.MPI_SOURCE), job, std::move(r), schedule, on_done);
      return;
    }
  }

  void Finish(std::size_t worker, std::size_t job, JobResult r, Schedule* schedule,
              const ResultCallback* on_done) {
    busy_[worker].reset();
    if (!schedule) return;  // draining: nobody waits for the result
    schedule->finish(job);
    (*on_done)(job, std::move(r));
  }

  JobHandler handler_;
  int size_;
  std::vector<std::optional<std::size_t>> busy_;  // the job each worker holds
  std::optional<LocalWorker> local_;
};

}  // namespace

std::unique_ptr<JobPool> StartJobPool(JobHandler handler, unsigned local_workers) {
  if (!LaunchedByMpiLauncher()) return MakeLocalJobPool(std::move(handler), local_workers);
  const MpiSession& mpi = MpiSession::Get();
  if (mpi.size() == 1) return MakeLocalJobPool(std::move(handler), local_workers);
  if (mpi.rank() != 0) {
    Serve(handler, mpi.rank());
    return nullptr;
  }
  return std::make_unique<MpiJobPool>(std::move(handler), mpi.size());
}

}  // namespace silotwin::parallel
