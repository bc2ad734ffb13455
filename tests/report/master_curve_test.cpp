// The master-curve fit against the closed-form linear regression it must agree with: the model
// W_D* = mu_0 (4 x + alpha) is the straight line a + b x with b = 4 mu_0 and a = mu_0 alpha, so
// the least-squares constants and their standard errors follow from ordinary regression and error
// propagation, independently of Ceres.
#include "silotwin/report/master_curve.hpp"

#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace silotwin::report {
namespace {

TEST(MasterCurve, RecoversExactConstants) {
  std::vector<double> x, w;
  for (int i = 0; i <= 20; ++i)
    x.push_back(0.5 + 0.2 * i), w.push_back(0.45 * (4 * x.back() + 2.0));
  const auto fit = FitMasterCurve(x, w);
  ASSERT_TRUE(fit);
  EXPECT_NEAR(fit->mu_0, 0.45, 1e-9);
  EXPECT_NEAR(fit->alpha, 2.0, 1e-8);
  EXPECT_NEAR(fit->rms, 0.0, 1e-9);
  EXPECT_EQ(fit->points, 21u);
}

TEST(MasterCurve, AgreesWithLinearRegressionOnNoisyPoints) {
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 0.05);
  std::vector<double> x, w;
  for (int i = 0; i < 60; ++i) {
    x.push_back(0.3 + 0.08 * i);
    w.push_back(0.38 * (4 * x.back() + 1.6) + noise(rng));
  }
  // Ordinary least squares for w = a + b x.
  const double n = static_cast<double>(x.size());
  double sx = 0, sw = 0;
  for (std::size_t i = 0; i < x.size(); ++i) sx += x[i], sw += w[i];
  const double mx = sx / n, mw = sw / n;
  double sxx = 0, sxw = 0;
  for (std::size_t i = 0; i < x.size(); ++i)
    sxx += (x[i] - mx) * (x[i] - mx), sxw += (x[i] - mx) * (w[i] - mw);
  const double b = sxw / sxx, a = mw - b * mx;
  double ss = 0;
  for (std::size_t i = 0; i < x.size(); ++i) ss += std::pow(w[i] - a - b * x[i], 2);
  const double s2 = ss / (n - 2);
  const double var_b = s2 / sxx, var_a = s2 * (1 / n + mx * mx / sxx), cov_ab = -mx * s2 / sxx;
  // mu_0 = b / 4, alpha = 4 a / b; first-order propagation (exact to first order, as Ceres' is).
  const double mu_0 = b / 4, alpha = 4 * a / b;
  const double d_alpha_da = 4 / b, d_alpha_db = -4 * a / (b * b);
  const double var_alpha = d_alpha_da * d_alpha_da * var_a + d_alpha_db * d_alpha_db * var_b +
                           2 * d_alpha_da * d_alpha_db * cov_ab;
  const double cov_mu_alpha = 0.25 * (d_alpha_da * cov_ab + d_alpha_db * var_b);

  const auto fit = FitMasterCurve(x, w);
  ASSERT_TRUE(fit);
  EXPECT_NEAR(fit->mu_0, mu_0, 1e-9);
  EXPECT_NEAR(fit->alpha, alpha, 1e-8);
  EXPECT_NEAR(fit->mu_0_std, std::sqrt(var_b) / 4, 1e-9);
  EXPECT_NEAR(fit->alpha_std, std::sqrt(var_alpha), 1e-8);
  EXPECT_NEAR(fit->correlation, cov_mu_alpha / (std::sqrt(var_b) / 4 * std::sqrt(var_alpha)), 1e-6);
  // And the truth lies within three standard errors.
  EXPECT_LT(std::abs(fit->mu_0 - 0.38), 3 * fit->mu_0_std);
  EXPECT_LT(std::abs(fit->alpha - 1.6), 3 * fit->alpha_std);
}

TEST(MasterCurve, RefusesDegenerateData) {
  std::string why;
  EXPECT_FALSE(FitMasterCurve(std::vector<double>{1, 2}, std::vector<double>{1, 2}, &why));
  EXPECT_NE(why.find("at least 3"), std::string::npos);
  EXPECT_FALSE(FitMasterCurve(std::vector<double>{2, 2, 2}, std::vector<double>{1, 2, 3}, &why));
  EXPECT_NE(why.find("range of h/Ds"), std::string::npos);
}

}  // namespace
}  // namespace silotwin::report
