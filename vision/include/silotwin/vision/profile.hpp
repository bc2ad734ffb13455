// Axial intensity profiles of the tube and their sub-pixel registration: the measuring core of the
// tracker.
//
// A profile is the mean intensity across the central band of the tube at each ideal image row. It
// is sampled along the images of ideal horizontal lines (through CameraGeometry), so roll and
// distortion do not smear the piston's faces; the frame itself is never resampled.
//
// Registration finds the shift d, gain a and offset b with P(y) ~ a R(y - d) + b over the rigid
// piston's rows, R a cubic B-spline through the reference profile. Gain and offset absorb flicker;
// Tukey reweighting drops rows hidden by a clamp, reflections or clinging grains.
#pragma once

#include <limits>
#include <optional>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "silotwin/vision/camera.hpp"

namespace silotwin::vision {

struct SampleTap {
  int offset;  // index of the top-left pixel of the bilinear tap, -1 if outside the image
  float wx, wy;
};

// Precomputed sample points of the tube's central band: for every ideal row y in [row_begin,
// row_end) and every column offset in [-half_width, half_width] around the axis, the bilinear
// taps in the recorded image.
class ProfileSampler {
 public:
  ProfileSampler(const CameraGeometry& camera, double axis_x_px, int half_width_px, int row_begin,
                 int row_end);
  // Mean over the band for ideal rows [begin, end) (clipped to the sampler's rows); rows whose
  // taps fall outside the image read as NaN.
  std::vector<double> Sample(const cv::Mat& gray, int begin, int end) const;
  int row_begin() const { return row_begin_; }
  int row_end() const { return row_end_; }

 private:
  using Tap = SampleTap;
  int row_begin_, row_end_, columns_;
  int image_cols_ = 0;
  std::vector<Tap> taps_;  // row-major: (row - row_begin) * columns_ + column
};

// Cubic B-spline through uniformly spaced samples (sample k at position origin + k * spacing).
class CubicSpline {
 public:
  CubicSpline() = default;
  CubicSpline(std::vector<double> samples, double origin, double spacing = 1.0);
  // The spline with these B-spline coefficients (coefficient k centred at origin + k * spacing).
  static CubicSpline FromCoefficients(std::vector<double> coefficients, double origin,
                                      double spacing);
  double value(double x) const;
  double derivative(double x) const;
  // Mean over [a, b] (a < b), exact: the difference of the antiderivative (prefix sums of the
  // coefficients plus the integrated basis), so a box of any length costs two evaluations. NaN
  // where the interval reaches the mirrored coefficients beyond the ends.
  double mean(double a, double b) const;
  bool has_exact_mean(double a, double b) const;  // [a, b] clear of the mirrored coefficients
  double begin() const { return origin_; }
  double end() const {
    return origin_ + spacing_ * (static_cast<double>(coefficients_.size()) - 1);
  }

 private:
  void UpdatePrefix();
  double Antiderivative(double u) const;  // in coefficient units, from coefficient 0 on
  std::vector<double> coefficients_;
  std::vector<double> prefix_;  // prefix_[k] = c_0 + ... + c_{k-1}
  double origin_ = 0, spacing_ = 1;
};

// Least-squares cubic B-spline through scattered samples (x, v) on [begin, end] with knots every
// `spacing`, with a small second-difference penalty (`smoothing`, relative to the mean sample
// weight per knot) that only decides coefficients the samples leave open. The super-resolved
// reference is this fit to every frame's rows at their registered positions: unlike averaging in
// bins, it does not blur the profile by the bin width, so the reference stays the profile itself.
// `blur_rows` (optional, one per sample): the sample is the profile averaged over a box of that
// length centred on x (motion blur), so the fit deblurs.
CubicSpline FitCubicSpline(const std::vector<double>& x, const std::vector<double>& v, double begin,
                           double end, double spacing, double smoothing = 1e-3,
                           const std::vector<double>* blur_rows = nullptr);

// Average over a box of `length` rows centred on x (motion blur during the exposure): exact
// (CubicSpline::mean), by the midpoint rule with points at most a quarter row apart only where
// the box reaches beyond the spline's coefficients.
class BoxBlur {
 public:
  explicit BoxBlur(double length);
  double length() const { return length_; }
  double Value(const CubicSpline& s, double x) const;
  double Derivative(const CubicSpline& s, double x) const;

