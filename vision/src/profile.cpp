#include "silotwin/vision/profile.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/core.hpp>

namespace silotwin::vision {

ProfileSampler::ProfileSampler(const CameraGeometry& camera, double axis_x_px, int half_width_px,
                               int row_begin, int row_end)
    : row_begin_(row_begin),
      row_end_(std::max(row_begin, row_end)),
      columns_(2 * half_width_px + 1) {
  const cv::Size size = camera.image_size();
  image_cols_ = size.width;
  taps_.resize(static_cast<std::size_t>(row_end_ - row_begin_) *
               static_cast<std::size_t>(columns_));
  std::size_t i = 0;
  for (int y = row_begin_; y < row_end_; ++y)
    for (int j = -half_width_px; j <= half_width_px; ++j, ++i) {
      const cv::Point2d p = camera.ToImage({axis_x_px + j, static_cast<double>(y)});
      const double fx = std::floor(p.x), fy = std::floor(p.y);
      Tap tap{-1, 0, 0};
      if (fx >= 0 && fy >= 0 && fx + 1 < size.width && fy + 1 < size.height) {
        tap.offset = static_cast<int>(fy) * size.width + static_cast<int>(fx);
        tap.wx = static_cast<float>(p.x - fx);
        tap.wy = static_cast<float>(p.y - fy);
      } else if (fx >= 0 && fy >= 0 && p.x == fx && p.y == fy && fx < size.width &&
                 fy < size.height) {
        tap.offset = static_cast<int>(fy) * size.width + static_cast<int>(fx);  // last row/col
      }
      taps_[i] = tap;
    }
}

namespace {

template <typename Pixel>
double BandMean(const Pixel* data, int cols, const SampleTap* taps, int n) {
  float sum = 0;
  for (int j = 0; j < n; ++j) {
    const SampleTap& t = taps[j];
    if (t.offset < 0) return std::numeric_limits<double>::quiet_NaN();
    const Pixel* p = data + t.offset;
    if (t.wx == 0.0f && t.wy == 0.0f) {
      sum += static_cast<float>(p[0]);
      continue;
    }
    const float top =
        static_cast<float>(p[0]) + t.wx * (static_cast<float>(p[1]) - static_cast<float>(p[0]));
    const float bottom = static_cast<float>(p[cols]) +
                         t.wx * (static_cast<float>(p[cols + 1]) - static_cast<float>(p[cols]));
    sum += top + t.wy * (bottom - top);
  }
  return static_cast<double>(sum) / n;
}

}  // namespace

std::vector<double> ProfileSampler::Sample(const cv::Mat& gray, int begin, int end) const {
  begin = std::max(begin, row_begin_);
  end = std::min(end, row_end_);
  std::vector<double> out(static_cast<std::size_t>(std::max(0, end - begin)));
  CV_Assert(gray.isContinuous() && gray.cols == image_cols_);
  for (int y = begin; y < end; ++y) {
    const Tap* taps = taps_.data() + static_cast<std::size_t>(y - row_begin_) * columns_;
    out[static_cast<std::size_t>(y - begin)] =
        gray.depth() == CV_16U ? BandMean(gray.ptr<std::uint16_t>(), gray.cols, taps, columns_)
                               : BandMean(gray.ptr<std::uint8_t>(), gray.cols, taps, columns_);
  }
  return out;
}

// ---- cubic B-spline (Unser's recursive prefilter, mirror boundaries) ----

CubicSpline::CubicSpline(std::vector<double> s, double origin, double spacing)
    : origin_(origin), spacing_(spacing) {
  const double z = std::sqrt(3.0) - 2.0;
  const std::size_t n = s.size();
  if (n >= 2) {
    // causal init: sum z^k s_k (truncated where z^k < 1e-12)
    double sum = s[0], zk = z;
    for (std::size_t k = 1; k < n && std::abs(zk) > 1e-12; ++k, zk *= z) sum += zk * s[k];
    s[0] = sum;
    for (std::size_t k = 1; k < n; ++k) s[k] += z * s[k - 1];
    s[n - 1] = (z / (z * z - 1.0)) * (s[n - 1] + z * s[n - 2]);
    for (std::size_t k = n - 1; k-- > 0;) s[k] = z * (s[k + 1] - s[k]);
    for (double& c : s) c *= 6.0;
  }
  coefficients_ = std::move(s);
  UpdatePrefix();
}

void CubicSpline::UpdatePrefix() {
  prefix_.assign(coefficients_.size() + 1, 0.0);
  for (std::size_t k = 0; k < coefficients_.size(); ++k)
    prefix_[k + 1] = prefix_[k] + coefficients_[k];
}

namespace {
inline void Bspline3(double t, double w[4], double dw[4]) {
  // weights of coefficients k-1, k, k+1, k+2 at fractional position t in [0, 1)
  const double t2 = t * t, t3 = t2 * t, u = 1.0 - t;
  w[0] = u * u * u / 6.0;
  w[1] = (3 * t3 - 6 * t2 + 4) / 6.0;
  w[2] = (-3 * t3 + 3 * t2 + 3 * t + 1) / 6.0;
  w[3] = t3 / 6.0;
  dw[0] = -u * u / 2.0;
  dw[1] = (9 * t2 - 12 * t) / 6.0;
  dw[2] = (-9 * t2 + 6 * t + 3) / 6.0;
  dw[3] = t2 / 2.0;
}
}  // namespace

static double Eval(const std::vector<double>& c, double x, bool derivative) {
  const int n = static_cast<int>(c.size());
  if (n == 0) return 0;
  const double fk = std::floor(x);
  const int k = static_cast<int>(fk);
  double w[4], dw[4];
  Bspline3(x - fk, w, dw);
  double v = 0;
  for (int i = 0; i < 4; ++i) {
    int idx = k - 1 + i;  // mirror boundary
    if (idx < 0) idx = -idx;
    if (idx >= n) idx = 2 * (n - 1) - idx;
    idx = std::clamp(idx, 0, n - 1);
    v += (derivative ? dw[i] : w[i]) * c[static_cast<std::size_t>(idx)];
  }
  return v;
}

CubicSpline CubicSpline::FromCoefficients(std::vector<double> coefficients, double origin,
                                          double spacing) {
  CubicSpline s;
  s.coefficients_ = std::move(coefficients);
  s.origin_ = origin;
  s.spacing_ = spacing;
  s.UpdatePrefix();
  return s;
}

namespace {
// Integral of the centred cubic B-spline basis from -2 to t (0 below -2, 1 above 2).
inline double IntegratedBspline3(double t) {
  if (t <= -2) return 0;
  if (t >= 2) return 1;
  if (t <= -1) {
    const double u = (2 + t) * (2 + t);
    return u * u / 24;
  }
  if (t >= 1) {
    const double u = (2 - t) * (2 - t);
    return 1 - u * u / 24;
  }
  const double t2 = t * t;
  return 0.5 + t * (2.0 / 3.0 - t2 / 3.0) + (t < 0 ? -1 : 1) * t2 * t2 / 8;
}
}  // namespace

double CubicSpline::Antiderivative(double u) const {
  const int n = static_cast<int>(coefficients_.size());
  const int k = static_cast<int>(std::floor(u));
  double v = prefix_[static_cast<std::size_t>(std::clamp(k - 1, 0, n))];
  for (int j = std::max(0, k - 1); j <= std::min(n - 1, k + 2); ++j)
    v += coefficients_[static_cast<std::size_t>(j)] * IntegratedBspline3(u - j);
  return v;
}

bool CubicSpline::has_exact_mean(double a, double b) const {
  // Coefficients beyond the ends are mirrored by value(); their integral is not kept.
  const double ua = (a - origin_) / spacing_, ub = (b - origin_) / spacing_;
  return ua >= 1 && ub <= static_cast<double>(coefficients_.size()) - 2 && ub > ua;
}

double CubicSpline::mean(double a, double b) const {
  if (!has_exact_mean(a, b)) return std::numeric_limits<double>::quiet_NaN();
  const double ua = (a - origin_) / spacing_, ub = (b - origin_) / spacing_;
  return (Antiderivative(ub) - Antiderivative(ua)) / (ub - ua);
}

CubicSpline FitCubicSpline(const std::vector<double>& x, const std::vector<double>& v, double begin,
                           double end, double spacing, double smoothing,
                           const std::vector<double>* blur_rows) {
  // Coefficients k = 0..n-1 at origin + k * spacing, two knots beyond [begin, end] on each side,
  // so that no sample's four basis functions reach the mirrored boundary.
  double max_blur = 0;
  if (blur_rows)
    for (double L : *blur_rows) max_blur = std::max(max_blur, L);
  // A sample touches coefficients k-1..k+2 (band 3), plus the knots its blur box spans; the
  // knots beyond [begin, end] also cover the boxes of the outermost samples.
  const int reach = static_cast<int>(std::ceil(0.5 * max_blur / spacing));
  const double origin = begin - (2 + reach) * spacing;
  const int n = static_cast<int>(std::ceil((end - origin) / spacing)) + 3 + reach;
  const int band = 3 + 2 * reach;
  std::vector<double> A(static_cast<std::size_t>(n) * (band + 1), 0.0),
      b(static_cast<std::size_t>(n), 0.0);
  auto a = [&](int i, int j) -> double& {  // lower band, j <= i
    return A[static_cast<std::size_t>(i) * (band + 1) + static_cast<std::size_t>(i - j)];
  };
  int used = 0;
  std::vector<double> row(static_cast<std::size_t>(band + 1));
  for (std::size_t s = 0; s < x.size(); ++s) {
    if (!std::isfinite(x[s]) || !std::isfinite(v[s]) || x[s] < begin || x[s] > end) continue;
    // the sample's design row: basis weights averaged over its blur box
    const BoxBlur box(blur_rows ? (*blur_rows)[s] : 0.0);
    const int first = static_cast<int>(std::floor((x[s] - origin) / spacing)) - 1 - reach;
    std::fill(row.begin(), row.end(), 0.0);
    const double u = (x[s] - origin) / spacing;
    if (box.length() > 0) {
      // each basis function integrated exactly over the box (the knots beyond [begin, end]
      // keep every box inside the coefficients)
      const double half = 0.5 * box.length() / spacing, ua = u - half, ub = u + half;
      for (int j = static_cast<int>(std::floor(ua)) - 1; j <= static_cast<int>(std::floor(ub)) + 2;
           ++j)
        row[static_cast<std::size_t>(j - first)] =
            (IntegratedBspline3(ub - j) - IntegratedBspline3(ua - j)) / (ub - ua);
    } else {
      const double fk = std::floor(u);
      const int k = static_cast<int>(fk);
      double w[4], dw[4];
      Bspline3(u - fk, w, dw);
      for (int i = 0; i < 4; ++i) row[static_cast<std::size_t>(k - 1 + i - first)] = w[i];
    }
    for (int i = 0; i <= band; ++i) {
      const double ri = row[static_cast<std::size_t>(i)];
      if (ri == 0) continue;
      b[static_cast<std::size_t>(first + i)] += ri * v[s];
      for (int j = 0; j <= i; ++j) a(first + i, first + j) += ri * row[static_cast<std::size_t>(j)];
    }
    ++used;
  }
  // Second-difference penalty lambda sum (c[k-1] - 2 c[k] + c[k+1])^2 (D^T D has band 2).
  const double lambda = smoothing * std::max(1.0, static_cast<double>(used)) / n;
  for (int k = 1; k + 1 < n; ++k) {
    const int idx[3] = {k - 1, k, k + 1};
    const double d[3] = {1, -2, 1};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j <= i; ++j) a(idx[i], idx[j]) += lambda * d[i] * d[j];
  }
  for (int k = 0; k < n; ++k) a(k, k) += 1e-12 * (1.0 + lambda);  // keeps empty ends definite
  // Banded Cholesky L L^T, then the two triangular solves.
  for (int i = 0; i < n; ++i) {
    for (int j = std::max(0, i - band); j <= i; ++j) {
      double sum = a(i, j);
      for (int k = std::max(0, i - band); k < j; ++k) sum -= a(i, k) * a(j, k);
      a(i, j) = i == j ? std::sqrt(std::max(sum, 1e-300)) : sum / a(j, j);
    }
  }
  for (int i = 0; i < n; ++i) {
    double sum = b[static_cast<std::size_t>(i)];
    for (int k = std::max(0, i - band); k < i; ++k) sum -= a(i, k) * b[static_cast<std::size_t>(k)];
    b[static_cast<std::size_t>(i)] = sum / a(i, i);
  }
  for (int i = n - 1; i >= 0; --i) {
    double sum = b[static_cast<std::size_t>(i)];
    for (int k = i + 1; k <= std::min(n - 1, i + band); ++k)
      sum -= a(k, i) * b[static_cast<std::size_t>(k)];
    b[static_cast<std::size_t>(i)] = sum / a(i, i);
  }
  return CubicSpline::FromCoefficients(std::move(b), origin, spacing);
}

