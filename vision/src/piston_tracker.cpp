#include "silotwin/vision/piston_tracker.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include <fmt/format.h>
#include <opencv2/core.hpp>

#include "refinement.hpp"
#include "scene.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/statistics.hpp"
#include "silotwin/vision/camera.hpp"

namespace silotwin::vision {

using refinement::Misfit;
using refinement::Registrations;
using refinement::StoredProfile;
using refinement::Window;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
using Clock = std::chrono::steady_clock;
double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// The strongest edge of the axial profile within `reach` rows of `row`, sub-pixel by the edge
// centroid; NaN if there is none.
double FaceNear(const std::vector<double>& p, double row, int reach, double noise, double* sigma) {
  const int n = static_cast<int>(p.size());
  int at = -1;
  double best = 0;
  for (int k = static_cast<int>(std::floor(row)) - reach;
       k <= static_cast<int>(std::floor(row)) + reach; ++k) {
    if (k < 0 || k + 1 >= n) continue;
    const double d = std::abs(p[static_cast<std::size_t>(k + 1)] - p[static_cast<std::size_t>(k)]);
    if (std::isfinite(d) && d > best) best = d, at = k;
  }
  if (at < 0) return kNaN;
  return EdgeCentroid(p, at - 3, at + 4, noise, sigma);
}

// How much a track jitters: the median |second difference| of the shifts of registered frames
// `stride` apart (0 if there are none), of those moving faster than `min_speed` rows per frame;
// `count`: how many went into it.
double Jitter(const Registrations& r, std::size_t stride = 1, double min_speed = 0,
              int* count = nullptr) {
  std::vector<double> d;
  for (std::size_t i = stride; i + stride < r.size(); i += stride)
    if (r[i - stride] && r[i] && r[i + stride] &&
        std::abs(r[i + stride]->shift - r[i - stride]->shift) >=
            2.0 * static_cast<double>(stride) * min_speed)
      d.push_back(std::abs(r[i + stride]->shift - 2 * r[i]->shift + r[i - stride]->shift));
  if (count) *count = static_cast<int>(d.size());
  return d.empty() ? 0.0 : Median(d);
}

std::vector<double> WindowSamples(const std::vector<double>& p, Window w) {
  std::vector<double> s;
  for (int k = static_cast<int>(w.first); k <= static_cast<int>(w.last); ++k)
    s.push_back(k >= 0 && k < static_cast<int>(p.size()) ? p[static_cast<std::size_t>(k)] : kNaN);
  return s;
}

// The region to search, in the ideal image: --roi's corners mapped through the camera model.
cv::Rect SearchRegion(const std::optional<cv::Rect>& roi, const CameraGeometry& camera) {
  const cv::Rect frame(cv::Point(0, 0), camera.image_size());
  if (!roi) return frame;
  double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
  for (const cv::Point& c : {roi->tl(), roi->br(), cv::Point(roi->x, roi->y + roi->height),
                             cv::Point(roi->x + roi->width, roi->y)}) {
    const cv::Point2d p = camera.ToIdeal(cv::Point2d(c));
    x0 = std::min(x0, p.x), y0 = std::min(y0, p.y), x1 = std::max(x1, p.x), y1 = std::max(y1, p.y);
  }
  return cv::Rect(cv::Point(static_cast<int>(std::floor(x0)), static_cast<int>(std::floor(y0))),
                  cv::Point(static_cast<int>(std::ceil(x1)), static_cast<int>(std::ceil(y1)))) &
         frame;
}

}  // namespace

struct PistonTracker::State {
  Experiment e;
  Params opt;
  double full = 255;
  std::string name;
  Clock::time_point start = Clock::now();
  std::optional<CameraGeometry> camera;
  std::optional<ProfileSampler> sampler;
  std::vector<double> axial;                                          // frame 0's profile
  double top = kNaN, bottom = kNaN, top_sigma = 0, bottom_sigma = 0;  // faces in frame 0
  Window piston_win, base_win;
  RegistrationParams piston_params;  // the options' with the levels beyond the faces free
  bool base_in_view = false;
  CubicSpline piston_ref, base_ref;
  // per frame
  std::vector<StoredProfile> piston_profiles, base_profiles;
  Registrations piston_regs, base_regs;
  std::vector<double> piston_blur;
  // image rows of a static occluder, counted as the piston passes them (CountOccluder)
  struct OccluderRow {
    int positions = 0, misfits = 0;
    double counted_at = kNaN, misfit_lo = kInf, misfit_hi = -kInf;
    bool hidden = false;
  };
  std::vector<OccluderRow> occluder;
  int occluded_first = std::numeric_limits<int>::max(), occluded_last = -1;
  // the prediction of the next frame's shift and the typical frame's fit
  int search = 8, wide_search = 8;
  double last_shift = 0, prev_shift = 0, typical_residual = 1e-3, typical_decorrelation = 0;
  int good = 0, searched = 0;
  TrackResult result;

