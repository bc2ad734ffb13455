// A fixed team of threads for the engine's parallel passes (private to the engine): run(work)
// calls work(t) on every member t (the caller is member 0) and returns when all are done; inside,
// barrier() waits for all members.
//
// Why not OpenMP: a step has a few short passes separated by waits of microseconds. OpenMP's
// passive waiting puts a waiting thread to sleep at once, and on a virtual machine waking an idle
// core costs tens of microseconds per wait (2 threads gave 1.4x of 1); its active waiting spins
// for milliseconds, which on a shared, loaded machine takes the core from the thread being
// waited for (8x slower). A member here waits by spinning briefly, then spinning while yielding
// the core to anything else runnable (as MPI's yield_when_idle does), and sleeps (a futex, by
// std::atomic::wait) only after kYieldFor: fast on a quiet machine, fair on a loaded one.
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

  static constexpr std::chrono::microseconds kYieldFor{200};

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