double CubicSpline::value(double x) const {
  return Eval(coefficients_, (x - origin_) / spacing_, false);
}
double CubicSpline::derivative(double x) const {
  return Eval(coefficients_, (x - origin_) / spacing_, true) / spacing_;
}

// ---- registration ----

BoxBlur::BoxBlur(double length) : length_(std::max(0.0, length)) {
  // Under a thousandth of a row the box changes a value by L^2 s'' / 24 < 1e-7 s'': sharp (and
  // the exact mean's difference quotient would be rounding noise).
  if (length_ < 1e-3) length_ = 0;
  points_ = std::max(1, static_cast<int>(std::ceil(length_ / 0.25)));
}
double BoxBlur::Value(const CubicSpline& s, double x) const {
  if (length_ == 0) return s.value(x);
  if (s.has_exact_mean(x - 0.5 * length_, x + 0.5 * length_))
    return s.mean(x - 0.5 * length_, x + 0.5 * length_);
  double v = 0;  // near the ends: midpoint rule over the mirrored spline
  for (int j = 0; j < points_; ++j) v += s.value(x + ((j + 0.5) / points_ - 0.5) * length_);
  return v / points_;
}
double BoxBlur::Derivative(const CubicSpline& s, double x) const {
  if (length_ == 0) return s.derivative(x);
  // d/dx of the box mean: the ends' difference over the length, exact for the value above
  if (s.has_exact_mean(x - 0.5 * length_, x + 0.5 * length_))
    return (s.value(x + 0.5 * length_) - s.value(x - 0.5 * length_)) / length_;
  double v = 0;
  for (int j = 0; j < points_; ++j) v += s.derivative(x + ((j + 0.5) / points_ - 0.5) * length_);
  return v / points_;
}

