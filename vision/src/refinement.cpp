#include "refinement.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/core.hpp>

#include "silotwin/core/statistics.hpp"

namespace silotwin::vision::refinement {

std::optional<CubicSpline> StackReference(const std::vector<StoredProfile>& profiles,
                                          const Registrations& regs,
                                          const CubicSpline& old_reference, Window w,
                                          double spacing, std::vector<double>* samples_out,
                                          double* origin_out, const std::vector<double>& blur,
                                          const RegistrationParams& params) {
  // The window the registration reads, plus half a row for the spline's support.
  const double lo = w.first - 0.5, hi = w.last + 0.5;
  if (!(hi > lo)) return std::nullopt;
  const int bins = static_cast<int>(std::ceil((hi - lo) / spacing)) + 1;
  std::vector<double> count(static_cast<std::size_t>(bins), 0.0), xs, vs, ls;
  for (std::size_t f = 0; f < profiles.size(); ++f) {
    if (!regs[f]) continue;
    const Registration& r = *regs[f];
    RegistrationParams p = params;
    p.blur_rows = blur[f];
    const double tol = std::max(6.0 * r.residual_rms, 0.05);  // drops occluded rows only
    for (std::size_t k = 0; k < profiles[f].values.size(); ++k) {
      const double v = profiles[f].values[k];
      if (!std::isfinite(v)) continue;
      const double x = profiles[f].origin + static_cast<double>(k) - r.shift;
      if (x < lo || x > hi) continue;
      const double y = profiles[f].origin + static_cast<double>(k);
      if (std::abs(v - ModelValue(old_reference, w.first, w.last, r, p, y)) > tol) continue;
      const int b = static_cast<int>(std::lround((x - lo) / spacing));
      if (b < 0 || b >= bins) continue;
      count[static_cast<std::size_t>(b)] += 1;
      xs.push_back(x);
      vs.push_back(ToReference(w.first, w.last, r, p, y, v));
      ls.push_back(p.blur_rows);
    }
  }
  // A piston that never moved leaves three bins in four empty; a few thin bins (rows dropped
  // where a face passed behind an occluder, or blurred faces) the smoothing term bridges.
  const auto thin = std::count_if(count.begin(), count.end(), [](double c) { return c < 2; });
  if (thin > bins / 10) return std::nullopt;
  CubicSpline fit = FitCubicSpline(xs, vs, lo, hi, spacing, 1e-3, &ls);
  if (samples_out) {
    samples_out->resize(static_cast<std::size_t>(bins));
    for (int b = 0; b < bins; ++b)
      (*samples_out)[static_cast<std::size_t>(b)] = fit.value(lo + b * spacing);
  }
  if (origin_out) *origin_out = lo;
  return fit;
}

void Reregister(const CubicSpline& ref, Window w, const std::vector<StoredProfile>& ps,
                Registrations& regs, const std::vector<double>& blur,
                const RegistrationParams& params) {
  // Each frame on its own (no decoding is left to share the cores with): on two threads.
  InParallel(ps.size(), [&](std::size_t i) {
    if (!regs[i]) return;
    RegistrationParams p = params;
    p.search_radius = 0;  // from the previous pass's shift
    p.blur_rows = blur[i];
    regs[i] = Register(ref, w.first, w.last, ps[i].values, ps[i].origin, regs[i]->shift, p);
  });
}

namespace {

// The robust quadratic through the shifts of frames i-reach..i+reach (i excluded) at frame i:
// fit, drop those more than half a row off, fit again. NaN where too few neighbours.
double NeighbourPrediction(const Registrations& regs, int i, int reach) {
  const int n = static_cast<int>(regs.size());
  std::vector<std::pair<double, double>> pts;
  for (int k = std::max(0, i - reach); k <= std::min(n - 1, i + reach); ++k)
    if (k != i && regs[static_cast<std::size_t>(k)])
      pts.emplace_back(k - i, regs[static_cast<std::size_t>(k)]->shift);
  if (static_cast<int>(pts.size()) < std::min(2 * reach, 6)) return kNaN;
  double pred = kNaN;
  for (int round = 0; round < 3; ++round) {
    cv::Matx33d A = cv::Matx33d::zeros();
    cv::Vec3d b(0, 0, 0);
    for (auto [x, y] : pts) {
      const cv::Vec3d f(1, x, x * x);
      A += f * f.t();
      b += f * y;
    }
    cv::Vec3d c;
    if (!cv::solve(A, b, c, cv::DECOMP_SVD)) break;
    pred = c[0];
    std::vector<std::pair<double, double>> kept;
    for (auto [x, y] : pts)
      if (std::abs(y - (c[0] + c[1] * x + c[2] * x * x)) < 0.5) kept.emplace_back(x, y);
    if (kept.size() < 4 || kept.size() == pts.size()) break;
    pts = kept;
  }
  return pred;
}

// `reach` neighbours each side; frames more than `threshold` rows off the prediction, and fitting
// worse than below_quality, are registered again from it. Runs of bad frames behind an occluder
// need the wide fit (only for partly hidden frames: a quadratic cannot follow the abrupt stop),
// single slips the close one.
void RepairPass(const CubicSpline& ref, Window w, const std::vector<StoredProfile>& ps,
                Registrations& regs, const std::vector<double>& blur,
                const RegistrationParams& params, int reach, double threshold,
                double misfit_allowance, double below_quality) {
  RegistrationParams p = params;
  p.search_radius = 0;
  const int n = static_cast<int>(regs.size());
  for (int i = 0; i < n; ++i) {
    auto& cur = regs[static_cast<std::size_t>(i)];
    if (!cur || cur->inlier_fraction >= below_quality) continue;
    const double pred = NeighbourPrediction(regs, i, reach);
    if (!std::isfinite(pred) || std::abs(cur->shift - pred) < threshold) continue;
    const auto& prof = ps[static_cast<std::size_t>(i)];
    p.blur_rows = blur[static_cast<std::size_t>(i)];
    auto again = Register(ref, w.first, w.last, prof.values, prof.origin, pred, p);
    // A frame whose rows all fit is replaced only by a better fit (at a sudden start or stop
    // the quadratic is wrong, and a shift a row off only makes outliers of the faces); behind
    // an occluder the cost is the occluder's, and one nearer the trajectory is trusted.
    const double allowance = cur->inlier_fraction < 0.95 ? misfit_allowance : 1.0;
    if (again && std::abs(again->shift - pred) < std::abs(cur->shift - pred) &&
        Misfit(*again) < allowance * Misfit(*cur))
      cur = again;
  }
}

}  // namespace

void RepairOutliers(const CubicSpline& ref, Window w, const std::vector<StoredProfile>& ps,
                    Registrations& regs, const std::vector<double>& blur,
                    const RegistrationParams& params) {
  RepairPass(ref, w, ps, regs, blur, params, 6, 1.0, 1.0, 0.95);
  RepairPass(ref, w, ps, regs, blur, params, 2, 0.3, 1.5, 2.0);
}

std::vector<double> MotionBlur(const Registrations& regs, double exposure) {
  const int n = static_cast<int>(regs.size());
  auto shift = [&](int i) {
    return i >= 0 && i < n && regs[static_cast<std::size_t>(i)]
               ? regs[static_cast<std::size_t>(i)]->shift
               : kNaN;
  };
  std::vector<double> blur(regs.size(), 0.0);
  for (int i = 0; i < n; ++i) {
    double v = 0.5 * (shift(i + 1) - shift(i - 1));
    if (!std::isfinite(v)) v = shift(i + 1) - shift(i);
    if (!std::isfinite(v)) v = shift(i) - shift(i - 1);
    blur[static_cast<std::size_t>(i)] = std::isfinite(v) ? exposure * std::abs(v) : 0.0;
  }
  return blur;
}

}  // namespace silotwin::vision::refinement
