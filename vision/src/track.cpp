#include "silotwin/vision/track.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <limits>
#include <mutex>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <opencv2/core.hpp>

#include "silotwin/core/error.hpp"
#include "silotwin/core/progress.hpp"
#include "silotwin/vision/camera.hpp"
#include "silotwin/vision/video_source.hpp"

namespace silotwin::vision {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
using Clock = std::chrono::steady_clock;

double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// Horizontal mean profile of image rows [r0, r1) of a gray frame, intensity 0..1.
std::vector<double> RowBandProfile(const cv::Mat& gray, int r0, int r1, double full) {
  std::vector<double> p(static_cast<std::size_t>(gray.cols), 0.0);
  for (int r = r0; r < r1; ++r)
    for (int c = 0; c < gray.cols; ++c)
      p[static_cast<std::size_t>(c)] +=
          gray.depth() == CV_16U ? gray.at<std::uint16_t>(r, c) : gray.at<std::uint8_t>(r, c);
  for (double& v : p) v /= (r1 - r0) * full;
  return p;
}

struct WallFit {
  double width_px = 0, width_sigma = 0, axis_x = 0;
  int bands = 0;
};

// Inner walls: in each band the rising edge (dark glass -> inside) left of the falling one
// (inside -> dark glass), strongest pair; sub-pixel by edge centroid, then mapped to the ideal
// image.
WallFit FindWalls(const cv::Mat& gray, double full, const CameraGeometry& camera,
                  std::optional<double> expected_width) {
  const int bands = 24;
  std::vector<double> widths, centres;
  for (int b = 1; b < bands - 1; ++b) {
    const int r0 = b * gray.rows / bands, r1 = (b + 1) * gray.rows / bands;
    const auto p = RowBandProfile(gray, r0, r1, full);
    const int n = static_cast<int>(p.size());
    std::vector<std::pair<double, int>> rising, falling;
    for (int x = 1; x + 2 < n; ++x) {
      const auto u = static_cast<std::size_t>(x);
      const double g = p[u + 1] - p[u];
      const double gl = p[u] - p[u - 1], gr = p[u + 2] - p[u + 1];
      if (g > 0 && g >= gl && g > gr) rising.emplace_back(g, x);
      if (g < 0 && g <= gl && g < gr) falling.emplace_back(-g, x);
    }
    std::sort(rising.rbegin(), rising.rend());
    std::sort(falling.rbegin(), falling.rend());
    rising.resize(std::min<std::size_t>(rising.size(), 8));
    falling.resize(std::min<std::size_t>(falling.size(), 8));
    double best = 0;
    int xl = -1, xr = -1;
    for (auto [gl, l] : rising)
      for (auto [gr, r] : falling) {
        if (r - l < 12) continue;
        if (expected_width && std::abs(r - l - *expected_width) > 0.15 * *expected_width) continue;
        const double score = std::min(gl, gr);
        if (score > best) best = score, xl = l, xr = r;
      }
    if (xl < 0 || best < 0.03) continue;
    const double el = EdgeCentroid(p, xl - 3, xl + 4), er = EdgeCentroid(p, xr - 3, xr + 4);
    if (!std::isfinite(el) || !std::isfinite(er)) continue;
    const double yc = 0.5 * (r0 + r1 - 1);
    const cv::Point2d il = camera.ToIdeal({el, yc}), ir = camera.ToIdeal({er, yc});
    widths.push_back(ir.x - il.x);
    centres.push_back(0.5 * (ir.x + il.x));
  }
  WallFit fit;
  if (widths.size() < 3) return fit;
  std::vector<double> sorted = widths;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(sorted.size() / 2),
                   sorted.end());
  const double median = sorted[sorted.size() / 2];
  double s = 0, s2 = 0, c = 0;
  int n = 0;
  for (std::size_t i = 0; i < widths.size(); ++i)
    if (std::abs(widths[i] - median) < std::max(1.0, 0.01 * median))
      s += widths[i], s2 += widths[i] * widths[i], c += centres[i], ++n;
  if (n < 3) return fit;
  fit.width_px = s / n;
  fit.width_sigma = std::sqrt(std::max(0.0, s2 / n - fit.width_px * fit.width_px) / (n - 1));
  fit.axis_x = c / n;
  fit.bands = n;
  return fit;
}

struct StoredProfile {
  std::vector<double> values;
  double origin = 0;
};

struct Window {
  double first = 0, last = 0;  // reference rows registered
};

