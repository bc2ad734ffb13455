#include "silotwin/core/progress.hpp"

#include <unistd.h>

#include <cmath>
#include <cstdio>

#include <fmt/format.h>

namespace silotwin {

namespace {
bool g_quiet = false;

std::string FormatDuration(double s) {
  if (!(s >= 0) || s > 1e7) return "?";
  const long total = std::lround(s);
  if (total >= 3600) return fmt::format("{}h{:02}m", total / 3600, (total / 60) % 60);
  if (total >= 60) return fmt::format("{}m{:02}s", total / 60, total % 60);
  return fmt::format("{}s", total);
}
}  // namespace

void SetQuiet(bool quiet) { g_quiet = quiet; }
bool Quiet() { return g_quiet; }

Progress::Progress(std::string label, double total)
    : label_(std::move(label)),
      total_(total),
      enabled_(!g_quiet && isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_ - std::chrono::seconds(1)) {}

Progress::~Progress() {
  if (drawn_) std::fputs("\n", stderr);
}

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Progress::update(double done, const std::string& detail) {
  if (!enabled_) return;
  const auto now = std::chrono::steady_clock::now();
  if (now - last_draw_ < std::chrono::milliseconds(200)) return;
  last_draw_ = now;
  const double elapsed = elapsed_s();
  std::string line;
  if (total_ > 0) {
    const double frac = std::min(1.0, std::max(0.0, done / total_));
    const int width = 24;
    const int filled = static_cast<int>(frac * width);
    const double eta = frac > 0 ? elapsed * (1 - frac) / frac : -1;
    line = fmt::format("{} [{}{}] {:5.1f}%  {} elapsed, ETA {}", label_, std::string(filled, '#'),
                       std::string(width - filled, '.'), 100 * frac, FormatDuration(elapsed),
                       FormatDuration(eta));
  } else {
    line = fmt::format("{} {} elapsed", label_, FormatDuration(elapsed));
  }
  if (!detail.empty()) line += "  " + detail;
  // \r then clear to end of line: one status line, rewritten in place.
  std::fprintf(stderr, "\r%s\x1b[K", line.c_str());
  std::fflush(stderr);
  drawn_ = true;
}

void Progress::finish(const std::string& detail) {
  if (!enabled_) return;
  last_draw_ = start_ - std::chrono::seconds(1);
  update(total_ > 0 ? total_ : 0, detail);
  std::fputs("\n", stderr);
  drawn_ = false;
}

}  // namespace silotwin