  std::vector<double> Normalise(std::vector<double> p) const {
    for (double& v : p) v /= full;
    return p;
  }
  StoredProfile Sample(const cv::Mat& gray, Window w, double predicted, int reach) const {
    const int r0 = static_cast<int>(std::floor(w.first + predicted)) - reach;
    const int r1 = static_cast<int>(std::ceil(w.last + predicted)) + reach + 1;
    return {Normalise(sampler->Sample(gray, r0, r1)), static_cast<double>(std::max(0, r0))};
  }

  // The column below the piston does not move with it, nor does the empty tube above it; an
  // overweight on it does.
  // The first pass registers with one gain and offset (robust: an occluder's edges cannot pull
  // a free level); the refinement frees the levels where the frames show they need it.
  struct Model {
    bool levels = false, tilt = false;
  } model;
  void SetFaces() {
    RegistrationParams& p = piston_params;
    p.top_face = top, p.bottom_face = bottom;
    const bool bare = e.piston.overweight_g <= 0;  // else the overweight is above the top face
    p.free_bottom_level = model.levels;
    p.free_top_level = model.levels && bare;
    p.gain_tilt = model.tilt;
  }
  void ChooseModel();
  scene::PistonGuess FindScene(const cv::Mat& ideal, const std::vector<scene::Segment>& segs);
  void FindFaces(const scene::PistonGuess& guess);
  void FindBase(const cv::Mat& ideal, const std::vector<scene::Segment>& segs,
                const scene::PistonGuess& guess);
  std::optional<Registration> RegisterPiston(const cv::Mat& gray, StoredProfile& sp);
  double FitExposure();
  bool RefinePasses(double exposure, std::vector<double>& ref_samples, double& ref_origin,
                    double& spacing);
  void LocateFaces(const std::vector<double>& ref_samples, double ref_origin, double spacing);
  void Calibrate();
  void CountOccluder(const StoredProfile& sp, const Registration& r);
  void HideOccluded(StoredProfile& sp) const;
  void MaskStaticOccluder();
  void CheckFaces();
  double FaceResidual(std::size_t i, double face) const;
};

std::unique_ptr<PistonTracker> PistonTracker::Create(const Experiment& e, const Params& params) {
  return std::make_unique<PistonTracker>(e, params);
}

PistonTracker::PistonTracker(const Experiment& e, const Params& params)
    : s_(std::make_unique<State>()) {
  s_->e = e;
  s_->opt = params;
}

PistonTracker::~PistonTracker() = default;
const TrackResult& PistonTracker::Result() const { return s_->result; }
TrackResult& PistonTracker::MutableResult() { return s_->result; }

// The piston's pair of faces in frame 0; with the experiment's scale first of the size it
// implies, else (a wrong scale in the file: the user's word, but worth a warning) of its shape.
scene::PistonGuess PistonTracker::State::FindScene(const cv::Mat& ideal,
                                                   const std::vector<scene::Segment>& segs) {
  scene::PistonShape shape;
  shape.aspect = e.piston.height_mm / e.piston.diameter_mm;
  shape.axis_x = opt.axis_x_px ? opt.axis_x_px : e.camera.axis_x_px;
  shape.bottom_row = opt.piston_y_hint_px;
  std::optional<scene::PistonGuess> guess;
  if (e.camera.mm_per_px) {
    scene::PistonShape sized = shape;
    sized.height_px = e.piston.height_mm / *e.camera.mm_per_px;
    sized.width_px = e.silo.diameter_mm / *e.camera.mm_per_px;
    guess = scene::FindPistonBlock(segs, sized);
  }
  if (!guess) guess = scene::FindPistonBlock(segs, shape);
  if (!guess)
    throw InputError(fmt::format(
        "{}: frame 0: no piston found: no pair of straight horizontal faces of the piston's "
        "shape (height_mm / diameter_mm = {:.3f}) in the {}x{} region searched; point at the "
        "tube with --roi X,Y,W,H, --axis-x PX or --piston-y-px, and check with --inspect",
        name, shape.aspect, result.scene.region.width, result.scene.region.height));
  (void)ideal;
  return *guess;
}

