#include "parameter_errors.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include <fmt/format.h>

#include "search_space.hpp"

namespace silotwin::calib {

Eigen::VectorXd Resolutions(const std::vector<ParameterSpec>& specs) {
  Eigen::VectorXd resolution(static_cast<Eigen::Index>(specs.size()));
  for (std::size_t i = 0; i < specs.size(); ++i)
    resolution(static_cast<Eigen::Index>(i)) = specs[i].resolution;
  return resolution;
}

bool IsInformative(double eigenvalue, double largest) {
  return eigenvalue > 1e-9 * largest && eigenvalue > 0;
}

Eigen::MatrixXd InformativePseudoInverse(
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>& eig) {
  const Eigen::VectorXd& lambda = eig.eigenvalues();
  const double top = std::max(lambda.maxCoeff(), 0.0);
  Eigen::MatrixXd pinv = Eigen::MatrixXd::Zero(lambda.size(), lambda.size());
  for (Eigen::Index k = 0; k < lambda.size(); ++k)
    if (IsInformative(lambda(k), top))
      pinv += eig.eigenvectors().col(k) * eig.eigenvectors().col(k).transpose() / lambda(k);
  return pinv;
}

double ReplayShareOfVariance(const ResponseSurface& s, const Eigen::VectorXd& resolution) {
  const Eigen::MatrixXd Hz = resolution.asDiagonal() * s.information * resolution.asDiagonal();
  const Eigen::MatrixXd pinv =
      InformativePseudoInverse(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(Hz));
  const Eigen::MatrixXd full =
      pinv * (resolution.asDiagonal() * s.meat * resolution.asDiagonal()) * pinv;
  const Eigen::MatrixXd replay =
      pinv * (resolution.asDiagonal() * s.replay_meat * resolution.asDiagonal()) * pinv;
  double share = 0;
  for (Eigen::Index i = 0; i < Hz.rows(); ++i)
    if (full(i, i) > 0) share = std::max(share, replay(i, i) / full(i, i));
  return share;
}

namespace {

// The information's directions in resolution units: eigenvalues (ascending) and vectors, and which
// carry information at all and which determine the parameters to better than a resolution unit.
struct Directions {
  Eigen::VectorXd lambda;
  Eigen::MatrixXd V;
  double lambda_max = 0;
  std::vector<bool> informative, determined;
  Eigen::MatrixXd Hz_pinv;
};
Directions DirectionsOf(const Eigen::MatrixXd& Hz) {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(Hz);
  Directions d;
  d.lambda = eig.eigenvalues();
  d.V = eig.eigenvectors();
  d.lambda_max = std::max(d.lambda.maxCoeff(), 0.0);
  d.Hz_pinv = InformativePseudoInverse(eig);
  for (Eigen::Index k = 0; k < d.lambda.size(); ++k) {
    d.informative.push_back(IsInformative(d.lambda(k), d.lambda_max));
    d.determined.push_back(d.lambda(k) > 1);
  }
  return d;
}

// The surface's minimum moves with the measured noise (common to every replay) and with the replay
// noise left after averaging: the sandwich H^+ (G^T W V W G) H^+, H the noise-corrected
// information. The error of every parameter is marginal over the directions the data leave
// undetermined: a free stiffness ends anywhere the data allow, and the friction that compensates
// it moves with it. Along such a direction k the data allow the variance the sandwich gives
// (unbounded without information), the bounds at most that of a uniform spread over the box's
// extent L_k along it (L_k^2 / 12, a flat prior); the smaller of the two is kept, the direction's
// correlations with the others scaled alike. Conditioning on the undetermined direction instead
// (the error as if it were known) gave friction pulls of rms 1.7-2.0 on the toy replay; the
// bounds alone (a flat prior over 1e5 .. 1e11 Pa) 0.49.
Eigen::MatrixXd MarginalCovariance(const ResponseSurface& surface,
                                   const std::vector<ParameterSpec>& specs,
                                   const Eigen::VectorXd& resolution, const Directions& d) {
  const auto N = static_cast<Eigen::Index>(specs.size());
  const Eigen::MatrixXd Mz = resolution.asDiagonal() * surface.meat * resolution.asDiagonal();
  const Eigen::MatrixXd cov_z = d.Hz_pinv * Mz * d.Hz_pinv;
  Eigen::VectorXd half_width(N);
  for (std::size_t i = 0; i < specs.size(); ++i) {
    const auto& p = specs[i];
    half_width(static_cast<Eigen::Index>(i)) =
        (ToInternal(p, p.upper) - ToInternal(p, p.lower)) / (2 * p.resolution);
  }
  const Eigen::MatrixXd Hz_raw =
      resolution.asDiagonal() * surface.raw_information * resolution.asDiagonal();
  const Eigen::MatrixXd& V = d.V;
  Eigen::MatrixXd cov_eig = V.transpose() * cov_z * V;
  for (Eigen::Index k = 0; k < N; ++k) {
    if (d.determined[static_cast<std::size_t>(k)]) continue;
    double extent = INFINITY;
    for (Eigen::Index i = 0; i < N; ++i)
      if (std::abs(V(i, k)) > 1e-12)
        extent = std::min(extent, 2 * half_width(i) / std::abs(V(i, k)));
    const double prior = extent * extent / 12;
    // What the data allow: the sandwich's variance where the direction has information beyond the
    // replay noise; where it has none, the slope as fitted (noise included) is all the data say,
    // and 1 / (v^T G^T G v) is the spread over which the measured cost rises by a half.
    const double raw = V.col(k).dot(Hz_raw * V.col(k));
    const double data = d.informative[static_cast<std::size_t>(k)] ? cov_eig(k, k)
                        : raw > 0                                  ? 1 / raw
                                                                   : INFINITY;
    const double kept = std::min(data, prior);
    const double scale =
        cov_eig(k, k) > 0 && std::isfinite(cov_eig(k, k)) ? std::sqrt(kept / cov_eig(k, k)) : 0.0;
    cov_eig.row(k) *= scale;
    cov_eig.col(k) *= scale;
    cov_eig(k, k) = kept;
  }
  return V * cov_eig * V.transpose();
}

// Why parameter i is not identifiable ("" if it is): its error beyond its resolution, a flat
// direction it is a large part of, or a bound the search left it on (there the curvature describes
// the box, not the data, so no error is a confidence interval).
std::string WhyNotIdentifiable(std::size_t i, const std::vector<ParameterSpec>& specs,
                               const std::vector<double>& u, double sz, const Directions& d) {
  const auto ii = static_cast<Eigen::Index>(i);
  const auto& spec = specs[i];
  const std::size_t n = specs.size();
  const char* ln = spec.scale == ParameterScale::kLog ? " in ln" : "";
  std::string why;
  if (sz > 1)
    why = std::isfinite(sz) ? fmt::format(
                                  "poorly determined: 1 sigma is {:.3g}{} ({:.1f}x the "
                                  "resolution {:.3g}{})",
                                  sz * spec.resolution, ln, sz, spec.resolution, ln)
                            : "not determined: the data do not change with it";
  for (Eigen::Index k = 0; k < static_cast<Eigen::Index>(n) && n > 1; ++k) {
    if (d.determined[static_cast<std::size_t>(k)] || std::abs(d.V(ii, k)) < 0.3) continue;
    std::string direction;
    for (std::size_t j = 0; j < n; ++j)
      if (std::abs(d.V(static_cast<Eigen::Index>(j), k)) > 0.05)
        direction += fmt::format(
            "{}{:+.2f} {}{}", direction.empty() ? "" : " ", d.V(static_cast<Eigen::Index>(j), k),
            specs[j].scale == ParameterScale::kLog ? "ln " : "", specs[j].name);
    why += fmt::format("{}flat direction ({}, in resolution units): 1 sigma = {}",
                       why.empty() ? "" : "; ", direction,
                       d.informative[static_cast<std::size_t>(k)]
                           ? fmt::format("{:.2f}", 1 / std::sqrt(d.lambda(k)))
                           : std::string("unbounded"));
  }
  const double span = ToInternal(spec, spec.upper) - ToInternal(spec, spec.lower);
  for (const auto& [bound, side] : {std::pair{spec.lower, "lower"}, {spec.upper, "upper"}})
    if (std::abs(u[i] - ToInternal(spec, bound)) < 1e-6 * span)
      why += fmt::format("{}at its {} bound {:g}: the data would take it beyond",
                         why.empty() ? "" : "; ", side, bound);
  return why;
}

}  // namespace

ParameterErrors EstimateErrors(const ResponseSurface& surface,
                               const std::vector<ParameterSpec>& specs,
                               const std::vector<double>& u) {
  const std::size_t n = specs.size();
  const auto N = static_cast<Eigen::Index>(n);
  const Eigen::VectorXd resolution = Resolutions(specs);
  const Directions d =
      DirectionsOf(resolution.asDiagonal() * surface.information * resolution.asDiagonal());
  const Eigen::MatrixXd cov = MarginalCovariance(surface, specs, resolution, d);
  ParameterErrors errors;
  errors.smallest_eigenvalue = d.lambda(0);
  errors.largest_eigenvalue = d.lambda_max;
  for (std::size_t i = 0; i < n; ++i) {
    const auto ii = static_cast<Eigen::Index>(i);
    const auto& spec = specs[i];
    FittedParameter fp;
    fp.name = spec.name;
    fp.unit = spec.unit;
    fp.start = spec.start;
    fp.lower = spec.lower;
    fp.upper = spec.upper;
    fp.value = ToPhysical(spec, u[i]);
    // A parameter that is a large part of a direction without information has no error the data
    // bound: it is reported as not determined, not with the bounds' spread.
    bool unbounded = false;
    for (Eigen::Index k = 0; k < N; ++k)
      if (!d.informative[static_cast<std::size_t>(k)] && std::abs(d.V(ii, k)) > 0.3)
        unbounded = true;
    const double sz = unbounded ? INFINITY : std::sqrt(std::max(cov(ii, ii), 0.0));
    const double sigma_u = sz * resolution(ii);
    fp.std_error = spec.scale == ParameterScale::kLog ? fp.value * sigma_u : sigma_u;
    fp.note = WhyNotIdentifiable(i, specs, u, sz, d);
    fp.identifiable = fp.note.empty();
    errors.parameters.push_back(fp);
  }
  errors.correlation.assign(n * n, 0.0);
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < n; ++j) {
      const auto ii = static_cast<Eigen::Index>(i), jj = static_cast<Eigen::Index>(j);
      const double dd = std::sqrt(cov(ii, ii) * cov(jj, jj));
      const bool defined =
          errors.parameters[i].identifiable && errors.parameters[j].identifiable && dd > 0;
      errors.correlation[i * n + j] = i == j    ? 1.0
                                      : defined ? cov(ii, jj) / dd
                                                : std::numeric_limits<double>::quiet_NaN();
    }
  return errors;
}

}  // namespace silotwin::calib
