// Inputs the tracker must survive: empty, corrupt, truncated, one-frame and wrong-geometry videos,
// and image sequences (16-bit PNG).
#include <fstream>
#include <random>
#include <sstream>

#include <gtest/gtest.h>

#include "silotwin/core/error.hpp"
#include "silotwin/vision/video_source.hpp"
#include "vision_fixture.hpp"

namespace silotwin::vision {
namespace {

class TrackInputs : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = testing::ScratchDir("inputs"); }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_;
};

TEST_F(TrackInputs, EmptyFileIsAnInputErrorNamingIt) {
  const auto path = dir_ / "empty.mkv";
  std::ofstream(path).close();
  try {
    TrackVideo(path, testing::TestExperiment());
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("empty.mkv"), std::string::npos) << e.what();
  }
}

TEST_F(TrackInputs, GarbageFileIsAnInputError) {
  const auto path = dir_ / "garbage.mp4";
  std::ofstream(path) << std::string(5000, 'x');
  EXPECT_THROW(TrackVideo(path, testing::TestExperiment()), InputError);
}

TEST_F(TrackInputs, TruncatedVideoIsTrackedUpToTheDamage) {
  const Experiment e = testing::TestExperiment();
  RenderSettings s = testing::SmallCamera();
  const auto path = dir_ / "full.avi";
  const silotwin::Run truth = RenderVideo(e, Trajectory::ForcedDischarge(e, 0.0), s, path);
  const auto size = std::filesystem::file_size(path);
  std::filesystem::resize_file(path, size * 6 / 10);  // cut the file at 60 %
  const TrackResult tr = TrackVideo(path, e);
  ASSERT_FALSE(tr.damage.empty()) << "the cut was not reported";
  EXPECT_NE(tr.damage.find("frame"), std::string::npos) << tr.damage;
  EXPECT_LT(tr.frames.size(), truth.rows());
  EXPECT_GT(tr.frames.size(), truth.rows() / 3);
  // what was tracked is right
  const auto& yt = truth.at("piston_y_px").values;
  for (const auto& f : tr.frames)
    EXPECT_NEAR(f.piston_y_px, yt[static_cast<std::size_t>(f.frame)], 0.5) << "frame " << f.frame;
}

TEST_F(TrackInputs, OneFrameVideoTracksThePistonButRefusesAFlowRate) {
  const Experiment e = testing::TestExperiment();
  RenderSettings s = testing::SmallCamera();
  s.duration_s = 0.04;  // one frame at 25 fps
  const auto path = dir_ / "one.mkv";
  const silotwin::Run truth = RenderVideo(e, Trajectory::ForcedDischarge(e, 0.0), s, path);
  ASSERT_EQ(truth.rows(), 1u);
  const TrackResult tr = TrackVideo(path, e);
  ASSERT_EQ(tr.frames.size(), 1u);
  EXPECT_NEAR(tr.frames[0].piston_y_px, truth.at("piston_y_px").values[0], 0.2);
  EXPECT_THROW(MakeMeasurementRun(tr, e, "one"), InputError);
}

// The experiment file is the user's word: a scale the image contradicts is used, with a warning
// that gives both numbers (issue 16), and the piston is still found (by its shape).
TEST_F(TrackInputs, WrongScaleInTheExperimentFileWarnsWithBothNumbersAndIsUsed) {
  const Experiment e = testing::TestExperiment();
  RenderSettings s = testing::SmallCamera();
  s.duration_s = 0.2;
  const auto path = dir_ / "scale.mkv";
  const silotwin::Run truth = RenderVideo(e, Trajectory::ForcedDischarge(e, 0.0), s, path);
  // The file claims 0.30 mm/px: the piston would be 123 px tall, the video shows 82 px.
  const Experiment wrong = ParseExperiment(
      testing::ExperimentText(false, 0.0, "mm_per_px = 0.30\nbase_y_px = 490.0\n"), "wrong.toml");
  const TrackResult tr = TrackVideo(path, wrong);
  ASSERT_EQ(tr.warnings.size(), 1u);
  const std::string& m = tr.warnings.front();
  EXPECT_NE(m.find("mm_per_px = 0.3"), std::string::npos) << m;
  EXPECT_NE(m.find("height_mm"), std::string::npos) << m;
  EXPECT_NE(m.find("mm_per_px = 0.4"), std::string::npos) << m;  // the image's own estimate
  EXPECT_EQ(tr.calibration.mm_per_px, 0.30);
  EXPECT_EQ(tr.calibration.scale_source, "experiment");
  const auto& yt = truth.at("piston_y_px").values;
  for (const auto& f : tr.frames)
    EXPECT_NEAR(f.piston_y_px, yt[static_cast<std::size_t>(f.frame)], 0.2) << "frame " << f.frame;
}

