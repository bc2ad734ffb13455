// `silotwin render` then `silotwin track` end to end through the executable: repeats and their
// average, the pictures to check a track by (--inspect, --overlay) and the exit status of a track
// that cannot be trusted.
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "silotwin/core/timeseries.hpp"
#include "support/cli_runner.hpp"
#include "vision_fixture.hpp"

namespace silotwin::vision {
namespace {

using silotwin::testing::ReadFile;
using silotwin::testing::Shell;

TEST(VisionCli, RenderThenTrackTwoRepeatsWritesRunsAndTheirAverage) {
  const auto dir = testing::ScratchDir("cli");
  const auto exp = dir / "experiment.toml";
  std::ofstream(exp) << testing::ExperimentText(true);
  const std::string bin = SILOTWIN_BINARY;
  for (int seed : {1, 2})
    ASSERT_EQ(Shell(fmt::format("{} -q render -e {} --forced-rise 0.5 --seed {} -o {}/rep{}.mkv "
                                "--truth {}/rep{}_truth.csv",
                                bin, exp.string(), seed, dir.string(), seed, dir.string(), seed)),
              0);
  ASSERT_EQ(
      Shell(fmt::format("{} -q track {}/rep1.mkv {}/rep2.mkv -e {} -o {}/out.h5 --csv "
                        "{}/rep1.csv",
                        bin, dir.string(), dir.string(), exp.string(), dir.string(), dir.string())),
      0);
  const auto runs = ReadRuns(dir / "out.h5");
  ASSERT_EQ(runs.size(), 3u);
  EXPECT_EQ(runs[0].kind, "measurement");
  EXPECT_EQ(runs[2].kind, "average");
  EXPECT_EQ(runs[0].files.count("experiment.toml"), 1u);
  for (const char* c : {"frame", "t_s", "piston_y_px", "h_mm", "Q_per_s", "Q_err_per_s", "flags"})
    EXPECT_NE(runs[0].find(c), nullptr) << c;
  // Same trajectory, different textures: the average's spread is small against Q itself.
  const auto& q = runs[2].at("Q_per_s").values;
  const auto& sd = runs[2].at("Q_std_per_s").values;
  ASSERT_GT(q.size(), 20u);
  for (std::size_t i = 0; i < q.size(); ++i) EXPECT_LT(sd[i], 0.02 * q[i]) << "h grid point " << i;
  EXPECT_TRUE(std::filesystem::exists(dir / "rep1.csv"));
  // Bad usage: exit status 2 with a message, nothing written.
  EXPECT_EQ(Shell(fmt::format("{} -q track {}/missing.mkv -e {} -o {}/bad.h5 2>/dev/null", bin,
                              dir.string(), exp.string(), dir.string())),
            2);
  EXPECT_FALSE(std::filesystem::exists(dir / "bad.h5"));
  std::filesystem::remove_all(dir);
}

// Rows [row - 1, row + 1] of columns axis -+ 8 hold a pixel of the overlay's face colour (green,
// BGR 0,200,0 before the codec), which the gray video itself never has.
bool FaceDrawnAt(const cv::Mat& bgr, double axis_x, double row) {
  const int r = static_cast<int>(std::lround(row)), x = static_cast<int>(std::lround(axis_x));
  for (int y = r - 1; y <= r + 1; ++y)
    for (int c = x - 8; c <= x + 8; ++c) {
      const cv::Vec3b p = bgr.at<cv::Vec3b>(y, c);
      if (p[1] > p[2] + 60 && p[1] > p[0] + 60) return true;
    }
  return false;
}

// --inspect draws frame 0's faces where the piston is; --overlay writes the whole video with each
// frame's faces at that frame's tracked row.
TEST(VisionCli, InspectAndOverlayDrawTheFacesWhereThePistonIs) {
  const auto dir = testing::ScratchDir("cli_pictures");
  const auto exp = dir / "experiment.toml";
  std::ofstream(exp) << testing::ExperimentText(true);
  const std::string bin = SILOTWIN_BINARY, d = dir.string();
  ASSERT_EQ(Shell(fmt::format("{} -q render -e {} --forced-rise 0.5 --glass --noise 2 -o "
                              "{}/v.mkv --truth {}/truth.h5",
                              bin, exp.string(), d, d)),
            0);
  const silotwin::Run truth = ReadRuns(dir / "truth.h5").front();
  const auto& yt = truth.at("piston_y_px").values;

  ASSERT_EQ(Shell(fmt::format("{} -q track --inspect {}/v.mkv -e {} -o {}/frame0.png", bin, d,
                              exp.string(), d)),
            0);
  const cv::Mat frame0 = cv::imread((dir / "frame0.png").string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(frame0.empty()) << "--inspect wrote no readable PNG";
  EXPECT_EQ(frame0.size(), cv::Size(640, 512));
  const double axis = 0.5 * 639;  // the renderer's tube axis: the frame's centre
  EXPECT_TRUE(FaceDrawnAt(frame0, axis, yt[0])) << "bottom face, truth row " << yt[0];
  EXPECT_FALSE(FaceDrawnAt(frame0, axis, yt[0] - 12)) << "inside the piston, nothing drawn";

  ASSERT_EQ(Shell(fmt::format("{} -q track {}/v.mkv -e {} -o {}/run.h5 --overlay {}/overlay.mp4",
                              bin, d, exp.string(), d, d)),
            0);
  const silotwin::Run run = ReadRuns(dir / "run.h5").front();
  const auto& y = run.at("piston_y_px").values;
  cv::VideoCapture overlay((dir / "overlay.mp4").string(), cv::CAP_FFMPEG);
  ASSERT_TRUE(overlay.isOpened()) << "the overlay video does not open";
  std::size_t frames = 0;
  for (cv::Mat f; overlay.read(f); ++frames) {
    ASSERT_EQ(f.size(), cv::Size(640, 512));
    if (frames % 20 == 0 && frames < y.size()) {
      EXPECT_TRUE(FaceDrawnAt(f, axis, y[frames])) << "frame " << frames << " row " << y[frames];
    }
  }
  EXPECT_EQ(frames, yt.size()) << "every frame of the video is in the overlay";
  std::filesystem::remove_all(dir);
}

// A piston that rises (what no discharge does: the track follows something else) is no
// trustworthy track: exit 1, the reason on stderr, and the outputs written with the frames flagged.
TEST(VisionCli, UntrustworthyTrackExitsOneWithTheReasonAndKeepsTheOutputs) {
  const auto dir = testing::ScratchDir("cli_untrusted");
  const auto exp = dir / "experiment.toml";
  std::ofstream(exp) << testing::ExperimentText(true);
  {
    std::ofstream traj(dir / "rising.csv");
    traj << "t_s,h_mm\n";
    for (int k = 0; k <= 60; ++k) traj << 0.05 * k << "," << 100.0 + 0.3 * k << "\n";  // 6 mm/s up
  }
  const std::string bin = SILOTWIN_BINARY, d = dir.string();
  ASSERT_EQ(
      Shell(fmt::format("{} -q render -e {} -t {}/rising.csv -o {}/v.mkv --truth {}/truth.csv", bin,
                        exp.string(), d, d, d)),
      0);
  EXPECT_EQ(Shell(fmt::format("{} -q track {}/v.mkv -e {} -o {}/run.h5 --csv {}/run.csv 2> "
                              "{}/stderr.txt",
                              bin, d, exp.string(), d, d, d)),
            1);
  const std::string err = ReadFile(dir / "stderr.txt");
  EXPECT_NE(err.find("no trustworthy track"), std::string::npos) << err;
  EXPECT_NE(err.find("rising"), std::string::npos) << err;
  ASSERT_TRUE(std::filesystem::exists(dir / "run.csv"));
  const silotwin::Run run = ReadRuns(dir / "run.h5").front();
  int rising = 0;
  for (double f : run.at("flags").values) rising += (static_cast<int>(f) & kMovingUp) != 0;
  EXPECT_GT(rising, static_cast<int>(run.rows()) / 2) << "frames flagged as moving up";
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace silotwin::vision