void PistonTracker::State::FindFaces(const scene::PistonGuess& guess) {
  const double noise = ProfileNoise(axial, guess.top.row + 4, guess.bottom.row - 3);
  top = FaceNear(axial, guess.top.row + 0.5, 2, noise, &top_sigma);
  bottom = FaceNear(axial, guess.bottom.row + 0.5, 2, noise, &bottom_sigma);
  // Faces crossed or outside the image (texture whose edge centroid runs off) are no piston: the
  // windows between them would be empty, reversed or unbounded.
  if (!(top >= 0 && bottom > top + 2 && bottom < static_cast<double>(axial.size())))
    throw InputError(
        fmt::format("{}: frame 0: the piston's faces near rows {} and {} do not "
                    "show on the tube's axial profile",
                    name, guess.top.row, guess.bottom.row));
  const double sep = bottom - top;
  if (e.camera.mm_per_px) {
    const double expected = e.piston.height_mm / *e.camera.mm_per_px;
    if (std::abs(sep - expected) > std::max(1.0, 0.03 * expected))
      result.warnings.push_back(fmt::format(
          "{}: frame 0: the piston's faces are {:.1f} px apart, i.e. {:.2f} mm at [camera] "
          "mm_per_px = {:g}, but [piston] height_mm = {:g} (the image suggests mm_per_px = "
          "{:.5f}); using the experiment file's scale",
          name, sep, sep * *e.camera.mm_per_px, *e.camera.mm_per_px, e.piston.height_mm,
          e.piston.height_mm / sep));
  }
}

void PistonTracker::State::FindBase(const cv::Mat& ideal, const std::vector<scene::Segment>& segs,
                                    const scene::PistonGuess& guess) {
  SceneCalibration& cal = result.calibration;
  const auto edge = scene::FindBasePlate(ideal, segs, guess, result.scene.band_half_px);
  if (edge) {
    cal.image_base_y_px = edge->row;
    result.scene.plate_x0 = edge->x0, result.scene.plate_x1 = edge->x1;
  }
  if (e.camera.base_y_px) {
    cal.base_y_px = *e.camera.base_y_px;
    cal.base_source = "experiment";
    if (edge && std::abs(edge->row - cal.base_y_px) > std::max(1.0, 3 * edge->sigma))
      result.warnings.push_back(
          fmt::format("{}: frame 0: the base plate's edge is at row {:.2f} +- {:.2f}, but [camera] "
                      "base_y_px = {:g}; using the experiment file's",
                      name, edge->row, edge->sigma, cal.base_y_px));
  } else if (edge) {
    cal.base_y_px = edge->row;
    cal.base_y_sigma_px = edge->sigma;
    cal.base_source = "inferred";
  } else {
    throw InputError(
        fmt::format("{}: frame 0: no base plate edge below the piston, and the "
                    "experiment file gives no [camera] base_y_px",
                    name));
  }
  const double b = cal.base_y_px;
  base_in_view = b > 8 && b + 12 < static_cast<double>(axial.size());
  if (base_in_view) {
    base_win = {std::floor(b) - 4, std::floor(b) + 8};
    base_ref = CubicSpline(WindowSamples(axial, base_win), base_win.first);
  }
}

void PistonTracker::Init(const Frame& first, double full_scale, const std::string& source_name) {
  State& s = *s_;
  s.full = full_scale;
  s.name = source_name;
  const cv::Size size = first.gray.size();
  s.camera = CameraGeometry::FromExperiment(s.e, size);
  const cv::Mat ideal = scene::IdealImage(first.gray, s.full, *s.camera);
  s.result.scene.region = SearchRegion(s.opt.roi, *s.camera);
  scene::SegmentParams sp;
  sp.region = s.result.scene.region;
  sp.min_length = s.e.camera.mm_per_px
                      ? static_cast<int>(0.5 * s.e.piston.diameter_mm / *s.e.camera.mm_per_px)
                      : std::max(16, size.width / 40);
  const auto segs = scene::HorizontalSegments(ideal, sp);
  const scene::PistonGuess guess = s.FindScene(ideal, segs);

  SceneCalibration& cal = s.result.calibration;
  cal.axis_x_px = s.opt.axis_x_px ? *s.opt.axis_x_px : s.e.camera.axis_x_px.value_or(guess.axis_x);
  cal.piston_width_px = guess.width_px;
  s.result.scene.axis_x_px = cal.axis_x_px;
  const int half_band = std::max(2, static_cast<int>(0.5 * s.opt.band_fraction * guess.width_px));
  s.result.scene.band_half_px = half_band;
  s.sampler.emplace(*s.camera, cal.axis_x_px, half_band, 0, size.height);
  s.axial = s.Normalise(s.sampler->Sample(first.gray, 0, size.height));
  s.occluder.assign(s.axial.size(), {});
  s.FindFaces(guess);
  s.FindBase(ideal, segs, guess);

  const int m = s.opt.face_margin_px;
  s.piston_win = {std::floor(s.top) - m, std::ceil(s.bottom) + m};
  s.piston_ref = CubicSpline(WindowSamples(s.axial, s.piston_win), s.piston_win.first);
  s.result.scene.top_row = s.top, s.result.scene.bottom_row = s.bottom;
  s.result.scene.window_first = s.piston_win.first, s.result.scene.window_last = s.piston_win.last;
  s.piston_params = s.opt.registration;
  s.SetFaces();
  s.search = s.opt.registration.search_radius + 2;
  // A wide search (half the window) where the prediction fails: a sudden start from rest or a
  // sudden stop (a forced discharge moves ~10 rows per frame and starts within one frame).
  s.wide_search =
      std::max(s.search, static_cast<int>(0.5 * (s.piston_win.last - s.piston_win.first)));
  s.Calibrate();  // from frame 0's faces; Refine calibrates again from the refined ones
  s.result.setup_seconds = Seconds(Clock::now() - s.start);
  Update(first);
}

