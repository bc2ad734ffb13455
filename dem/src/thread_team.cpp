#include "thread_team.hpp"

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif

namespace silotwin::dem {

namespace {
void Pause() {
#if defined(__x86_64__) || defined(__i386__)
  _mm_pause();
#endif
}
}  // namespace

ThreadTeam::ThreadTeam(int size) : size_(size < 1 ? 1 : size) {
  workers_.reserve(static_cast<std::size_t>(size_ - 1));
  for (int t = 1; t < size_; ++t) workers_.emplace_back([this, t] { serve(t); });
}

ThreadTeam::~ThreadTeam() {
  stop_ = true;
  generation_.fetch_add(1, std::memory_order_release);
  generation_.notify_all();
  for (auto& w : workers_) w.join();
}

void ThreadTeam::Await(const std::atomic<std::uint32_t>& a, std::uint32_t old) {
  const auto until = std::chrono::steady_clock::now() + kSpinFor;
  do {
    for (int k = 0; k < 64; ++k) {  // the clock is read every 64 pauses, not at each
      if (a.load(std::memory_order_acquire) != old) return;
      Pause();
    }
  } while (std::chrono::steady_clock::now() < until);
  while (a.load(std::memory_order_acquire) == old) a.wait(old, std::memory_order_acquire);
}

void ThreadTeam::run_erased(void* work, Call call) {
  if (size_ == 1) {
    call(work, 0);
    return;
  }
  work_ = work, call_ = call;
  finished_.store(0, std::memory_order_relaxed);
  generation_.fetch_add(1, std::memory_order_release);  // publishes work_, call_
  generation_.notify_all();
  call(work, 0);
  const auto workers = static_cast<std::uint32_t>(size_ - 1);
  for (std::uint32_t done = finished_.load(std::memory_order_acquire); done != workers;
       done = finished_.load(std::memory_order_acquire))
    Await(finished_, done);
}

void ThreadTeam::serve(int t) {
  std::uint32_t seen = 0;
  for (;;) {
    Await(generation_, seen);
    seen = generation_.load(std::memory_order_acquire);
    if (stop_) return;
    call_(work_, t);
    finished_.fetch_add(1, std::memory_order_acq_rel);
    finished_.notify_one();
  }
}

void ThreadTeam::barrier() {
  if (size_ == 1) return;
  const std::uint32_t phase = phase_.load(std::memory_order_acquire);
  if (arrived_.fetch_add(1, std::memory_order_acq_rel) + 1 == static_cast<std::uint32_t>(size_)) {
    arrived_.store(0, std::memory_order_relaxed);
    phase_.store(phase + 1, std::memory_order_release);
    phase_.notify_all();
  } else {
    Await(phase_, phase);
  }
}

}  // namespace silotwin::dem
