// Shared helpers for the vision tests: a small experiment, rendering into a scratch folder, and
// frame-by-frame comparison of a tracked run with the renderer's ground truth.
#pragma once

#include <cmath>
#include <filesystem>
#include <string>

#include <fmt/format.h>
#include <gtest/gtest.h>

#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/vision/render.hpp"
#include "silotwin/vision/track.hpp"
#include "support/reference_apparatus.hpp"

namespace silotwin::vision::testing {

// The reference apparatus with a 150 mm fill, filmed at 0.45 mm/px in 640x512 (the tube is 89 px
// wide, the piston 82 px tall).
inline std::string ExperimentText(bool with_scale, double overweight_g = 0.0,
                                  const std::string& extra_camera = "") {
  return silotwin::testing::ReferenceApparatusToml(
      "test", overweight_g,
      (with_scale ? "mm_per_px = 0.45\nbase_y_px = 490.0\n" : "") + extra_camera + "\n");
}

inline Experiment TestExperiment(bool with_scale = true, double overweight_g = 0.0,
                                 const std::string& extra_camera = "") {
  return ParseExperiment(ExperimentText(with_scale, overweight_g, extra_camera), "test.toml");
}

inline std::filesystem::path ScratchDir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   fmt::format("silotwin_vision_{}_{}", name, ::getpid());
  std::filesystem::create_directories(dir);
  return dir;
}

inline RenderSettings SmallCamera() {
  RenderSettings s;
  s.size = {640, 512};
  s.mm_per_px = 0.45;
  s.base_y_px = 490.0;
  return s;
}

struct Accuracy {
  double rms_px = 0, max_px = 0;
  int worst_frame = -1;
  double q_rel_rms = 0;  // over steady frames (flags 0)
  int steady_frames = 0;
  double h_max_mm = 0;
};

// Compares piston_y_px, h_mm and Q_per_s with the truth, frame by frame.
inline Accuracy Compare(const Run& measured, const Run& truth) {
  Accuracy a;
  const auto& y = measured.at("piston_y_px").values;
  const auto& yt = truth.at("piston_y_px").values;
  const auto& h = measured.at("h_mm").values;
  const auto& ht = truth.at("h_mm").values;
  const auto& q = measured.at("Q_per_s").values;
  const auto& qt = truth.at("Q_per_s").values;
  const auto& flags = measured.at("flags").values;
  EXPECT_EQ(y.size(), yt.size());
  double s2 = 0, q2 = 0;
  for (std::size_t i = 0; i < std::min(y.size(), yt.size()); ++i) {
    const double err = y[i] - yt[i];
    if (!std::isfinite(err)) {
      ADD_FAILURE() << "frame " << i << ": piston not tracked";
      continue;
    }
    s2 += err * err;
    if (std::abs(err) > a.max_px) a.max_px = std::abs(err), a.worst_frame = static_cast<int>(i);
    a.h_max_mm = std::max(a.h_max_mm, std::abs(h[i] - ht[i]));
    if (flags[i] == 0) {
      q2 += std::pow((q[i] - qt[i]) / qt[i], 2);
      ++a.steady_frames;
    }
  }
  a.rms_px = std::sqrt(s2 / static_cast<double>(y.size()));
  a.q_rel_rms = a.steady_frames ? std::sqrt(q2 / a.steady_frames) : NAN;
  return a;
}

inline std::string Describe(const Accuracy& a) {
  return fmt::format(
      "piston_y_px RMS {:.4f} px, max {:.4f} px at frame {}; h max err {:.4f} mm; "
      "Q RMS {:.3f} % over {} steady frames",
      a.rms_px, a.max_px, a.worst_frame, a.h_max_mm, 100 * a.q_rel_rms, a.steady_frames);
}

}  // namespace silotwin::vision::testing