// Super-resolved reference: every frame's rows at their registered positions, normalised by gain
// and offset, fitted by a least-squares B-spline with knots `spacing` rows apart (FitCubicSpline).
// Rows far from the previous fit (an occluder) are left out. Empty if more than a tenth of the
// knot intervals get fewer than two samples (the piston did not cross enough sub-pixel phases).
std::optional<CubicSpline> StackReference(const std::vector<StoredProfile>& profiles,
                                          const std::vector<std::optional<Registration>>& regs,
                                          const CubicSpline& old_reference, Window w,
                                          double spacing, std::vector<double>* samples_out,
                                          double* origin_out,
                                          const std::vector<double>* blur = nullptr) {
  // The window the registration reads, plus half a row for the spline's support.
  const double lo = w.first - 0.5, hi = w.last + 0.5;
  if (!(hi > lo)) return std::nullopt;
  const int bins = static_cast<int>(std::ceil((hi - lo) / spacing)) + 1;
  std::vector<double> count(static_cast<std::size_t>(bins), 0.0), xs, vs, ls;
  for (std::size_t f = 0; f < profiles.size(); ++f) {
    if (!regs[f]) continue;
    const Registration& r = *regs[f];
    const double blur_rows = blur ? (*blur)[f] : 0.0;
    const BoxBlur box(blur_rows);
    const double tol = std::max(6.0 * r.residual_rms, 0.05);  // drops occluded rows only
    for (std::size_t k = 0; k < profiles[f].values.size(); ++k) {
      const double v = profiles[f].values[k];
      if (!std::isfinite(v)) continue;
      const double x = profiles[f].origin + static_cast<double>(k) - r.shift;
      if (x < lo || x > hi) continue;
      if (std::abs(v - (r.gain * box.Value(old_reference, x) + r.offset)) > tol) continue;
      const int b = static_cast<int>(std::lround((x - lo) / spacing));
      if (b < 0 || b >= bins) continue;
      count[static_cast<std::size_t>(b)] += 1;
      xs.push_back(x);
      vs.push_back((v - r.offset) / r.gain);
      ls.push_back(blur_rows);
    }
  }
  // A piston that never moved leaves three bins in four empty; a few thin bins (rows dropped
  // where a face passed behind an occluder, or blurred faces) the smoothing term bridges.
  const auto thin = std::count_if(count.begin(), count.end(), [](double c) { return c < 2; });
  if (thin > bins / 10) return std::nullopt;
  CubicSpline fit = FitCubicSpline(xs, vs, lo, hi, spacing, 1e-3, blur ? &ls : nullptr);
  if (samples_out) {
    samples_out->resize(static_cast<std::size_t>(bins));
    for (int b = 0; b < bins; ++b)
      (*samples_out)[static_cast<std::size_t>(b)] = fit.value(lo + b * spacing);
  }
  if (origin_out) *origin_out = lo;
  return fit;
}

// How badly two registrations of one frame fit, to rank them: the truncated cost, since a shift
// a row or more off makes outliers of the sharp faces' rows and fits the rest as well.
double Misfit(const Registration& r) { return r.truncated_rms; }

// body(i) for every i < n, the upper half on a second thread; body may touch only item i.
template <typename Body>
void InParallel(std::size_t n, const Body& body) {
  const std::size_t half = n / 2;
  std::thread helper([&] {
    for (std::size_t i = half; i < n; ++i) body(i);
  });
  for (std::size_t i = 0; i < half; ++i) body(i);
  helper.join();
}

// Bounded queue between the decoding thread and the tracker.
class FrameQueue {
 public:
  void Push(Frame f) {
    std::unique_lock lock(m_);
    not_full_.wait(lock, [&] { return q_.size() < 6; });
    q_.push_back(std::move(f));
    not_empty_.notify_one();
  }
  void Close() {
    std::lock_guard lock(m_);
    closed_ = true;
    not_empty_.notify_all();
  }
  bool Pop(Frame& f) {
    std::unique_lock lock(m_);
    not_empty_.wait(lock, [&] { return !q_.empty() || closed_; });
    if (q_.empty()) return false;
    f = std::move(q_.front());
    q_.pop_front();
    not_full_.notify_one();
    return true;
  }

 private:
  std::mutex m_;
  std::condition_variable not_full_, not_empty_;
  std::deque<Frame> q_;
  bool closed_ = false;
};

struct PistonFaces {
  double top = kNaN, bottom = kNaN, top_sigma = 0, bottom_sigma = 0;
};

