#include "silotwin/vision/overlay.hpp"

#include <cmath>

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/vision/camera.hpp"
#include "silotwin/vision/flow_rate.hpp"
#include "silotwin/vision/track.hpp"

namespace silotwin::vision {

namespace {

cv::Mat ToBgr(const cv::Mat& gray) {
  cv::Mat g8, bgr;
  if (gray.depth() == CV_16U)
    gray.convertTo(g8, CV_8U, 1.0 / 257.0);
  else
    g8 = gray;
  cv::cvtColor(g8, bgr, cv::COLOR_GRAY2BGR);
  return bgr;
}

// The ideal-image segment from (x0, y0) to (x1, y1), drawn as a polyline through the camera model.
void IdealLine(cv::Mat& img, const CameraGeometry& cam, cv::Point2d a, cv::Point2d b,
               const cv::Scalar& colour, int thickness = 1) {
  std::vector<cv::Point> pts;
  for (int k = 0; k <= 16; ++k) {
    const cv::Point2d p = cam.ToImage(a + (b - a) * (k / 16.0));
    pts.emplace_back(static_cast<int>(std::lround(p.x)), static_cast<int>(std::lround(p.y)));
  }
  cv::polylines(img, pts, false, colour, thickness, cv::LINE_AA);
}

const cv::Scalar kFace(0, 200, 0), kBase(0, 140, 255), kAxis(255, 160, 0), kBand(200, 200, 0),
    kRegion(160, 160, 160), kFlag(0, 0, 255);

void DrawFaces(cv::Mat& img, const CameraGeometry& cam, const SceneGeometry& sc, double bottom,
               double top, double base, bool flagged) {
  const double half = 0.5 * std::max(sc.band_half_px / 0.35, 2 * sc.band_half_px);
  const cv::Scalar face = flagged ? kFlag : kFace;
  for (double row : {bottom, top})
    if (std::isfinite(row))
      IdealLine(img, cam, {sc.axis_x_px - half, row}, {sc.axis_x_px + half, row}, face);
  if (std::isfinite(base)) {
    const double x0 = sc.plate_x1 > sc.plate_x0 ? sc.plate_x0 : sc.axis_x_px - 1.5 * half;
    const double x1 = sc.plate_x1 > sc.plate_x0 ? sc.plate_x1 : sc.axis_x_px + 1.5 * half;
    IdealLine(img, cam, {x0, base}, {x1, base}, kBase);
  }
}

void WriteImage(const cv::Mat& img, const std::filesystem::path& out) {
  std::filesystem::path temp = TempPathFor(out);
  temp += out.extension();  // imwrite picks the format from the extension
  if (!cv::imwrite(temp.string(), img))
    throw InputError(fmt::format("{}: cannot write the image (use .png or .tif)", out.string()));
  CommitTempFile(temp, out);
}

}  // namespace

TrackResult InspectFirstFrame(const std::filesystem::path& video, const Experiment& e,
                              const TrackOptions& options, const std::filesystem::path& image) {
  std::unique_ptr<VideoSource> source;
  TrackResult r = StartTracker(video, e, options, source)->Result();
  source = VideoSource::Open(video, e.camera.fps);  // frame 0 again, to draw on
  Frame first;
  source->Read(first);
  const CameraGeometry cam = CameraGeometry::FromExperiment(e, first.gray.size());
  const SceneGeometry& sc = r.scene;
  cv::Mat img = ToBgr(first.gray);
  const cv::Rect& g = sc.region;
  IdealLine(img, cam, {1.0 * g.x, 1.0 * g.y}, {1.0 * g.x + g.width, 1.0 * g.y}, kRegion);
  IdealLine(img, cam, {1.0 * g.x, 1.0 * g.y + g.height},
            {1.0 * g.x + g.width, 1.0 * g.y + g.height}, kRegion);
  const double h = first.gray.rows - 1;
  IdealLine(img, cam, {sc.axis_x_px, 0}, {sc.axis_x_px, h}, kAxis);
  for (double dx : {-sc.band_half_px, sc.band_half_px})
    IdealLine(img, cam, {sc.axis_x_px + dx, sc.window_first}, {sc.axis_x_px + dx, sc.window_last},
              kBand);
  DrawFaces(img, cam, sc, sc.bottom_row, sc.top_row, r.calibration.base_y_px, false);
  const std::string text =
      fmt::format("axis x={:.1f}  faces y={:.2f}/{:.2f}  base y={:.2f} ({})", sc.axis_x_px,
                  sc.top_row, sc.bottom_row, r.calibration.base_y_px, r.calibration.base_source);
  cv::putText(img, text, {8, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, kFace, 1, cv::LINE_AA);
  WriteImage(img, image);
  return r;
}

void WriteOverlayVideo(const std::filesystem::path& video, const Experiment& e,
                       const TrackResult& tr, const Run& run, const std::filesystem::path& out) {
  auto source = VideoSource::Open(video, e.camera.fps);
  const CameraGeometry cam = CameraGeometry::FromExperiment(e, source->size());
  const std::filesystem::path temp =
      out.parent_path() / (out.stem().string() + ".partial" + out.extension().string());
  cv::VideoWriter writer;
  const double fps = e.camera.fps.value_or(25.0);
  if (!writer.open(temp.string(), cv::CAP_FFMPEG, cv::VideoWriter::fourcc('a', 'v', 'c', '1'), fps,
                   source->size(), true))
    throw InputError(
        fmt::format("{}: FFmpeg cannot write H.264 here (use .mp4 or .mkv)", out.string()));
  const auto& y = run.at("piston_y_px").values;
  const auto& hmm = run.at("h_mm").values;
  const auto& flags = run.at("flags").values;
  const double sep = tr.scene.bottom_row - tr.scene.top_row;
  std::size_t i = 0;
  ForEachFrame(*source, static_cast<int>(tr.frames.size()), true, [&](const Frame& f) {
    cv::Mat img = ToBgr(f.gray);
    if (i < y.size()) {
      const int fl = static_cast<int>(flags[i]);
      const double base = tr.calibration.base_y_px + tr.frames[i].base_shift_px;
      DrawFaces(img, cam, tr.scene, y[i], y[i] - sep, base, (fl & kUntrusted) != 0);
      cv::putText(img, fmt::format("frame {}  h = {:.2f} mm  flags {}", f.index, hmm[i], fl),
                  {8, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, (fl & kUntrusted) ? kFlag : kFace, 1,
                  cv::LINE_AA);
    }
    writer.write(img);
    ++i;
  });
  writer.release();
  CommitTempFile(temp, out);
}

}  // namespace silotwin::vision
