// The side camera's geometry: maps between the ideal image (no roll, no distortion; the frame in
// which the experiment's axis_x_px, base_y_px and mm_per_px and the tracker's piston_y_px live) and
// the recorded image. Recorded = Distort(Roll(ideal)), both about the image centre:
//   roll: rotation by roll_deg, positive clockwise on screen (row 0 at the top);
//   distortion: x_d = c + (x_r - c)(1 + k1 r^2), r = |x_r - c| / half-diagonal (experiment.hpp).
// Tracked points are corrected through this model; whole frames never are.
#pragma once

#include <opencv2/core/types.hpp>

#include "silotwin/core/experiment.hpp"

namespace silotwin::vision {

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
