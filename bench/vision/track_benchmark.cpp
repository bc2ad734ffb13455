// Run time against error of the piston trackers on rendered videos, in one run:
//   decode   : decoding alone (VideoSource, gray), the physical limit;
//   track    : silotwin's tracker (decode in a second thread, registration, refinement);
//   track-1t : the same in one thread;
//   edge     : the simple baseline, bottom face = largest gradient of the axial profile with a
//              parabola through the peak (the "profile-and-gradient" tracker);
// across noise levels (0 lossless FFV1; 4 and 8 gray levels with H.264) at 640x512 and
// 1280x1024. Prints a Markdown table: RMS and max piston_y_px error, frames per second.
//
//   build-X/bench/vision_track_benchmark [scratch folder] [--quick]
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/vision/camera.hpp"
#include "silotwin/vision/profile.hpp"
#include "silotwin/vision/render.hpp"
#include "silotwin/vision/track.hpp"
#include "silotwin/vision/video_source.hpp"

using namespace silotwin;
using namespace silotwin::vision;

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

Experiment BenchExperiment(double mm_per_px, double base_y_px) {
  return ParseExperiment(fmt::format(R"(name = "bench"
[silo]
diameter_mm = 40.0
orifice_mm = 15.0
height_mm = 300.0
fill_height_mm = 150.0
[grains]
diameter_mm = 1.0
density_kg_m3 = 2500.0
bulk_density_kg_m3 = 1470.0
[piston]
height_mm = 37.0
diameter_mm = 39.5
mass_g = 130.0
overweight_g = 0.0
[camera]
fps = 25.0
mm_per_px = {}
base_y_px = {}
)",
                                     mm_per_px, base_y_px),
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

}  // namespace

int main(int argc, char** argv) {
  const std::filesystem::path dir = argc > 1 && argv[1][0] != '-'
                                        ? std::filesystem::path(argv[1])
                                        : std::filesystem::temp_directory_path() / "silotwin_bench";
  bool quick = false;
  for (int i = 1; i < argc; ++i) quick |= std::string(argv[i]) == "--quick";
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
  fmt::print("| size | noise (gray levels) | method | RMS px | max px | fps | vs decode |\n");
  fmt::print("| --- | --- | --- | --- | --- | --- | --- |\n");
  for (const Size& sz : sizes) {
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
      auto row = [&](const char* method, const Errors& err, double seconds, double decode_fps) {
        const double fps = frames / seconds;
        fmt::print("| {}x{} | {} | {} | {} | {} | {:.0f} | {} |\n", sz.size.width, sz.size.height,
                   n.label, method, err.rms < 0 ? "-" : fmt::format("{:.4f}", err.rms),
                   err.rms < 0 ? "-" : fmt::format("{:.4f}", err.max), fps,
                   decode_fps > 0 ? fmt::format("{:.0f} %", 100 * fps / decode_fps) : "-");
        std::fflush(stdout);
        return fps;
      };
      // decode only (best of 2: the machine is shared)
      double decode_s = 1e9;
      for (int rep = 0; rep < 2; ++rep) {
        const auto t0 = Clock::now();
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
          const TrackResult tr = TrackVideo(video, e, opt);
          best = std::min(best, Since(t0));
          std::vector<double> y;
          for (const auto& f : tr.frames) y.push_back(f.piston_y_px);
          err = Compare(y, yt);
        }
        row(pipelined ? "silotwin track (2 threads)" : "silotwin track (1 thread)", err, best,
            decode_fps);
      }
      {
        const auto t0 = Clock::now();
        const auto y = EdgeTracker(video, e, yt.front());
        const double secs = Since(t0);
        row("edge baseline (gradient peak)", Compare(y, yt), secs, decode_fps);
      }
    }
  }
  return 0;
}