namespace {

// What one registration reads: the reference (averaged over the frame's motion blur, a box of
// blur_rows centred on the mid-exposure position) over rows [first, last], and the current
// profile (sample k at row origin + k).
struct RegistrationProblem {
  const CubicSpline& reference;
  double first, last;
  const std::vector<double>& current;
  double origin;
  BoxBlur blur;
  int n() const { return static_cast<int>(current.size()); }
  double span() const { return last - first; }
  double cur(int k) const { return current[static_cast<std::size_t>(k)]; }
  double ref_value(double x) const { return blur.Value(reference, x); }
  double ref_slope(double x) const { return blur.Derivative(reference, x); }
  // Rows of `current` that see reference rows [first, last] at shift d.
  void rows_for(double d, int& k0, int& k1) const {
    k0 = std::max(0, static_cast<int>(std::ceil(first + d - origin)));
    k1 = std::min(n() - 1, static_cast<int>(std::floor(last + d - origin)));
  }
};

// The registration model of one row (RegistrationParams): at ideal image row y, reference row
// x = y - d,
//   m = (a + t u) R(x) + b + c_t U_top(x) + c_b U_bot(x),
// R the reference (averaged over the frame's motion blur), U_top / U_bot the share of the row
// beyond the top / bottom face (a blurred pixel step), u the row's place in the window (-1/2 .. 1/2) and t the gain tilt. c_t, c_b and t are zero unless
// fitted.
class WindowModel {
 public:
  // the coefficients: d, a, b, c_t, c_b, t
  static constexpr int kParams = 6;
  using Coefficients = cv::Vec<double, kParams>;

