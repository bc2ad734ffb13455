#include "silotwin/report/master_curve.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include <ceres/ceres.h>
#include <fmt/format.h>

namespace silotwin::report {

namespace {

// One point of the master curve: r = mu_0 (4 x + alpha) - W_D*.
struct MasterCurveResidual {
  double x, w;
  template <typename T>
  bool operator()(const T* const mu_0, const T* const alpha, T* residual) const {
    residual[0] = mu_0[0] * (4.0 * x + alpha[0]) - w;
    return true;
  }
};

}  // namespace

std::optional<MasterCurveFit> FitMasterCurve(std::span<const double> h_over_Ds,
                                             std::span<const double> W_D_star, std::string* why) {
  auto fail = [why](std::string message) -> std::optional<MasterCurveFit> {
    if (why) *why = std::move(message);
    return std::nullopt;
  };
  std::vector<double> xs, ws;
  for (std::size_t k = 0; k < std::min(h_over_Ds.size(), W_D_star.size()); ++k)
    if (std::isfinite(h_over_Ds[k]) && std::isfinite(W_D_star[k]))
      xs.push_back(h_over_Ds[k]), ws.push_back(W_D_star[k]);
  if (xs.size() < 3)
    return fail(fmt::format("{} finite points; the fit needs at least 3", xs.size()));
  const auto [x_min, x_max] = std::minmax_element(xs.begin(), xs.end());
  if (*x_max - *x_min < 1e-3)
    return fail("the points do not span a range of h/Ds: mu_0 and alpha cannot be told apart");

  // Start: the mean level with alpha = 1 (the converging zone about one silo radius); the model is
  // bilinear, so Ceres converges from any start with mu_0 != 0.
  double mean_x = 0, mean_w = 0;
  for (std::size_t k = 0; k < xs.size(); ++k) mean_x += xs[k], mean_w += ws[k];
  mean_x /= static_cast<double>(xs.size());
  mean_w /= static_cast<double>(xs.size());
  double mu_0 = mean_w / (4.0 * mean_x + 1.0);
  double alpha = 1.0;
  if (mu_0 == 0) mu_0 = 1.0;

  ceres::Problem problem;
  for (std::size_t k = 0; k < xs.size(); ++k)
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<MasterCurveResidual, 1, 1, 1>(
                                 new MasterCurveResidual{xs[k], ws[k]}),
                             nullptr, &mu_0, &alpha);
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.function_tolerance = 1e-14;
  options.parameter_tolerance = 1e-14;
  options.gradient_tolerance = 1e-16;
  options.max_num_iterations = 200;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  if (!summary.IsSolutionUsable())
    return fail(fmt::format("Ceres found no solution: {}", summary.message));

  MasterCurveFit fit;
  fit.mu_0 = mu_0;
  fit.alpha = alpha;
  fit.points = xs.size();
  const double squares = 2.0 * summary.final_cost;  // Ceres' cost is half the sum of squares
  fit.rms = std::sqrt(squares / static_cast<double>(xs.size()));

  ceres::Covariance::Options covariance_options;
  ceres::Covariance covariance(covariance_options);
  const std::vector<std::pair<const double*, const double*>> blocks = {
      {&mu_0, &mu_0}, {&alpha, &alpha}, {&mu_0, &alpha}};
  if (!covariance.Compute(blocks, &problem))
    return fail("the fit's covariance is singular: mu_0 and alpha are not identifiable");
  double c_mm = 0, c_aa = 0, c_ma = 0;
  covariance.GetCovarianceBlock(&mu_0, &mu_0, &c_mm);
  covariance.GetCovarianceBlock(&alpha, &alpha, &c_aa);
  covariance.GetCovarianceBlock(&mu_0, &alpha, &c_ma);
  const double variance = xs.size() > 2 ? squares / static_cast<double>(xs.size() - 2) : 0.0;
  fit.mu_0_std = std::sqrt(c_mm * variance);
  fit.alpha_std = std::sqrt(c_aa * variance);
  fit.correlation = (c_mm > 0 && c_aa > 0) ? c_ma / std::sqrt(c_mm * c_aa) : 0.0;
  return fit;
}

}  // namespace silotwin::report