// Two candidates: Gauss-Newton straight from the constant-velocity prediction (an occluder's
// strong edges cannot capture it) and, unless that fits as well as usual, a search around the
// prediction (recovers from sudden starts); the one whose rows fit better wins (Misfit).
std::optional<Registration> PistonTracker::State::RegisterPiston(const cv::Mat& gray,
                                                                 StoredProfile& sp) {
  const double predicted = good >= 2 ? 2 * last_shift - prev_shift : last_shift;
  sp = Sample(gray, piston_win, predicted, search);
  HideOccluded(sp);
  const Window& w = piston_win;
  std::optional<Registration> direct_reg;
  if (good >= 3 && opt.direct_refinement) {
    RegistrationParams direct = piston_params;
    direct.search_radius = 0;
    direct_reg = Register(piston_ref, w.first, w.last, sp.values, sp.origin, predicted, direct);
    // a direct fit as good as the typical frame's needs no search (half the per-frame cost);
    // a wrong minimum a row off shows as outlier rows at the sharp faces (4 of ~100)
    if (direct_reg && direct_reg->inlier_fraction > 0.985 &&
        direct_reg->residual_rms < 1.5 * typical_residual)
      return direct_reg;
  }
  auto search_reg =
      Register(piston_ref, w.first, w.last, sp.values, sp.origin, predicted, piston_params);
  // The best correlation far below the typical frame's: the piston is outside the search (a
  // wrong shift by two rows decorrelates a sharp-faced profile by ~0.3, noise by ~0.01).
  const double decorrelation = search_reg ? 1 - search_reg->correlation : 2.0;
  if (searched >= 1 && decorrelation > std::max(0.05, 4 * typical_decorrelation)) {
    StoredProfile wide = Sample(gray, piston_win, predicted, wide_search + 2);
    HideOccluded(wide);
    RegistrationParams p = piston_params;
    p.search_radius = wide_search;
    auto wide_reg = Register(piston_ref, w.first, w.last, wide.values, wide.origin, predicted, p);
    if (wide_reg && (!search_reg || wide_reg->correlation > search_reg->correlation)) {
      search_reg = wide_reg;
      sp = std::move(wide);
    }
  } else if (search_reg) {
    typical_decorrelation =
        searched == 0 ? decorrelation : 0.8 * typical_decorrelation + 0.2 * decorrelation;
    ++searched;
  }
  if (direct_reg && (!search_reg || Misfit(*direct_reg) < Misfit(*search_reg))) return direct_reg;
  return search_reg;
}

std::optional<double> PistonTracker::Update(const Frame& f) {
  State& s = *s_;
  const auto t0 = Clock::now();
  StoredProfile sp;
  const std::optional<Registration> reg = s.RegisterPiston(f.gray, sp);
  if (reg) s.CountOccluder(sp, *reg);
  StoredProfile bp;
  std::optional<Registration> breg;
  if (s.base_in_view && s.opt.track_base) {
    bp = s.Sample(f.gray, s.base_win, 0.0, s.search);
    breg = Register(s.base_ref, s.base_win.first, s.base_win.last, bp.values, bp.origin, 0.0,
                    s.opt.registration);
  }
  if (reg) {
    const double r = std::max(reg->residual_rms, 1e-3);
    s.typical_residual = s.good == 0 ? r : 0.8 * s.typical_residual + 0.2 * r;
    s.prev_shift = s.good >= 1 ? s.last_shift : reg->shift;
    s.last_shift = reg->shift;
    ++s.good;
  }
  TrackedFrame tf;
  tf.frame = f.index;
  tf.t_s = f.t_s;
  tf.piston_y_px = reg ? s.bottom + reg->shift : kNaN;
  s.result.frames.push_back(tf);
  s.piston_profiles.push_back(std::move(sp));
  s.piston_regs.push_back(reg);
  s.base_profiles.push_back(std::move(bp));
  s.base_regs.push_back(breg);
  s.result.frame_work_seconds += Seconds(Clock::now() - t0);
  return tf.piston_y_px;
}

