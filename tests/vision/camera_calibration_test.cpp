// Camera calibration from checkerboards (camera_calibration.hpp) on boards rendered through the
// camera model with exact area-integrated pixels (RenderCheckerboard), so the truth is exact:
// recovery of roll, k1 and scale within their stated errors, the pulls over noise seeds, no false
// distortion, bad inputs, the CLI end to end, and the round trip through the tracker.
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "silotwin/core/error.hpp"
#include "silotwin/vision/camera_calibration.hpp"
#include "support/cli_runner.hpp"
#include "vision_fixture.hpp"

namespace silotwin::vision {
namespace {

constexpr double kScale = 0.45;        // mm/px, the vision fixture's camera
const BoardSpec kBoard{{9, 6}, 12.0};  // 26.7 px squares: 213 x 133 px between outer corners

// Five views of the board: the four quadrants and the centre of a 640x512 frame (corners out to
// about 0.85 of the half-diagonal), each with its own noise.
std::vector<CheckerboardSettings> FivePlacements(double roll_deg, double k1, double noise,
                                                 unsigned seed) {
  std::vector<CheckerboardSettings> out;
  for (cv::Point2d origin : {cv::Point2d{62, 60}, cv::Point2d{365, 64}, cv::Point2d{60, 318},
                             cv::Point2d{363, 316}, cv::Point2d{213.3, 190.7}}) {
    CheckerboardSettings s;
    s.size = {640, 512};
    s.board = kBoard;
    s.mm_per_px = kScale;
    s.origin_px = origin;
    s.roll_deg = roll_deg;
    s.k1 = k1;
    s.noise_sigma = noise;
    s.blur_sigma_px = 0.7;  // a slightly soft lens
    s.seed = seed * 10 + static_cast<unsigned>(out.size());
    out.push_back(s);
  }
  return out;
}

std::vector<BoardView> FindAll(const std::vector<CheckerboardSettings>& placements) {
  std::vector<BoardView> views;
  for (std::size_t i = 0; i < placements.size(); ++i)
    views.push_back(FindBoard(RenderCheckerboard(placements[i]).image, placements[i].board,
                              fmt::format("view{}", i)));
  return views;
}

TEST(Checkerboard, DetectedCornersMatchTheRenderedTruth) {
  // The renderer and the detector agree to a few hundredths of a pixel on a rolled, distorted
  // board: the corners the fit sees are where the camera model put them.
  CheckerboardSettings s = FivePlacements(1.5, -0.03, 0.0, 1).front();
  const RenderedBoard board = RenderCheckerboard(s);
  const BoardView view = FindBoard(board.image, s.board, "rendered");
  ASSERT_EQ(view.grid, s.board.inner_corners);
  double s2 = 0, worst = 0;
  for (std::size_t k = 0; k < board.corners.size(); ++k) {
    const double e = cv::norm(view.corners[k] - board.corners[k]);
    s2 += e * e, worst = std::max(worst, e);
  }
  const double rms = std::sqrt(s2 / static_cast<double>(board.corners.size()));
  RecordProperty("corner_rms_px", std::to_string(rms));
  EXPECT_LT(rms, 0.03);
  EXPECT_LT(worst, 0.08);
}

TEST(Checkerboard, ABoardTurnedHalfWayRoundGivesTheSameCanonicalCorners) {
  // The detector may number the corners from any end; the canonical order does not depend on it.
  CheckerboardSettings s = FivePlacements(1.5, -0.03, 0.0, 1)[4];
  const RenderedBoard board = RenderCheckerboard(s);
  cv::Mat flipped;
  cv::flip(board.image, flipped, -1);  // a 180 degree turn of the image
  const BoardView a = FindBoard(board.image, s.board, "a");
  const BoardView b = FindBoard(flipped, s.board, "b");
  const cv::Point2d far(s.size.width - 1, s.size.height - 1);
  for (std::size_t k = 0; k < a.corners.size(); ++k) {
    const cv::Point2d mirrored = far - b.corners[a.corners.size() - 1 - k];
    EXPECT_NEAR(cv::norm(a.corners[k] - mirrored), 0.0, 0.02) << "corner " << k;
  }
}

struct Truth {
  double roll_deg, k1, mm_per_px;
};

void ExpectRecovered(const CameraCalibration& cal, const Truth& t) {
  SCOPED_TRACE(cal.TomlFragment());
  // Within 4 stated standard errors (three parameters, a few seeds: a 4-sigma miss of a correct
  // error has odds of 6e-5 per value)...
  EXPECT_NEAR(cal.roll_deg, t.roll_deg, 4 * cal.roll_sigma_deg);
  EXPECT_NEAR(cal.k1, t.k1, 4 * cal.k1_sigma);
  EXPECT_NEAR(cal.mm_per_px, t.mm_per_px, 4 * cal.mm_per_px_sigma);
  // ... and to what matters: roll to 0.02 deg, k1 to 1e-3, scale to 0.1 %.
  EXPECT_NEAR(cal.roll_deg, t.roll_deg, 0.02);
  EXPECT_NEAR(cal.k1, t.k1, 1e-3);
  EXPECT_NEAR(cal.mm_per_px, t.mm_per_px, 1e-3 * t.mm_per_px);
}

TEST(CameraCalibration, RecoversRollDistortionAndScaleWithinTheirErrors) {
  const Truth truth{1.5, -0.03, kScale};
  std::vector<double> pulls;
  for (unsigned seed : {1u, 2u, 3u}) {
    const CameraCalibration cal =
        CalibrateCamera(FindAll(FivePlacements(truth.roll_deg, truth.k1, 2.0, seed)), kBoard);
    ExpectRecovered(cal, truth);
    EXPECT_EQ(cal.corners, 5 * 54);
    pulls.push_back((cal.roll_deg - truth.roll_deg) / cal.roll_sigma_deg);
    pulls.push_back((cal.k1 - truth.k1) / cal.k1_sigma);
    pulls.push_back((cal.mm_per_px - truth.mm_per_px) / cal.mm_per_px_sigma);
    std::printf("seed %u: roll %.5f +- %.5f, k1 %.6f +- %.6f, mm/px %.7f +- %.7f, rms %.4f px\n",
                seed, cal.roll_deg, cal.roll_sigma_deg, cal.k1, cal.k1_sigma, cal.mm_per_px,
                cal.mm_per_px_sigma, cal.rms_px);
  }
  // The pulls: if the stated errors are right they are unit normal, so their RMS over 9 values
  // lies in [0.4, 1.7] with 98 % probability (chi-square with 9 dof). The bounds are a little
  // wider because part of the corner error is a fixed pixel-phase bias shared by the seeds, not
  // fresh noise; stated errors several times too small (or too large) still fail.
  double s2 = 0;
  for (double p : pulls) s2 += p * p;
  const double rms_pull = std::sqrt(s2 / static_cast<double>(pulls.size()));
  RecordProperty("rms_pull", std::to_string(rms_pull));
  std::printf("rms pull %.3f\n", rms_pull);
  EXPECT_GT(rms_pull, 0.3);
  EXPECT_LT(rms_pull, 2.0);
}

TEST(CameraCalibration, NoRollAndNoDistortionAreConsistentWithZero) {
  const CameraCalibration cal = CalibrateCamera(FindAll(FivePlacements(0, 0, 2.0, 7)), kBoard);
  ExpectRecovered(cal, {0.0, 0.0, kScale});
}

TEST(CameraCalibration, RefusesAnImageWithoutABoardNamingIt) {
  const cv::Mat blank(512, 640, CV_8UC1, cv::Scalar(128));
  try {
    FindBoard(blank, kBoard, "empty.png");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("empty.png"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("9x6"), std::string::npos) << e.what();
  }
}

TEST(CameraCalibration, RefusesTheWrongBoardSize) {
  const auto placement = FivePlacements(0, 0, 0, 1).front();
  const cv::Mat image = RenderCheckerboard(placement).image;
  for (cv::Size wrong : {cv::Size{8, 6}, cv::Size{10, 7}})
    EXPECT_THROW(FindBoard(image, {wrong, 12.0}, "board.png"), InputError) << wrong;
}

TEST(CameraCalibration, RefusesOneTinyBoardSayingWhy) {
  // 5 mm squares at 0.45 mm/px: the board is 89 x 56 px, its corners within 13 % of the
  // half-diagonal, where barrel distortion is a scale change the fit cannot tell from mm_per_px.
  CheckerboardSettings s = FivePlacements(0, -0.03, 1.0, 1)[4];
  s.board.square_mm = 5.0;
  s.origin_px = {275, 200};
  const BoardView view = FindBoard(RenderCheckerboard(s).image, s.board, "tiny.png");
  try {
    CalibrateCamera({view}, s.board);
    FAIL() << "no error";
  } catch (const InputError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("tiny.png"), std::string::npos) << m;
    EXPECT_NE(m.find("too small to constrain k1"), std::string::npos) << m;
  }
}

TEST(CameraCalibration, RefusesViewsOfDifferentImageSizes) {
  auto placements = FivePlacements(0, 0, 0, 1);
  placements.resize(2);
  std::vector<BoardView> views = FindAll(placements);
  placements[1].size = {800, 600};
  views[1] = FindBoard(RenderCheckerboard(placements[1]).image, kBoard, "big.png");
  try {
    CalibrateCamera(views, kBoard);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("big.png"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("800x600"), std::string::npos) << e.what();
  }
}

TEST(CameraCalibration, ReportsAndLeavesOutACornerOffTheBoard) {
  const Truth truth{1.5, -0.03, kScale};
  std::vector<BoardView> views = FindAll(FivePlacements(truth.roll_deg, truth.k1, 2.0, 4));
  views[2].corners[17].x += 1.5;  // a speck of dirt pulled one corner by 1.5 px
  const CameraCalibration cal = CalibrateCamera(views, kBoard);
  ASSERT_EQ(cal.outliers.size(), 1u);
  EXPECT_EQ(cal.outliers[0].source, "view2");
  EXPECT_EQ(cal.outliers[0].ix, 17 % 9);
  EXPECT_EQ(cal.outliers[0].iy, 17 / 9);
  EXPECT_NEAR(cal.outliers[0].residual_px, 1.5, 0.1);
  EXPECT_EQ(cal.corners, 5 * 54 - 1);
  ExpectRecovered(cal, truth);
}

TEST(CameraCalibration, ABoardTheModelCannotFitIsARunError) {
  // A third of the corners 2 px off (a warped board): more than a fifth are outliers.
  std::vector<BoardView> views = FindAll(FivePlacements(1.5, -0.03, 2.0, 4));
  for (BoardView& view : views)
    for (std::size_t k = 0; k < view.corners.size(); k += 3) view.corners[k].y += 2.0;
  try {
    CalibrateCamera(views, kBoard);
    FAIL() << "no error";
  } catch (const RunError& e) {
    EXPECT_NE(std::string(e.what()).find("does not fit"), std::string::npos) << e.what();
  }
}

using silotwin::testing::ReadFile;
using silotwin::testing::Shell;

TEST(CameraCalibrationCli, WritesTheFragmentThatCheckAccepts) {
  const auto dir = testing::ScratchDir("calcam");
  const Truth truth{1.2, -0.02, kScale};
  const auto placements = FivePlacements(truth.roll_deg, truth.k1, 2.0, 5);
  // Three views as 8-bit PNG, one as 16-bit TIFF, and all five again as a lossless video.
  cv::VideoWriter video((dir / "sweep.mkv").string(), cv::VideoWriter::fourcc('F', 'F', 'V', '1'),
                        25.0, placements[0].size, false);
  ASSERT_TRUE(video.isOpened());
  std::string images;
  for (std::size_t i = 0; i < placements.size(); ++i) {
    const cv::Mat image = RenderCheckerboard(placements[i]).image;
    video.write(image);
    if (i < 3) {
      const auto file = dir / fmt::format("board{}.png", i);
      cv::imwrite(file.string(), image);
      images += " " + file.string();
    } else if (i == 3) {
      cv::Mat sixteen;
      image.convertTo(sixteen, CV_16U, 16.0);  // a 12-bit camera's values in a 16-bit file
      const auto file = dir / "board3.tif";
      cv::imwrite(file.string(), sixteen);
      images += " " + file.string();
    }
  }
  video.release();
  // A video whose third frame shows no board.
  cv::VideoWriter gap((dir / "gap.mkv").string(), cv::VideoWriter::fourcc('F', 'F', 'V', '1'), 25.0,
                      placements[0].size, false);
  gap.write(RenderCheckerboard(placements[0]).image);
  gap.write(RenderCheckerboard(placements[1]).image);
  gap.write(cv::Mat(placements[0].size, CV_8UC1, cv::Scalar(128)));
  gap.release();
  const std::string bin = SILOTWIN_BINARY;
  const auto fragment = dir / "camera.toml";
  ASSERT_EQ(Shell(fmt::format("{} -q calibrate-camera{} --board 9x6 --square-mm 12 -o {} > {}", bin,
                              images, fragment.string(), (dir / "stdout.txt").string())),
            0);
  const std::string toml = ReadFile(fragment);
  EXPECT_EQ(ReadFile(dir / "stdout.txt"), toml);
  // The pasted keys (and the base row a scale needs): an experiment file with them passes `check`.
  const std::string keys = toml.substr(toml.find("[camera]\n") + 9) + "base_y_px = 490.0\n";
  const auto exp = dir / "experiment.toml";
  std::ofstream(exp) << silotwin::testing::ReferenceApparatusToml("pasted", 0.0, keys);
  EXPECT_EQ(Shell(fmt::format("{} -q check {} > /dev/null", bin, exp.string())), 0) << keys;
  const Experiment e = LoadExperiment(exp);
  EXPECT_NEAR(e.camera.roll_deg, truth.roll_deg, 0.02);
  EXPECT_NEAR(e.camera.k1, truth.k1, 1e-3);
  ASSERT_TRUE(e.camera.mm_per_px);
  EXPECT_NEAR(*e.camera.mm_per_px, kScale, 1e-3 * kScale);

  // The video: every frame (--every 1) is a view; it agrees with the images.
  ASSERT_EQ(Shell(fmt::format("{} -q calibrate-camera {} --every 1 --board 9x6 --square-mm 12 "
                              "-o {} > /dev/null",
                              bin, (dir / "sweep.mkv").string(), (dir / "video.toml").string())),
            0);
  EXPECT_NE(ReadFile(dir / "video.toml").find("5 view(s)"), std::string::npos);

  // Bad input: exit status 2, a message naming the file, nothing written.
  cv::imwrite((dir / "blank.png").string(), cv::Mat(512, 640, CV_8UC1, cv::Scalar(200)));
  std::ofstream(dir / "garbage.png") << "not an image";
  const auto err = dir / "stderr.txt";
  const auto bad = dir / "bad.toml";
  auto run_bad = [&](const std::string& args) {
    const int rc = Shell(fmt::format("{} -q calibrate-camera {} -o {} > /dev/null 2> {}", bin, args,
                                     bad.string(), err.string()));
    EXPECT_FALSE(std::filesystem::exists(bad)) << args;
    return rc;
  };
  EXPECT_EQ(run_bad(images + " " + (dir / "blank.png").string() + " --square-mm 12"), 2);
  EXPECT_NE(ReadFile(err).find("blank.png"), std::string::npos) << ReadFile(err);
  EXPECT_EQ(run_bad((dir / "gap.mkv").string() + " --every 1 --square-mm 12"), 2);
  EXPECT_NE(ReadFile(err).find("gap.mkv, frame 2: no checkerboard"), std::string::npos)
      << ReadFile(err);
  EXPECT_EQ(run_bad((dir / "garbage.png").string() + " --square-mm 12"), 2);
  EXPECT_NE(ReadFile(err).find("garbage.png"), std::string::npos) << ReadFile(err);
  EXPECT_EQ(run_bad(images + " --board 8x6 --square-mm 12"), 2);
  EXPECT_NE(ReadFile(err).find("8x6"), std::string::npos) << ReadFile(err);
  EXPECT_EQ(run_bad(images + " --board 9by6 --square-mm 12"), 2);
  EXPECT_EQ(run_bad((dir / "missing.png").string() + " --square-mm 12"), 2);
  EXPECT_NE(ReadFile(err).find("missing.png"), std::string::npos) << ReadFile(err);
  std::filesystem::remove_all(dir);
}

TEST(CameraCalibrationCli, RendersABoardWithItsTrueCorners) {
  const auto dir = testing::ScratchDir("calcam_render");
  const std::string bin = SILOTWIN_BINARY;
  const auto image = dir / "board.png", truth = dir / "corners.csv";
  ASSERT_EQ(Shell(fmt::format("{} -q render --checkerboard 9x6 --square-mm 12 --mm-per-px 0.45 "
                              "--roll-deg 1.5 --k1 -0.03 --blur 0.7 --board-at 60,60 -o {} "
                              "--truth {}",
                              bin, image.string(), truth.string())),
            0);
  const BoardView view = FindBoard(cv::imread(image.string(), cv::IMREAD_GRAYSCALE), kBoard, "cli");
  std::ifstream in(truth);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "ix,iy,x_px,y_px");
  double s2 = 0;
  int n = 0;
  while (std::getline(in, line)) {
    int ix = 0, iy = 0;
    double x = 0, y = 0;
    ASSERT_EQ(std::sscanf(line.c_str(), "%d,%d,%lf,%lf", &ix, &iy, &x, &y), 4) << line;
    s2 += std::pow(
        cv::norm(view.corners.at(static_cast<std::size_t>(iy) * 9 + static_cast<std::size_t>(ix)) -
                 cv::Point2d(x, y)),
        2);
    ++n;
  }
  EXPECT_EQ(n, 54);
  EXPECT_LT(std::sqrt(s2 / n), 0.03);  // the detector's 0.014 px RMS on such boards, with margin
  // A board needs a scale: exit status 2.
  EXPECT_EQ(Shell(fmt::format("{} -q render --checkerboard 9x6 -o {} 2> /dev/null", bin,
                              (dir / "no_scale.png").string())),
            2);
  EXPECT_FALSE(std::filesystem::exists(dir / "no_scale.png"));
  std::filesystem::remove_all(dir);
}

