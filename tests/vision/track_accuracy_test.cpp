// Accuracy of the tracker on rendered videos, one test per effect: piston_y_px RMS and max against
// the exact truth, Q within 1 % RMS over the steady frames.
#include <cstdlib>

#include <gtest/gtest.h>

#include "vision_fixture.hpp"

namespace silotwin::vision {
namespace {

using testing::Accuracy;
using testing::Compare;
using testing::Describe;

struct Case {
  const char* name;
  RenderSettings settings;
  const char* extension;
  double rms_bound_px, max_bound_px;
  bool with_scale = true;
};

Accuracy RunCase(const Case& c, const Experiment& e, Run* measured_out = nullptr) {
  const auto dir = testing::ScratchDir(c.name);
  const auto video = dir / (std::string(c.name) + c.extension);
  const Trajectory traj = Trajectory::ForcedDischarge(e, 0.0);
  const Run truth = RenderVideo(e, traj, c.settings, video);
  const Experiment tracked_with = c.with_scale ? e : testing::TestExperiment(false);
  const TrackResult tr = TrackVideo(video, tracked_with);
  const Run run = MakeMeasurementRun(tr, tracked_with, c.name);
  if (measured_out) *measured_out = run;
  if (std::getenv("SILOTWIN_VISION_DUMP")) {
    WriteCsv(std::string(c.name) + "_measured.csv", run);
    WriteCsv(std::string(c.name) + "_truth.csv", truth);
  }
  std::filesystem::remove_all(dir);
  return Compare(run, truth);
}

TEST(TrackAccuracy, Clean) {
  const Experiment e = testing::TestExperiment();
  const Case c{"clean", testing::SmallCamera(), ".mkv", 0.02, 0.06};
  const auto a = RunCase(c, e);
  SCOPED_TRACE(Describe(a));
  fmt::print("clean: {}\n", Describe(a));
  EXPECT_LE(a.rms_px, c.rms_bound_px) << "worst frame " << a.worst_frame;
  EXPECT_LE(a.max_px, c.max_bound_px) << "at frame " << a.worst_frame;
  EXPECT_LE(a.q_rel_rms, 0.01);
}

}  // namespace
}  // namespace silotwin::vision