// The exposure (0 to a whole frame period) whose deblurred reference and blurred registration
// give the smoothest track (Jitter over the moving frames), one trial refinement pass each on
// every third frame. The piston's motion is smooth, so a wrong blur model shows as jitter (an
// error correlated over neighbouring frames: three frames apart it stands out of the noise
// better than between neighbours, though a forced discharge's acceleration adds ~0.1 px to
// every exposure's second differences alike), while the registration
// residual hardly tells the exposures apart on noisy video (flicker and vignetting let a whole
// frame's blur fit 4 % better than none on a sharp video; the true 0.8 fitted worse than none).
// A blur must earn its place: the least exposure whose jitter is within one standard error of
// the least jitter (the median of n |second differences|: 1.17 / sqrt(n) of it, relative).
double PistonTracker::State::FitExposure() {
  double fastest = 0;  // rows per frame
  for (double v : refinement::MotionBlur(piston_regs, 1.0)) fastest = std::max(fastest, v);
  if (!opt.fit_motion_blur || fastest <= 0.5) return 0;  // under half a row of travel
  constexpr std::size_t kStride = 3;
  const std::vector<double> trials = {0.0, 0.25, 0.5, 0.75, 1.0};
  std::vector<double> jitters;
  int n = 0;
  for (double trial : trials) {
    const auto blur = refinement::MotionBlur(piston_regs, trial);
    auto regs = piston_regs;
    for (std::size_t i = 0; i < regs.size(); ++i)
      if (i % kStride != 0) regs[i].reset();
    auto stacked = refinement::StackReference(piston_profiles, regs, piston_ref, piston_win, 0.25,
                                              nullptr, nullptr, blur, piston_params);
    if (!stacked) break;
    refinement::Reregister(*stacked, piston_win, piston_profiles, regs, blur, piston_params);
    // the moving frames: at rest every exposure is the sharp model
    jitters.push_back(Jitter(regs, kStride, 0.5, trial == 0.0 ? &n : nullptr));
  }
  if (jitters.empty() || n == 0) return 0;
  const double least = *std::min_element(jitters.begin(), jitters.end());
  std::size_t k = 0;
  while (jitters[k] > least * (1 + 1.17 / std::sqrt(n))) ++k;
  return trials[k];
}

// Alternations of the super-resolved reference and re-registration (and repair); false if the
// piston never crossed enough sub-pixel phases for a super-resolved reference.
bool PistonTracker::State::RefinePasses(double exposure, std::vector<double>& ref_samples,
                                        double& ref_origin, double& spacing) {
  // Knots a quarter row apart (an eighth fits the noise, not the profile); half a row where a
  // short video (a fast forced discharge: ~30 moving frames) leaves quarter-row phases unsampled.
  constexpr double kSpacing = 0.25;
  spacing = kSpacing;
  bool refined = false;
  const std::vector<double> no_blur(base_profiles.size(), 0.0);
  for (int pass = 0; pass < opt.refine_passes; ++pass) {
    piston_blur = refinement::MotionBlur(piston_regs, exposure);
    auto stack = [&](double sp) {
      return refinement::StackReference(piston_profiles, piston_regs, piston_ref, piston_win, sp,
                                        &ref_samples, &ref_origin, piston_blur, piston_params);
    };
    auto stacked = stack(spacing);
    if (!stacked && pass == 0) stacked = stack(spacing = 2 * kSpacing);
    if (!stacked) break;
    piston_ref = *stacked;
    refined = true;
    LocateFaces(ref_samples, ref_origin, spacing);
    refinement::Reregister(piston_ref, piston_win, piston_profiles, piston_regs, piston_blur,
                           piston_params);
    refinement::RepairOutliers(piston_ref, piston_win, piston_profiles, piston_regs, piston_blur,
                               piston_params);
    if (base_in_view && opt.track_base) {
      if (auto sb =
              refinement::StackReference(base_profiles, base_regs, base_ref, base_win, kSpacing,
                                         nullptr, nullptr, no_blur, opt.registration)) {
        base_ref = *sb;
        refinement::Reregister(base_ref, base_win, base_profiles, base_regs, no_blur,
                               opt.registration);
      }
    }
  }
  return refined;
}

