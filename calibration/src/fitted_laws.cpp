#include "silotwin/calibration/fitted_laws.hpp"

#include <algorithm>
#include <cmath>
#include <set>

#include <ceres/ceres.h>
#include <fmt/format.h>

#include "silotwin/core/curves.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::calib {

Experiment RunExperiment(const Run& run) {
  const auto it = run.files.find("experiment.toml");
  if (it == run.files.end())
    throw InputError(
        fmt::format("{}: the run stores no experiment.toml, so its silo and grains "
                    "are unknown",
                    run.name));
  return ParseExperiment(it->second, run.name + ":experiment.toml");
}

namespace {

// Solves, then returns the covariance of one parameter block of size 2 (row-major), or throws
// RunError naming `what`.
std::array<double, 4> SolveWithCovariance(ceres::Problem& problem, double* block,
                                          const std::string& what) {
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.max_num_iterations = 200;
  options.function_tolerance = 1e-12;
  options.parameter_tolerance = 1e-12;
  options.gradient_tolerance = 1e-14;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  if (!summary.IsSolutionUsable())
    throw RunError(fmt::format("{}: Ceres found no solution: {}", what, summary.message));
  ceres::Covariance::Options cov_options;
  cov_options.algorithm_type = ceres::DENSE_SVD;
  ceres::Covariance covariance(cov_options);
  const std::vector<std::pair<const double*, const double*>> blocks = {{block, block}};
  if (!covariance.Compute(blocks, &problem))
    throw InputError(
        fmt::format("{}: the parameters are not determined by the data (singular "
                    "information matrix)",
                    what));
  std::array<double, 4> c{};
  covariance.GetCovarianceBlock(block, block, c.data());
  return c;
}

double MedianAbs(std::vector<double> v) {
  for (double& x : v) x = std::abs(x);
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace

// ---- Beverloo ----------------------------------------------------------------------------------

double BeverlooFlow(double C, double k, double orifice_m, double grain_m, double n_per_m3) {
  const double gap = orifice_m - k * grain_m;
  return gap > 0 ? C * n_per_m3 * std::sqrt(kStandardGravity_m_s2) * std::pow(gap, 2.5) : 0.0;
}

BeverlooObservation ObserveBeverloo(const Run& run, const WindowOptions& window) {
  const Experiment e = RunExperiment(run);
  if (e.piston.overweight_g > 0)
    throw InputError(
        fmt::format("{}: the run carries an overweight of {:g} g; Beverloo is fitted "
                    "to unforced runs only",
                    run.name, e.piston.overweight_g));
  const double k_d_mm = e.beverloo.k * e.grains.diameter_mm;
  if (e.silo.orifice_mm <= k_d_mm)
    throw InputError(
        fmt::format("{}: orifice D = {:g} mm <= k d = {:g} mm (k = {:g} from its "
                    "experiment file): Beverloo does not apply to an orifice that "
                    "small; leave the run out",
                    run.name, e.silo.orifice_mm, k_d_mm, e.beverloo.k));
  BeverlooObservation o;
  o.run = run.name;
  o.orifice_m = e.silo.orifice_mm * 1e-3;
  o.grain_m = e.grain_diameter_m();
  o.number_density_per_m3 = e.number_density_per_m3();
  o.window = SelectFlowWindow(run, window);
  const auto& q = run.at("Q_per_s").values;
  const auto mean = BatchMean(std::span(q).subspan(o.window.begin, o.window.size()));
  o.Q_per_s = mean.mean;
  o.Q_err_per_s = mean.std_error;
  if (!(o.Q_per_s > 0))
    throw InputError(
        fmt::format("{}: mean Q over {} is {} <= 0", run.name, o.window.describe(), o.Q_per_s));
  return o;
}

namespace {

// One run: its mean Q against the law, in units of its standard error (Beverloo, docs/physics.md).
struct BeverlooResidual {
  double orifice_m, grain_m, n_sqrt_g, Q, Q_err;
  template <typename T>
  bool operator()(const T* const Ck, T* residual) const {
    const T gap = T(orifice_m) - Ck[1] * T(grain_m);
    if (!(gap > T(0))) return false;  // outside the law's domain: Ceres shortens the step
    residual[0] = (Ck[0] * T(n_sqrt_g) * pow(gap, 2.5) - T(Q)) / T(Q_err);
    return true;
  }
};

}  // namespace

BeverlooFit FitBeverloo(std::span<const BeverlooObservation> observations) {
  std::set<double> orifices_mm;
  for (const auto& o : observations) orifices_mm.insert(std::round(o.orifice_m * 1e6) / 1e3);
  if (orifices_mm.size() < 3)
    throw InputError(
        fmt::format("a Beverloo fit of C and k needs unforced runs at 3 or more "
                    "different orifice diameters (got {}: {} mm)",
                    orifices_mm.size(), fmt::join(orifices_mm, ", ")));
  double min_ratio = INFINITY;
  for (const auto& o : observations) {
    if (!(o.Q_err_per_s > 0) || !std::isfinite(o.Q_err_per_s))
      throw InputError(
          fmt::format("{}: the standard error of Q is {} (must be > 0)", o.run, o.Q_err_per_s));
    min_ratio = std::min(min_ratio, o.orifice_m / o.grain_m);
  }

  // Start from the published values, kept inside the domain D > k d of every run.
  double Ck[2] = {0.58, std::min(1.9, 0.5 * min_ratio)};
  ceres::Problem problem;
  for (const auto& o : observations) {
    auto* cost = new ceres::AutoDiffCostFunction<BeverlooResidual, 1, 2>(new BeverlooResidual{
        o.orifice_m, o.grain_m, o.number_density_per_m3 * std::sqrt(kStandardGravity_m_s2),
        o.Q_per_s, o.Q_err_per_s});
    problem.AddResidualBlock(cost, nullptr, Ck);
  }
  problem.SetParameterLowerBound(Ck, 0, 0.0);
  problem.SetParameterLowerBound(Ck, 1, 0.0);
  const double k_max = min_ratio * (1 - 1e-9);
  problem.SetParameterUpperBound(Ck, 1, k_max);
  const auto cov = SolveWithCovariance(problem, Ck, "Beverloo fit");
  if (Ck[1] > min_ratio * (1 - 1e-6)) {
    const auto smallest = std::min_element(
        observations.begin(), observations.end(), [](const auto& a, const auto& b) {
          return a.orifice_m / a.grain_m < b.orifice_m / b.grain_m;
        });
    throw InputError(
        fmt::format("{}: the fit drives k to D/d = {:.4g}, i.e. D <= k d for its "
                    "orifice of {:g} mm: the runs do not follow Beverloo",
                    smallest->run, min_ratio, smallest->orifice_m * 1e3));
  }

  BeverlooFit fit;
  fit.C = {Ck[0], std::sqrt(cov[0])};
  fit.k = {Ck[1], std::sqrt(cov[3])};
  fit.correlation = cov[1] / std::sqrt(cov[0] * cov[3]);
  fit.dof = static_cast<int>(observations.size()) - 2;
  for (const auto& o : observations) {
    const double pull =
        (BeverlooFlow(Ck[0], Ck[1], o.orifice_m, o.grain_m, o.number_density_per_m3) - o.Q_per_s) /
        o.Q_err_per_s;
    fit.pulls.push_back(pull);
    fit.chi2 += pull * pull;
  }
  fit.observations.assign(observations.begin(), observations.end());
  return fit;
}

// ---- master curve ------------------------------------------------------------------------------

bool CarriesDissipation(const Run& run) {
  return run.find("W_D_star") ||
         (run.find("W_D_W") && run.find("P_mean_Pa") && run.find("Q_per_s"));
}

std::vector<MasterCurvePoint> ObserveMasterCurve(const Run& run, const WindowOptions& window,
                                                 std::size_t bins) {
  if (!CarriesDissipation(run))
    throw InputError(
        fmt::format("{}: the master curve needs a W_D_star column, or W_D_W, "
                    "P_mean_Pa and Q_per_s to compute it",
                    run.name));
  const Experiment e = RunExperiment(run);
  const std::size_t n = run.rows();
  std::vector<double> w_star(n);
  if (const Column* c = run.find("W_D_star")) {
    w_star = c->values;
  } else {
    const Column* wd = run.find("W_D_W");
    const Column* p = run.find("P_mean_Pa");
    const Column* q = run.find("Q_per_s");
    // W_D* = (rho_b/m) W_D / (P Q) (docs/physics.md, dissipated power).
    for (std::size_t i = 0; i < n; ++i)
      w_star[i] = e.number_density_per_m3() * wd->values[i] / (p->values[i] * q->values[i]);
  }
  const auto& h = run.at("h_mm").values;
  const FlowWindow w = SelectFlowWindow(run, window);
  double h_min = INFINITY, h_max = -INFINITY;
  for (std::size_t i = w.begin; i < w.end; ++i) {
    h_min = std::min(h_min, h[i]);
    h_max = std::max(h_max, h[i]);
  }
  if (!(h_max > h_min))
    throw InputError(fmt::format("{}: h_mm does not change over {}", run.name, w.describe()));
  // Each bin's point at the mean height of its samples: W_D* is linear in h, so the fitted
  // constants carry no binning error however unevenly a bin is sampled.
  const std::span<const double> rows_h = std::span(h).subspan(w.begin, w.size());
  const CellMeans binned = MeansInCells(HeightCells::Spanning(h_min, h_max, bins), rows_h,
                                        std::span(w_star).subspan(w.begin, w.size()));
  std::vector<MasterCurvePoint> points;
  for (std::size_t b = 0; b < bins; ++b)
    if (binned.samples[b] > 0)
      points.push_back({run.name, 4 * binned.h_mm[b] / e.silo.diameter_mm, binned.mean[b]});
  if (points.empty())
    throw InputError(fmt::format("{}: no finite W_D* in {}", run.name, w.describe()));
  return points;
}

namespace {

struct MasterCurveResidual {
  double x, y, scale;
  template <typename T>
  bool operator()(const T* const mu_alpha, T* residual) const {
    residual[0] = (mu_alpha[0] * (T(x) + mu_alpha[1]) - T(y)) / T(scale);
    return true;
  }
};

}  // namespace

MasterCurveFit FitMasterCurve(std::span<const MasterCurvePoint> points) {
  const std::size_t n = points.size();
  if (n < 3)
    throw InputError(fmt::format("the master-curve fit needs at least 3 binned points, got {}", n));
  // First pass: ordinary least squares of y = a x + b, which gives mu_0 = a, alpha = b / a.
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (const auto& p : points) {
    sx += p.x;
    sy += p.W_D_star;
    sxx += p.x * p.x;
    sxy += p.x * p.W_D_star;
  }
  const double nd = static_cast<double>(n);
  const double det = nd * sxx - sx * sx;
  if (!(det > 1e-12 * nd * sxx))
    throw InputError(
        "the master-curve points span no range of 4 h / Ds: mu_0 and alpha cannot be "
        "told apart");
  const double a = (nd * sxy - sx * sy) / det, b = (sy - a * sx) / nd;
  if (!(a > 0))
    throw InputError(
        fmt::format("W_D* does not grow with h (slope {:.3g}): the points do not "
                    "follow the master curve",
                    a));
  std::vector<double> e(n);
  for (std::size_t i = 0; i < n; ++i) e[i] = a * points[i].x + b - points[i].W_D_star;
  double scale = 1.4826 * MedianAbs(e);
  if (!(scale > 0)) scale = 1e-12 * std::max(std::abs(sy / nd), 1e-300);  // exact data

  double mu_alpha[2] = {a, b / a};
  constexpr double kHuber = 1.345;
  ceres::Problem problem;
  for (const auto& p : points)
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<MasterCurveResidual, 1, 2>(
                                 new MasterCurveResidual{p.x, p.W_D_star, scale}),
                             new ceres::HuberLoss(kHuber), mu_alpha);
  auto cov = SolveWithCovariance(problem, mu_alpha, "master-curve fit");

  MasterCurveFit fit;
  for (std::size_t i = 0; i < n; ++i)
    e[i] = (mu_alpha[0] * (points[i].x + mu_alpha[1]) - points[i].W_D_star) / scale;
  // The covariance assumed unit scatter in units of `scale`; rescale it by the robust variance of
  // the final residuals, with the n / (n - 2) correction for the two fitted parameters.
  const double s = 1.4826 * MedianAbs(e) * std::sqrt(nd / (nd - 2));
  const double factor = s > 0 ? s * s : 1.0;
  for (double& c : cov) c *= factor;
  for (double r : e) fit.downweighted += std::abs(r) > kHuber ? 1 : 0;
  fit.mu_0 = {mu_alpha[0], std::sqrt(cov[0])};
  fit.alpha = {mu_alpha[1], std::sqrt(cov[3])};
  fit.correlation = cov[1] / std::sqrt(cov[0] * cov[3]);
  fit.residual_scale = s * scale;
  fit.points = n;
  return fit;
}

}  // namespace silotwin::calib
