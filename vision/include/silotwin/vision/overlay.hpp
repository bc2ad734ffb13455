// Pictures to trust a track by: `silotwin track --inspect` draws what frame 0's scene search found
// (the region searched, the axis, the band averaged into the profile, the registration window,
// the piston's faces and the base row) on the first frame; `--overlay out.mp4` writes the video
// again with each frame's faces, the base row and h(t) drawn on it. Geometry found in the ideal
// image is drawn through the camera model, where it lies in the recorded frame.
#pragma once

#include <filesystem>

#include <opencv2/core/mat.hpp>

#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/vision/piston_tracker.hpp"

namespace silotwin::vision {

// Frame 0's scene (PistonTracker::Init only) drawn on frame 0, written to `image` (PNG/TIFF,
// atomically). InputError as TrackVideo's when no piston is found.
TrackResult InspectFirstFrame(const std::filesystem::path& video, const Experiment& e,
                              const TrackOptions& options, const std::filesystem::path& image);

// `video` again with the measurement run's faces, base row, h_mm and flags drawn on every frame,
// as H.264 in `out` (atomically).
void WriteOverlayVideo(const std::filesystem::path& video, const Experiment& e,
                       const TrackResult& tracked, const Run& measurement,
                       const std::filesystem::path& out);

}  // namespace silotwin::vision