// Faces on the super-resolved reference, each a blurred step plus a line fitted to the rows
// outside the piston (3.5 rows beyond the face) and only the face's first row inside it: the
// piston's interior beside a face is not the face (under the top face, lit from above through the
// empty tube, the acrylic glows in a bright rim that a symmetric step fit takes for part of the
// step: 0.1 px high on the independent renderer's videos, 0.15 % of the scale). One optics images
// both faces, and a feature beside a face can only widen its fitted step, so both take the blur
// of the sharper face's symmetric fit. The standard error: the plateau noise of the stacked
// reference over the edge's contrast.
void PistonTracker::State::LocateFaces(const std::vector<double>& ref_samples, double ref_origin,
                                       double spacing) {
  constexpr double kOutside = 3.5, kInside = 1.0;
  const double blur = std::min(FittedEdgeBlur(piston_ref, top, kOutside),
                               FittedEdgeBlur(piston_ref, bottom, kOutside));
  if (!std::isfinite(blur)) return;
  auto standard_error = [&](double at) {
    const int c = static_cast<int>(std::lround((at - ref_origin) / spacing));
    const int w = static_cast<int>(2.0 / spacing);
    const double noise = ProfileNoise(ref_samples, c + w, c + 3 * w);
    const auto lo = static_cast<std::size_t>(std::max(0, c - w));
    const auto hi =
        static_cast<std::size_t>(std::min<int>(static_cast<int>(ref_samples.size()) - 1, c + w));
    const double contrast = std::abs(ref_samples[hi] - ref_samples[lo]);
    return contrast > 0 ? noise / contrast : 0.0;
  };
  // the one-sided fit within a row of the reference's steepest point within 2.5 rows of the
  // face (the first pass's faces come from one frame's whole rows, and can be a row off)
  auto near = [&](double at) {
    double best = at, slope = 0;
    for (double x = at - 2.5; x <= at + 2.5 + 1e-9; x += 0.05)
      if (const double d = std::abs(piston_ref.derivative(x)); d > slope) slope = d, best = x;
    return best;
  };
  const double t = FitEdgeOutside(piston_ref, near(top), kOutside, kInside, blur);
  const double b = FitEdgeOutside(piston_ref, near(bottom), kOutside, kOutside, blur);
  if (!std::isfinite(b) || !std::isfinite(t)) return;
  bottom = b, top = t;
  bottom_sigma = standard_error(b), top_sigma = standard_error(t);
  piston_params.face_sigma = blur;
  SetFaces();
}

void PistonTracker::State::Calibrate() {
  SceneCalibration& cal = result.calibration;
  const double face_sep = bottom - top;
  // each face's fit is good to ~0.02 px on rendered video whatever its noise estimate says
  const double sep_sigma = std::hypot(std::hypot(bottom_sigma, 0.02), std::hypot(top_sigma, 0.02));
  cal.scale_from_piston = e.piston.height_mm / face_sep;
  cal.scale_from_piston_sigma = cal.scale_from_piston * sep_sigma / face_sep;
  if (e.camera.mm_per_px) {
    cal.mm_per_px = *e.camera.mm_per_px;
    cal.scale_source = "experiment";
  } else {
    cal.mm_per_px = cal.scale_from_piston;
    cal.mm_per_px_sigma = cal.scale_from_piston_sigma;
    cal.scale_source = "inferred";
  }
}

