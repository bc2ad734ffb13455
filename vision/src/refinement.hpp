// The tracker's refinement after the last frame, on the stored profiles (no decoding): the
// super-resolved reference, re-registration of every frame, the temporal repair of frames far off
// their neighbours' trajectory, and the motion-blur model's per-frame travel.
#pragma once

#include <optional>
#include <thread>
#include <vector>

#include "silotwin/vision/profile.hpp"

namespace silotwin::vision::refinement {

struct StoredProfile {
  std::vector<double> values;
  double origin = 0;
};

struct Window {
  double first = 0, last = 0;  // reference rows registered
};

using Registrations = std::vector<std::optional<Registration>>;

// How badly two registrations of one frame fit, to rank them: the truncated cost, since a shift
// a row or more off makes outliers of the sharp faces' rows and fits the rest as well.
inline double Misfit(const Registration& r) { return r.truncated_rms; }

// body(i) for every i < n, the upper half on a second thread; body may touch only item i.
template <typename Body>
void InParallel(std::size_t n, const Body& body) {
  const std::size_t half = n / 2;
  std::thread helper([&] {
    for (std::size_t i = half; i < n; ++i) body(i);
  });
  for (std::size_t i = 0; i < half; ++i) body(i);
  helper.join();
}

// Super-resolved reference: every frame's rows at their registered positions, in the reference's
// terms (ToReference: the frame's gain, offset, levels and tilt taken out), fitted by a least-squares B-spline with knots `spacing` rows apart (FitCubicSpline).
// Rows far from the previous fit (an occluder) are left out. Empty if more than a tenth of the
// knot intervals get fewer than two samples (the piston did not cross enough sub-pixel phases).
// `samples_out` / `origin_out` (optional): the fit sampled at its knots.
std::optional<CubicSpline> StackReference(const std::vector<StoredProfile>& profiles,
                                          const Registrations& regs,
                                          const CubicSpline& old_reference, Window w,
                                          double spacing, std::vector<double>* samples_out,
                                          double* origin_out, const std::vector<double>& blur,
                                          const RegistrationParams& params);

// Every registered frame again from its own shift, against `ref` (on two threads).
void Reregister(const CubicSpline& ref, Window w, const std::vector<StoredProfile>& ps,
                Registrations& regs, const std::vector<double>& blur,
                const RegistrationParams& params);

// Temporal consistency: frames far from the robust quadratic through their neighbours (a wrong
// minimum at a sudden start or behind an occluder) are registered again from that prediction.
void RepairOutliers(const CubicSpline& ref, Window w, const std::vector<StoredProfile>& ps,
                    Registrations& regs, const std::vector<double>& blur,
                    const RegistrationParams& params);

// Motion blur of each frame (rows): exposure x the piston's speed in rows per frame from the
// registered shifts (central differences, one-sided at the ends and gaps).
std::vector<double> MotionBlur(const Registrations& regs, double exposure);

}  // namespace silotwin::vision::refinement