TEST_F(TrackInputs, SixteenBitImageSequenceMatchesTheTruth) {
  const Experiment e = testing::TestExperiment();
  RenderSettings s = testing::SmallCamera();
  s.codec = Codec::kPng16;
  s.noise_sigma = 1;
  const auto folder = dir_ / "sequence";
  const silotwin::Run truth = RenderVideo(e, Trajectory::ForcedDischarge(e, 0.0), s, folder);
  auto source = VideoSource::Open(folder, 25.0);
  EXPECT_EQ(source->max_value(), 65535);
  EXPECT_EQ(source->announced_frames(), static_cast<int>(truth.rows()));
  const silotwin::Run run = MakeMeasurementRun(TrackVideo(folder, e), e, "sequence");
  const auto a = testing::Compare(run, truth);
  SCOPED_TRACE(testing::Describe(a));
  EXPECT_LE(a.rms_px, 0.075);
  EXPECT_LE(a.q_rel_rms, 0.01);
}

TEST_F(TrackInputs, FolderWithoutImagesIsAnInputError) {
  std::filesystem::create_directories(dir_ / "nothing");
  EXPECT_THROW(VideoSource::Open(dir_ / "nothing", 25.0), InputError);
}

// The bundled unforced sample (data_samples/unforced: a 20 mm tube at 0.2 mm/px, H.264, noise,
// flicker, roll 0.6 deg, streaks) tracked without its [camera] mm_per_px and base_y_px: the
// tracker must find the base plate and the scale itself, and agree with the keys the file gives.
TEST(TrackSample, InfersTheUnforcedSamplesCameraFromTheImage) {
  const std::filesystem::path dir =
      std::filesystem::path(SILOTWIN_SOURCE_DIR) / "data_samples" / "unforced";
  std::ifstream in(dir / "experiment.toml");
  std::string text, line;
  while (std::getline(in, line))
    if (line.rfind("mm_per_px", 0) != 0 && line.rfind("base_y_px", 0) != 0) text += line + "\n";
  const Experiment blind = ParseExperiment(text, "unforced_without_camera.toml");
  ASSERT_FALSE(blind.camera.mm_per_px.has_value());
  const TrackResult tr = TrackVideo(dir / "video_1.mp4", blind);
  const auto& cal = tr.calibration;
  SCOPED_TRACE(cal.Summary());
  EXPECT_EQ(cal.base_source, "inferred");
  // the file's keys: 0.2 mm/px, base at row 440 (the renderer's exact camera)
  EXPECT_NEAR(cal.mm_per_px, 0.2, 0.002);
  EXPECT_NEAR(cal.base_y_px, 440.0, 0.5);
  RecordProperty("mm_per_px", std::to_string(cal.mm_per_px));
  RecordProperty("base_y_px", std::to_string(cal.base_y_px));
}