// A static occluder (a clamp of the stand in front of the tube) hides the same image rows
// whatever the piston's position, while a mismatch of the piston's own (a face fitted a row off,
// a grain on it, the column's grains beside a face) moves with it or comes and goes. An image row
// that does not fit (beyond the Tukey cutoff) at more than half of the distinct piston positions
// (a row or more apart) whose window covered it, at least six, over which the piston moved more
// than the window's margin (so not just the rows beyond a face), is hidden from then on, with a
// row each side for the occluder's blurred edges. Counted while the video is read, so that the
// occluder's edges cannot capture the first pass's registration behind it.
void PistonTracker::State::CountOccluder(const StoredProfile& sp, const Registration& r) {
  constexpr int kPositions = 6, kEdge = 1;
  const int rows = static_cast<int>(occluder.size());
  const double cutoff = piston_params.tukey_c * std::max(r.residual_rms, piston_params.noise_floor);
  for (std::size_t k = 0; k < sp.values.size(); ++k) {
    const double y = sp.origin + static_cast<double>(k);
    const double x = y - r.shift;
    if (x < piston_win.first || x > piston_win.last || y >= rows || !std::isfinite(sp.values[k]))
      continue;
    OccluderRow& o = occluder[static_cast<std::size_t>(y)];
    if (std::abs(r.shift - o.counted_at) < 1.0) continue;
    o.counted_at = r.shift;
    ++o.positions;
    if (std::abs(sp.values[k] - ModelValue(piston_ref, piston_win.first, piston_win.last, r,
                                           piston_params, y)) > cutoff) {
      ++o.misfits;
      o.misfit_lo = std::min(o.misfit_lo, r.shift), o.misfit_hi = std::max(o.misfit_hi, r.shift);
    }
    if (o.positions < kPositions || 2 * o.misfits <= o.positions ||
        o.misfit_hi - o.misfit_lo <= opt.face_margin_px + 1.0)
      continue;
    const int row = static_cast<int>(y);
    for (int d = -kEdge; d <= kEdge; ++d)
      if (row + d >= 0 && row + d < rows) occluder[static_cast<std::size_t>(row + d)].hidden = true;
    occluded_first = std::min(occluded_first, row), occluded_last = std::max(occluded_last, row);
  }
}

void PistonTracker::State::HideOccluded(StoredProfile& sp) const {
  if (occluded_last < 0) return;
  for (std::size_t k = 0; k < sp.values.size(); ++k) {
    const auto y = static_cast<std::size_t>(sp.origin + static_cast<double>(k));
    if (y < occluder.size() && occluder[y].hidden) sp.values[k] = kNaN;
  }
}

// The occluder's rows taken out of every frame (those read before they were known too): each
// frame is then fitted from the piston's visible rows alone (it is rigid, and its profile known
// from the frames that see it), and a face among the hidden rows is flagged (CheckFaces). The
// rows are named in a warning, for the user to check.
void PistonTracker::State::MaskStaticOccluder() {
  if (occluded_last < 0) return;
  for (StoredProfile& sp : piston_profiles) HideOccluded(sp);
  refinement::Reregister(piston_ref, piston_win, piston_profiles, piston_regs, piston_blur,
                         piston_params);
  result.warnings.push_back(fmt::format(
      "{}: rows {} to {} of the tube are hidden whatever the piston's position (a clamp in front "
      "of it?): the piston is fitted from its visible rows there, and frames with a face behind "
      "them are flagged",
      name, occluded_first, occluded_last));
}
// Mean |residual| of frame i's rows within 1.5 rows of `face` (reference rows) against the
// reference at its registration; NaN if it has none there or some are hidden (outside the image
// or behind a static occluder: MaskStaticOccluder).
double PistonTracker::State::FaceResidual(std::size_t i, double face) const {
  const Registration& reg = *piston_regs[i];
  RegistrationParams params = piston_params;
  params.blur_rows = piston_blur.empty() ? 0.0 : piston_blur[i];
  const StoredProfile& p = piston_profiles[i];
  double sum = 0;
  int n = 0;
  for (std::size_t k = 0; k < p.values.size(); ++k) {
    const double x = p.origin + static_cast<double>(k) - reg.shift;
    if (std::abs(x - face) > 1.5) continue;
    if (!std::isfinite(p.values[k])) return kNaN;
    const double y = p.origin + static_cast<double>(k);
    sum += std::abs(p.values[k] -
                    ModelValue(piston_ref, piston_win.first, piston_win.last, reg, params, y));
    ++n;
  }
  return n > 0 ? sum / n : kNaN;
}