// The pair of edges `height_px` apart with the largest summed gradient on the axial profile.
PistonFaces FindPiston(const std::vector<double>& p, double height_px, double tolerance_px,
                       int row_limit, std::optional<double> hint) {
  const int n = static_cast<int>(p.size());
  std::vector<double> g(p.size(), 0.0);
  for (int k = 0; k + 1 < n; ++k) {
    const double d = p[static_cast<std::size_t>(k + 1)] - p[static_cast<std::size_t>(k)];
    g[static_cast<std::size_t>(k)] = std::isfinite(d) ? std::abs(d) : 0.0;
  }
  auto peak = [&](double centre, double tol, int& at) {
    double best = 0;
    for (int k = static_cast<int>(std::floor(centre - tol));
         k <= static_cast<int>(std::ceil(centre + tol)); ++k)
      if (k >= 0 && k < n && g[static_cast<std::size_t>(k)] > best)
        best = g[static_cast<std::size_t>(k)], at = k;
    return best;
  };
  PistonFaces f;
  // A piston under 2 rows or taller than the image (a scale inferred from a misfit of the walls)
  // cannot be found; its row count must also fit an int before it bounds the search below.
  if (!(height_px >= 2 && height_px < n)) return f;
  double best = 0;
  int best_top = -1, best_bottom = -1;
  const int h = static_cast<int>(std::lround(height_px));
  for (int top = 2; top + h + 2 < std::min(n, row_limit); ++top) {
    if (hint && std::abs(top + height_px - *hint) > 12) continue;
    if (g[static_cast<std::size_t>(top)] <= 0) continue;
    int bottom = -1;
    const double score =
        g[static_cast<std::size_t>(top)] + peak(top + height_px, tolerance_px, bottom);
    if (bottom <= top) continue;  // no edge at all where the bottom face should be
    if (score > best) best = score, best_top = top, best_bottom = bottom;
  }
  if (best_top < 0) return f;
  const double noise = ProfileNoise(p, best_top + 4, best_bottom - 4);
  f.top = EdgeCentroid(p, best_top - 3, best_top + 4, noise, &f.top_sigma);
  f.bottom = EdgeCentroid(p, best_bottom - 3, best_bottom + 4, noise, &f.bottom_sigma);
  return f;
}

}  // namespace

std::string SceneCalibration::Summary() const {
  std::string s =
      fmt::format("scale {:.5f} +- {:.5f} mm/px ({})", mm_per_px, mm_per_px_sigma, scale_source);
  if (scale_from_diameter > 0)
    s += fmt::format("; tube {:.3f} px wide -> {:.5f} +- {:.5f} mm/px", tube_width_px,
                     scale_from_diameter, scale_from_diameter_sigma);
  if (scale_from_piston > 0)
    s += fmt::format("; piston -> {:.5f} +- {:.5f} mm/px", scale_from_piston,
                     scale_from_piston_sigma);
  s += fmt::format("; base at row {:.3f} +- {:.3f} ({}); axis at column {:.2f}", base_y_px,
                   base_y_sigma_px, base_source, axis_x_px);
  return s;
}