// The forced sample (data_samples/forced: ~10 px per frame, a start within one frame, a dead
// stop, 18 moving frames; noise, flicker, an unstated 0.6 deg roll, streaks, H.264) against its
// exact truth: 0.061 and 0.13 px RMS, 0.12 and 0.23 px max (2.28 and 0.98 px RMS, 6.3 px max
// before the wide search and the truncated cost). 0.2 / 0.4 px: no frame a row off.
TEST(TrackSample, FollowsTheForcedSamplesFastDischarge) {
  const std::filesystem::path dir =
      std::filesystem::path(SILOTWIN_SOURCE_DIR) / "data_samples" / "forced";
  const Experiment e = LoadExperiment(dir / "experiment.toml");
  for (int n : {1, 2}) {
    const TrackResult tr = TrackVideo(dir / fmt::format("video_{}.mp4", n), e);
    std::ifstream truth(dir / fmt::format("truth_{}.csv", n));
    std::string line;
    std::getline(truth, line);
    ASSERT_EQ(line.rfind("frame,t_s,h_mm,piston_y_px,", 0), 0u) << line;
    double s2 = 0, worst = 0;
    std::size_t i = 0;
    for (; std::getline(truth, line) && i < tr.frames.size(); ++i) {
      std::stringstream cells(line);
      std::string cell;
      for (int c = 0; c < 4; ++c) std::getline(cells, cell, ',');
      const double err = tr.frames[i].piston_y_px - std::stod(cell);
      s2 += err * err;
      worst = std::max(worst, std::abs(err));
    }
    ASSERT_EQ(i, 37u);
    const double rms = std::sqrt(s2 / static_cast<double>(i));
    EXPECT_LE(rms, 0.2) << "video " << n;
    EXPECT_LE(worst, 0.4) << "video " << n;
    RecordProperty(fmt::format("video_{}_rms_px", n), std::to_string(rms));
  }
}

}  // namespace
// The rows' scatter about a smooth motion (issue 16: never silently wrong): a forced discharge's
// rows (speed rising by half over the run, at rest before and after) with Gaussian noise of
// sigma; the third differences over the moving frames give sigma back, and a track scattering
// beyond the tracker's 0.1 px is refused with the reason (even where the registration's own error
// says as much: rows that noisy are not the 0.1 px the tracker is good for), one within it is not.
TEST(TrackTrust, RowsScatteringAboutTheSmoothMotionBeyondATenthOfAPixelAreNotTrusted) {
  const Experiment e = testing::TestExperiment();
  for (const double sigma : {0.03, 0.25}) {
    std::mt19937 rng(5);
    std::normal_distribution<double> noise(0.0, sigma);
    TrackResult tr;
    tr.calibration.mm_per_px = 0.45;
    tr.calibration.base_y_px = 490;
    tr.calibration.base_source = "experiment";
    double y = 150, v = 0;
    for (int i = 0; i < 140; ++i) {
      if (i >= 20 && i < 120) v = 3.0 * (1 + 0.5 * (i - 20) / 100.0);  // rows per frame
      if (i >= 120) v = 0;
      y += v;
      TrackedFrame f;
      f.frame = i;
      f.t_s = i / 25.0;
      f.piston_y_px = y + noise(rng);
      f.piston_y_err_px = sigma;  // honest: a rise within the noise is no rise
      f.inlier_fraction = f.confidence = 1;
      tr.frames.push_back(f);
    }
    const silotwin::Run run = MakeMeasurementRun(tr, e, "smooth");
    const double scatter = run.numbers.at("moving_row_scatter_px");
    EXPECT_NEAR(scatter, sigma, 0.25 * sigma) << "sigma " << sigma;
    const std::string problem = TrustProblem(run);
    if (sigma < 0.1)
      EXPECT_EQ(problem, "");
    else
      EXPECT_NE(problem.find("scatter"), std::string::npos) << problem;
    // A piston that moves in jerks scatters by itself: with the bar raised above the scatter
    // (silotwin track --max-row-scatter-px) the same rows are trusted, and the reason names it.
    EXPECT_EQ(TrustProblem(run, 1.5 * sigma), "");
    if (sigma >= 0.1) {
      EXPECT_NE(problem.find("--max-row-scatter-px"), std::string::npos);
    }
  }
}

}  // namespace silotwin::vision