// Each frame's faces: rows within 1.5 of a face that do not fit the reference (beyond the Tukey
// cutoff on average) hide that face (a clamp in front of the tube). With one face hidden the
// shift is carried by the other and the piston's body (the piston is rigid), and flagged.
void PistonTracker::State::CheckFaces() {
  std::vector<double> residuals;
  for (const auto& r : piston_regs)
    if (r) residuals.push_back(r->residual_rms);
  const double typical = residuals.empty() ? 1e-3 : std::max(1e-3, Median(residuals));
  const double contrast = std::abs(piston_ref.value(bottom + 2.5) - piston_ref.value(bottom - 2.5));
  result.edge_fit_residual = contrast > 0 ? typical / contrast : kNaN;
  std::vector<double> face_bottom(piston_regs.size(), kNaN), face_top(piston_regs.size(), kNaN);
  for (std::size_t i = 0; i < piston_regs.size(); ++i)
    if (piston_regs[i])
      face_bottom[i] = FaceResidual(i, bottom), face_top[i] = FaceResidual(i, top);
  const double typical_bottom = Median(face_bottom), typical_top = Median(face_top);
  for (std::size_t i = 0; i < piston_regs.size(); ++i) {
    TrackedFrame& f = result.frames[i];
    const auto& reg = piston_regs[i];
    f.base_shift_px = base_regs[i] ? base_regs[i]->shift : 0.0;
    if (!reg) {
      f.piston_y_px = f.piston_y_err_px = kNaN;
      f.confidence = 0;
      f.bottom_visible = f.top_visible = false;
      continue;
    }
    f.piston_y_px = bottom + reg->shift;
    f.piston_y_err_px = reg->shift_sigma;
    f.inlier_fraction = reg->inlier_fraction;
    f.residual_rms = reg->residual_rms;
    // hidden: beyond the Tukey cutoff, and far above what the face shows in the typical frame
    // (a face's rows always fit a little worse than the body's: the levels beside it change)
    const double cutoff =
        opt.registration.tukey_c * std::max(reg->residual_rms, opt.registration.noise_floor);
    f.bottom_visible = face_bottom[i] < std::max(cutoff, 4 * typical_bottom);
    f.top_visible = face_top[i] < std::max(cutoff, 4 * typical_top);
    // a residual above the typical frame's lowers it, once above a gray level or so (on clean
    // video residuals of a tenth of a level vary by factors without meaning anything)
    const double floor = 0.5 * opt.registration.noise_floor;
    f.confidence = reg->inlier_fraction *
                   std::min(1.0, std::max(typical, floor) / std::max(reg->residual_rms, floor));
    if (!f.bottom_visible || !f.top_visible) f.confidence *= 0.6;
    if (!f.bottom_visible && !f.top_visible) f.confidence = 0;
  }
}

// The registration model: free levels beyond the faces and a gain tilt across the window cost
// precision where they are not needed (a column that moves with the piston near it, a uniform
// empty tube, even light), and remove a bias where they are (the background seen through the
// tube, grains rearranging under the piston; vignetting, a lamp to one side). The piston's motion
// is smooth (Q changes over seconds, not frames), so of the first pass's model (one gain and
// offset), that with a tilt and that with free levels and a tilt, the one whose shifts jitter
// least from frame to frame (median |second difference|) follows the piston, not its
// surroundings.
void PistonTracker::State::ChooseModel() {
  auto jitter = [](const Registrations& r) { return Jitter(r); };
  // Each model after one refinement pass of its own (a super-resolved reference from its shifts,
  // every frame registered again): the first pass's reference is one noisy frame, whose noise
  // would decide instead of the model.
  auto trial = [&](Model m, Registrations& regs) {
    model = m;
    SetFaces();
    refinement::Reregister(piston_ref, piston_win, piston_profiles, regs, piston_blur,
                           piston_params);
    const auto stacked =
        refinement::StackReference(piston_profiles, regs, piston_ref, piston_win, 0.25, nullptr,
                                   nullptr, piston_blur, piston_params);
    if (!stacked) return jitter(regs);
    Registrations again = regs;
    refinement::Reregister(*stacked, piston_win, piston_profiles, again, piston_blur,
                           piston_params);
    return jitter(again);
  };
  double best = std::numeric_limits<double>::infinity();
  Registrations chosen;
  Model best_model;
  for (const Model c : {Model{false, false}, Model{false, true}, Model{true, true}}) {
    Registrations regs = piston_regs;
    if (const double j = trial(c, regs); j < best) {
      best = j;
      chosen = std::move(regs);
      best_model = c;
    }
  }
  piston_regs = std::move(chosen);
  model = best_model;
  SetFaces();
  result.model = model.levels ? "free levels beyond the faces, gain tilt"
                              : (model.tilt ? "gain tilt" : "one gain and offset");
}

void PistonTracker::Refine() {
  State& s = *s_;
  const auto refine_start = Clock::now();
  s.piston_blur.assign(s.piston_profiles.size(), 0.0);
  refinement::RepairOutliers(s.piston_ref, s.piston_win, s.piston_profiles, s.piston_regs,
                             s.piston_blur, s.piston_params);
  s.MaskStaticOccluder();
  s.ChooseModel();
  s.result.exposure = s.FitExposure();
  std::vector<double> ref_samples;
  double ref_origin = 0, spacing = 0.25;
  s.RefinePasses(s.result.exposure, ref_samples, ref_origin, spacing);
  s.Calibrate();
  s.CheckFaces();
  s.result.scene.top_row = s.top, s.result.scene.bottom_row = s.bottom;
  s.result.refine_seconds = Seconds(Clock::now() - refine_start);
}

}  // namespace silotwin::vision
