// The checkerboard test bench of the camera calibration (render.hpp).
#include <algorithm>
#include <array>
#include <cmath>
#include <random>

#include <opencv2/imgproc.hpp>

#include "silotwin/core/error.hpp"
#include "silotwin/vision/camera.hpp"
#include "silotwin/vision/render.hpp"

namespace silotwin::vision {

namespace {

constexpr double kBlack = 0.08, kWhite = 0.92, kBackground = 0.5;

// A convex polygon of at most 8 vertices (a quadrilateral clipped by up to 4 half-planes).
struct Polygon {
  std::array<cv::Point2d, 12> p;
  int n = 0;
};

// Keeps the part of `in` where sign * (coordinate axis of the point - bound) <= 0.
Polygon ClipHalfPlane(const Polygon& in, int axis, double bound, double sign) {
  Polygon out;
  auto value = [&](const cv::Point2d& q) { return sign * ((axis == 0 ? q.x : q.y) - bound); };
  for (int i = 0; i < in.n; ++i) {
    const cv::Point2d& a = in.p[static_cast<std::size_t>(i)];
    const cv::Point2d& b = in.p[static_cast<std::size_t>((i + 1) % in.n)];
    const double va = value(a), vb = value(b);
    if (va <= 0) out.p[static_cast<std::size_t>(out.n++)] = a;
    if ((va < 0 && vb > 0) || (va > 0 && vb < 0))
      out.p[static_cast<std::size_t>(out.n++)] = a + (b - a) * (va / (va - vb));
  }
  return out;
}

double Area(const Polygon& poly) {  // shoelace, absolute
  double twice = 0;
  for (int i = 0; i < poly.n; ++i) {
    const cv::Point2d& a = poly.p[static_cast<std::size_t>(i)];
    const cv::Point2d& b = poly.p[static_cast<std::size_t>((i + 1) % poly.n)];
    twice += a.x * b.y - b.x * a.y;
  }
  return 0.5 * std::abs(twice);
}

}  // namespace

RenderedBoard RenderCheckerboard(const CheckerboardSettings& s) {
  const int nx = s.board.inner_corners.width, ny = s.board.inner_corners.height;
  if (!(s.mm_per_px > 0) || !(s.board.square_mm > 0) || nx < 1 || ny < 1)
    throw InputError("checkerboard render: scale, square size and corner counts must be positive");
  const CameraGeometry camera(s.size, s.roll_deg, s.k1);
  const double square_px = s.board.square_mm / s.mm_per_px;
  // Board coordinates in squares: inner corner (ix, iy) at (ix, iy); squares span [-1, nx] x
  // [-1, ny], the white margin one square more.
  auto colour = [&](int i, int j) {
    if (i >= -1 && i < nx && j >= -1 && j < ny) return (i + j) % 2 == 0 ? kBlack : kWhite;
    if (i >= -2 && i <= nx && j >= -2 && j <= ny) return kWhite;
    return kBackground;
  };
  // Pixel corners mapped to the board once (each is shared by four pixels).
  const int w = s.size.width, h = s.size.height;
  std::vector<cv::Point2d> grid(static_cast<std::size_t>(w + 1) * static_cast<std::size_t>(h + 1));
  auto at = [&](int u, int v) -> cv::Point2d& {
    return grid[static_cast<std::size_t>(v) * static_cast<std::size_t>(w + 1) +
                static_cast<std::size_t>(u)];
  };
  for (int v = 0; v <= h; ++v)
    for (int u = 0; u <= w; ++u) {
      const cv::Point2d ideal = camera.ToIdeal({u - 0.5, v - 0.5});
      at(u, v) = (ideal - s.origin_px) / square_px;
    }
  cv::Mat frame(s.size, CV_64F);
  for (int v = 0; v < h; ++v) {
    double* out = frame.ptr<double>(v);
    for (int u = 0; u < w; ++u) {
      Polygon quad;
      quad.n = 4;
      quad.p[0] = at(u, v);
      quad.p[1] = at(u + 1, v);
      quad.p[2] = at(u + 1, v + 1);
      quad.p[3] = at(u, v + 1);
      double x0 = quad.p[0].x, x1 = x0, y0 = quad.p[0].y, y1 = y0;
      for (int k = 1; k < 4; ++k) {
        x0 = std::min(x0, quad.p[static_cast<std::size_t>(k)].x);
        x1 = std::max(x1, quad.p[static_cast<std::size_t>(k)].x);
        y0 = std::min(y0, quad.p[static_cast<std::size_t>(k)].y);
        y1 = std::max(y1, quad.p[static_cast<std::size_t>(k)].y);
      }
      const int i0 = static_cast<int>(std::floor(x0)), i1 = static_cast<int>(std::floor(x1));
      const int j0 = static_cast<int>(std::floor(y0)), j1 = static_cast<int>(std::floor(y1));
      if (i0 == i1 && j0 == j1) {
        out[u] = colour(i0, j0);
        continue;
      }
      double sum = 0;
      for (int j = j0; j <= j1; ++j) {
        const Polygon row = ClipHalfPlane(ClipHalfPlane(quad, 1, j, -1.0), 1, j + 1, 1.0);
        for (int i = i0; i <= i1; ++i) {
          const Polygon cell = ClipHalfPlane(ClipHalfPlane(row, 0, i, -1.0), 0, i + 1, 1.0);
          if (cell.n >= 3) sum += Area(cell) * colour(i, j);
        }
      }
      out[u] = sum / Area(quad);
    }
  }
  if (s.blur_sigma_px > 0) cv::GaussianBlur(frame, frame, cv::Size(0, 0), s.blur_sigma_px);
  frame *= 255.0;
  if (s.noise_sigma > 0) {
    std::mt19937 rng(s.seed * 7919u + 29u);
    std::normal_distribution<double> normal(0.0, s.noise_sigma);
    for (int v = 0; v < h; ++v) {
      double* p = frame.ptr<double>(v);
      for (int u = 0; u < w; ++u) p[u] += normal(rng);
    }
  }
  RenderedBoard out;
  frame.convertTo(out.image, CV_8U);  // rounds and saturates
  for (int iy = 0; iy < ny; ++iy)
    for (int ix = 0; ix < nx; ++ix)
      out.corners.push_back(camera.ToImage(s.origin_px + cv::Point2d(ix, iy) * square_px));
  return out;
}

}  // namespace silotwin::vision
