// Synthetic experiment videos with exact ground truth: the tracker's test bench.
//
// The scene (our reference apparatus): glass tube with dark walls, the grainy bead column (its
// texture compresses with the column as it drains), the lighter Plexiglas piston with a faint
// texture, an optional darker overweight, the empty tube above and the aluminium base plate below.
// Geometry is rendered area-integrated: every pixel gets the exact fraction of its footprint (the
// recorded pixel mapped back through roll and distortion) on each side of every face and wall, so
// sub-pixel positions are true. Effects: Gaussian noise, defocus blur, motion blur (exposure),
// flicker, compression (H.264, MJPEG, FFV1 or PNG/TIFF sequences), roll, barrel distortion, a clamp
// in front of the tube, reflection streaks, grains clinging to the glass and shake; and the look of
// a lab video (RenderSettings::glass: a transparent tube before a textured background, glare, a
// ruler, a stand's rod, vignetting).
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core/types.hpp>

#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/vision/camera_calibration.hpp"

namespace silotwin::vision {

// Column height h(t) (piston bottom above the base): monotone cubic (PCHIP) through samples, so
// its derivative, the truth for Q, is continuous and overshoot-free. Constant outside its range.
class Trajectory {
 public:
  static Trajectory FromSamples(std::vector<double> t_s, std::vector<double> h_mm);
  // A CSV (header with t_s and h_mm or piston_z_mm) or a time-series HDF5 run with those columns
  // (the first such run, or `run_name`). InputError naming the file and the missing column.
  static Trajectory Load(const std::filesystem::path& file, const std::string& run_name = "");
  // A forced discharge of the experiment: Q(h) = Q_Beverloo (1 + rise (1 - h / h0)), switched on
  // over 50 ms at t_open_s and stopping smoothly as h reaches stop_mm. h0 = fill height.
  static Trajectory ForcedDischarge(const Experiment& e, double t_open_s, double rise = 0.5,
                                    double stop_mm = 30.0);

  double h_mm(double t_s) const;
  double dh_dt(double t_s) const;  // mm/s
  double t_begin() const { return t_.front(); }
  double t_end() const { return t_.back(); }

 private:
  std::vector<double> t_, h_, slope_;
};

enum class Codec { kFfv1, kH264, kMjpeg, kPng8, kPng16, kTiff16 };
Codec ParseCodec(const std::string& name);  // "ffv1", "h264", "mjpeg", "png", "png16", "tiff16"

struct RenderSettings {
  cv::Size size{640, 512};
  // Camera (ideal-image frame, see camera.hpp). Unset: from the experiment's [camera], else the
  // tube and base fitted into the frame.
  std::optional<double> mm_per_px, base_y_px, axis_x_px, roll_deg, k1, fps;
  double lead_in_s = 0.4;  // at rest before the trajectory starts (the tracker's reference)
  double tail_s = 0.4;     // at rest after it ends
  std::optional<double> duration_s;  // cut the video (default: trajectory plus lead-in and tail)
  double noise_sigma = 0;            // Gaussian noise, gray levels of 255
  double blur_sigma_px = 0;          // defocus (Gaussian PSF)
  double exposure = 0;               // motion blur: exposure as a fraction of the frame period
  double flicker = 0;                // relative amplitude of the frame-to-frame gain variation
  Codec codec = Codec::kFfv1;
  bool clamp = false;      // a dark clamp bar in front of the tube
  double clamp_z_mm = 90;  // its lower edge above the base, and its height
  double clamp_height_mm = 12;
  int streaks = 0;          // reflection streaks on the glass
  int clinging_grains = 0;  // grains stuck to the front glass along the piston's path
  double shake_px = 0;      // rig shake amplitude (pixels, both axes)
  // The real apparatus's look (issue 16): a transparent glass tube (thin wall edges, the textured
  // background with its grid lines seen through the empty tube, two glare streaks on the glass),
  // the whole frame rendered; optionally a ruler beside the tube, a lab stand's rod with an arm
  // behind it, and vignetting (relative loss of light in the corners).
  bool glass = false;
  bool ruler = false;
  bool rod = false;
  std::optional<double> rod_arm_mm;  // height of the rod's arm above the base (0.75 of the tube)
  double vignetting = 0;
  unsigned seed = 1;
};

// Renders `out` (a video file, or a folder for PNG/TIFF sequences) and returns the ground truth as
// a run of kind "truth": frame, t_s, h_mm, piston_y_px (ideal image row of the piston's bottom face
// on the axis, shake included), base_y_px (ideal row of the base, shake included), Q_per_s. Run
// numbers hold the camera used (mm_per_px, base_y_px, axis_x_px, roll_deg, k1, fps).
Run RenderVideo(const Experiment& e, const Trajectory& h, const RenderSettings& settings,
                const std::filesystem::path& out);

// A checkerboard in the tube's plane (camera_calibration.hpp's test bench): black and white
// squares with a white margin of one square on a mid-gray background, its rows level in the ideal
// image, seen through the camera model (roll, k1). Each recorded pixel's footprint (its corners
// mapped to the ideal image) is clipped exactly against the squares, so the integral is exact up
// to the footprint's edge curvature (below 1e-5 px for |k1| <= 0.1). Then blur, noise, 8 bits.
struct CheckerboardSettings {
  cv::Size size{640, 512};
  BoardSpec board{{9, 6}, 5.0};
  double mm_per_px = 0.45;
  cv::Point2d origin_px{200, 150};  // ideal-image position of inner corner (0, 0), the top left
  double roll_deg = 0, k1 = 0;
  double noise_sigma = 0;    // gray levels of 255
  double blur_sigma_px = 0;  // Gaussian PSF
  unsigned seed = 1;
};

struct RenderedBoard {
  cv::Mat image;                     // CV_8UC1
  std::vector<cv::Point2d> corners;  // true inner corners in the recorded image, canonical order
};

RenderedBoard RenderCheckerboard(const CheckerboardSettings& settings);

}  // namespace silotwin::vision
