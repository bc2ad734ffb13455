#include "scene.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include <opencv2/imgproc.hpp>

namespace silotwin::vision::scene {

cv::Mat IdealImage(const cv::Mat& gray, double full, const CameraGeometry& camera) {
  cv::Mat f;
  gray.convertTo(f, CV_32F, 1.0 / full);
  if (camera.is_identity()) return f;
  cv::Mat map_x(gray.size(), CV_32F), map_y(gray.size(), CV_32F);
  for (int y = 0; y < gray.rows; ++y)
    for (int x = 0; x < gray.cols; ++x) {
      const cv::Point2d p = camera.ToImage({static_cast<double>(x), static_cast<double>(y)});
      map_x.at<float>(y, x) = static_cast<float>(p.x);
      map_y.at<float>(y, x) = static_cast<float>(p.y);
    }
  cv::Mat ideal;
  cv::remap(f, ideal, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  return ideal;
}

namespace {

// Signed vertical gradient between rows y and y + 1, summed over 3 rows (a face within a row of
// either side, or slanted by a small unknown roll, is caught whole) and averaged over 7 columns
// (grain texture, whose gradient changes sign every few pixels, averages out; a face does not).
cv::Mat SmoothedVerticalGradient(const cv::Mat& ideal) {
  cv::Mat g = ideal.rowRange(1, ideal.rows) - ideal.rowRange(0, ideal.rows - 1);
  cv::Mat s;
  cv::boxFilter(g, s, CV_32F, cv::Size(7, 3), cv::Point(-1, -1), false, cv::BORDER_REPLICATE);
  return s / 7.0f;
}

double RobustNoise(const cv::Mat& g) {
  std::vector<float> v;
  v.reserve(g.total() / 4 + 1);
  for (int y = 0; y < g.rows; y += 2)
    for (int x = 0; x < g.cols; x += 2) v.push_back(std::abs(g.at<float>(y, x)));
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return 1.4826 * v[v.size() / 2];
}

}  // namespace

std::vector<Segment> HorizontalSegments(const cv::Mat& ideal, const SegmentParams& p) {
  const cv::Rect region = p.region & cv::Rect(0, 0, ideal.cols, ideal.rows - 1);
  std::vector<Segment> out;
  if (region.width < p.min_length || region.height < 4) return out;
  const cv::Mat g = SmoothedVerticalGradient(ideal)(region);
  // 5 robust noise levels of the smoothed gradient, and at least 2 % of full scale (a face of
  // the piston has tens of percent; sensor noise alone never makes a long run above this)
  const float threshold = static_cast<float>(std::max(5.0 * RobustNoise(g), 0.02));
  for (int y = 0; y < g.rows; ++y) {
    const float* row = g.ptr<float>(y);
    for (int sign : {1, -1}) {
      int start = -1, last = -1;
      double sum = 0;
      auto close = [&] {
        const int len = last - start + 1;
        if (start >= 0 && len >= p.min_length && len <= p.max_length)
          out.push_back({y + region.y, start + region.x, last + 1 + region.x, sum / len});
        start = -1, sum = 0;
      };
      for (int x = 0; x < g.cols; ++x) {
        const float v = static_cast<float>(sign) * row[x];
        if (v > threshold) {
          if (start < 0) start = x;
          last = x;
        } else if (start >= 0 && x - last > p.max_gap) {
          close();
        }
        if (start >= 0) sum += std::max(0.0f, v);
      }
      if (start >= 0) close();
    }
  }
  // Keep the strongest of segments that overlap within 2 rows (the 3-row sum repeats a face).
  std::sort(out.begin(), out.end(),
            [](const Segment& a, const Segment& b) { return a.strength > b.strength; });
  std::vector<Segment> kept;
  for (const Segment& s : out) {
    const bool repeated = std::any_of(kept.begin(), kept.end(), [&](const Segment& k) {
      const int overlap = std::min(k.x1, s.x1) - std::max(k.x0, s.x0);
      return std::abs(k.row - s.row) <= 2 && overlap > s.length() / 2;
    });
    if (!repeated) kept.push_back(s);
  }
  return kept;
}

namespace {
// A line of the background or a shelf continues beside the tube (seen through it or past it); a
// face of the piston ends at the tube's walls.
bool ContinuesBeside(const Segment& s, const std::vector<Segment>& segments) {
  const double reach = 0.5 * s.length();
  return std::any_of(segments.begin(), segments.end(), [&](const Segment& o) {
    if (&o == &s || std::abs(o.row - s.row) > 1) return false;
    const double gap = o.x0 >= s.x1 ? o.x0 - s.x1 : s.x0 - o.x1;
    return gap >= 0 && gap <= reach;
  });
}
}  // namespace

std::optional<PistonGuess> FindPistonBlock(const std::vector<Segment>& segments,
                                           const PistonShape& shape) {
  std::vector<const Segment*> faces;
  for (const Segment& s : segments)
    if (!ContinuesBeside(s, segments)) faces.push_back(&s);
  std::vector<PistonGuess> pairs;
  for (const Segment* pa : faces)
    for (const Segment* pb : faces) {
      const Segment &a = *pa, &b = *pb;
      const int sep = b.row - a.row;
      if (sep < 4) continue;
      const int overlap = std::min(a.x1, b.x1) - std::max(a.x0, b.x0);
      const int longer = std::max(a.length(), b.length());
      if (overlap < 0.75 * longer) continue;
      const double width = 0.5 * (a.length() + b.length());
      if (std::abs(a.centre() - b.centre()) > 0.1 * width) continue;
      if (shape.height_px) {
        if (std::abs(sep - *shape.height_px) > std::max(3.0, 0.04 * *shape.height_px)) continue;
        if (shape.width_px && (width < 0.7 * *shape.width_px || width > 1.15 * *shape.width_px))
          continue;
      } else if (sep / width < shape.aspect / 1.35 || sep / width > 1.15 * shape.aspect) {
        // the faces are seen through the glass walls too: up to the tube's outer diameter wide
        continue;
      }
      const double axis = 0.5 * (a.centre() + b.centre());
      if (shape.axis_x && std::abs(axis - *shape.axis_x) > 0.15 * width) continue;
      if (shape.bottom_row && std::abs(b.row + 0.5 - *shape.bottom_row) > 12) continue;
      // the faces' contrast first: a piston stands out of its surroundings
      pairs.push_back({a, b, axis, width, std::min(a.strength, b.strength) * std::sqrt(overlap)});
    }
  if (pairs.empty()) return std::nullopt;
  const double best = std::max_element(pairs.begin(), pairs.end(), [](auto& x, auto& y) {
                        return x.score < y.score;
                      })->score;
  // An overweight of the piston's proportions (a stack of disks) sits on it: of the strong
  // pairs, the lowest is the piston.
  std::optional<PistonGuess> pick;
  for (const PistonGuess& g : pairs)
    if (g.score >= 0.5 * best && (!pick || g.bottom.row > pick->bottom.row)) pick = g;
  return pick;
}

namespace {

// Mean horizontal variation |I(x+1) - I(x)| over rows [r0, r1) of the band: the grains' texture.
double Texture(const cv::Mat& ideal, int r0, int r1, int x0, int x1) {
  r0 = std::max(r0, 0), r1 = std::min(r1, ideal.rows);
  x0 = std::max(x0, 0), x1 = std::min(x1, ideal.cols - 1);
  double s = 0;
  int n = 0;
  for (int y = r0; y < r1; ++y)
    for (int x = x0; x < x1; ++x, ++n)
      s += std::abs(ideal.at<float>(y, x + 1) - ideal.at<float>(y, x));
  return n ? s / n : 0.0;
}

// Sub-pixel row of the edge near `row` on the mean of columns [x0, x1): the peak of the forward
// differences (sign `sign`), by a parabola through the largest and its neighbours.
double GradientPeak(const cv::Mat& ideal, int row, int x0, int x1, int sign) {
  const int r0 = row - 6, r1 = row + 8;
  if (r0 < 0 || r1 >= ideal.rows || x1 <= x0) return std::nan("");
  std::vector<double> p;
  for (int y = r0; y < r1; ++y) p.push_back(cv::mean(ideal.row(y).colRange(x0, x1))[0]);
  int k = -1;
  double best = 0;
  for (int i = 3; i + 4 < static_cast<int>(p.size()); ++i) {  // within 3 rows of `row`
    const double d = sign * (p[static_cast<std::size_t>(i + 1)] - p[static_cast<std::size_t>(i)]);
    if (d > best) best = d, k = i;
  }
  if (k < 1) return std::nan("");
  auto g = [&](int i) {
    return sign * (p[static_cast<std::size_t>(i + 1)] - p[static_cast<std::size_t>(i)]);
  };
  const double gl = g(k - 1), gc = g(k), gr = g(k + 1);
  const double den = gl - 2 * gc + gr;
  const double d = den < 0 ? std::clamp(0.5 * (gl - gr) / den, -0.5, 0.5) : 0.0;
  return r0 + k + 0.5 + d;
}

}  // namespace

std::optional<BaseEdge> FindBasePlate(const cv::Mat& ideal, const std::vector<Segment>& segments,
                                      const PistonGuess& piston, double band_half_px) {
  const int bx0 = static_cast<int>(piston.axis_x - band_half_px);
  const int bx1 = static_cast<int>(piston.axis_x + band_half_px);
  // the grains' texture just below the piston, where the column surely is
  const double column = Texture(ideal, piston.bottom.row + 4, piston.bottom.row + 16, bx0, bx1);
  const Segment* pick = nullptr;
  const Segment* fallback = nullptr;
  for (const Segment& s : segments) {
    if (s.row <= piston.bottom.row + 3) continue;
    if (s.length() < 1.1 * piston.width_px) continue;
    if (!(s.x0 < piston.axis_x && piston.axis_x < s.x1)) continue;
    if (!fallback || s.row < fallback->row) fallback = &s;
    // the column's grains reach the plate; a clamp's lower edge or the plate's own lower edge
    // have no grains above them
    const double above = Texture(ideal, s.row - 6, s.row, bx0, bx1);
    const double below = Texture(ideal, s.row + 2, s.row + 8, bx0, bx1);
    if (above > 0.5 * column && below < 0.5 * above && (!pick || s.row > pick->row)) pick = &s;
  }
  if (!pick) pick = fallback;
  if (!pick) return std::nullopt;
  // the plate's top edge is where the column ends: the first of the edges a bright chamfer or
  // the plate's texture make within a few rows
  for (const Segment& s : segments)
    if (s.row < pick->row && s.row >= pick->row - 4 && s.length() >= 1.1 * piston.width_px &&
        s.x0 < piston.axis_x && piston.axis_x < s.x1)
      pick = &s;
  const int sign = [&] {
    const int r = pick->row;
    const double up = cv::mean(ideal.row(std::max(0, r - 2)).colRange(pick->x0, pick->x1))[0];
    const double down =
        cv::mean(ideal.row(std::min(ideal.rows - 1, r + 3)).colRange(pick->x0, pick->x1))[0];
    return down > up ? 1 : -1;
  }();
  BaseEdge b;
  b.x0 = pick->x0, b.x1 = pick->x1;
  const int mid = (pick->x0 + pick->x1) / 2;
  const double all = GradientPeak(ideal, pick->row, pick->x0, pick->x1, sign);
  const double left = GradientPeak(ideal, pick->row, pick->x0, mid, sign);
  const double right = GradientPeak(ideal, pick->row, mid, pick->x1, sign);
  if (!std::isfinite(all)) return std::nullopt;
  b.row = all;
  // the halves' disagreement, and the peak's interpolation bias (up to 0.1 px measured on
  // plates with a bright chamfer)
  const double spread =
      std::isfinite(left) && std::isfinite(right) ? 0.5 * std::abs(left - right) : 0.1;
  b.sigma = std::hypot(spread, 0.1);
  return b;
}

}  // namespace silotwin::vision::scene
