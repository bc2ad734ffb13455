#include "silotwin/vision/video_source.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <vector>

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "silotwin/core/error.hpp"
#include "silotwin/core/paths.hpp"

namespace silotwin::vision {

namespace {

double RequireFps(const std::filesystem::path& path, std::optional<double> fps, double container) {
  if (fps) return *fps;
  if (container > 0 && std::isfinite(container)) return container;
  throw InputError(
      fmt::format("{}: no frame rate: the source has no timestamps; give [camera] fps "
                  "in the experiment file",
                  path.string()));
}

class VideoFile final : public VideoSource {
 public:
  VideoFile(const std::filesystem::path& path, std::optional<double> fps_fallback) {
    path_ = path;
    if (!IsRegularFile(path))
      throw InputError(fmt::format("{}: no such video file", path.string()));
    if (std::filesystem::file_size(path) == 0)
      throw InputError(fmt::format("{}: empty file (0 bytes), not a video", path.string()));
    if (!capture_.open(path.string(), cv::CAP_FFMPEG) || !capture_.isOpened())
      throw InputError(
          fmt::format("{}: FFmpeg cannot open this file as a video (unknown container "
                      "or codec, or a corrupt header)",
                      path.string()));
    announced_ = std::max(0, static_cast<int>(capture_.get(cv::CAP_PROP_FRAME_COUNT)));
    fps_ = RequireFps(path, fps_fallback, capture_.get(cv::CAP_PROP_FPS));
    if (!capture_.read(decoded_))
      throw InputError(
          fmt::format("{}: the video has no decodable frame (empty or corrupt at "
                      "frame 0)",
                      path.string()));
    size_ = decoded_.size();
    have_first_ = true;
    timestamps_from_ = "container";
  }

  bool Read(Frame& frame) override {
    if (!have_first_ && !capture_.read(decoded_)) {
      if (announced_ > 0 && next_ < announced_)
        damage_ = fmt::format(
            "{}: decoding stopped at frame {} of the {} the container announces "
            "(truncated or corrupt); frames 0..{} are kept",
            path_.string(), next_, announced_, next_ - 1);
      return false;
    }
    have_first_ = false;
    if (decoded_.size() != size_) {
      damage_ = fmt::format(
          "{}: frame {} has size {}x{}, the video started at {}x{}; stopped there", path_.string(),
          next_, decoded_.cols, decoded_.rows, size_.width, size_.height);
      return false;
    }
    // Decoded once: the backend delivers BGR with equal channels for gray video; keep one.
    if (decoded_.channels() == 1)
      decoded_.copyTo(frame.gray);
    else if (decoded_.channels() == 3)
      cv::extractChannel(decoded_, frame.gray, 1);
    else
      cv::cvtColor(decoded_, frame.gray, cv::COLOR_BGRA2GRAY);
    frame.index = next_;
    // Container time of this frame; falls back to index / fps unless strictly increasing.
    const double t_ms = capture_.get(cv::CAP_PROP_POS_MSEC);
    const double t = t_ms * 1e-3;
    if (timestamps_from_ == "container" && std::isfinite(t) && (next_ == 0 || t > last_t_)) {
      frame.t_s = t;
    } else {
      timestamps_from_ = "fps";
      frame.t_s = next_ / fps_;
    }
    last_t_ = frame.t_s;
    ++next_;
    return true;
  }
  cv::Size size() const override { return size_; }
  int announced_frames() const override { return announced_; }

 private:
  cv::VideoCapture capture_;
  cv::Mat decoded_;
  cv::Size size_;
  int announced_ = 0;
  int next_ = 0;
  double fps_ = 0;
  double last_t_ = 0;
  bool have_first_ = false;
};

// "img_0012.png" < "img_0100.png" by the last run of digits in the stem.
long long FrameNumber(const std::filesystem::path& p) {
  const std::string s = p.stem().string();
  auto end = s.find_last_of("0123456789");
  if (end == std::string::npos) return -1;
  auto begin = end;
  while (begin > 0 && std::isdigit(static_cast<unsigned char>(s[begin - 1]))) --begin;
  return std::stoll(s.substr(begin, end - begin + 1));
}

class ImageSequence final : public VideoSource {
 public:
  ImageSequence(const std::filesystem::path& dir, std::optional<double> fps) {
    path_ = dir;
    for (const auto& entry : std::filesystem::directory_iterator(dir)) {
      std::string ext = entry.path().extension().string();
      std::transform(ext.begin(), ext.end(), ext.begin(),
                     [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
      if (entry.is_regular_file() && (ext == ".png" || ext == ".tif" || ext == ".tiff"))
        files_.push_back(entry.path());
    }
    if (files_.empty())
      throw InputError(fmt::format("{}: the folder holds no PNG or TIFF images", dir.string()));
    std::sort(files_.begin(), files_.end(), [](const auto& a, const auto& b) {
      const auto na = FrameNumber(a), nb = FrameNumber(b);
      return na != nb ? na < nb : a < b;
    });
    fps_ = RequireFps(dir, fps, 0);
    cv::Mat first = Load(0);
    size_ = first.size();
    type_ = first.type();
    max_value_ = type_ == CV_16UC1 ? 65535 : 255;
  }

  bool Read(Frame& frame) override {
    if (next_ >= files_.size()) return false;
    frame.gray = Load(next_);
    if (frame.gray.size() != size_ || frame.gray.type() != type_)
      throw InputError(
          fmt::format("{}: image {} is {}x{} of type {}, the sequence started with "
                      "{}x{} of type {}",
                      files_[next_].string(), next_, frame.gray.cols, frame.gray.rows,
                      frame.gray.type(), size_.width, size_.height, type_));
    frame.index = static_cast<int>(next_);
    frame.t_s = static_cast<double>(next_) / fps_;
    ++next_;
    return true;
  }
  cv::Size size() const override { return size_; }
  int announced_frames() const override { return static_cast<int>(files_.size()); }

 private:
  cv::Mat Load(std::size_t i) const {
    cv::Mat m = cv::imread(files_[i].string(), cv::IMREAD_ANYDEPTH | cv::IMREAD_GRAYSCALE);
    if (m.empty())
      throw InputError(
          fmt::format("{}: cannot decode image {} of the sequence", files_[i].string(), i));
    if (m.depth() != CV_8U && m.depth() != CV_16U)
      throw InputError(
          fmt::format("{}: only 8- and 16-bit images are supported", files_[i].string()));
    return m;
  }
  std::vector<std::filesystem::path> files_;
  std::size_t next_ = 0;
  cv::Size size_;
  int type_ = CV_8UC1;
  double fps_ = 0;
};

}  // namespace

std::unique_ptr<VideoSource> VideoSource::Open(const std::filesystem::path& path,
                                               std::optional<double> fps_fallback) {
  if (IsDirectory(path)) return std::make_unique<ImageSequence>(path, fps_fallback);
  return std::make_unique<VideoFile>(path, fps_fallback);
}

}  // namespace silotwin::vision
