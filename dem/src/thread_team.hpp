// A fixed team of threads for the engine's parallel passes (private to the engine): run(work)
// calls work(t) on every member t (the caller is member 0) and returns when all are done; inside,
// barrier() waits for all members.
//
// Why not OpenMP: a step has a few short passes separated by waits of microseconds. OpenMP's
// passive waiting puts a waiting thread to sleep at once, and on a virtual machine waking an idle
// core costs tens of microseconds per wait (2 threads gave 1.4x of 1); its active waiting spins
// for milliseconds. A member here spins (with the pause instruction) for up to kSpinFor, then
// sleeps on a futex (std::atomic::wait) until it is woken.
// It does not yield while it waits: on a loaded machine sched_yield hands the core to another
// process for the rest of that process's time slice (milliseconds), at nearly every wait. A forced
// test run on 2 threads beside two busy processes took 108 s of wall time for 14 CPU-s when the team
// yielded for 200 us before sleeping, and 9 to 11 s (8 to 11 CPU-s) when it spins for 250 us
// instead; a sleeping member is woken at once by the futex, ahead of the busier process.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <thread>
#include <vector>

namespace silotwin::dem {

class ThreadTeam {
 public:
  explicit ThreadTeam(int size);
  ~ThreadTeam();
  ThreadTeam(const ThreadTeam&) = delete;
  ThreadTeam& operator=(const ThreadTeam&) = delete;

  int size() const { return size_; }
  template <class Work>
  void run(Work&& work) {
    run_erased(&work, [](void* w, int t) { (*static_cast<Work*>(w))(t); });
  }
  void barrier();

  static constexpr std::chrono::microseconds kSpinFor{250};

 private:
  using Call = void (*)(void*, int);
  void run_erased(void* work, Call call);
  void serve(int t);
  // Returns once `a` no longer holds `old`.
  static void Await(const std::atomic<std::uint32_t>& a, std::uint32_t old);

  int size_;
  std::vector<std::thread> workers_;
  void* work_ = nullptr;
  Call call_ = nullptr;
  bool stop_ = false;
  std::atomic<std::uint32_t> generation_{0};  // bumped to start a run (or to stop)
  std::atomic<std::uint32_t> finished_{0};    // workers done with the current run
  std::atomic<std::uint32_t> arrived_{0};     // at the current barrier
  std::atomic<std::uint32_t> phase_{0};       // barriers passed
};

}  // namespace silotwin::dem
