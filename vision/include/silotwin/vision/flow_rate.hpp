// From the column height h(t) to the flow rate Q(t) = -(rho_b/m) A_s dh/dt, and the average of
// repeated runs as Q against h.
//
// The derivative is the slope of a local quadratic least-squares fit around each frame whose half
// window m is chosen per frame to minimise the mean squared error of the slope: the noise term
// sigma_h^2 / sum(t - t0)^2 falls with m, the bias term h''' dt^2 (3m^2 + 3m - 1) / 30 (the cubic
// part of h that a quadratic cannot follow) grows with m^2. Where Q changes fast (the start, the
// accelerating end of a forced run) h''' is large and the window shrinks; where the flow is steady
// it widens. Q_err_per_s is the root of that MSE (noise and bias bound) plus the scale's relative
// uncertainty, so it is an honest standard uncertainty rather than a noise-only one.
#pragma once

#include <string>
#include <vector>

#include "silotwin/core/timeseries.hpp"

namespace silotwin::vision {

struct FlowOptions {
  int min_half_window = 1;        // frames
  int max_half_window = 12;       // frames (0.5 s at 25 fps: Q is not averaged over more)
  int curvature_half_window = 8;  // for the local cubic that estimates h'''
};

struct FlowEstimate {
  std::vector<double> Q_per_s, Q_err_per_s;
  std::vector<double> half_window;  // frames used on each side
  double h_noise_mm = 0;            // robust frame-to-frame noise of h
};

// t_s strictly increasing; h_mm may hold NaN (frames not tracked: skipped by the fits).
// `scale_rel_sigma` is the relative uncertainty of the image scale (0 when given by the file).
FlowEstimate EstimateFlowRate(const std::vector<double>& t_s, const std::vector<double>& h_mm,
                              double grains_per_mm, double scale_rel_sigma,
                              const FlowOptions& options = {});

// Frame phases from h(t): static before the start, the start transient, steady flow, the end
// transient and static after the end. Bit flags stored in the run's `flags` column.
enum FrameFlag : int {
  kBeforeStart = 1,
  kStartTransient = 2,
  kEndTransient = 4,
  kAfterEnd = 8,
  kNotTracked = 16,
  kLowQuality = 32,  // confidence under one half
  kMovingUp = 64,
  kJump = 128,
  kBottomHidden = 256,
  kTopHidden = 512,
};
// Flags that make a frame's h untrustworthy (a hidden face is flagged but carried).
constexpr int kUntrusted = kNotTracked | kLowQuality | kMovingUp | kJump;
const char* FlagLegend();

struct DischargePhases {
  int start_frame = -1;  // last frame before the piston moves; -1 if it never does
  int end_frame = -1;    // first frame at rest after the motion
  std::vector<int> flags;
};
// `h_noise_mm` sets the motion threshold; `Q` marks the transients: they last until Q reaches
// 90 % of its median over the following (preceding, for the end) second, and at least the fit's
// half window.
DischargePhases DetectPhases(const std::vector<double>& t_s, const std::vector<double>& h_mm,
                             const FlowEstimate& flow, double h_noise_mm);

// Average of repeated measurement runs (columns h_mm, Q_per_s, flags) as Q against h, by the
// project's rules for curves along h (core/curves.hpp): each repeat's flowing part, over the
// frames it tracked (flags without "not tracked" and "low quality"), as the mean Q of its frames in
// cells of h_step_mm (edges on multiples of it) inside the height every repeat's part covers; a
// cell is kept where every repeat has a frame in it (a step finer than the frames' spacing in h
// leaves cells out). Returns a run of kind "average" with columns h_mm (the mean height of those
// frames), Q_per_s (mean), Q_std_per_s (sample standard deviation across repeats), Q_sem_per_s
// (standard error of the mean) and n_repeats.
Run AverageRepeats(const std::vector<Run>& repeats, double h_step_mm, const std::string& name);

}  // namespace silotwin::vision
