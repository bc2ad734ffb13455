#include "silotwin/vision/camera_calibration.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>

#include <ceres/ceres.h>
#include <fmt/format.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "silotwin/core/error.hpp"
#include "silotwin/core/statistics.hpp"
#include "silotwin/vision/camera.hpp"

namespace silotwin::vision {

namespace {
// Row-major index of grid point (x, y) in rows of `width` (computed in size_t).
std::size_t GridIndex(int x, int y, int width) {
  return static_cast<std::size_t>(y) * static_cast<std::size_t>(width) +
         static_cast<std::size_t>(x);
}
}  // namespace

BoardSpec BoardSpec::Parse(const std::string& size, double square_mm, const std::string& what) {
  int w = 0, h = 0;
  char tail = 0;
  if (std::sscanf(size.c_str(), "%dx%d%c", &w, &h, &tail) != 2 || w < 3 || h < 3)
    throw InputError(fmt::format(
        "{} {}: expected the inner corners as WxH, at least 3x3 (a 10x7-square board is 9x6)", what,
        size));
  if (!(square_mm > 0) || !std::isfinite(square_mm))
    throw InputError(fmt::format("--square-mm {:g}: the square size must be positive", square_mm));
  return {{w, h}, square_mm};
}

BoardView FindBoard(const cv::Mat& gray, const BoardSpec& board, const std::string& source) {
  if (gray.channels() != 1 || (gray.depth() != CV_8U && gray.depth() != CV_16U))
    throw InputError(fmt::format("{}: not a gray 8- or 16-bit image", source));
  // 16-bit images (often 10 or 12 significant bits) are stretched to their own range first.
  cv::Mat image32, image8;
  gray.convertTo(image32, CV_32F);
  if (gray.depth() == CV_16U) cv::normalize(image32, image32, 0, 255, cv::NORM_MINMAX);
  image32.convertTo(image8, CV_8U);
  std::vector<cv::Point2f> found;
  const bool ok =
      cv::findChessboardCorners(image8, board.inner_corners, found,
                                cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE);
  if (!ok || found.size() != static_cast<std::size_t>(board.inner_corners.area()))
    throw InputError(fmt::format(
        "{}: no checkerboard with {}x{} inner corners found (check --board: a board of 10x7 "
        "squares has 9x6 inner corners, and the whole board with its white margin must be in view)",
        source, board.inner_corners.width, board.inner_corners.height));
  // Refinement: cv::cornerSubPix on the image smoothed by a Gaussian of 7.5 % of the corner
  // spacing, in a window of half-width 27 % of it. An X-corner is point-symmetric, so the
  // smoothing does not move it, but it removes the pixel-phase bias of the gradient criterion: on
  // rendered boards (26.7 px squares, 0.7 px lens blur) the corner error falls from 0.05 px RMS
  // (no smoothing, 0.4-spacing window) to 0.014 px clean and 0.019 px at noise 2/255.
  const int w = board.inner_corners.width;
  double spacing = 1e9;
  for (std::size_t k = 0; k + 1 < found.size(); ++k)
    if ((k + 1) % static_cast<std::size_t>(w) != 0)
      spacing = std::min(spacing, static_cast<double>(cv::norm(found[k + 1] - found[k])));
  cv::Mat smooth;
  cv::GaussianBlur(image32, smooth, cv::Size(0, 0), std::min(3.0, 0.075 * spacing));
  const int half = std::clamp(static_cast<int>(std::lround(0.27 * spacing)), 2, 12);
  cv::cornerSubPix(smooth, found, cv::Size(half, half), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 100, 1e-4));

  // Canonical order: ix along +x, iy along +y, whichever corner the detector started from.
  const int h = board.inner_corners.height;
  const cv::Point2f along_row = found[1] - found[0];
  const cv::Point2f along_col = found[static_cast<std::size_t>(w)] - found[0];
  const bool rows_along_x = std::abs(along_row.x) >= std::abs(along_row.y);
  BoardView view;
  view.source = source;
  view.image_size = gray.size();
  view.grid = rows_along_x ? cv::Size(w, h) : cv::Size(h, w);
  view.corners.resize(found.size());
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) {
      int ix = 0, iy = 0;
      if (rows_along_x) {
        ix = along_row.x > 0 ? c : w - 1 - c;
        iy = along_col.y > 0 ? r : h - 1 - r;
      } else {
        ix = along_col.x > 0 ? r : h - 1 - r;
        iy = along_row.y > 0 ? c : w - 1 - c;
      }
      const cv::Point2f p = found[GridIndex(c, r, w)];
      view.corners[GridIndex(ix, iy, view.grid.width)] = {p.x, p.y};
    }
  return view;
}