// Round trip: the fitted roll, k1 and scale are the ones CameraGeometry applies (same centre,
// normalisation and sign). A tube video rendered with roll and distortion, tracked with the keys
// calibrated from boards seen by the same camera, meets issue 7's bar of 0.1 px.
TEST(CameraCalibrationRoundTrip, TrackingWithTheCalibratedKeysMeetsTheBar) {
  const Truth truth{1.5, -0.03, kScale};
  const CameraCalibration cal =
      CalibrateCamera(FindAll(FivePlacements(truth.roll_deg, truth.k1, 2.0, 9)), kBoard);
  auto experiment = [&](double roll_deg) {
    return testing::TestExperiment(
        false, 0.0,
        fmt::format("mm_per_px = {}\nbase_y_px = 490.0\nroll_deg = {}\nk1 = {}\n", cal.mm_per_px,
                    roll_deg, cal.k1));
  };
  RenderSettings s = testing::SmallCamera();
  s.roll_deg = truth.roll_deg;
  s.k1 = truth.k1;
  const auto dir = testing::ScratchDir("calcam_roundtrip");
  const auto video = dir / "rolled.mkv";
  const Experiment e = testing::TestExperiment(true);
  const silotwin::Run rendered = RenderVideo(e, Trajectory::ForcedDischarge(e, 0.0), s, video);
  auto track = [&](const Experiment& with) {
    return testing::Compare(MakeMeasurementRun(TrackVideo(video, with), with, "rolled"), rendered);
  };
  const testing::Accuracy a = track(experiment(cal.roll_deg));
  SCOPED_TRACE(testing::Describe(a));
  RecordProperty("rms_px", std::to_string(a.rms_px));
  EXPECT_LE(a.rms_px, 0.1);  // measured 0.015 px
  EXPECT_LE(a.h_max_mm, 0.1);
  // The control: the same keys with the roll's sign flipped miss the bar (measured 0.16 px), so
  // the test does tell the conventions apart.
  const testing::Accuracy flipped = track(experiment(-cal.roll_deg));
  std::filesystem::remove_all(dir);
  EXPECT_GT(flipped.rms_px, 0.1) << testing::Describe(flipped);
}

}  // namespace
}  // namespace silotwin::vision