  WindowModel(const CubicSpline* reference, double first, double last, const RegistrationParams& p)
      : reference_(reference),
        blur_(p.blur_rows),
        top_(p.top_face),
        bottom_(p.bottom_face),
        free_top_(p.free_top_level),
        free_bottom_(p.free_bottom_level),
        sigma_(std::hypot(p.face_sigma, p.blur_rows / std::sqrt(12.0))),
        centre_(0.5 * (first + last)),
        span_(last - first) {}

  static Coefficients Of(const Registration& r) {
    return {r.shift, r.gain, r.offset, r.level_top, r.level_bottom, r.tilt};
  }
  // m at image row y; J (optional): dm/dx (= -dm/dd) and dm/d(a, b, c_t, c_b, t)
  double Value(const Coefficients& c, double y, double* J = nullptr) const {
    const double x = y - c[0];
    const bool top = free_top_ || c[3] != 0, bottom = free_bottom_ || c[4] != 0;
    const double ut = top ? Beyond(top_ - x) : 0.0, ub = bottom ? Beyond(x - bottom_) : 0.0;
    const double u = (x - centre_) / span_, gain = c[1] + c[5] * u;
    const double body = blur_.Value(*reference_, x);
    if (J) {
      J[0] = gain * blur_.Derivative(*reference_, x) + c[5] * body / span_;
      if (top) J[0] -= c[3] * Slope(top_ - x);
      if (bottom) J[0] += c[4] * Slope(x - bottom_);
      J[1] = body, J[2] = 1, J[3] = ut, J[4] = ub, J[5] = u * body;
    }
    return gain * body + c[2] + c[3] * ut + c[4] * ub;
  }
  // the inverse for R(x): an observed v at row y in the reference's terms
  double ToReference(const Coefficients& c, double y, double v) const {
    const double x = y - c[0];
    const double ut = c[3] != 0 ? Beyond(top_ - x) : 0.0,
                 ub = c[4] != 0 ? Beyond(x - bottom_) : 0.0;
    const double gain = c[1] + c[5] * (x - centre_) / span_;
    return (v - c[2] - c[3] * ut - c[4] * ub) / gain;
  }

