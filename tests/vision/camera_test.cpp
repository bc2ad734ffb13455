// The camera model: recorded <-> ideal image is a bijection, and roll turns the axis clockwise.
#include <cmath>

#include <gtest/gtest.h>

#include "silotwin/vision/camera.hpp"

namespace silotwin::vision {
namespace {

TEST(CameraGeometry, IdealAndImageRoundTrip) {
  const CameraGeometry cam({1280, 1024}, 1.7, -0.04);
  for (double x : {0.0, 300.0, 639.5, 1279.0})
    for (double y : {0.0, 511.5, 1023.0}) {
      const cv::Point2d p = cam.ToIdeal(cam.ToImage({x, y}));
      EXPECT_NEAR(p.x, x, 1e-8);
      EXPECT_NEAR(p.y, y, 1e-8);
    }
}

TEST(CameraGeometry, PositiveRollTurnsTheAxisClockwise) {
  const CameraGeometry cam({640, 512}, 2.0, 0.0);
  // A point above the centre on the axis moves right (clockwise on screen, rows down).
  const cv::Point2d top = cam.ToImage({319.5, 55.5});
  EXPECT_NEAR(top.x - 319.5, 200 * std::sin(2.0 * kPi / 180), 1e-9);
}

TEST(CameraGeometry, BarrelDistortionPullsCornersInward) {
  const CameraGeometry cam({640, 512}, 0.0, -0.05);
  const cv::Point2d corner = cam.ToImage({0, 0});
  // pixel centre (0, 0) is r = |(319.5, 255.5)| / (hypot(640, 512) / 2) = 0.9983 half-diagonals
  // out: x_d = c + (x - c)(1 + k1 r^2), about 5 % closer to the centre
  const double r2 = (319.5 * 319.5 + 255.5 * 255.5) / std::pow(0.5 * std::hypot(640, 512), 2);
  EXPECT_NEAR(corner.x, 319.5 - 319.5 * (1 - 0.05 * r2), 1e-9);
  EXPECT_NEAR(corner.y, 255.5 - 255.5 * (1 - 0.05 * r2), 1e-9);
  EXPECT_GT(corner.x, 15.0);
}

}  // namespace
}  // namespace silotwin::vision