 private:
  double length_;
  int points_;
};

struct Registration {
  double shift = 0;  // d: the current profile is the reference moved by d rows
  double gain = 1, offset = 0;
  // the other terms of the model (RegistrationParams): the free levels beyond the faces and the
  // gain tilt, zero where not fitted
  double level_top = 0, level_bottom = 0, tilt = 0;
  double shift_sigma = 0;   // standard error of d from the residuals
  double residual_rms = 0;  // of the inlier rows, intensity units
  double inlier_fraction = 0;
  // RMS over all rows with each outlier counted at the Tukey cutoff (the truncated-quadratic
  // cost): unlike residual_rms it does not improve when a wrong shift turns the sharp faces'
  // rows into outliers, so it ranks two registrations of one frame.
  double truncated_rms = 0;
  double correlation = std::numeric_limits<double>::quiet_NaN();  // best of the search, if any
  int iterations = 0;
};

struct RegistrationParams {
  int search_radius = 6;  // whole-row steps searched around the prediction
  int max_iterations = 30;
  double tukey_c = 4.685;     // Tukey biweight constant, in robust standard deviations
  double blur_rows = 0;       // motion blur of this frame: box length in rows (see BoxBlur)
  double noise_floor = 0.01;  // least robust scale (intensity 0..1), ~2.5 8-bit levels: keeps
                              // interpolation error at sharp faces from counting as outliers
  // The piston's faces (reference rows; NaN: unknown). What lies above the top face (the empty
  // tube, the background seen through it) and below the bottom face (the column, its grains
  // rearranging) does not move with the piston; each part enters a row by the share of the row
  // beyond that face (PixelBlurredStep of width face_sigma).
  double top_face = std::numeric_limits<double>::quiet_NaN();
  double bottom_face = std::numeric_limits<double>::quiet_NaN();
  double face_sigma = 0.7;  // rows
  // A free additive level beyond a face (the column's brightness changing as grains rearrange).
  bool free_top_level = false, free_bottom_level = false;
  // A gain that changes linearly across the window (vignetting, light from one side): the
  // piston's brightness then depends on where it is, which one gain cannot follow.
  bool gain_tilt = false;
};

// The registration model at ideal image row y for registration r of a frame over the reference
// rows [ref_first, ref_last] (see Register), and an observed value v at row y in the reference's
// terms: v with that frame's gain, offset, levels and tilt taken out (what the
// super-resolved reference is fitted to).
double ModelValue(const CubicSpline& reference, double ref_first, double ref_last,
                  const Registration& r, const RegistrationParams& params, double y);
double ToReference(double ref_first, double ref_last, const Registration& r,
                   const RegistrationParams& params, double y, double v);

// Registers `current` (samples at rows current_origin + k) to the reference over the reference
// rows [ref_first, ref_last] (the piston window), starting from the predicted shift. Returns
// nothing when too few rows overlap or the fit does not converge.
std::optional<Registration> Register(const CubicSpline& reference, double ref_first,
                                     double ref_last, const std::vector<double>& current,
                                     double current_origin, double predicted_shift,
                                     const RegistrationParams& params);

// Sub-pixel position of the single edge inside samples [first, last] (indices into `profile`):
// the centroid of the forward differences after subtracting the plateau levels. Exact for an
// area-sampled edge of any symmetric blur between flat plateaus (see the note in profile.cpp).
// `sigma` (optional) receives its standard error for profile noise `noise` per sample.
double EdgeCentroid(const std::vector<double>& profile, int first, int last, double noise = 0,
                    double* sigma = nullptr);
// Where samples (sample k at origin + k * spacing) cross the mean of the two plateaus beside an
// edge near `near`: the plateaus are the medians of the samples between `inner` and `outer` rows
// away on either side. For a symmetric blur this is the edge itself, and plateau texture enters
// only through the medians (no lever arm as in the centroid). NaN if there is no crossing.
double EdgeMidCrossing(const std::vector<double>& samples, double origin, double spacing,
                       double near, double inner = 1.5, double outer = 3.5);

// Position of the edge near `near` on a continuous profile (the super-resolved reference): the
// least-squares fit over [near - half_width, near + half_width] of a line plus an area-sampled
// step (pixel box) blurred by a Gaussian of fitted width, A + B (y - near) + C S_sigma(y - c). The
// line takes up the plateaus' texture and tilt, the blur any symmetric defocus, so the edge is
// found where the step is, not where the profile crosses a level that texture moves. NaN if the
// best fit puts the edge at the border of the search. `sigma_out`: the fitted blur.
double FitBlurredEdge(const CubicSpline& profile, double near, double half_width = 3.5,
                      double* sigma_out = nullptr);

// The blur (sigma, rows) of the step that FitBlurredEdge fits around `near`; NaN where that fit
// puts the edge at the border of its search.
double FittedEdgeBlur(const CubicSpline& profile, double near, double half_width = 3.5);

// The edge near `near` fitted as a line plus an area-sampled step of the given blur over
// [near - before, near + after], the edge within a row of `near`: with a short side the fit reads
// the edge from the other side and the step's first row, so a feature beside the edge on the
// short side (a bright rim inside a piston under its lit top face) is not taken for part of the
// step. NaN if the best edge is at the border of the search.
double FitEdgeOutside(const CubicSpline& profile, double near, double before, double after,
                      double sigma);

// Pixel-box average of a unit step blurred by a Gaussian of `sigma` rows, at offset t from the
// edge (0 far before it, 1 far beyond).
double PixelBlurredStep(double t, double sigma);

// Robust noise of a profile: 1.4826 MAD of second differences / sqrt(6) over [first, last].
double ProfileNoise(const std::vector<double>& profile, int first, int last);

}  // namespace silotwin::vision
