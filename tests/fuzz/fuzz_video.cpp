// Fuzzes the vision module's frame path: the image-sequence reader and the tracker's per-frame code
// (walls, axial profile, piston faces, base, registration, refinement, flow rate) on arbitrary
// images. The first byte chooses how the rest becomes frames:
//   bit 0 clear: an encoded image file (PNG, TIFF, anything cv::imread sniffs), stored verbatim as
//                frame 0 of a folder, so VideoSource's own decode and type checks see fuzz bytes;
//   bit 0 set:   an 8- or 16-bit image of any size: 2 bytes width, 2 bytes height, 1 byte depth and
//                shift, then the pixels (cycled if short);
//   bit 1:       track with the experiment's [camera] scale and base, or infer them from the image.
// Frames 1 and 2 are frame 0 moved down by 1x and 2x the shift (lossless PNG), so the tracker has
// motion to follow. TrackVideo and MakeMeasurementRun must return a run or an InputError.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"
#include "silotwin/vision/track.hpp"

namespace {

namespace fs = std::filesystem;

std::string ReadText(const fs::path& p) {
  std::ifstream in(p);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// The fuzz experiment, as written (scale and base given) and with them removed (inferred).
struct Experiments {
  silotwin::Experiment scaled, inferred;
};

const Experiments& FuzzExperiments() {
  static const Experiments e = [] {
    const fs::path file = fs::path(SILOTWIN_SOURCE_DIR) / "tests/fuzz/video_experiment.toml";
    const std::string text = ReadText(file);
    std::string stripped;
    std::size_t at = 0;
    while (at < text.size()) {
      std::size_t end = text.find('\n', at);
      if (end == std::string::npos) end = text.size();
      const std::string line = text.substr(at, end - at);
      if (line.rfind("mm_per_px", 0) != 0 && line.rfind("base_y_px", 0) != 0)
        stripped += line + "\n";
      at = end + 1;
    }
    return Experiments{silotwin::ParseExperiment(text, file.string()),
                       silotwin::ParseExperiment(stripped, "inferred.toml")};
  }();
  return e;
}

cv::Mat RawImage(const std::uint8_t* d, std::size_t n) {
  auto byte = [&](std::size_t i) -> unsigned { return i < n ? d[i] : 0u; };
  const int width = 1 + static_cast<int>((byte(0) | byte(1) << 8) % 320);
  const int height = 1 + static_cast<int>((byte(2) | byte(3) << 8) % 640);
  const bool wide = byte(4) & 1;
  cv::Mat m(height, width, wide ? CV_16UC1 : CV_8UC1, cv::Scalar(0));
  const std::size_t first = 5, avail = n > first ? n - first : 0;
  if (avail == 0) return m;
  std::size_t k = 0;
  for (int r = 0; r < height; ++r)
    for (int c = 0; c < width; ++c) {
      if (wide) {
        const unsigned lo = d[first + k++ % avail], hi = d[first + k++ % avail];
        m.at<std::uint16_t>(r, c) = static_cast<std::uint16_t>(lo | hi << 8);
      } else {
        m.at<std::uint8_t>(r, c) = d[first + k++ % avail];
      }
    }
  return m;
}

// `m` moved down by `rows` (the top row repeated above).
cv::Mat MovedDown(const cv::Mat& m, int rows) {
  cv::Mat out(m.size(), m.type());
  for (int r = 0; r < m.rows; ++r) m.row(std::max(0, r - rows)).copyTo(out.row(r));
  return out;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  // A frame of a billion pixels is a valid image but not a useful fuzz input (memory, not logic).
  setenv("OPENCV_IO_MAX_IMAGE_PIXELS", "4000000", 1);
  cv::setNumThreads(1);
  spdlog::set_level(spdlog::level::off);
  FuzzExperiments();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 1) return 0;
  static const fs::path kDir =
      fs::temp_directory_path() / ("fuzz_video_" + std::to_string(getpid()));
  fs::remove_all(kDir);
  fs::create_directories(kDir);
  const std::uint8_t mode = data[0];
  const std::uint8_t* body = data + 1;
  const std::size_t n = size - 1;
  cv::Mat frame0;
  int shift = 1;
  if (mode & 1) {
    frame0 = RawImage(body, n);
    shift = n > 4 ? (body[4] >> 1) % 8 : 1;
    cv::imwrite((kDir / "frame_0.png").string(), frame0);
  } else {
    std::ofstream((kDir / "frame_0.png").string(), std::ios::binary)
        .write(reinterpret_cast<const char*>(body), static_cast<std::streamsize>(n));
    const std::vector<std::uint8_t> bytes(body, body + n);
    frame0 = cv::imdecode(bytes, cv::IMREAD_ANYDEPTH | cv::IMREAD_GRAYSCALE);
  }
  if (!frame0.empty() && (frame0.depth() == CV_8U || frame0.depth() == CV_16U)) {
    cv::imwrite((kDir / "frame_1.png").string(), MovedDown(frame0, shift));
    cv::imwrite((kDir / "frame_2.png").string(), MovedDown(frame0, 2 * shift));
  }
  const auto& experiments = FuzzExperiments();
  const silotwin::Experiment& e = mode & 2 ? experiments.inferred : experiments.scaled;
  try {
    const auto tracked = silotwin::vision::TrackVideo(kDir, e);
    const auto run = silotwin::vision::MakeMeasurementRun(tracked, e, "fuzz");
    run.validate();  // what the tracker accepted must be a consistent run
  } catch (const silotwin::InputError&) {
  }
  return 0;
}
