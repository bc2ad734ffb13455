// Run time against error of the piston trackers on rendered videos, in one run:
//   decode   : decoding alone (VideoSource, gray), the physical limit;
//   track    : silotwin's tracker (decode in a second thread, registration, refinement);
//   track-1t : the same in one thread;
//   track, refine 0 / 2 : fewer alternations of reference fit and registration (the study);
//   edge     : the simple baseline, bottom face = largest gradient of the axial profile with a
//              parabola through the peak (the "profile-and-gradient" tracker);
//   KCF      : OpenCV's cv::TrackerKCF (opencv_contrib) on a box around the piston, its box's
//              displacement added to the first frame's face row (whole pixels by design);
// across noise levels (0 lossless FFV1; 4 and 8 gray levels with H.264) at 640x512 and
// 1280x1024. Prints two Markdown tables -- piston_y_px RMS / max error and frames per second;
// and, for the derivative (issue 8's study), Q and h errors per method and window -- and writes
// the study's rows to <scratch>/vision_study.csv for bench/vision/plot_study.py.
//
//   build-X/bench/vision_track_benchmark [scratch folder] [--quick] [--only 1280x1024]
//   build-X/bench/vision_track_benchmark --video VIDEO --experiment TOML  (decode-only against
//       tracking on one video, 5 interleaved runs, medians)
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>
#include <opencv2/tracking.hpp>

#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/vision/camera.hpp"
#include "silotwin/vision/profile.hpp"
#include "silotwin/vision/render.hpp"
#include "silotwin/vision/track.hpp"
#include "silotwin/vision/video_source.hpp"
#include "support/reference_apparatus.hpp"

using namespace silotwin;
using namespace silotwin::vision;

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}
// Process CPU seconds (all threads): on a shared machine the fair cost, beside the wall time.
double CpuSeconds() { return static_cast<double>(std::clock()) / CLOCKS_PER_SEC; }

Experiment BenchExperiment(double mm_per_px, double base_y_px) {
  return ParseExperiment(
      testing::ReferenceApparatusToml(
          "bench", 0.0, fmt::format("mm_per_px = {}\nbase_y_px = {}\n", mm_per_px, base_y_px)),
      "bench.toml");
}

struct Errors {
  double rms = 0, max = 0;
};
Errors Compare(const std::vector<double>& y, const std::vector<double>& truth) {
  Errors e;
  double s2 = 0;
  std::size_t n = std::min(y.size(), truth.size());
  for (std::size_t i = 0; i < n; ++i) {
    const double d = std::isfinite(y[i]) ? y[i] - truth[i] : 1e3;
    s2 += d * d;
    e.max = std::max(e.max, std::abs(d));
  }
  e.rms = std::sqrt(s2 / static_cast<double>(n));
  return e;
}

// The baseline: per frame, the largest positive step (piston above, darker column below) of the
// axial profile near the last position, refined by a parabola through the gradient peak.
std::vector<double> EdgeTracker(const std::filesystem::path& video, const Experiment& e,
                                double first_bottom) {
  auto src = VideoSource::Open(video, e.camera.fps);
  const cv::Size size = src->size();
  const CameraGeometry cam = CameraGeometry::FromExperiment(e, size);
  const double width = e.silo.diameter_mm / *e.camera.mm_per_px;
  const ProfileSampler sampler(cam, 0.5 * (size.width - 1), static_cast<int>(0.35 * width), 0,
                               size.height);
  std::vector<double> out;
  double last = first_bottom;
  Frame f;
  while (src->Read(f)) {
    const int r0 = static_cast<int>(last) - 12, r1 = static_cast<int>(last) + 13;
    const auto p = sampler.Sample(f.gray, r0, r1);
    int best = -1;
    double g_best = 0;
    std::vector<double> g(p.size(), 0.0);
    for (std::size_t k = 1; k + 1 < p.size(); ++k) g[k] = p[k - 1] - p[k + 1];
    for (std::size_t k = 2; k + 2 < p.size(); ++k)
      if (g[k] > g_best) g_best = g[k], best = static_cast<int>(k);
    if (best < 0) {
      out.push_back(NAN);
      continue;
    }
    const auto b = static_cast<std::size_t>(best);
    const double den = g[b - 1] - 2 * g[b] + g[b + 1];
    const double sub = den != 0 ? 0.5 * (g[b - 1] - g[b + 1]) / den : 0.0;
    last = r0 + best + sub;
    out.push_back(last);
  }
  return out;
}