 private:
  // the share of a row whose centre is t rows beyond a face (0 for an unknown face), and its
  // slope: the blurred step's value at the pixel's two ends
  double Beyond(double t) const { return std::isfinite(t) ? PixelBlurredStep(t, sigma_) : 0.0; }
  double Slope(double t) const {
    if (!std::isfinite(t)) return 0.0;
    const double k = 1 / (sigma_ * std::sqrt(2.0));
    return 0.5 * (std::erfc(-(t + 0.5) * k) - std::erfc(-(t - 0.5) * k));
  }
  const CubicSpline* reference_;
  BoxBlur blur_;
  double top_, bottom_;
  bool free_top_, free_bottom_;  // the levels' terms are evaluated only where fitted (or set)
  double sigma_, centre_, span_;
};

struct RegistrationStart {
  double d = 0, gain = 1, offset = 0;
  double correlation = std::numeric_limits<double>::quiet_NaN();
};

std::optional<RegistrationStart> SearchStart(const RegistrationProblem& pr, double predicted_shift,
                                             int search_radius) {
  const double span = pr.span(), current_origin = pr.origin;
  auto cur = [&](int k) { return pr.cur(k); };
  auto ref_value = [&](double x) { return pr.ref_value(x); };
  auto rows_for = [&](double d, int& k0, int& k1) { pr.rows_for(d, k0, k1); };
  double best_d = predicted_shift, best_gain = 1, best_offset = 0;
  // The best normalised cross-correlation near the prediction, in whole rows and then in quarter
  // rows around the best: the Gauss-Newton start is then within 1/8 row, inside the
  // robust weights' reach even for a sharp face.
  double best_score = -2;
  auto try_shift = [&](double d) {
    int k0, k1;
    rows_for(d, k0, k1);
    if (k1 - k0 < 0.8 * span) return;
    double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
    int m = 0;
    for (int k = k0; k <= k1; ++k) {
      const double y = cur(k), x = ref_value(current_origin + k - d);
      if (!std::isfinite(y)) continue;
      sx += x, sy += y, sxx += x * x, syy += y * y, sxy += x * y, ++m;
    }
    if (m < 4) return;
    const double cov = sxy - sx * sy / m, vx = sxx - sx * sx / m, vy = syy - sy * sy / m;
    const double score = vx > 0 && vy > 0 ? cov / std::sqrt(vx * vy) : -1;
    if (score > best_score) {
      best_score = score, best_d = d;
      best_gain = vx > 0 ? cov / vx : 1.0;
      best_offset = (sy - best_gain * sx) / m;
    }
  };
  for (int s = -search_radius; s <= search_radius; ++s) try_shift(predicted_shift + s);
  const double coarse = best_d;
  for (int q = -3; q <= 3; ++q)
    if (q != 0) try_shift(coarse + 0.25 * q);

  if (best_score <= -2) return std::nullopt;
  return RegistrationStart{best_d, best_gain, best_offset, best_score};
}

std::optional<RegistrationStart> DirectStart(const RegistrationProblem& pr,
                                             double predicted_shift) {
  const double current_origin = pr.origin;
  auto cur = [&](int k) { return pr.cur(k); };
  auto ref_value = [&](double x) { return pr.ref_value(x); };
  double best_gain = 1, best_offset = 0;
  // No search: gain and offset from a straight-line fit at the prediction, refitted on the 70 %
  // best-fitting rows so that an occluder cannot skew the start.
  int k0, k1;
  pr.rows_for(predicted_shift, k0, k1);
  std::vector<std::pair<double, double>> xy;
  for (int k = k0; k <= k1; ++k) {
    const double y = cur(k), x = ref_value(current_origin + k - predicted_shift);
    if (std::isfinite(y)) xy.emplace_back(x, y);
  }
  if (xy.size() < 6) return std::nullopt;
  for (int round = 0; round < 2; ++round) {
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    for (auto [x, y] : xy) sx += x, sy += y, sxx += x * x, sxy += x * y;
    const double m = static_cast<double>(xy.size());
    const double vx = sxx - sx * sx / m;
    best_gain = vx > 0 ? (sxy - sx * sy / m) / vx : 1.0;
    best_offset = (sy - best_gain * sx) / m;
    if (round == 1) break;
    // the best-fitting 70 % (which, not in what order)
    const std::size_t keep = std::max<std::size_t>(6, xy.size() * 7 / 10);
    std::nth_element(xy.begin(), xy.begin() + static_cast<long>(keep - 1), xy.end(),
                     [&](const auto& a, const auto& b) {
                       return std::abs(a.second - best_gain * a.first - best_offset) <
                              std::abs(b.second - best_gain * b.first - best_offset);
                     });
    xy.resize(keep);
  }
  return RegistrationStart{predicted_shift, best_gain, best_offset};
}

}  // namespace

