#include "silotwin/vision/camera.hpp"

#include <cmath>

namespace silotwin::vision {

CameraGeometry::CameraGeometry(cv::Size image_size, double roll_deg, double k1)
    : size_(image_size),
      centre_(ImageCentre(image_size)),
      half_diagonal_(HalfDiagonal(image_size)),
      roll_rad_(roll_deg * kPi / 180.0),
      cos_(std::cos(roll_rad_)),
      sin_(std::sin(roll_rad_)),
      k1_(k1) {
  if (roll_deg == 0.0) cos_ = 1.0, sin_ = 0.0;
}

cv::Point2d CameraGeometry::ToImage(cv::Point2d ideal) const {
  const cv::Point2d p = ideal - centre_;
  cv::Point2d d;
  RollAndDistort(p.x, p.y, cos_, sin_, k1_, half_diagonal_, d.x, d.y);
  return centre_ + d;
}

cv::Point2d CameraGeometry::ToIdeal(cv::Point2d image) const {
  const cv::Point2d d = image - centre_;
  cv::Point2d r = d;
  if (k1_ != 0.0) {
    for (int i = 0; i < 50; ++i) {  // r = d / (1 + k1 |r|^2): contraction for |k1| <= 0.5
      const double rho2 = (r.x * r.x + r.y * r.y) / (half_diagonal_ * half_diagonal_);
      const cv::Point2d next = d * (1.0 / (1.0 + k1_ * rho2));
      const bool done = std::abs(next.x - r.x) + std::abs(next.y - r.y) < 1e-10;
      r = next;
      if (done) break;
    }
  }
  return centre_ + cv::Point2d{cos_ * r.x + sin_ * r.y, -sin_ * r.x + cos_ * r.y};
}

double CameraGeometry::LocalScale(cv::Point2d ideal) const {
  const cv::Point2d p = ideal - centre_;
  const double rho2 = (p.x * p.x + p.y * p.y) / (half_diagonal_ * half_diagonal_);
  return 1.0 + 2.0 * k1_ * rho2;  // mean of radial (1+3k r^2) and tangential (1+k r^2) factors
}

}  // namespace silotwin::vision