// OpenCV's KCF correlation-filter tracker on a box spanning the piston's faces and the band of
// the tube the silotwin profile reads.
std::vector<double> KcfTracker(const std::filesystem::path& video, const Experiment& e,
                               double first_bottom) {
  auto src = VideoSource::Open(video, e.camera.fps);
  const cv::Size size = src->size();
  const double width = e.silo.diameter_mm / *e.camera.mm_per_px;
  const double piston = e.piston.height_mm / *e.camera.mm_per_px;
  const cv::Rect box(static_cast<int>(0.5 * (size.width - 1) - 0.35 * width),
                     static_cast<int>(first_bottom - piston - 6), static_cast<int>(0.7 * width),
                     static_cast<int>(piston + 12));
  auto tracker = cv::TrackerKCF::create();
  std::vector<double> out;
  Frame f;
  cv::Mat bgr;
  bool started = false;
  while (src->Read(f)) {
    cv::cvtColor(f.gray, bgr, cv::COLOR_GRAY2BGR);
    if (!started) {
      tracker->init(bgr, box);
      started = true;
      out.push_back(first_bottom);
      continue;
    }
    cv::Rect r;
    out.push_back(tracker->update(bgr, r) ? first_bottom + (r.y - box.y) : NAN);
  }
  return out;
}

// Q and h errors over the steady frames (the truth's Q above 90 % of its median: away from the
// start and end transients) of a tracked run, with the flow estimator's options.
struct FlowErrors {
  double q_rel_rms = 0, h_rms_mm = 0, seconds = 0;
};
FlowErrors FlowError(const TrackResult& tr, const Experiment& e, const Run& truth,
                     const FlowOptions& flow) {
  const auto t0 = Clock::now();
  const Run run = MakeMeasurementRun(tr, e, "study", flow);
  FlowErrors out;
  out.seconds = Since(t0);
  const auto& q = run.at("Q_per_s").values;
  const auto& h = run.at("h_mm").values;
  const auto& qt = truth.at("Q_per_s").values;
  const auto& ht = truth.at("h_mm").values;
  std::vector<double> sorted(qt);
  std::sort(sorted.begin(), sorted.end());
  const double qmed = sorted[sorted.size() * 3 / 4];
  double q2 = 0, h2 = 0;
  int nq = 0;
  for (std::size_t i = 0; i < std::min(q.size(), qt.size()); ++i) {
    h2 += (h[i] - ht[i]) * (h[i] - ht[i]);
    // steady: the flow at >= 80 % of its typical level, its own fit window off the transients
    bool steady = qt[i] > 0.8 * qmed;
    for (std::size_t k = std::max<std::size_t>(i, 12) - 12; k <= std::min(qt.size() - 1, i + 12);
         ++k)
      steady = steady && qt[k] > 0.8 * qmed;
    if (!steady || !std::isfinite(q[i])) continue;
    q2 += std::pow((q[i] - qt[i]) / qt[i], 2);
    ++nq;
  }
  out.q_rel_rms = nq ? std::sqrt(q2 / nq) : NAN;
  out.h_rms_mm = std::sqrt(h2 / static_cast<double>(h.size()));
  return out;
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : v[v.size() / 2];
}

