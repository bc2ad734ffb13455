#include "interrupt.hpp"

#include <csignal>

namespace silotwin::cli {

namespace {
std::atomic<bool> g_interrupt{false};
extern "C" void OnInterrupt(int) { g_interrupt.store(true); }
}  // namespace

InterruptGuard::InterruptGuard() {
  std::signal(SIGINT, OnInterrupt);
  std::signal(SIGTERM, OnInterrupt);
}

InterruptGuard::~InterruptGuard() {
  std::signal(SIGINT, SIG_DFL);
  std::signal(SIGTERM, SIG_DFL);
}

const std::atomic<bool>* InterruptGuard::flag() const { return &g_interrupt; }

}  // namespace silotwin::cli