std::optional<Registration> Register(const CubicSpline& reference, double ref_first,
                                     double ref_last, const std::vector<double>& current,
                                     double current_origin, double predicted_shift,
                                     const RegistrationParams& params) {
  const RegistrationProblem pr{reference, ref_first,      ref_last,
                               current,   current_origin, BoxBlur(params.blur_rows)};
  auto cur = [&](int k) { return pr.cur(k); };
  auto rows_for = [&](double d, int& k0, int& k1) { pr.rows_for(d, k0, k1); };
  const double span = pr.span();
  // 1) the start: the best normalised cross-correlation near the prediction, or (no search) gain
  // and offset fitted at the prediction
  const auto start = params.search_radius > 0
                         ? SearchStart(pr, predicted_shift, params.search_radius)
                         : DirectStart(pr, predicted_shift);
  if (!start) return std::nullopt;
  const double best_d = start->d, best_gain = start->gain, best_offset = start->offset;
  const double correlation = start->correlation;

  // 2) Gauss-Newton on (d, a, b) -- and the levels beyond the faces and the gain tilt where they
  // are fitted -- with Tukey reweighting (IRLS).
  const WindowModel model(&reference, ref_first, ref_last, params);
  constexpr int kParams = WindowModel::kParams;
  bool fitted_term[kParams] = {
      true, true, true, params.free_top_level, params.free_bottom_level, params.gain_tilt};
  WindowModel::Coefficients coef(best_d, best_gain, best_offset, 0, 0, 0);
  Registration r;
  r.correlation = correlation;
  std::vector<double> res;
  double scale = 0;
  for (int it = 0; it < params.max_iterations; ++it) {
    int k0, k1;
    rows_for(coef[0], k0, k1);
    if (k1 - k0 < 0.6 * span) return std::nullopt;
    res.assign(static_cast<std::size_t>(k1 - k0 + 1), 0.0);
    for (int k = k0; k <= k1; ++k)
      res[static_cast<std::size_t>(k - k0)] = cur(k) - model.Value(coef, current_origin + k);
    // robust scale: 1.4826 MAD of the residuals (recomputed every iteration, floored)
    std::vector<double> absr;
    for (double v : res)
      if (std::isfinite(v)) absr.push_back(std::abs(v));
    if (absr.size() < 4) return std::nullopt;
    std::nth_element(absr.begin(), absr.begin() + static_cast<long>(absr.size() / 2), absr.end());
    // The floor keeps a near-perfect fit (clean video) from calling its own edges outliers.
    scale = std::max(1.4826 * absr[absr.size() / 2], params.noise_floor);
    const double c = params.tukey_c * (it < 3 ? 4.0 : 1.0);  // wide at first: far from the fit
    cv::Matx<double, kParams, kParams> A = cv::Matx<double, kParams, kParams>::zeros();
    cv::Vec<double, kParams> g = cv::Vec<double, kParams>::all(0.0);
    double wsum = 0, wres2 = 0, truncated2 = 0;
    int inliers = 0, used = 0;
    for (int k = k0; k <= k1; ++k) {
      const double e = res[static_cast<std::size_t>(k - k0)];
      if (!std::isfinite(e)) continue;
      ++used;
      const double u = e / (c * scale);
      truncated2 += std::min(e * e, c * scale * c * scale);
      if (std::abs(u) >= 1) continue;
      const double w = (1 - u * u) * (1 - u * u);
      ++inliers;
      double J[kParams];
      model.Value(coef, current_origin + k, J);
      for (int i = 0; i < kParams; ++i) {
        if (!fitted_term[i]) continue;
        g[i] += w * J[i] * e;
        for (int j = 0; j < kParams; ++j)
          if (fitted_term[j]) A(i, j) += w * J[i] * J[j];
      }
      wsum += w, wres2 += w * e * e;
    }
    if (inliers < 6) return std::nullopt;
    // A level beyond a face that less than half of one of the window's rows sees is not determined by
    // this frame (a face at the window's end): fitted, it runs away and takes the shift along.
    for (int i : {3, 4})
      if (fitted_term[i] && A(i, i) < 0.5) {
        fitted_term[i] = false, coef[i] = 0, g[i] = 0;
        for (int j = 0; j < kParams; ++j) A(i, j) = A(j, i) = 0;
      }
    // Parameters not fitted have zero rows and columns: a unit diagonal keeps A invertible.
    int fitted = 0;
    for (int i = 0; i < kParams; ++i)
      if (A(i, i) == 0)
        A(i, i) = 1;
      else
        ++fitted;
    cv::Vec<double, kParams> step;
    if (!cv::solve(A, g, step, cv::DECOMP_CHOLESKY)) return std::nullopt;
    // J[0] is dm/dx = -dm/dd: the shift moves against its step
    step[0] = -step[0];
    coef += step;
    r.iterations = it + 1;
    const double sigma2 = wres2 / std::max(1.0, wsum - fitted);
    const cv::Matx<double, kParams, kParams> cov = A.inv(cv::DECOMP_CHOLESKY) * sigma2;
    r.shift_sigma = std::sqrt(std::max(0.0, cov(0, 0)));
    r.residual_rms = std::sqrt(wres2 / std::max(1e-12, wsum));
    r.inlier_fraction = static_cast<double>(inliers) / std::max(1, used);
    r.truncated_rms = std::sqrt(truncated2 / std::max(1, used));
    if (std::abs(step[0]) > params.search_radius + 2.0) return std::nullopt;
    // 1e-4 row: two orders below the accuracy sought; more iterations only cost time
    if (std::abs(step[0]) < 1e-4 && it > 2) break;
  }
  r.shift = coef[0], r.gain = coef[1], r.offset = coef[2];
  r.level_top = coef[3], r.level_bottom = coef[4], r.tilt = coef[5];
  return r;
}

