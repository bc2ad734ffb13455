// silotwin calibrate-camera IMAGES_OR_VIDEO... --board 9x6 --square-mm 5 [-o camera.toml]: roll,
// radial distortion and scale of the side camera from views of a checkerboard in the tube's plane,
// as a [camera] fragment for experiment.toml.
#include <memory>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <opencv2/imgcodecs.hpp>

#include "commands.hpp"
#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/paths.hpp"
#include "silotwin/vision/camera_calibration.hpp"
#include "silotwin/vision/video_source.hpp"

namespace silotwin::cli {

namespace {
struct CalibrateCameraArgs {
  std::vector<std::string> inputs;
  std::string board = "9x6", output;
  double square_mm = 0;
  int every = 25;
};

bool IsImageFile(const std::filesystem::path& p) {
  std::string ext = p.extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext == ".png" || ext == ".tif" || ext == ".tiff";
}

// The views of one input: a PNG/TIFF image, a folder of them, or every Nth frame of a video.
void AddViews(const std::filesystem::path& input, const vision::BoardSpec& board, int every,
              std::vector<vision::BoardView>& views) {
  if (IsImageFile(input) && !IsDirectory(input)) {
    if (!PathExists(input)) throw InputError(fmt::format("{}: no such image file", input.string()));
    const cv::Mat gray = cv::imread(input.string(), cv::IMREAD_ANYDEPTH | cv::IMREAD_GRAYSCALE);
    if (gray.empty())
      throw InputError(
          fmt::format("{}: cannot read the image (not a PNG or TIFF?)", input.string()));
    views.push_back(vision::FindBoard(gray, board, input.string()));
    return;
  }
  const auto source = vision::VideoSource::Open(input, 25.0);
  const bool folder = IsDirectory(input);
  const int step = folder ? 1 : every;  // an image folder: every image is a view
  vision::Frame frame;
  while (source->Read(frame))
    if (frame.index % step == 0)
      views.push_back(vision::FindBoard(frame.gray, board,
                                        fmt::format("{}, frame {}", input.string(), frame.index)));
  if (!source->damage().empty()) spdlog::warn("{}", source->damage());
}
}  // namespace

CommandRunner SetupCalibrateCamera(CLI::App& cmd) {
  auto a = std::make_shared<CalibrateCameraArgs>();
  cmd.add_option("inputs", a->inputs,
                 "PNG/TIFF images, folders of them, or videos (every Nth frame) of the board")
      ->required();
  cmd.add_option("--board", a->board, "inner corners per row x rows (10x7 squares: 9x6)")
      ->capture_default_str();
  cmd.add_option("--square-mm", a->square_mm, "side of one square, mm")->required();
  cmd.add_option("--every", a->every, "videos: use every Nth frame")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd.add_option("-o,--output", a->output, "write the [camera] fragment to this TOML file");
  cmd.footer(
      "Examples:\n"
      "  silotwin calibrate-camera board_*.png --board 9x6 --square-mm 5 -o camera.toml\n"
      "  silotwin calibrate-camera board_sweep.mp4 --every 50 --board 9x6 --square-mm 5\n"
      "Hold a flat checkerboard against the tube (its plane is the tube's plane, parallel to the "
      "sensor) with its rows level, and take views with the board at several places, towards the "
      "corners of the frame as well. Fits roll_deg, k1 and mm_per_px of the camera model (about "
      "the image centre) with Ceres and prints them as a [camera] fragment, standard errors as "
      "comments, to merge into experiment.toml. Every view must show the whole board; corners "
      "off the fit are reported and left out.");
  return [a]() {
    const vision::BoardSpec board = vision::BoardSpec::Parse(a->board, a->square_mm, "--board");
    std::vector<vision::BoardView> views;
    for (const std::string& input : a->inputs) AddViews(input, board, a->every, views);
    const vision::CameraCalibration cal = vision::CalibrateCamera(views, board);
    for (const auto& o : cal.outliers)
      spdlog::warn("{}: corner ({}, {}) is {:.3f} px off the fit; left out", o.source, o.ix, o.iy,
                   o.residual_px);
    spdlog::info("{} views, {} corners: RMS residual {:.4f} px", cal.views, cal.corners,
                 cal.rms_px);
    const std::string toml = cal.TomlFragment();
    std::fputs(toml.c_str(), stdout);
    if (!a->output.empty()) WriteFileAtomically(a->output, toml);
    return kExitOk;
  };
}

}  // namespace silotwin::cli
