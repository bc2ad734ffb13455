#include "silotwin/vision/flow_rate.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>
#include <opencv2/core.hpp>

#include "silotwin/core/curves.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/statistics.hpp"

namespace silotwin::vision {

namespace {

// Least-squares polynomial of `degree` in (t - t0) over frames [i - m, i + m] (clipped, NaN
// skipped); returns the coefficients c[0..degree] or false if too few points.
bool LocalFit(const std::vector<double>& t, const std::vector<double>& h, int i, int m, int degree,
              double c[4], double* top_variance = nullptr) {
  const int n = static_cast<int>(t.size());
  const int a = std::max(0, i - m), b = std::min(n - 1, i + m);
  const int p = degree + 1;
  cv::Mat A = cv::Mat::zeros(p, p, CV_64F), g = cv::Mat::zeros(p, 1, CV_64F);
  int used = 0;
  const double t0 = t[static_cast<std::size_t>(i)];
  for (int k = a; k <= b; ++k) {
    const double hk = h[static_cast<std::size_t>(k)];
    if (!std::isfinite(hk)) continue;
    double pw[4] = {1, 0, 0, 0};
    for (int j = 1; j < p; ++j) pw[j] = pw[j - 1] * (t[static_cast<std::size_t>(k)] - t0);
    for (int r = 0; r < p; ++r) {
      g.at<double>(r) += pw[r] * hk;
      for (int s = 0; s < p; ++s) A.at<double>(r, s) += pw[r] * pw[s];
    }
    ++used;
  }
  if (used < p + 1 && !(degree == 2 && used == 3)) return false;
  cv::Mat x;
  if (!cv::solve(A, g, x, cv::DECOMP_SVD)) return false;
  for (int j = 0; j < p; ++j) c[j] = x.at<double>(j);
  // variance of the highest coefficient per unit variance of h: (A^-1)_pp
  if (top_variance) *top_variance = cv::Mat(A.inv(cv::DECOMP_SVD)).at<double>(p - 1, p - 1);
  return true;
}

}  // namespace

FlowEstimate EstimateFlowRate(const std::vector<double>& t, const std::vector<double>& h,
                              double grains_per_mm, double scale_rel_sigma,
                              const FlowOptions& opt) {
  const int n = static_cast<int>(t.size());
  if (n < 3)
    throw InputError(fmt::format("flow rate: {} frame(s); a derivative needs at least 3", n));
  FlowEstimate out;
  out.Q_per_s.assign(t.size(), kNaN);
  out.Q_err_per_s.assign(t.size(), kNaN);
  out.half_window.assign(t.size(), kNaN);
  const double dt = (t.back() - t.front()) / (n - 1);

  // Noise of h: third differences cancel any quadratic motion; var(d3) = 20 sigma^2.
  std::vector<double> d3;
  for (int k = 0; k + 3 < n; ++k) {
    const auto u = static_cast<std::size_t>(k);
    d3.push_back(std::abs(h[u + 3] - 3 * h[u + 2] + 3 * h[u + 1] - h[u]));
  }
  const double mad = Median(d3);
  out.h_noise_mm = std::isfinite(mad) ? 1.4826 * mad / std::sqrt(20.0) : 0.0;
  const double sigma = std::max(out.h_noise_mm, 1e-9);

  // h''' from a wide local cubic, less twice its own standard error: the estimate's noise alone
  // (large: a third derivative) would otherwise pass for curvature and shrink the window where
  // the flow is steady (bench/README.md, the derivative study: fixed 8-12 frame windows beat an
  // adaptive one that read noise as h''').
  std::vector<double> h3(t.size(), 0.0);
  for (int i = 0; i < n; ++i) {
    double c[4], var3 = 0;
    if (LocalFit(t, h, i, opt.curvature_half_window, 3, c, &var3))
      h3[static_cast<std::size_t>(i)] =
          std::max(0.0, 6 * std::abs(c[3]) - 2 * 6 * sigma * std::sqrt(std::max(0.0, var3)));
  }
  for (int i = 0; i < n; ++i) {
    const auto u = static_cast<std::size_t>(i);
    if (!std::isfinite(h[u])) continue;
    double best_mse = std::numeric_limits<double>::infinity(), best_slope = kNaN;
    int best_m = 0;
    // the bias bound holds for the largest |h'''| the window itself spans (an abrupt change
    // inside it, not merely nearby, is what a quadratic cannot follow)
    double worst = 0;
    for (int k = std::max(0, i - opt.min_half_window);
         k <= std::min(n - 1, i + opt.min_half_window); ++k)
      worst = std::max(worst, h3[static_cast<std::size_t>(k)]);
    for (int m = opt.min_half_window; m <= opt.max_half_window; ++m) {
      if (i - m >= 0) worst = std::max(worst, h3[static_cast<std::size_t>(i - m)]);
      if (i + m < n) worst = std::max(worst, h3[static_cast<std::size_t>(i + m)]);
      double c[4];
      if (!LocalFit(t, h, i, m, 2, c)) continue;
      const double s2 = static_cast<double>(m) * (m + 1) * (2 * m + 1) / 3.0;  // sum k^2
      const double var = sigma * sigma / (dt * dt * s2);
      const double bias = worst * dt * dt * (3.0 * m * m + 3.0 * m - 1.0) / 30.0;
      const double mse = var + bias * bias;
      if (mse < best_mse) best_mse = mse, best_slope = c[1], best_m = m;
    }
    if (!std::isfinite(best_slope)) continue;
    const double q = -grains_per_mm * best_slope;
    out.Q_per_s[u] = q;
    out.Q_err_per_s[u] =
        std::sqrt(grains_per_mm * grains_per_mm * best_mse + std::pow(q * scale_rel_sigma, 2));
    out.half_window[u] = best_m;
  }
  return out;
}

const char* FlagLegend() {
  return "bit flags: 1 before the start (at rest), 2 start transient, 4 end transient, 8 after the "
         "end (at rest), 16 not tracked, 32 low confidence (under half), 64 moving up, 128 a jump "
         "beyond what the flow allows, 256 the piston's bottom face hidden (h carried by its top "
         "face), 512 its top face hidden; 0 = steady flow";
}

DischargePhases DetectPhases(const std::vector<double>& t, const std::vector<double>& h,
                             const FlowEstimate& flow, double h_noise_mm) {
  const int n = static_cast<int>(h.size());
  DischargePhases ph;
  ph.flags.assign(h.size(), 0);
  // Motion threshold: well above the tracking noise, and at least 0.01 mm.
  const double thr = std::max(6.0 * h_noise_mm, 0.01);
  int first_valid = 0;
  while (first_valid < n && !std::isfinite(h[static_cast<std::size_t>(first_valid)])) ++first_valid;
  int last_valid = n - 1;
  while (last_valid >= 0 && !std::isfinite(h[static_cast<std::size_t>(last_valid)])) --last_valid;
  if (first_valid >= last_valid) return ph;
  const double h0 = h[static_cast<std::size_t>(first_valid)];
  const double h1 = h[static_cast<std::size_t>(last_valid)];
  int moved = -1, settled = -1;
  for (int i = first_valid; i <= last_valid; ++i)
    if (std::isfinite(h[static_cast<std::size_t>(i)]) &&
        std::abs(h[static_cast<std::size_t>(i)] - h0) > thr) {
      moved = i;
      break;
    }
  for (int i = last_valid; i >= first_valid; --i)
    if (std::isfinite(h[static_cast<std::size_t>(i)]) &&
        std::abs(h[static_cast<std::size_t>(i)] - h1) > thr) {
      settled = i;
      break;
    }
  if (moved < 0 || std::abs(h1 - h0) <= thr) return ph;
  ph.start_frame = std::max(first_valid, moved - 1);
  ph.end_frame = std::min(last_valid, settled + 1);

  const double fps = (n - 1) / (t.back() - t.front());
  const int second = std::max(2, static_cast<int>(std::lround(fps)));
  auto q = [&](int i) { return flow.Q_per_s[static_cast<std::size_t>(i)]; };
  auto window = [&](int i) {
    const double w = flow.half_window[static_cast<std::size_t>(i)];
    return std::isfinite(w) ? static_cast<int>(w) : 1;
  };
  // Start transient: until Q reaches 90 % of its median over the following second.
  int start_end = ph.start_frame;
  {
    std::vector<double> ahead;
    for (int i = ph.start_frame + 1; i <= std::min(ph.end_frame, ph.start_frame + second); ++i)
      ahead.push_back(q(i));
    const double ref = Median(ahead);
    while (start_end < ph.end_frame && !(q(start_end) >= 0.9 * ref)) ++start_end;
    start_end = std::min(ph.end_frame, start_end + window(start_end));
  }
  int end_begin = ph.end_frame;
  {
    std::vector<double> behind;
    for (int i = std::max(ph.start_frame, ph.end_frame - second); i < ph.end_frame; ++i)
      behind.push_back(q(i));
    const double ref = Median(behind);
    while (end_begin > start_end && !(q(end_begin) >= 0.9 * ref)) --end_begin;
    end_begin = std::max(start_end, end_begin - window(end_begin));
  }
  for (int i = 0; i < n; ++i) {
    int& f = ph.flags[static_cast<std::size_t>(i)];
    if (i <= ph.start_frame)
      f |= kBeforeStart;
    else if (i <= start_end)
      f |= kStartTransient;
    if (i >= ph.end_frame)
      f |= kAfterEnd;
    else if (i >= end_begin)
      f |= kEndTransient;
  }
  return ph;
}

Run AverageRepeats(const std::vector<Run>& repeats, double h_step_mm, const std::string& name) {
  if (repeats.size() < 2)
    throw InputError(
        fmt::format("average: {} run(s); averaging needs at least 2 repeats", repeats.size()));
  if (!(h_step_mm > 0)) throw InputError("average: the h grid step must be positive");
  // Each repeat's flowing part (core/curves.hpp), over the frames it tracked well.
  struct Curve {
    std::vector<double> h, q;
  };
  std::vector<Curve> curves;
  HeightSpan common{-std::numeric_limits<double>::infinity(),
                    std::numeric_limits<double>::infinity()};
  for (const Run& r : repeats) {
    const auto& hs = r.at("h_mm").values;
    const auto& fl = r.at("flags").values;
    Curve c{hs, r.at("Q_per_s").values};
    for (std::size_t i = 0; i < hs.size(); ++i)
      if (static_cast<int>(fl[i]) & (kNotTracked | kLowQuality)) c.h[i] = kNaN;
    const auto part = FindFlowingPart(c.h, c.q);
    if (!part)
      throw InputError(fmt::format("average: run '{}' has no flowing part to average", r.name));
    c.h.assign(c.h.begin() + static_cast<long>(part->first),
               c.h.begin() + static_cast<long>(part->last) + 1);
    c.q.assign(c.q.begin() + static_cast<long>(part->first),
               c.q.begin() + static_cast<long>(part->last) + 1);
    common.h_bottom_mm = std::max(common.h_bottom_mm, part->span.h_bottom_mm);
    common.h_top_mm = std::min(common.h_top_mm, part->span.h_top_mm);
    curves.push_back(std::move(c));
  }
  // Cells of h_step, edges on its multiples, inside the height every repeat's flowing part covers.
  const double bottom = std::ceil(common.h_bottom_mm / h_step_mm) * h_step_mm;
  const double top = std::floor(common.h_top_mm / h_step_mm) * h_step_mm;
  const auto count =
      static_cast<std::size_t>(std::max(0.0, std::round((top - bottom) / h_step_mm)));
  if (count == 0)
    throw InputError(
        fmt::format("average: the repeats' flowing parts share no {:g} mm cell of h", h_step_mm));
  const HeightCells cells = HeightCells::Spanning(bottom, top, count);
  std::vector<CellMeans> per_repeat;
  for (const Curve& c : curves) per_repeat.push_back(MeansInCells(cells, c.h, c.q));
  const RepeatAverage average = AcrossRepeats(per_repeat);
  std::vector<double> h, mean, stdev, sem, n;
  for (std::size_t i = 0; i < cells.count; ++i) {
    if (average.repeats[i] != static_cast<int>(repeats.size())) continue;  // a repeat has no frame
    const double k = static_cast<double>(average.repeats[i]);
    h.push_back(average.mean.h_mm[i]), mean.push_back(average.mean.mean[i]);
    stdev.push_back(average.spread[i]), sem.push_back(average.spread[i] / std::sqrt(k));
    n.push_back(k);
  }
  Run avg;
  avg.name = name;
  avg.kind = "average";
  avg.add("h_mm", h, "column height: the mean of the repeats' frames in the cell");
  avg.add("Q_per_s", mean, "mean flow rate of the repeats in the cell");
  avg.add("Q_std_per_s", stdev, "sample standard deviation across repeats");
  avg.add("Q_sem_per_s", sem, "standard error of the mean");
  avg.add("n_repeats", n, "repeats averaged", "1");
  std::string names;
  for (const Run& r : repeats) names += (names.empty() ? "" : ", ") + r.name;
  avg.info["repeats"] = names;
  avg.info["method"] =
      "each repeat's flowing part (tracked frames) as the mean Q of its frames in cells of h_step; "
      "the cells every repeat has frames in";
  avg.numbers["h_step_mm"] = h_step_mm;
  if (!repeats.front().files.empty()) avg.files = repeats.front().files;
  return avg;
}

}  // namespace silotwin::vision