TrackResult TrackVideo(const std::filesystem::path& video, const Experiment& e,
                       const TrackOptions& opt) {
  const auto wall_start = Clock::now();
  auto source = VideoSource::Open(video, e.camera.fps);
  const double full = source->max_value();
  TrackResult result;
  result.video = video;
  Frame first;
  if (!source->Read(first)) {
    throw InputError(source->damage().empty() ? fmt::format("{}: no frames", video.string())
                                              : source->damage());
  }
  const cv::Size size = first.gray.size();
  const CameraGeometry camera = CameraGeometry::FromExperiment(e, size);
  SceneCalibration& cal = result.calibration;

  // ---- scene geometry on frame 0 ----
  // Inner diameter in pixels the experiment file implies (0: no scale given).
  const double expected_width = e.silo.diameter_mm / e.camera.mm_per_px.value_or(kNaN);
  const bool scale_given = e.camera.mm_per_px.has_value();
  const WallFit walls = FindWalls(first.gray, full, camera, std::nullopt);
  if (walls.bands == 0 && !(e.camera.axis_x_px && scale_given))
    throw InputError(
        fmt::format("{}: frame 0: no tube walls found (need two dark glass walls "
                    "with a brighter inside, in at least 3 bands of rows)",
                    video.string()));
  if (walls.bands > 0) {
    cal.tube_width_px = walls.width_px;
    cal.scale_from_diameter = e.silo.diameter_mm / walls.width_px;
    cal.scale_from_diameter_sigma =
        cal.scale_from_diameter * std::hypot(walls.width_sigma, 0.05) / walls.width_px;
  }
  if (scale_given && walls.bands > 0 &&
      std::abs(walls.width_px - expected_width) > 0.08 * expected_width)
    throw InputError(fmt::format(
        "{}: frame 0: the tube's inner walls are {:.1f} px apart, i.e. {:.1f} mm at [camera] "
        "mm_per_px = {:g}, but [silo] diameter_mm = {:g}: the experiment file does not describe "
        "this video",
        video.string(), walls.width_px, walls.width_px * *e.camera.mm_per_px, *e.camera.mm_per_px,
        e.silo.diameter_mm));
  cal.axis_x_px = e.camera.axis_x_px ? *e.camera.axis_x_px : walls.axis_x;
  const double width_px = walls.bands > 0 ? walls.width_px : expected_width;
  const double mmpp = e.camera.mm_per_px ? *e.camera.mm_per_px : cal.scale_from_diameter;

  const int half_band = std::max(2, static_cast<int>(0.5 * opt.band_fraction * width_px));
  const ProfileSampler sampler(camera, cal.axis_x_px, half_band, 0, size.height);
  auto normalise = [full](std::vector<double> p) {
    for (double& v : p) v /= full;
    return p;
  };
  const std::vector<double> axial = normalise(sampler.Sample(first.gray, 0, size.height));

  const double piston_px = e.piston.height_mm / mmpp;
  const int row_limit =
      e.camera.base_y_px ? static_cast<int>(*e.camera.base_y_px) - 2 : size.height;
  PistonFaces faces = FindPiston(axial, piston_px, e.camera.mm_per_px ? 1.5 : 0.06 * piston_px,
                                 row_limit, opt.piston_y_hint_px);
  // Faces a few pixels apart, crossed or outside the image (a piston of 1-2 px, or texture whose
  // edge centroid runs off) are no piston either: the windows between them would be empty,
  // reversed or unbounded.
  if (!(faces.top >= 0 && faces.bottom > faces.top + 2 && faces.bottom < size.height))
    throw InputError(
        fmt::format("{}: frame 0: no piston found on the tube axis (two faces {:.0f} "
                    "px apart, the [piston] height_mm at {:.4f} mm/px)",
                    video.string(), piston_px, mmpp));
  const double face_distance = faces.bottom - faces.top;
  if (e.camera.mm_per_px && std::abs(face_distance - piston_px) > 0.1 * piston_px)
    throw InputError(fmt::format(
        "{}: frame 0: the piston's faces are {:.1f} px apart, but [piston] "
        "height_mm = {:g} at [camera] mm_per_px = {:g} means {:.1f} px",
        video.string(), face_distance, e.piston.height_mm, *e.camera.mm_per_px, piston_px));

  // Registration windows (reference rows) for the piston and the base.
  const int m = opt.face_margin_px;
  const Window piston_win{std::floor(faces.top) - m, std::ceil(faces.bottom) + m};
  std::optional<double> base_guess = e.camera.base_y_px;
  if (!base_guess) {
    // The base plate: the strongest rising edge (column -> bright plate) below the piston.
    int at = -1;
    double best = 0;
    for (int k = static_cast<int>(faces.bottom) + 6; k + 1 < size.height; ++k) {
      const double d = axial[static_cast<std::size_t>(k + 1)] - axial[static_cast<std::size_t>(k)];
      if (std::isfinite(d) && d > best) best = d, at = k;
    }
    if (at >= 0 && best > 0.05) base_guess = at + 0.5;
  }
  const bool base_in_view = base_guess && *base_guess > 8 && *base_guess + 12 < size.height;
  const Window base_win = base_in_view
                              ? Window{std::floor(*base_guess) - 4, std::floor(*base_guess) + 8}
                              : Window{0, 0};
  if (!e.camera.base_y_px && !base_in_view)
    throw InputError(
        fmt::format("{}: frame 0: no base plate edge below the piston, and the "
                    "experiment file gives no [camera] base_y_px",
                    video.string()));

  auto window_samples = [&](const std::vector<double>& p, Window w) {
    std::vector<double> s;
    for (int k = static_cast<int>(w.first); k <= static_cast<int>(w.last); ++k)
      s.push_back(k >= 0 && k < static_cast<int>(p.size()) ? p[static_cast<std::size_t>(k)] : kNaN);
    return s;
  };
  CubicSpline piston_ref(window_samples(axial, piston_win), piston_win.first);
  CubicSpline base_ref =
      base_in_view ? CubicSpline(window_samples(axial, base_win), base_win.first) : CubicSpline();

  // ---- first pass over the video (decoding in a second thread) ----
  const int search = opt.registration.search_radius + 2;
  std::vector<StoredProfile> piston_profiles, base_profiles;
  std::vector<std::optional<Registration>> piston_regs, base_regs;
  std::vector<TrackedFrame> frames;
  double last_shift = 0, prev_shift = 0, prev_velocity = 0, typical_residual = 1e-3;
  // 1 - the search's best correlation on a typical frame (the noise's share of the profile)
  double typical_decorrelation = 0;
  int good = 0, searched = 0;
  // A wide search (half the window) where the prediction fails: a sudden start from rest or a
  // sudden stop (a forced discharge moves ~10 rows per frame and starts within one frame).
  const int wide_search =
      std::max(search, static_cast<int>(0.5 * (piston_win.last - piston_win.first)));
  auto track_frame = [&](const Frame& f) {
    const double predicted = good >= 2 ? 2 * last_shift - prev_shift : last_shift;
    auto sample = [&](int reach) {
      const int r0 = static_cast<int>(std::floor(piston_win.first + predicted)) - reach;
      const int r1 = static_cast<int>(std::ceil(piston_win.last + predicted)) + reach + 1;
      return StoredProfile{normalise(sampler.Sample(f.gray, r0, r1)),
                           static_cast<double>(std::max(0, r0))};
    };
    StoredProfile sp = sample(search);
    // Two candidates: Gauss-Newton straight from the constant-velocity prediction (an occluder's
    // strong edges cannot capture it) and, unless that fits as well as usual, a search around
    // the prediction (recovers from sudden starts); the one whose rows fit better wins (Misfit).
    std::optional<Registration> reg, direct_reg;
    if (good >= 3 && opt.direct_refinement) {
      RegistrationParams direct = opt.registration;
      direct.search_radius = 0;
      direct_reg = Register(piston_ref, piston_win.first, piston_win.last, sp.values, sp.origin,
                            predicted, direct);
      // a direct fit as good as the typical frame's needs no search (half the per-frame cost);
      // a wrong minimum a row off shows as outlier rows at the sharp faces (4 of ~100)
      if (direct_reg && direct_reg->inlier_fraction > 0.985 &&
          direct_reg->residual_rms < 1.5 * typical_residual)
        reg = direct_reg;
    }
    if (!reg) {
      auto search_reg = Register(piston_ref, piston_win.first, piston_win.last, sp.values,
                                 sp.origin, predicted, opt.registration);
      // The best correlation far below the typical frame's: the piston is outside the search
      // (a wrong shift by two rows decorrelates a sharp-faced profile by ~0.3, noise by ~0.01).
      const double decorrelation = search_reg ? 1 - search_reg->correlation : 2.0;
      if (searched >= 1 && decorrelation > std::max(0.05, 4 * typical_decorrelation)) {
        StoredProfile wide = sample(wide_search + 2);
        RegistrationParams p = opt.registration;
        p.search_radius = wide_search;
        auto wide_reg = Register(piston_ref, piston_win.first, piston_win.last, wide.values,
                                 wide.origin, predicted, p);
        if (wide_reg && (!search_reg || wide_reg->correlation > search_reg->correlation)) {
          search_reg = wide_reg;
          sp = std::move(wide);
        }
      } else if (search_reg) {
        typical_decorrelation =
            searched == 0 ? decorrelation : 0.8 * typical_decorrelation + 0.2 * decorrelation;
        ++searched;
      }
      reg = search_reg;
      if (direct_reg && (!search_reg || Misfit(*direct_reg) < Misfit(*search_reg)))
        reg = direct_reg;
    }
    StoredProfile bp;
    std::optional<Registration> breg;
    if (base_in_view && opt.track_base) {
      const int b0 = static_cast<int>(base_win.first) - search,
                b1 = static_cast<int>(base_win.last) + search + 1;
      bp = {normalise(sampler.Sample(f.gray, b0, b1)), static_cast<double>(std::max(0, b0))};
      breg = Register(base_ref, base_win.first, base_win.last, bp.values, bp.origin, 0.0,
                      opt.registration);
    }
    if (reg) {
      typical_residual = good == 0
                             ? std::max(reg->residual_rms, 1e-3)
                             : 0.8 * typical_residual + 0.2 * std::max(reg->residual_rms, 1e-3);
      prev_velocity = last_shift - prev_shift;
      prev_shift = good >= 1 ? last_shift : reg->shift;
      last_shift = reg->shift;
      ++good;
    }
    TrackedFrame tf;
    tf.frame = f.index;
    tf.t_s = f.t_s;
    frames.push_back(tf);
    piston_profiles.push_back(std::move(sp));
    piston_regs.push_back(reg);
    base_profiles.push_back(std::move(bp));
    base_regs.push_back(breg);
  };

  result.setup_seconds = Seconds(Clock::now() - wall_start);
  double frame_work_seconds = 0;
  auto track_timed = [&](const Frame& f) {
    const auto t0 = Clock::now();
    track_frame(f);
    frame_work_seconds += Seconds(Clock::now() - t0);
  };
  Progress progress("track " + video.filename().string(),
                    static_cast<std::size_t>(std::max(0, source->announced_frames())));
  double decode_seconds = 0;
  track_timed(first);
  const int limit = opt.max_frames > 0 ? opt.max_frames : std::numeric_limits<int>::max();
  if (opt.pipelined) {
    FrameQueue queue;
    std::thread decoder([&] {
      Frame f;
      int n = 1;
      while (n < limit) {
        const auto t0 = Clock::now();
        if (!source->Read(f)) break;
        decode_seconds += Seconds(Clock::now() - t0);
        queue.Push(std::move(f));
        ++n;
      }
      queue.Close();
    });
    Frame f;
    while (queue.Pop(f)) {
      track_timed(f);
      progress.update(static_cast<double>(frames.size()));
    }
    decoder.join();
  } else {
    Frame f;
    while (static_cast<int>(frames.size()) < limit) {
      const auto t0 = Clock::now();
      if (!source->Read(f)) break;
      decode_seconds += Seconds(Clock::now() - t0);
      track_timed(f);
      progress.update(static_cast<double>(frames.size()));
    }
  }
  result.damage = source->damage();
  result.timestamps_from = source->timestamps_from();
  result.decode_seconds = decode_seconds;

  result.frame_work_seconds = frame_work_seconds;
  const auto refine_start = Clock::now();
  // ---- refinement: super-resolved references, registration again ----
  std::vector<double> ref_samples;
  double ref_origin = 0;
  double bottom_in_ref = faces.bottom, top_in_ref = faces.top;
  double bottom_sigma = faces.bottom_sigma, top_sigma = faces.top_sigma;
  // Knots of the super-resolved reference: a quarter row (an eighth fits the noise, not the
  // profile); half a row where a short video (a fast forced discharge: ~30 moving frames) leaves
  // quarter-row phases unsampled.
  constexpr double kSpacing = 0.25;
  double spacing = kSpacing;
  // Motion blur of each frame (rows): exposure x the piston's speed in rows per frame, from the
  // current shifts; the exposure (fraction of the frame period) is fitted below.
  std::vector<double> piston_blur(piston_profiles.size(), 0.0);
  const std::vector<double> no_blur(base_profiles.size(), 0.0);
  auto update_blur = [&](double exposure) {
    const int n = static_cast<int>(piston_regs.size());
    auto shift = [&](int i) {
      return i >= 0 && i < n && piston_regs[static_cast<std::size_t>(i)]
                 ? piston_regs[static_cast<std::size_t>(i)]->shift
                 : kNaN;
    };
    for (int i = 0; i < n; ++i) {
      double v = 0.5 * (shift(i + 1) - shift(i - 1));
      if (!std::isfinite(v)) v = shift(i + 1) - shift(i);
      if (!std::isfinite(v)) v = shift(i) - shift(i - 1);
      piston_blur[static_cast<std::size_t>(i)] = std::isfinite(v) ? exposure * std::abs(v) : 0.0;
    }
  };
  auto reregister = [&](const CubicSpline& ref, Window w, const std::vector<StoredProfile>& ps,
                        std::vector<std::optional<Registration>>& regs,
                        const std::vector<double>& blur) {
    // Each frame on its own (no decoding is left to share the cores with): on two threads.
    InParallel(ps.size(), [&](std::size_t i) {
      if (!regs[i]) return;
      RegistrationParams p = opt.registration;
      p.search_radius = 0;  // from the previous pass's shift
      p.blur_rows = blur[i];
      regs[i] = Register(ref, w.first, w.last, ps[i].values, ps[i].origin, regs[i]->shift, p);
    });
  };
  // Temporal consistency: a frame far from the quadratic through its four neighbours (a wrong
  // minimum at a sudden start or behind an occluder) is registered again from that prediction.
  // `reach` neighbours each side; frames more than `threshold` rows off the robust quadratic
  // through them, and fitting worse than below_quality, are registered again from it. Runs of
  // bad frames behind an occluder need the wide fit (only for partly hidden frames: a quadratic
  // cannot follow the abrupt stop), single slips the close one.
  auto repair_pass = [&](const CubicSpline& ref, Window w, const std::vector<StoredProfile>& ps,
                         std::vector<std::optional<Registration>>& regs,
                         const std::vector<double>& blur, int reach, double threshold,
                         double misfit_allowance, double below_quality) {
    RegistrationParams p = opt.registration;
    p.search_radius = 0;
    const int n = static_cast<int>(regs.size());
    for (int i = 0; i < n; ++i) {
      if (!regs[static_cast<std::size_t>(i)]) continue;
      // only partly hidden frames (below_quality) may be far off
      if (regs[static_cast<std::size_t>(i)]->inlier_fraction >= below_quality) continue;
      // robust quadratic through the neighbours i-6..i+6 (i excluded): fit, drop those more than
      // half a row off, fit again
      std::vector<std::pair<double, double>> pts;
      for (int k = std::max(0, i - reach); k <= std::min(n - 1, i + reach); ++k)
        if (k != i && regs[static_cast<std::size_t>(k)])
          pts.emplace_back(k - i, regs[static_cast<std::size_t>(k)]->shift);
      if (static_cast<int>(pts.size()) < std::min(2 * reach, 6)) continue;
      double pred = 0;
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
      auto& cur = regs[static_cast<std::size_t>(i)];
      const auto& prof = ps[static_cast<std::size_t>(i)];
      if (std::abs(cur->shift - pred) < threshold) continue;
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
  };
  auto repair_outliers = [&](const CubicSpline& ref, Window w, const std::vector<StoredProfile>& ps,
                             std::vector<std::optional<Registration>>& regs,
                             const std::vector<double>& blur) {
    repair_pass(ref, w, ps, regs, blur, 6, 1.0, 1.0, 0.95);
    repair_pass(ref, w, ps, regs, blur, 2, 0.3, 1.5, 2.0);
  };
  repair_outliers(piston_ref, piston_win, piston_profiles, piston_regs, piston_blur);

  // Exposure: the one (0 to a whole frame period) whose deblurred reference and blurred
  // registration fit the frames best, one trial refinement pass each.
  double exposure = 0;
  double fastest = 0;  // rows per frame
  update_blur(1.0);
  for (double v : piston_blur) fastest = std::max(fastest, v);
  if (opt.fit_motion_blur && fastest > 0.5) {  // under half a row of travel, nothing to model
    double best_cost = std::numeric_limits<double>::infinity();  // residual RMS
    for (double trial : {0.0, 0.25, 0.5, 0.75, 1.0}) {
      update_blur(trial);
      // every third frame is enough to rank the exposures (and a third of the cost)
      auto regs = piston_regs;
      for (std::size_t i = 0; i < regs.size(); ++i)
        if (i % 3 != 0) regs[i].reset();
      auto stacked = StackReference(piston_profiles, regs, piston_ref, piston_win, kSpacing,
                                    nullptr, nullptr, &piston_blur);
      if (!stacked) break;
      reregister(*stacked, piston_win, piston_profiles, regs, piston_blur);
      double cost = 0;
      int used = 0;
      for (const auto& r : regs)
        if (r) cost += r->residual_rms * r->residual_rms, ++used;
      if (used == 0) break;
      // A blur model must earn its place: 3 % less residual than the sharp one (noise alone lets
      // a small exposure win by a fraction of a percent, and costs accuracy).
      const double rms = std::sqrt(cost / used);
      if (trial == 0.0 || rms < 0.97 * best_cost) best_cost = rms, exposure = trial;
    }
  }
  result.exposure = exposure;

  bool refined = false;
  for (int pass = 0; pass < opt.refine_passes; ++pass) {
    update_blur(exposure);
    auto stacked = StackReference(piston_profiles, piston_regs, piston_ref, piston_win, spacing,
                                  &ref_samples, &ref_origin, &piston_blur);
    if (!stacked && pass == 0) {
      spacing = 2 * kSpacing;
      stacked = StackReference(piston_profiles, piston_regs, piston_ref, piston_win, spacing,
                               &ref_samples, &ref_origin, &piston_blur);
    }
    if (!stacked) break;  // the piston never moved across enough sub-pixel phases
    piston_ref = *stacked;
    refined = true;
    reregister(piston_ref, piston_win, piston_profiles, piston_regs, piston_blur);
    repair_outliers(piston_ref, piston_win, piston_profiles, piston_regs, piston_blur);
    if (base_in_view && opt.track_base) {
      if (auto sb = StackReference(base_profiles, base_regs, base_ref, base_win, kSpacing, nullptr,
                                   nullptr)) {
        base_ref = *sb;
        reregister(base_ref, base_win, base_profiles, base_regs, no_blur);
      }
    }
  }

  if (refined) {
    // Faces on the super-resolved reference: a blurred step plus a line fitted around each.
    auto face = [&](double at, double& sigma) {
      const double pos = FitBlurredEdge(piston_ref, at);
      // plateau noise of the stacked reference over the edge's slope (contrast per row)
      const int c = static_cast<int>(std::lround((at - ref_origin) / spacing));
      const int w = static_cast<int>(2.0 / spacing);
      const double noise = ProfileNoise(ref_samples, c + w, c + 3 * w);
      const auto lo = static_cast<std::size_t>(std::max(0, c - w));
      const auto hi =
          static_cast<std::size_t>(std::min<int>(static_cast<int>(ref_samples.size()) - 1, c + w));
      const double contrast = std::abs(ref_samples[hi] - ref_samples[lo]);
      sigma = contrast > 0 ? noise / contrast : 0.0;
      return pos;
    };
    const double b = face(faces.bottom, bottom_sigma), t = face(faces.top, top_sigma);
    if (std::isfinite(b) && std::isfinite(t)) bottom_in_ref = b, top_in_ref = t;
  }

  result.refine_seconds = Seconds(Clock::now() - refine_start);
  // ---- calibration ----
  const double face_sep = bottom_in_ref - top_in_ref;
  cal.scale_from_piston = e.piston.height_mm / face_sep;
  cal.scale_from_piston_sigma =
      cal.scale_from_piston * std::hypot(bottom_sigma, top_sigma) / face_sep;
  if (e.camera.mm_per_px) {
    cal.mm_per_px = *e.camera.mm_per_px;
    cal.scale_source = "experiment";
  } else {
    const double w1 = 1 / std::pow(std::max(cal.scale_from_diameter_sigma, 1e-9), 2);
    const double w2 = 1 / std::pow(std::max(cal.scale_from_piston_sigma, 1e-9), 2);
    cal.mm_per_px = (w1 * cal.scale_from_diameter + w2 * cal.scale_from_piston) / (w1 + w2);
    const double chi2 = w1 * std::pow(cal.scale_from_diameter - cal.mm_per_px, 2) +
                        w2 * std::pow(cal.scale_from_piston - cal.mm_per_px, 2);
    cal.mm_per_px_sigma = std::sqrt(1 / (w1 + w2)) * std::max(1.0, std::sqrt(chi2));
    cal.scale_source = "inferred";
  }
  if (e.camera.base_y_px) {
    cal.base_y_px = *e.camera.base_y_px;
    cal.base_source = "experiment";
  } else {
    // Edge centroid of the base's rising edge on the mean profile of the frames before the start.
    const int c = static_cast<int>(std::floor(*base_guess));
    const double noise = ProfileNoise(axial, c + 3, c + 10);
    cal.base_y_px = EdgeCentroid(axial, c - 3, c + 4, noise, &cal.base_y_sigma_px);
    cal.base_source = "inferred";
  }

  for (std::size_t i = 0; i < frames.size(); ++i) {
    TrackedFrame& f = frames[i];
    if (piston_regs[i]) {
      f.piston_y_px = bottom_in_ref + piston_regs[i]->shift;
      f.piston_y_err_px = piston_regs[i]->shift_sigma;
      f.inlier_fraction = piston_regs[i]->inlier_fraction;
      f.residual_rms = piston_regs[i]->residual_rms;
    } else {
      f.piston_y_px = f.piston_y_err_px = kNaN;
    }
    f.base_shift_px = base_regs[i] ? base_regs[i]->shift : 0.0;
  }
  result.frames = std::move(frames);
  result.wall_seconds = Seconds(Clock::now() - wall_start);
  return result;
}

Run MakeMeasurementRun(const TrackResult& tr, const Experiment& e, const std::string& name,
                       const FlowOptions& flow_options) {
  const auto& cal = tr.calibration;
  const std::size_t n = tr.frames.size();
  std::vector<double> frame(n), t(n), y(n), yerr(n), bshift(n), h(n), quality(n);
  // base_shift_px is measured from frame 0. A base row from the experiment file is the rig at
  // rest, the centre of any shake, so h is measured from the base's median displacement; an
  // inferred base row is frame 0's own.
  double rest_shift = 0;
  if (cal.base_source == "experiment" && n > 0) {
    std::vector<double> shifts;
    for (const TrackedFrame& f : tr.frames) shifts.push_back(f.base_shift_px);
    std::nth_element(shifts.begin(), shifts.begin() + static_cast<long>(n / 2), shifts.end());
    rest_shift = shifts[n / 2];
  }
  for (std::size_t i = 0; i < n; ++i) {
    const TrackedFrame& f = tr.frames[i];
    frame[i] = f.frame;
    t[i] = f.t_s;
    y[i] = f.piston_y_px;
    yerr[i] = f.piston_y_err_px;
    bshift[i] = f.base_shift_px;
    h[i] = (cal.base_y_px + f.base_shift_px - rest_shift - f.piston_y_px) * cal.mm_per_px;
    quality[i] = f.inlier_fraction;
  }
  const double rel = cal.mm_per_px_sigma / cal.mm_per_px;
  const FlowEstimate flow = EstimateFlowRate(t, h, e.grains_per_mm(), rel, flow_options);
  const DischargePhases phases = DetectPhases(t, h, flow, flow.h_noise_mm);
  std::vector<double> flags(n);
  for (std::size_t i = 0; i < n; ++i) {
    int fl = phases.flags[i];
    if (!std::isfinite(y[i]))
      fl |= kNotTracked;
    else if (quality[i] < 0.5)
      fl |= kLowQuality;
    flags[i] = fl;
  }
  Run run;
  run.name = name;
  run.kind = "measurement";
  run.add("frame", frame, "frame index in the video", "1");
  run.add("t_s", t, "frame time (" + tr.timestamps_from + ")");
  run.add("piston_y_px", y, "ideal-image row of the piston's bottom face on the tube axis", "px");
  run.add("piston_y_err_px", yerr, "standard error of piston_y_px from the registration", "px");
  run.add("base_shift_px", bshift, "displacement of the base plate since frame 0 (shake)", "px");
  run.add("h_mm", h, "column height: piston bottom above the base");
  run.add("Q_per_s", flow.Q_per_s, "flow rate -(rho_b/m) A_s dh/dt");
  run.add("Q_err_per_s", flow.Q_err_per_s, "standard uncertainty of Q (noise, window bias, scale)");
  run.add("Q_half_window", flow.half_window, "frames each side in the local quadratic fit", "1");
  run.add("quality", quality, "fraction of the piston window's rows that fit the reference", "1");
  run.add("flags", flags, FlagLegend(), "1");
  run.files["experiment.toml"] = e.source_text;
  run.info["video"] = tr.video.string();
  run.info["timestamps_from"] = tr.timestamps_from;
  run.info["calibration"] = cal.Summary();
  run.info["flags"] = FlagLegend();
  if (!tr.damage.empty()) run.info["damage"] = tr.damage;
  run.numbers["mm_per_px"] = cal.mm_per_px;
  run.numbers["mm_per_px_sigma"] = cal.mm_per_px_sigma;
  run.numbers["scale_from_diameter_mm_per_px"] = cal.scale_from_diameter;
  run.numbers["scale_from_piston_mm_per_px"] = cal.scale_from_piston;
  run.numbers["base_y_px"] = cal.base_y_px;
  run.numbers["base_y_sigma_px"] = cal.base_y_sigma_px;
  run.numbers["axis_x_px"] = cal.axis_x_px;
  run.numbers["h_noise_mm"] = flow.h_noise_mm;
  run.numbers["start_frame"] = phases.start_frame;
  run.numbers["end_frame"] = phases.end_frame;
  return run;
}

}  // namespace silotwin::vision
