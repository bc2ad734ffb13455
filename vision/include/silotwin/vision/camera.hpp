// The side camera's geometry: maps between the ideal image (no roll, no distortion; the frame in
// which the experiment's axis_x_px, base_y_px and mm_per_px and the tracker's piston_y_px live) and
// the recorded image. Recorded = Distort(Roll(ideal)), both about the image centre:
//   roll: rotation by roll_deg, positive clockwise on screen (row 0 at the top);
//   distortion: x_d = c + (x_r - c)(1 + k1 r^2), r = |x_r - c| / half-diagonal (experiment.hpp).
// Tracked points are corrected through this model; whole frames never are.
#pragma once

#include <cmath>

#include <opencv2/core/types.hpp>

#include "silotwin/core/experiment.hpp"

namespace silotwin::vision {

// The forward model on coordinates relative to the image centre: roll, then radial distortion with
// r in units of the half-diagonal. One template for CameraGeometry and the checkerboard fit
// (camera_calibration.cpp), so that a fitted roll and k1 mean exactly what the tracker applies.
template <typename T>
void RollAndDistort(const T& x, const T& y, const T& cos_roll, const T& sin_roll, const T& k1,
                    double half_diagonal, T& x_image, T& y_image) {
  const T xr = cos_roll * x - sin_roll * y, yr = sin_roll * x + cos_roll * y;
  const T rho2 = (xr * xr + yr * yr) / (half_diagonal * half_diagonal);
  const T factor = T(1.0) + k1 * rho2;
  x_image = xr * factor;
  y_image = yr * factor;
}
inline cv::Point2d ImageCentre(cv::Size s) { return {0.5 * (s.width - 1), 0.5 * (s.height - 1)}; }
inline double HalfDiagonal(cv::Size s) { return 0.5 * std::hypot(s.width, s.height); }

class CameraGeometry {
 public:
  CameraGeometry(cv::Size image_size, double roll_deg, double k1);
  static CameraGeometry FromExperiment(const Experiment& e, cv::Size image_size) {
    return {image_size, e.camera.roll_deg, e.camera.k1};
  }

  cv::Point2d ToImage(cv::Point2d ideal) const;
  // Inverse of ToImage (fixed-point iteration on the radial factor, converged to 1e-9 px).
  cv::Point2d ToIdeal(cv::Point2d image) const;
  // Local magnification of the distortion at an ideal point (1 without distortion).
  double LocalScale(cv::Point2d ideal) const;
  bool is_identity() const { return cos_ == 1.0 && sin_ == 0.0 && k1_ == 0.0; }
  cv::Size image_size() const { return size_; }
  double roll_rad() const { return roll_rad_; }

 private:
  cv::Size size_;
  cv::Point2d centre_;
  double half_diagonal_;
  double roll_rad_, cos_, sin_, k1_;
};

}  // namespace silotwin::vision