namespace {

// One corner: the ideal point origin + (ix, iy) square / mm_per_px through RollAndDistort, minus
// where it was found in the recorded image.
struct CornerResidual {
  double x_mm, y_mm;         // on the board, from corner (0, 0)
  double u, v;               // found, recorded image
  double cx, cy, half_diag;  // the image's centre and half-diagonal (camera.hpp)
  template <typename T>
  bool operator()(const T* roll_deg, const T* k1, const T* mm_per_px, const T* origin,
                  T* residual) const {
    using std::cos, std::sin;
    const T roll = roll_deg[0] * (kPi / 180.0);
    const T x = origin[0] + x_mm / mm_per_px[0] - cx, y = origin[1] + y_mm / mm_per_px[0] - cy;
    T xd, yd;
    RollAndDistort(x, y, cos(roll), sin(roll), k1[0], half_diag, xd, yd);
    residual[0] = xd + cx - u;
    residual[1] = yd + cy - v;
    return true;
  }
  // Corner (ix, iy) of a view, as found in its image.
  static CornerResidual Of(const BoardView& view, const BoardSpec& board, int ix, int iy) {
    const cv::Point2d found = view.corners[GridIndex(ix, iy, view.grid.width)];
    const cv::Point2d centre = ImageCentre(view.image_size);
    return {
        ix * board.square_mm,         iy * board.square_mm, found.x, found.y, centre.x, centre.y,
        HalfDiagonal(view.image_size)};
  }
};

struct Fit {
  double roll_deg = 0, k1 = 0, mm_per_px = 0;
  std::vector<std::array<double, 2>> origin;
  double cov_roll = 0, cov_k1 = 0, cov_scale = 0;  // unit-weight covariance (px^-2 scaled later)
  double ssr = 0;
  int residuals = 0, parameters = 0;
};

// Least squares over the corners not in `excluded` (per view, per corner index); with
// robust_scale_px > 0 under a Cauchy loss of that scale (for finding outliers).
Fit Solve(const std::vector<BoardView>& views, const BoardSpec& board, Fit start,
          const std::vector<std::vector<bool>>& excluded, double robust_scale_px = 0) {
  ceres::Problem problem;
  Fit fit = std::move(start);
  int residuals = 0;
  for (std::size_t v = 0; v < views.size(); ++v) {
    const BoardView& view = views[v];
    for (int iy = 0; iy < view.grid.height; ++iy)
      for (int ix = 0; ix < view.grid.width; ++ix) {
        const std::size_t k = GridIndex(ix, iy, view.grid.width);
        if (excluded[v][k]) continue;
        const CornerResidual r = CornerResidual::Of(view, board, ix, iy);
        problem.AddResidualBlock(
            new ceres::AutoDiffCostFunction<CornerResidual, 2, 1, 1, 1, 2>(new CornerResidual(r)),
            robust_scale_px > 0 ? new ceres::CauchyLoss(robust_scale_px) : nullptr, &fit.roll_deg,
            &fit.k1, &fit.mm_per_px, fit.origin[v].data());
        residuals += 2;
      }
  }
  problem.SetParameterLowerBound(&fit.mm_per_px, 0, 1e-9);
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.max_num_iterations = 100;
  options.function_tolerance = 1e-14;
  options.parameter_tolerance = 1e-14;
  options.gradient_tolerance = 1e-16;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  if (!summary.IsSolutionUsable())
    throw RunError(fmt::format("calibrate-camera: Ceres found no solution: {}", summary.message));
  ceres::Covariance::Options cov_options;
  cov_options.algorithm_type = ceres::DENSE_SVD;
  ceres::Covariance covariance(cov_options);
  const std::vector<std::pair<const double*, const double*>> blocks = {
      {&fit.roll_deg, &fit.roll_deg}, {&fit.k1, &fit.k1}, {&fit.mm_per_px, &fit.mm_per_px}};
  if (!covariance.Compute(blocks, &problem))
    throw InputError(fmt::format(
        "{}{}: roll, k1 and scale are not determined by the corners (singular information "
        "matrix): use views that spread over the frame",
        views.front().source,
        views.size() > 1 ? fmt::format(" (and {} more)", views.size() - 1) : ""));
  covariance.GetCovarianceBlock(&fit.roll_deg, &fit.roll_deg, &fit.cov_roll);
  covariance.GetCovarianceBlock(&fit.k1, &fit.k1, &fit.cov_k1);
  covariance.GetCovarianceBlock(&fit.mm_per_px, &fit.mm_per_px, &fit.cov_scale);
  fit.ssr = 2.0 * summary.final_cost;
  fit.residuals = residuals;
  fit.parameters = 3 + 2 * static_cast<int>(views.size());
  return fit;
}

// Starting point: roll from the rows' direction, scale from the corner spacing, k1 = 0.
Fit Start(const std::vector<BoardView>& views, const BoardSpec& board) {
  double spacing = 0, dx = 0, dy = 0;
  int n = 0;
  for (const BoardView& view : views)
    for (int iy = 0; iy < view.grid.height; ++iy)
      for (int ix = 0; ix + 1 < view.grid.width; ++ix) {
        const std::size_t k = GridIndex(ix, iy, view.grid.width);
        const cv::Point2d step = view.corners[k + 1] - view.corners[k];
        spacing += cv::norm(step), dx += step.x, dy += step.y, ++n;
      }
  Fit fit;
  fit.mm_per_px = board.square_mm / (spacing / n);
  fit.roll_deg = std::atan2(dy, dx) * 180.0 / kPi;  // rows turn clockwise (y down) for roll > 0
  const CameraGeometry camera(views.front().image_size, fit.roll_deg, 0.0);
  for (const BoardView& view : views) {
    const cv::Point2d p = camera.ToIdeal(view.corners.front());
    fit.origin.push_back({p.x, p.y});
  }
  return fit;
}

}  // namespace

