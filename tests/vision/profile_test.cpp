// The measuring core: B-spline interpolation, edge centroids and profile registration against
// analytic profiles.
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "silotwin/vision/profile.hpp"

namespace silotwin::vision {
namespace {

// Area-sampled step of height 1 at `edge` blurred by a Gaussian of `sigma` (pixel k covers
// [k - 1/2, k + 1/2]): exact integral of Phi((x - edge) / sigma).
double SampledStep(int k, double edge, double sigma) {
  auto integral = [&](double x) {  // integral of Phi(t / sigma) dt up to x - edge
    const double t = x - edge;
    if (sigma <= 0) return std::max(0.0, t);
    const double z = t / sigma;
    return t * 0.5 * std::erfc(-z / std::sqrt(2.0)) +
           sigma * std::exp(-0.5 * z * z) / std::sqrt(2 * M_PI);
  };
  return integral(k + 0.5) - integral(k - 0.5);
}

TEST(CubicSpline, InterpolatesItsSamplesAndSmoothFunctionsExactly) {
  std::vector<double> s;
  for (int k = 0; k < 40; ++k) s.push_back(std::sin(0.3 * k));
  const CubicSpline spline(s, 10.0);
  for (int k = 0; k < 40; ++k)
    EXPECT_NEAR(spline.value(10.0 + k), s[static_cast<std::size_t>(k)], 1e-9);
  // Between samples, a band-limited function is reproduced to O(h^4): 0.3^4 / 384 ~ 2e-5.
  for (double x = 15.3; x < 40; x += 1.7) {
    EXPECT_NEAR(spline.value(x), std::sin(0.3 * (x - 10.0)), 1e-4) << x;
    EXPECT_NEAR(spline.derivative(x), 0.3 * std::cos(0.3 * (x - 10.0)), 1e-3) << x;
  }
}

// The box mean (motion blur) through the antiderivative against a fine midpoint rule, and the
// exact integral of sin over the box for a spline through sin (spline error ~1e-4 at 0.3 rad per
// sample, so 1e-3 is the spline's own accuracy, not the integration's; away from the ends, where
// the mirror boundary bends a sloped function).
TEST(CubicSpline, BoxMeanIsTheIntegralOverTheBox) {
  std::vector<double> s;
  for (int k = 0; k < 60; ++k) s.push_back(std::sin(0.3 * k) + 0.01 * k);
  const CubicSpline spline(s, 5.0, 0.25);
  for (double a : {6.3, 9.87, 12.1})
    for (double length : {0.05, 0.7, 2.3, 6.0}) {
      const double b = a + length;
      ASSERT_TRUE(spline.has_exact_mean(a, b));
      double midpoint = 0;
      const int n = 20000;
      for (int i = 0; i < n; ++i) midpoint += spline.value(a + (i + 0.5) / n * length);
      midpoint /= n;
      EXPECT_NEAR(spline.mean(a, b), midpoint, 1e-9) << a << " " << length;
      const double ua = (a - 5.0) / 0.25, ub = (b - 5.0) / 0.25;
      const double exact =
          (std::cos(0.3 * ua) - std::cos(0.3 * ub)) / (0.3 * (ub - ua)) + 0.01 * 0.5 * (ua + ub);
      EXPECT_NEAR(spline.mean(a, b), exact, 1e-3);
    }
  EXPECT_FALSE(spline.has_exact_mean(5.0, 6.0));  // reaches the mirrored coefficients
  EXPECT_TRUE(std::isnan(spline.mean(18.0, 20.0)));
}

TEST(EdgeCentroid, ExactForAreaSampledEdgesOfAnyBlur) {
  for (double sigma : {0.0, 0.4, 1.2})
    for (double edge = 10.0; edge < 11.0; edge += 0.13) {
      std::vector<double> p;
      for (int k = 0; k < 24; ++k) p.push_back(0.2 + 0.5 * SampledStep(k, edge, sigma));
      // 1e-5: the Gaussian tails beyond the +-6 px window (erfc(6 / 1.2 / sqrt 2) ~ 6e-7 each)
      EXPECT_NEAR(EdgeCentroid(p, 4, 18), edge, 1e-5) << "sigma " << sigma;
    }
}

TEST(Register, RecoversSubPixelShiftGainAndOffset) {
  auto profile = [](double shift, double gain, double offset, std::vector<double>& out) {
    out.clear();
    for (int k = 0; k < 80; ++k) {
      // a piston: rising face at 20, falling face at 50, blur 0.7 px
      const double v =
          0.4 + 0.4 * SampledStep(k, 20 + shift, 0.7) - 0.2 * SampledStep(k, 50 + shift, 0.7);
      out.push_back(gain * v + offset);
    }
  };
  std::vector<double> ref, cur;
  profile(0, 1, 0, ref);
  const CubicSpline spline(ref, 0.0);
  for (double d : {0.0, 0.25, 0.5, 2.37, -3.81}) {
    profile(d, 1.1, -0.05, cur);
    const auto r = Register(spline, 15, 55, cur, 0.0, std::round(d), RegistrationParams{});
    ASSERT_TRUE(r.has_value());
    // 5e-3: the interpolation bias of a pixel-sampled reference (2.6e-3 px measured at this blur;
    // the tracker's stacked quarter-pixel reference removes it)
    EXPECT_NEAR(r->shift, d, 5e-3);
    EXPECT_NEAR(r->gain, 1.1, 1e-3);
    EXPECT_NEAR(r->offset, -0.05, 1e-3);
  }
}

// A frame blurred by 2.5 rows of travel, registered with that blur against the sharp reference
// (both through the exact box mean): the same shift as without blur.
TEST(Register, RecoversTheShiftOfAMotionBlurredFrame) {
  auto sharp = [](double x) {
    return 0.4 + 0.4 * SampledStep(0, 20 - x, 0.7) - 0.2 * SampledStep(0, 50 - x, 0.7);
  };
  std::vector<double> ref;
  for (int k = 0; k < 320; ++k) ref.push_back(sharp(0.25 * k));
  const CubicSpline spline(ref, 0.0, 0.25);
  const double length = 2.5;
  for (double d : {0.0, 0.3, -1.7}) {
    std::vector<double> cur;
    for (int k = 0; k < 80; ++k) {
      double v = 0;
      for (int i = 0; i < 400; ++i) v += sharp(k - d + ((i + 0.5) / 400 - 0.5) * length);
      cur.push_back(0.9 * v / 400 + 0.02);
    }
    RegistrationParams p;
    p.blur_rows = length;
    const auto r = Register(spline, 15, 55, cur, 0.0, std::round(d), p);
    ASSERT_TRUE(r.has_value()) << d;
    EXPECT_NEAR(r->shift, d, 5e-3);
    EXPECT_NEAR(r->gain, 0.9, 1e-3);
  }
}

TEST(Register, IgnoresAnOccludedBlockOfRows) {
  std::vector<double> ref, cur;
  for (int k = 0; k < 80; ++k)
    ref.push_back(0.4 + 0.4 * SampledStep(k, 20, 0.7) - 0.2 * SampledStep(k, 50, 0.7) +
                  0.03 * std::sin(0.7 * k));
  const CubicSpline spline(ref, 0.0);
  for (int k = 0; k < 80; ++k) {
    const double x = k - 1.3;
    cur.push_back(spline.value(x));
  }
  for (int k = 30; k < 38; ++k) cur[static_cast<std::size_t>(k)] = 0.1;  // a clamp in front
  const auto r = Register(spline, 15, 55, cur, 0.0, 1.0, RegistrationParams{});
  ASSERT_TRUE(r.has_value());
  EXPECT_NEAR(r->shift, 1.3, 5e-3);
  EXPECT_LT(r->inlier_fraction, 0.85);
}

// The super-resolved reference: many area-sampled profiles of one piston at scattered sub-pixel
// shifts, put back at their shifts, must give the continuous profile itself -- not its average
// over bins, which blurs a sharp face by the bin width and biases registration by the phase.
TEST(FitCubicSpline, RecoversTheContinuousProfileFromScatteredShiftedSamples) {
  auto piston = [](double x) {  // area-sampled (pixel box) step up at 20, down at 30, sharp
    return 0.4 + 0.4 * SampledStep(0, 20 - x, 0.3) - 0.2 * SampledStep(0, 30 - x, 0.3);
  };
  std::vector<double> xs, vs;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> phase(-0.5, 0.5);
  for (int f = 0; f < 120; ++f) {
    const double d = phase(rng);
    for (int k = 10; k <= 40; ++k) xs.push_back(k - d), vs.push_back(piston(k - d));
  }
  const CubicSpline fit = FitCubicSpline(xs, vs, 12, 38, 0.25);
  double worst = 0;
  for (double x = 14; x <= 36; x += 0.01)
    worst = std::max(worst, std::abs(fit.value(x) - piston(x)));
  // 4e-3 of a 0.4 contrast: a cubic with quarter-row knots cannot follow the sampled step's
  // curvature at 0.3 px blur exactly; this is the residual that shifts nothing (symmetric).
  EXPECT_LT(worst, 4e-3);
}

// Faces located on a continuous profile: the blurred-step-plus-line fit finds the edge under
// defocus and with tilted plateaus (texture), where a mid-level crossing would move.
// Motion blur: samples that are the profile averaged over boxes of 0.5-3 rows (the travel during
// the exposure). The fit through the same boxes recovers the sharp profile (deblurs), to the
// accuracy of the unblurred fit above.
TEST(FitCubicSpline, DeblursSamplesAveragedOverKnownBoxes) {
  auto piston = [](double x) {
    return 0.4 + 0.4 * SampledStep(0, 20 - x, 0.8) - 0.2 * SampledStep(0, 30 - x, 0.8);
  };
  auto boxed = [&](double x, double length) {
    double v = 0;
    const int n = 400;
    for (int i = 0; i < n; ++i) v += piston(x + ((i + 0.5) / n - 0.5) * length);
    return v / n;
  };
  std::vector<double> xs, vs, ls;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> phase(-0.5, 0.5), length(0.5, 3.0);
  for (int f = 0; f < 120; ++f) {
    const double d = phase(rng), l = length(rng);
    for (int k = 10; k <= 40; ++k)
      xs.push_back(k - d), vs.push_back(boxed(k - d, l)), ls.push_back(l);
  }
  const CubicSpline fit = FitCubicSpline(xs, vs, 12, 38, 0.25, 1e-3, &ls);
  double worst = 0;
  for (double x = 14; x <= 36; x += 0.01)
    worst = std::max(worst, std::abs(fit.value(x) - piston(x)));
  EXPECT_LT(worst, 4e-3);
  // and the model of a blurred sample is the box mean of the fit
  const BoxBlur box(2.0);
  EXPECT_NEAR(box.Value(fit, 25.3), boxed(25.3, 2.0), 2e-3);
}

TEST(FitBlurredEdge, FindsTheEdgeUnderBlurAndTiltedPlateaus) {
  for (double sigma : {0.0, 0.7, 1.5})
    for (double edge = 20.0; edge < 21.0; edge += 0.17) {
      // the continuous area-sampled profile (value at every position, as the super-resolved
      // reference holds it), tabulated finely
      std::vector<double> p;
      for (double x = 0; x < 40; x += 0.05)
        p.push_back(0.3 + 0.01 * (x - 20) + 0.4 * SampledStep(0, edge - x, sigma));
      const CubicSpline spline(p, 0.0, 0.05);
      // 2e-3 px: the fit's pattern search stops at 1e-4 px; the rest is the tabulation
      EXPECT_NEAR(FitBlurredEdge(spline, 20.5, 4.5), edge, 2e-3) << "sigma " << sigma;
    }
}

}  // namespace
}  // namespace silotwin::vision
