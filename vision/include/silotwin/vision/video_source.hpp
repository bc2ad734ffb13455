// Frames of one recording, decoded once to gray: a video file through OpenCV's FFmpeg backend (mp4,
// avi, mkv; H.264, MJPEG, FFV1, ...) or a folder of numbered 8- or 16-bit PNG/TIFF images.
//
// Timestamps come from the container when it has them (strictly increasing presentation times),
// else from frame / fps with the experiment's fps. A video that stops decoding before the frame
// count its container announced is reported through damage(): what was read stays valid.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include <opencv2/core/mat.hpp>

namespace silotwin::vision {

struct Frame {
  int index = 0;
  double t_s = 0;
  cv::Mat gray;  // CV_8UC1 or CV_16UC1
};

class VideoSource {
 public:
  virtual ~VideoSource() = default;
  // Opens a video file or an image folder. InputError naming the path if it cannot be read, has no
  // frames, or (for folders) holds images of different sizes or types.
  static std::unique_ptr<VideoSource> Open(const std::filesystem::path& path,
                                           std::optional<double> fps_fallback);

  // The next frame, or false at the end (or at damage, see damage()).
  virtual bool Read(Frame& frame) = 0;
  virtual cv::Size size() const = 0;
  // Frames the container announces (0 if unknown).
  virtual int announced_frames() const = 0;
  // Empty while the source is intact; otherwise what went wrong and at which frame.
  const std::string& damage() const { return damage_; }
  const std::string& timestamps_from() const { return timestamps_from_; }  // "container"/"fps"
  const std::filesystem::path& path() const { return path_; }
  double max_value() const { return max_value_; }  // 255 or 65535

 protected:
  std::filesystem::path path_;
  std::string damage_;
  std::string timestamps_from_ = "fps";
  double max_value_ = 255;
};

}  // namespace silotwin::vision