CameraCalibration CalibrateCamera(const std::vector<BoardView>& views, const BoardSpec& board,
                                  const CalibrationOptions& options) {
  if (views.empty()) throw InputError("calibrate-camera: no views of the board");
  for (const BoardView& view : views) {
    if (view.image_size != views.front().image_size)
      throw InputError(fmt::format(
          "{}: the image is {}x{}, but {} is {}x{}: all views must come from one camera setting",
          view.source, view.image_size.width, view.image_size.height, views.front().source,
          views.front().image_size.width, views.front().image_size.height));
    if (view.corners.size() != static_cast<std::size_t>(board.inner_corners.area()))
      throw InputError(fmt::format("{}: {} corners, the board has {}", view.source,
                                   view.corners.size(), board.inner_corners.area()));
  }
  std::vector<std::vector<bool>> excluded;
  excluded.reserve(views.size());
  for (const BoardView& view : views) excluded.emplace_back(view.corners.size(), false);
  const Fit first = Solve(views, board, Start(views, board), excluded);

  // A layout too small for k1: what the corner geometry alone allows at a typical precision.
  const double layout_k1_sigma = options.assumed_corner_precision_px * std::sqrt(first.cov_k1);
  if (layout_k1_sigma > options.max_k1_sigma) {
    const double half_diag = HalfDiagonal(views.front().image_size);
    const cv::Point2d centre = ImageCentre(views.front().image_size);
    double r_max = 0;
    for (const BoardView& view : views)
      for (const cv::Point2d& p : view.corners) r_max = std::max(r_max, cv::norm(p - centre));
    throw InputError(fmt::format(
        "{}{}: the board{} too small to constrain k1: its corners reach only {:.0f} % of the "
        "half-diagonal from the image centre, which determines k1 to +-{:.3g} at {:g} px corner "
        "precision (at most {:g} is useful); use larger squares or add views with the board "
        "towards the corners of the frame",
        views.front().source,
        views.size() > 1 ? fmt::format(" (and {} more)", views.size() - 1) : "",
        views.size() > 1 ? "s are" : " is", 100 * r_max / half_diag, layout_k1_sigma,
        options.assumed_corner_precision_px, options.max_k1_sigma));
  }

  // Outliers: corner residuals (Rayleigh-distributed for Gaussian errors: median = 1.1774 sigma).
  auto residual_norms = [&](const Fit& fit) {
    std::vector<std::vector<double>> out;
    for (std::size_t v = 0; v < views.size(); ++v) {
      const BoardView& view = views[v];
      std::vector<double> norms;
      for (int iy = 0; iy < view.grid.height; ++iy)
        for (int ix = 0; ix < view.grid.width; ++ix) {
          const CornerResidual r = CornerResidual::Of(view, board, ix, iy);
          double res[2];
          r(&fit.roll_deg, &fit.k1, &fit.mm_per_px, fit.origin[v].data(), res);
          norms.push_back(std::hypot(res[0], res[1]));
        }
      out.push_back(std::move(norms));
    }
    return out;
  };
  // Outliers against a robust refit: in plain least squares a few bad corners drag the fit
  // towards them and hide among the others' residuals. Cauchy scale 0.1 px: corners at the
  // detector's typical precision (0.02-0.1 px) keep almost full weight.
  const auto norms = residual_norms(Solve(views, board, first, excluded, 0.1));
  std::vector<double> all;
  for (const auto& n : norms) all.insert(all.end(), n.begin(), n.end());
  const double robust_sigma = Median(all) / 1.1774;
  const double limit = std::max(0.05, options.outlier_sigmas * robust_sigma);
  CameraCalibration cal;
  int n_out = 0;
  for (std::size_t v = 0; v < views.size(); ++v)
    for (std::size_t k = 0; k < norms[v].size(); ++k)
      if (norms[v][k] > limit) {
        excluded[v][k] = true;
        ++n_out;
        const int w = views[v].grid.width;
        cal.outliers.push_back(
            {views[v].source, static_cast<int>(k) % w, static_cast<int>(k) / w, norms[v][k]});
      }
  if (5 * n_out > static_cast<int>(all.size()))
    throw RunError(fmt::format(
        "calibrate-camera: the model does not fit: {} of {} corners lie more than {:.3f} px from "
        "it (is the board flat, in the tube's plane and parallel to the sensor?)",
        n_out, all.size(), limit));
  const Fit fit = n_out ? Solve(views, board, first, excluded) : first;

  const double variance = fit.ssr / std::max(1, fit.residuals - fit.parameters);
  cal.roll_deg = fit.roll_deg;
  cal.roll_sigma_deg = std::sqrt(variance * fit.cov_roll);
  cal.k1 = fit.k1;
  cal.k1_sigma = std::sqrt(variance * fit.cov_k1);
  cal.mm_per_px = fit.mm_per_px;
  cal.mm_per_px_sigma = std::sqrt(variance * fit.cov_scale);
  cal.rms_px = std::sqrt(2.0 * fit.ssr / fit.residuals);  // per corner (two residuals)
  cal.views = static_cast<int>(views.size());
  cal.corners = fit.residuals / 2;
  cal.image_size = views.front().image_size;
  for (const auto& o : fit.origin) cal.board_origin_px.emplace_back(o[0], o[1]);
  return cal;
}

std::string CameraCalibration::TomlFragment() const {
  return fmt::format(
      "# silotwin calibrate-camera: {} view(s) of {}x{} px, {} corners, RMS residual {:.4f} px{}\n"
      "# Merge these keys into the [camera] table of experiment.toml (errors: 1 standard "
      "deviation).\n"
      "# mm_per_px needs base_y_px beside it (the ideal-image row of the base plate's top):\n"
      "# `silotwin track` without a scale prints the row it infers; or leave the scale out.\n"
      "[camera]\n"
      "roll_deg = {:.5f}  # +- {:.5f}\n"
      "k1 = {:.6f}  # +- {:.6f}\n"
      "mm_per_px = {:.7f}  # +- {:.7f}\n",
      views, image_size.width, image_size.height, corners, rms_px,
      outliers.empty() ? "" : fmt::format(" ({} outlier corners left out)", outliers.size()),
      roll_deg, roll_sigma_deg, k1, k1_sigma, mm_per_px, mm_per_px_sigma);
}

}  // namespace silotwin::vision
