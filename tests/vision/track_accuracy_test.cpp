// Accuracy of the tracker on rendered videos, one test per effect: piston_y_px RMS and max against
// the exact truth (naming the worst frame), Q within 1 % RMS over the steady frames (flags 0).
//
// See kCases for the bounds and what is measured.
#include <cstdlib>
#include <functional>
#include <iostream>

#include <gtest/gtest.h>

#include "vision_fixture.hpp"

namespace silotwin::vision {
namespace {

using testing::Accuracy;
using testing::Compare;
using testing::Describe;

struct Case {
  const char* name;
  std::function<void(RenderSettings&)> effect;
  const char* extension;
  double rms_bound_px, max_bound_px;
  double q_bound = 0.01;  // relative RMS of Q over the steady frames; issue 7's bar is 1 %
};

Accuracy RunCase(const Case& c) {
  RenderSettings s = testing::SmallCamera();
  c.effect(s);
  std::string camera_extra;
  if (s.roll_deg) camera_extra += fmt::format("roll_deg = {}\n", *s.roll_deg);
  if (s.k1) camera_extra += fmt::format("k1 = {}\n", *s.k1);
  const Experiment e = testing::TestExperiment(true, 0.0, camera_extra);
  const auto dir = testing::ScratchDir(c.name);
  const auto video = dir / (std::string(c.name) + c.extension);
  const Run truth = RenderVideo(e, Trajectory::ForcedDischarge(e, 0.0), s, video);
  const Run run = MakeMeasurementRun(TrackVideo(video, e), e, c.name);
  if (std::getenv("SILOTWIN_VISION_DUMP")) {
    WriteCsv(std::string(c.name) + "_measured.csv", run);
    WriteCsv(std::string(c.name) + "_truth.csv", truth);
  }
  std::filesystem::remove_all(dir);
  return Compare(run, truth);
}

class TrackEffect : public ::testing::TestWithParam<Case> {};

TEST_P(TrackEffect, PistonRowAndFlowRateMatchTheTruth) {
  const Case& c = GetParam();
  const Accuracy a = RunCase(c);
  std::cout << c.name << ": " << Describe(a) << "\n";
  SCOPED_TRACE(Describe(a));
  EXPECT_LE(a.rms_px, c.rms_bound_px) << c.name << ": worst frame " << a.worst_frame;
  EXPECT_LE(a.max_px, c.max_bound_px) << c.name << ": frame " << a.worst_frame;
  EXPECT_GT(a.steady_frames, 60);
  // Q within 1 % RMS of the exact -(rho_b/m) A_s dh/dt over the steady flow: the bar of issue 7.
  EXPECT_LE(a.q_rel_rms, c.q_bound) << c.name;
}

// Bounds: issue 7's bars (0.02 px clean, 0.06 px strong noise + H.264, 0.1 px every other
// effect; Q within 1 %), tightened to about twice what the tracker measures now where it is well
// inside them (measured RMS in the comments), so that a regression shows.
const Case kCases[] = {
    {"clean", [](RenderSettings&) {}, ".mkv", 0.02, 0.06},  // 0.013 px, max 0.035, Q 0.25 %
    {"noise_h264", [](RenderSettings& s) { s.noise_sigma = 8, s.codec = Codec::kH264; }, ".mp4",
     0.045, 0.12},  // 0.025 px, max 0.078, Q 0.41 %
    {"mjpeg", [](RenderSettings& s) { s.noise_sigma = 2, s.codec = Codec::kMjpeg; }, ".avi", 0.03,
     0.07},                                                                             // 0.015 px
    {"flicker", [](RenderSettings& s) { s.flicker = 0.1; }, ".mkv", 0.03, 0.06},        // 0.014 px
    {"defocus", [](RenderSettings& s) { s.blur_sigma_px = 1.5; }, ".mkv", 0.07, 0.14},  // 0.033
    {"roll", [](RenderSettings& s) { s.roll_deg = 1.5; }, ".mkv", 0.03, 0.07},          // 0.014 px
    // Barrel distortion: rows sampled off the pixel grid (bilinear across a sharp face) give a
    // phase error that the rigid reference cannot absorb: 0.060 px RMS, max 0.14 px; Q 0.59 %.
    {"distortion", [](RenderSettings& s) { s.k1 = -0.03; }, ".mkv", 0.1, 0.2},
    {"streaks", [](RenderSettings& s) { s.streaks = 2; }, ".mkv", 0.03, 0.06},  // 0.013 px
    // Grains stuck on the glass: 0.037 px RMS, max 0.11 px (they make a small exposure fit a
    // little better, which the tracker then models)
    {"clinging_grains", [](RenderSettings& s) { s.clinging_grains = 12; }, ".mkv", 0.06, 0.16},
    // A clamp bar (12 mm) crossing the piston's path: its rows are found and left out of every
    // frame, 0.013 px RMS, max 0.034 px, Q 0.15 % (0.051 px, max 0.27 px where the bottom face
    // passed behind it, while the rows were only down-weighted).
    {"clamp", [](RenderSettings& s) { s.clamp = true; }, ".mkv", 0.03, 0.07},
    // Shake (0.7 px both axes): the base is registered every frame, so h and Q follow the
    // piston relative to the rig: 0.040 px RMS, max 0.068 (0.017 before the axis came from the
    // piston's faces, which shake with the rig), Q 0.27 % RMS.
    {"shake", [](RenderSettings& s) { s.shake_px = 0.7; }, ".mkv", 0.05, 0.1},
    // Motion blur, exposure 0.8 of the frame period (2-3 px of travel per exposure): the
    // exposure is fitted (0.75) and the reference deblurred: 0.028 px RMS, max 0.051, Q 0.13 %.
    {"motion_blur", [](RenderSettings& s) { s.exposure = 0.8; }, ".mkv", 0.05, 0.1},
};

INSTANTIATE_TEST_SUITE_P(Effects, TrackEffect, ::testing::ValuesIn(kCases),
                         [](const auto& param_info) { return std::string(param_info.param.name); });

// A fast forced discharge like data_samples/forced (the piston 82 rows tall, an overweight on
// it): at rest for 10 frames, then moving 8 rows per frame at once (the plug opens within a
// frame), accelerating to 12 rows per frame, and stopping dead after 27 frames. The constant-
// velocity prediction misses the start by 8 rows and the stop by 12, and there are only 27
// moving frames to super-resolve the reference from.
Trajectory FastForcedDischarge(const Experiment& e, double mm_per_px, double fps) {
  const double v0 = 8 * mm_per_px * fps, v1 = 12 * mm_per_px * fps;  // mm/s
  const double h0 = e.silo.fill_height_mm.value(), h_end = 30.0;
  // h = h0 - v0 t - a t^2 / 2 with v reaching v1 where h reaches h_end
  const double duration = 2 * (h0 - h_end) / (v0 + v1), a = (v1 - v0) / duration;
  std::vector<double> t, h;
  for (int k = 0; k <= 100; ++k) {
    const double tk = duration * k / 100;
    t.push_back(tk);
    h.push_back(h0 - v0 * tk - 0.5 * a * tk * tk);
  }
  t.push_back(duration + 1e-3);  // stops within a millisecond
  h.push_back(h_end);
  return Trajectory::FromSamples(t, h);
}

struct ForcedCase {
  const char* name;
  std::function<void(RenderSettings&)> effect;
  double rms_bound_px;
};

class FastForced : public ::testing::TestWithParam<ForcedCase> {};

TEST_P(FastForced, SuddenStartAndStopAreTrackedAndQFollowsTheAcceleration) {
  const ForcedCase& c = GetParam();
  const Experiment e = testing::TestExperiment(true, 130.0);  // the 130 g overweight
  RenderSettings s = testing::SmallCamera();
  s.codec = Codec::kH264;
  c.effect(s);
  const auto dir = testing::ScratchDir(c.name);
  const auto video = dir / (std::string(c.name) + ".mp4");
  const silotwin::Run truth = RenderVideo(e, FastForcedDischarge(e, 0.45, 25.0), s, video);
  const TrackResult tr = TrackVideo(video, e);
  const silotwin::Run run = MakeMeasurementRun(tr, e, c.name);
  if (std::getenv("SILOTWIN_VISION_DUMP")) {
    WriteCsv(std::string(c.name) + "_measured.csv", run);
    WriteCsv(std::string(c.name) + "_truth.csv", truth);
  }
  std::filesystem::remove_all(dir);
  const Accuracy a = Compare(run, truth);
  std::cout << c.name << ": " << Describe(a) << "\n";
  SCOPED_TRACE(Describe(a));
  // issue 7's bars: 0.06 px with noise + H.264 only, 0.1 px under the other effects
  EXPECT_LE(a.rms_px, c.rms_bound_px) << "worst frame " << a.worst_frame;
  // no frame lost: a whole row off at the start or the stop would be 1 px
  EXPECT_LE(a.max_px, 0.25) << "frame " << a.worst_frame;
  // Q within 1 % RMS where the flow is steady (the derivative's window clear of both
  // transients); the window may leave only a few such frames in 27
  EXPECT_GE(a.steady_frames, 5);
  EXPECT_LE(a.q_rel_rms, 0.01);
}

const ForcedCase kForcedCases[] = {
    // measured: 0.032 px RMS, max 0.11 px; Q 0.18 % RMS over 16 steady frames
    {"forced_noise_h264", [](RenderSettings& s) { s.noise_sigma = 8; }, 0.06},
    // the sample's effects (data_samples/make_samples.sh), the roll not in the experiment file:
    // 0.047 px RMS, max 0.096 px; Q 0.33 %
    {"forced_sample_effects",
     [](RenderSettings& s) {
       s.noise_sigma = 4, s.flicker = 0.03, s.roll_deg = 0.6, s.streaks = 2, s.seed = 2;
     },
     0.1},
};

INSTANTIATE_TEST_SUITE_P(Effects, FastForced, ::testing::ValuesIn(kForcedCases),
                         [](const auto& param_info) { return std::string(param_info.param.name); });

// Without [camera] mm_per_px and base_y_px: the scale from the tube and the piston, h = 0 at the
// base plate's edge. The bar of issue 7 is h within 0.1 mm.
TEST(TrackCalibration, InfersScaleAndBaseFromTheImage) {
  const Experiment given = testing::TestExperiment(true);
  const Experiment blind = testing::TestExperiment(false);
  const auto dir = testing::ScratchDir("autocal");
  const auto video = dir / "autocal.mkv";
  const silotwin::Run truth =
      RenderVideo(given, Trajectory::ForcedDischarge(given, 0.0), testing::SmallCamera(), video);
  const TrackResult tr = TrackVideo(video, blind);
  std::filesystem::remove_all(dir);
  const auto& cal = tr.calibration;
  SCOPED_TRACE(cal.Summary());
  EXPECT_EQ(cal.scale_source, "inferred");
  // true scale 0.45 mm/px: within 3 stated standard uncertainties, and within 0.1 %
  EXPECT_NEAR(cal.mm_per_px, 0.45, 3 * cal.mm_per_px_sigma + 1e-5);
  EXPECT_NEAR(cal.mm_per_px, 0.45, 0.00045);
  EXPECT_NEAR(cal.base_y_px, 490.0, 0.1);
  const silotwin::Run run = MakeMeasurementRun(tr, blind, "autocal");
  const Accuracy a = Compare(run, truth);
  SCOPED_TRACE(Describe(a));
  // issue 7's bar
  EXPECT_LE(a.h_max_mm, 0.1);
  RecordProperty("h_max_mm", std::to_string(a.h_max_mm));
  RecordProperty("mm_per_px", std::to_string(cal.mm_per_px));
  RecordProperty("base_y_px", std::to_string(cal.base_y_px));
}

}  // namespace
}  // namespace silotwin::vision
