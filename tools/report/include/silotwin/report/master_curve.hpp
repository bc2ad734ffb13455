// The dissipation master curve W_D* = mu_0 (4 h/Ds + alpha) (docs/physics.md: mu(I) rheology in its
// quasistatic limit over the contact area 2 pi R_s h + alpha pi R_s^2), fitted with Ceres.
#pragma once

#include <optional>
#include <span>
#include <string>

namespace silotwin::report {

struct MasterCurveFit {
  double mu_0 = 0;
  double alpha = 0;
  // One-sigma errors from Ceres' covariance (J^T J)^-1 scaled by the residual variance
  // s^2 = sum r^2 / (n - 2), the usual estimate when the points carry no error bars of their own.
  double mu_0_std = 0;
  double alpha_std = 0;
  double correlation = 0;  // between mu_0 and alpha
  double rms = 0;          // RMS residual of W_D*
  std::size_t points = 0;

  double operator()(double h_over_Ds) const { return mu_0 * (4.0 * h_over_Ds + alpha); }
};

// Least-squares fit over the finite points; nullopt (with `why` set) if fewer than three finite
// points or if they do not span a range of h/Ds (the two constants would be degenerate).
std::optional<MasterCurveFit> FitMasterCurve(std::span<const double> h_over_Ds,
                                             std::span<const double> W_D_star,
                                             std::string* why = nullptr);

}  // namespace silotwin::report