double ModelValue(const CubicSpline& reference, double ref_first, double ref_last,
                  const Registration& r, const RegistrationParams& params, double y) {
  return WindowModel(&reference, ref_first, ref_last, params).Value(WindowModel::Of(r), y);
}

double ToReference(double ref_first, double ref_last, const Registration& r,
                   const RegistrationParams& params, double y, double v) {
  return WindowModel(nullptr, ref_first, ref_last, params).ToReference(WindowModel::Of(r), y, v);
}

// For an area-sampled profile S integrated over pixels, sum_k (k + 1/2)(P[k+1] - P[k]) over a
// window with flat ends telescopes to the exact integral of the edge's derivative times position:
// the edge's centre plus the (zero) mean of a symmetric blur, whatever its width.
double EdgeCentroid(const std::vector<double>& p, int first, int last, double noise,
                    double* sigma) {
  first = std::max(first, 0);
  last = std::min(last, static_cast<int>(p.size()) - 1);
  if (last - first < 2) return std::numeric_limits<double>::quiet_NaN();
  double num = 0, den = 0;
  for (int k = first; k < last; ++k) {
    const double d = p[static_cast<std::size_t>(k + 1)] - p[static_cast<std::size_t>(k)];
    if (!std::isfinite(d)) return std::numeric_limits<double>::quiet_NaN();
    num += (k + 0.5) * d;
    den += d;
  }
  if (den == 0) return std::numeric_limits<double>::quiet_NaN();
  const double c = num / den;
  // A single edge's centroid lies between the first and the last difference; differences of both
  // signs that nearly cancel (texture, no edge) put it anywhere, even 1e16 rows away: no edge.
  if (!(c >= first + 0.5 && c <= last - 0.5)) return std::numeric_limits<double>::quiet_NaN();
  if (sigma) {
    // first-order propagation: dc/dP_j = -1/D inside, (c - first - 1/2)/D and (last - 1/2 - c)/D
    // at the ends
    const double inner = static_cast<double>(last - first - 1);
    const double a = c - first - 0.5, b = last - 0.5 - c;
    *sigma = noise * std::sqrt(inner + a * a + b * b) / std::abs(den);
  }
  return c;
}

double ProfileNoise(const std::vector<double>& p, int first, int last) {
  first = std::max(first, 1);
  last = std::min(last, static_cast<int>(p.size()) - 2);
  std::vector<double> d2;
  for (int k = first; k <= last; ++k) {
    const auto u = static_cast<std::size_t>(k);
    const double v = p[u + 1] - 2 * p[u] + p[u - 1];
    if (std::isfinite(v)) d2.push_back(std::abs(v));
  }
  if (d2.empty()) return 0;
  std::nth_element(d2.begin(), d2.begin() + static_cast<long>(d2.size() / 2), d2.end());
  return 1.4826 * d2[d2.size() / 2] / std::sqrt(6.0);
}

}  // namespace silotwin::vision

namespace silotwin::vision {

double EdgeMidCrossing(const std::vector<double>& s, double origin, double spacing, double near,
                       double inner, double outer) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const int n = static_cast<int>(s.size());
  auto index = [&](double x) { return (x - origin) / spacing; };
  auto median_between = [&](double a, double b) {
    std::vector<double> v;
    for (int k = static_cast<int>(std::ceil(index(std::min(a, b))));
         k <= static_cast<int>(std::floor(index(std::max(a, b)))); ++k)
      if (k >= 0 && k < n && std::isfinite(s[static_cast<std::size_t>(k)]))
        v.push_back(s[static_cast<std::size_t>(k)]);
    if (v.empty()) return nan;
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  const double before = median_between(near - outer, near - inner);
  const double after = median_between(near + inner, near + outer);
  if (!std::isfinite(before) || !std::isfinite(after) || before == after) return nan;
  const double mid = 0.5 * (before + after);
  // the crossing closest to `near` within the inner zone
  double best = nan, best_dist = inner + spacing;
  const int k0 = std::max(0, static_cast<int>(std::floor(index(near - inner))));
  const int k1 = std::min(n - 2, static_cast<int>(std::ceil(index(near + inner))));
  for (int k = k0; k <= k1; ++k) {
    const double a = s[static_cast<std::size_t>(k)] - mid,
                 b = s[static_cast<std::size_t>(k + 1)] - mid;
    if (!std::isfinite(a) || !std::isfinite(b) || (a > 0) == (b > 0) || a == b) continue;
    const double x = origin + (k + a / (a - b)) * spacing;
    if (std::abs(x - near) < best_dist) best_dist = std::abs(x - near), best = x;
  }
  return best;
}

}  // namespace silotwin::vision