// `--video VIDEO --experiment TOML`: decoding alone and `silotwin track` on one video, side by
// side, interleaved `reps` times (the machine is shared: medians of wall and CPU seconds).
int BenchOneVideo(const std::filesystem::path& video, const std::filesystem::path& toml, int reps) {
  const Experiment e = LoadExperiment(toml);
  std::vector<double> decode_wall, decode_cpu, track_wall, track_cpu, refine;
  for (int rep = 0; rep < reps; ++rep) {
    auto t0 = Clock::now();
    double c0 = CpuSeconds();
    auto src = VideoSource::Open(video, e.camera.fps);
    Frame f;
    int frames = 0;
    while (src->Read(f)) ++frames;
    decode_wall.push_back(Since(t0) / frames);
    decode_cpu.push_back((CpuSeconds() - c0) / frames);
    t0 = Clock::now();
    c0 = CpuSeconds();
    const TrackResult tr = TrackVideo(video, e);
    track_wall.push_back(Since(t0) / frames);
    track_cpu.push_back((CpuSeconds() - c0) / frames);
    refine.push_back(tr.refine_seconds / frames);
  }
  const double dw = Median(decode_wall), tw = Median(track_wall);
  fmt::print("| {} | {:.2f} | {:.2f} | {:.2f} | {:.2f} | {:.2f} | {:.0f} % |\n",
             video.parent_path().filename().string(), 1e3 * dw, 1e3 * Median(decode_cpu), 1e3 * tw,
             1e3 * Median(track_cpu), 1e3 * Median(refine), 100 * dw / tw);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  for (int i = 1; i + 3 < argc; ++i)
    if (std::string(argv[i]) == "--video" && std::string(argv[i + 2]) == "--experiment") {
      fmt::print(
          "| video | decode ms/frame | decode CPU ms | track ms/frame | track CPU ms | refinement "
          "ms/frame | throughput (track / decode-only fps) |\n| --- | --- | --- | --- | --- | --- "
          "| --- |\n");
      return BenchOneVideo(argv[i + 1], argv[i + 3], 5);
    }
  const std::filesystem::path dir = argc > 1 && argv[1][0] != '-'
                                        ? std::filesystem::path(argv[1])
                                        : std::filesystem::temp_directory_path() / "silotwin_bench";
  bool quick = false;
  std::string only;  // --only 1280x1024: one frame size
  for (int i = 1; i < argc; ++i) {
    quick |= std::string(argv[i]) == "--quick";
    if (std::string(argv[i]) == "--only" && i + 1 < argc) only = argv[i + 1];
  }
  std::filesystem::create_directories(dir);
  struct Size {
    cv::Size size;
    double mm_per_px, base_y_px;
  };
  const std::vector<Size> sizes = {{{640, 512}, 0.45, 490.0}, {{1280, 1024}, 0.225, 980.0}};
  struct Noise {
    double sigma;
    Codec codec;
    const char* ext;
    const char* label;
  };
  std::vector<Noise> noises = {{0, Codec::kFfv1, ".mkv", "0 (FFV1)"},
                               {4, Codec::kH264, ".mp4", "4 + H.264"},
                               {8, Codec::kH264, ".mp4", "8 + H.264"}};
  if (quick) noises.resize(2);
  std::vector<std::string> study;
  fmt::print(
      "| size | noise (gray levels) | method | RMS px | max px | fps | vs decode | CPU ms/frame "
      "|\n");
  fmt::print("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
  for (const Size& sz : sizes) {
    if (!only.empty() && only != fmt::format("{}x{}", sz.size.width, sz.size.height)) continue;
    const Experiment e = BenchExperiment(sz.mm_per_px, sz.base_y_px);
    for (const Noise& n : noises) {
      RenderSettings s;
      s.size = sz.size;
      s.noise_sigma = n.sigma;
      s.codec = n.codec;
      const auto video =
          dir / fmt::format("bench_{}x{}_{}{}", sz.size.width, sz.size.height, n.sigma, n.ext);
      const Run truth = RenderVideo(e, Trajectory::ForcedDischarge(e, 0.0), s, video);
      const auto& yt = truth.at("piston_y_px").values;
      const double frames = static_cast<double>(truth.rows());
      double cpu0 = CpuSeconds();
      auto row = [&](const char* method, const Errors& err, double seconds, double decode_fps) {
        const double fps = frames / seconds;
        const double cpu_ms = 1e3 * (CpuSeconds() - cpu0) / frames;
        fmt::print("| {}x{} | {} | {} | {} | {} | {:.0f} | {} | {:.2f} |\n", sz.size.width,
                   sz.size.height, n.label, method,
                   err.rms < 0 ? "-" : fmt::format("{:.4f}", err.rms),
                   err.rms < 0 ? "-" : fmt::format("{:.4f}", err.max), fps,
                   decode_fps > 0 ? fmt::format("{:.0f} %", 100 * fps / decode_fps) : "-", cpu_ms);
        std::fflush(stdout);
        return fps;
      };
      // decode only (best of 2: the machine is shared)
      double decode_s = 1e9;
      for (int rep = 0; rep < 2; ++rep) {
        const auto t0 = Clock::now();
        cpu0 = CpuSeconds();
        auto src = VideoSource::Open(video, 25.0);
        Frame f;
        while (src->Read(f)) {
        }
        decode_s = std::min(decode_s, Since(t0));
      }
      const double decode_fps = row("decode only", {-1, -1}, decode_s, 0);
      for (bool pipelined : {true, false}) {
        TrackOptions opt;
        opt.pipelined = pipelined;
        double best = 1e9;
        Errors err;
        for (int rep = 0; rep < 2; ++rep) {
          const auto t0 = Clock::now();
          cpu0 = CpuSeconds();
          const TrackResult tr = TrackVideo(video, e, opt);
          best = std::min(best, Since(t0));
          std::vector<double> y;
          for (const auto& f : tr.frames) y.push_back(f.piston_y_px);
          err = Compare(y, yt);
        }
        row(pipelined ? "silotwin track (2 threads)" : "silotwin track (1 thread)", err, best,
            decode_fps);
      }
      for (int passes : {0, 2, 5}) {
        TrackOptions opt;
        opt.refine_passes = passes;
        const auto t0 = Clock::now();
        cpu0 = CpuSeconds();
        const TrackResult tr = TrackVideo(video, e, opt);
        const double secs = Since(t0);
        std::vector<double> y;
        for (const auto& f : tr.frames) y.push_back(f.piston_y_px);
        if (passes != 5)
          row(passes == 0 ? "silotwin track, no refinement" : "silotwin track, 2 refinements",
              Compare(y, yt), secs, decode_fps);
        // The derivative study on this video: the tracker's method (refinements) x the flow
        // estimator (adaptive window, or a fixed half window m).
        for (int m : {0, 2, 4, 8, 12}) {
          FlowOptions flow;
          if (m > 0) flow.min_half_window = flow.max_half_window = m;
          const FlowErrors fe = FlowError(tr, e, truth, flow);
          study.push_back(fmt::format("{}x{},{},{},{},{:.5f},{:.5f},{:.4f},{:.5f}", sz.size.width,
                                      sz.size.height, n.sigma, passes, m, fe.q_rel_rms, fe.h_rms_mm,
                                      Compare(y, yt).rms, frames / secs));
        }
      }
      {
        const auto t0 = Clock::now();
        cpu0 = CpuSeconds();
        const auto y = EdgeTracker(video, e, yt.front());
        const double secs = Since(t0);
        row("edge baseline (gradient peak)", Compare(y, yt), secs, decode_fps);
      }
      {
        const auto t0 = Clock::now();
        cpu0 = CpuSeconds();
        const auto y = KcfTracker(video, e, yt.front());
        const double secs = Since(t0);
        row("OpenCV TrackerKCF", Compare(y, yt), secs, decode_fps);
      }
    }
  }
  // The derivative study: Q and h errors per tracker refinement and flow window.
  fmt::print(
      "\n| size | noise | refinements | half window | Q RMS % | h RMS mm | px RMS | fps |\n");
  fmt::print("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
  std::ofstream csv(dir / "vision_study.csv");
  csv << "size,noise,refine_passes,half_window,Q_rel_rms,h_rms_mm,px_rms,fps\n";
  for (const std::string& line : study) {
    csv << line << "\n";
    std::vector<std::string> c;
    std::stringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');) c.push_back(cell);
    fmt::print("| {} | {} | {} | {} | {:.3f} | {} | {} | {:.0f} |\n", c[0], c[1], c[2],
               c[3] == "0" ? "adaptive" : c[3], 100 * std::stod(c[4]), c[5], c[6], std::stod(c[7]));
  }
  fmt::print("\nstudy rows: {}\n", (dir / "vision_study.csv").string());
  return 0;
}