namespace silotwin::vision {

double PixelBlurredStep(double t, double sigma) {
  auto integral = [sigma](double u) {  // integral of Phi(u' / sigma) du' up to u
    if (sigma <= 1e-6) return std::max(0.0, u);
    const double z = u / sigma;
    return u * 0.5 * std::erfc(-z / std::sqrt(2.0)) +
           sigma * std::exp(-0.5 * z * z) / std::sqrt(2 * 3.14159265358979323846);
  };
  return integral(t + 0.5) - integral(t - 0.5);
}

double FitBlurredEdge(const CubicSpline& profile, double near, double half_width,
                      double* sigma_out) {
  const double sigma = FittedEdgeBlur(profile, near, half_width);
  if (sigma_out) *sigma_out = std::isfinite(sigma) ? sigma : 0.0;
  return std::isfinite(sigma) ? FitEdgeOutside(profile, near, half_width, half_width, sigma)
                              : std::numeric_limits<double>::quiet_NaN();
}

namespace {

// Sum of squared residuals of the best line plus blurred pixel step with its edge at c (rows
// from `near`) to the samples (xs from `near`, vs); variable projection: the linear part in
// closed form.
double StepMisfit(const std::vector<double>& xs, const std::vector<double>& vs, double c,
                  double sigma) {
  cv::Matx33d M = cv::Matx33d::zeros();
  cv::Vec3d g(0, 0, 0);
  for (std::size_t i = 0; i < xs.size(); ++i) {
    const cv::Vec3d f(1.0, xs[i], PixelBlurredStep(xs[i] - c, sigma));
    M += f * f.t();
    g += f * vs[i];
  }
  cv::Vec3d p;
  if (!cv::solve(M, g, p, cv::DECOMP_CHOLESKY)) return std::numeric_limits<double>::infinity();
  double s = 0;
  for (std::size_t i = 0; i < xs.size(); ++i) {
    const double r = vs[i] - (p[0] + p[1] * xs[i] + p[2] * PixelBlurredStep(xs[i] - c, sigma));
    s += r * r;
  }
  return s;
}

void SampleAround(const CubicSpline& profile, double near, double before, double after,
                  std::vector<double>& xs, std::vector<double>& vs) {
  constexpr double kStep = 0.1;  // samples of the continuous profile, rows
  for (double x = -before; x <= after + 1e-9; x += kStep) {
    xs.push_back(x);
    vs.push_back(profile.value(near + x));
  }
}

}  // namespace

double FittedEdgeBlur(const CubicSpline& profile, double near, double half_width) {
  std::vector<double> xs, vs;
  SampleAround(profile, near, half_width, half_width, xs, vs);
  const double reach = half_width - 1.5;
  double best = std::numeric_limits<double>::infinity(), bc = 0, bs = 0;
  for (double c = -reach; c <= reach + 1e-9; c += 0.05)
    for (double sigma = 0; sigma <= 3.0 + 1e-9; sigma += 0.25)
      if (const double v = StepMisfit(xs, vs, c, sigma); v < best) best = v, bc = c, bs = sigma;
  // Refinement: shrinking pattern search around the grid minimum.
  for (double dc = 0.025, ds = 0.12; dc > 1e-4; dc *= 0.5, ds *= 0.5) {
    bool moved = true;
    while (moved) {
      moved = false;
      for (auto [c, sigma] :
           {std::pair{bc + dc, bs}, {bc - dc, bs}, {bc, bs + ds}, {bc, bs - ds}}) {
        if (sigma < 0) continue;
        if (const double v = StepMisfit(xs, vs, c, sigma); v < best)
          best = v, bc = c, bs = sigma, moved = true;
      }
    }
  }
  if (std::abs(bc) >= reach - 1e-6) return std::numeric_limits<double>::quiet_NaN();
  return bs;
}

double FitEdgeOutside(const CubicSpline& profile, double near, double before, double after,
                      double sigma) {
  std::vector<double> xs, vs;
  SampleAround(profile, near, before, after, xs, vs);
  // the edge within a row of `near` (the faces are known to a row before they are fitted), and
  // clear of the samples' ends
  const double lo = std::max(-1.0, -before + 0.5), hi = std::min(1.0, after - 0.5);
  double best = std::numeric_limits<double>::infinity(), bc = 0;
  for (double c = lo; c <= hi + 1e-9; c += 0.05)
    if (const double v = StepMisfit(xs, vs, c, sigma); v < best) best = v, bc = c;
  for (double dc = 0.025; dc > 1e-4; dc *= 0.5)
    for (bool moved = true; moved;) {
      moved = false;
      for (double c : {bc - dc, bc + dc})
        if (const double v = StepMisfit(xs, vs, c, sigma); c >= lo && c <= hi && v < best)
          best = v, bc = c, moved = true;
    }
  if (bc <= lo + 1e-6 || bc >= hi - 1e-6) return std::numeric_limits<double>::quiet_NaN();
  return near + bc;
}

}  // namespace silotwin::vision
