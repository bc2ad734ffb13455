// `silotwin track`: the piston in a video -> h(t), Q(t) in the shared time-series format.
//
// 1. Scene: the tube's inner walls (sub-pixel, in bands down the image, through the camera model)
//    give the axis and the inner diameter in pixels; the piston is the pair of faces the piston
//    height apart with the strongest edges on the axial profile; the base plate is the rising edge
//    below it. With [camera] mm_per_px and base_y_px those are used (and checked against the image:
//    a tube or piston of the wrong size is an error); without, the scale is the weighted mean of
//    diameter/width and piston height/face distance, with an uncertainty that includes their
//    disagreement, and h = 0 is the base edge.
// 2. Tracking: each frame's axial profile over the piston window (both faces and the body between)
//    is registered to the reference (shift, gain, offset; robust), starting from a
//    constant-velocity prediction. Where the best correlation of that search is far below the
//    typical frame's (a forced discharge starting or stopping within a frame), the search widens
//    to half the window. Candidates are ranked by the truncated cost (outlier rows counted at
//    the cutoff), which a shift that only makes outliers of the sharp faces cannot improve. The
//    base is registered the same way, so rig shake does not enter h.
// 3. Refinement: a super-resolved reference (a least-squares B-spline with quarter-row knots, or
//    half-row ones where a short video leaves quarter-row phases unsampled) is
//    fitted to every frame's rows at their registered positions, and every stored profile is
//    registered again (no decoding), alternately: this removes the reference's noise and the
//    interpolation bias of a pixel-sampled reference. Frames far from a robust quadratic through
//    their neighbours are registered again from it. The faces are located on the final
//    reference by a blurred-step fit (FitBlurredEdge), which defocus and texture do not shift.
// Decoding runs in its own thread. The per-frame work is ~0.2 ms at 1280x1024; what the tracker
// adds to decoding is mostly the refinement after the last frame (its re-registrations on two
// threads): 0.6-0.9 ms of CPU per frame of a 110-frame video in all (bench/README.md; motion blur
// is modelled by exact box means).
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/vision/flow_rate.hpp"
#include "silotwin/vision/profile.hpp"

namespace silotwin::vision {

struct TrackOptions {
  double band_fraction = 0.7;  // of the inner diameter averaged into the profile
  int face_margin_px = 4;      // rows beyond each face in the registration window
  RegistrationParams registration;
  std::optional<double> piston_y_hint_px;  // approximate bottom-face row in frame 0
  bool track_base = true;                  // register the base each frame (shake)
  // Alternations of reference fit and re-registration: the sub-pixel-phase error of the shifts
  // shrinks with each (measured on clean video: 0.017 px RMS after 2, 0.013 after 5); each costs
  // one registration per stored profile, no decoding.
  int refine_passes = 5;
  // Fit the exposure (motion blur: the piston moves during it) and register against the
  // reference averaged over each frame's travel; the reference is deblurred the same way.
  bool fit_motion_blur = true;
  bool direct_refinement = true;  // also try Gauss-Newton straight from the prediction
  bool pipelined = true;          // decode in a second thread
  int max_frames = 0;             // 0: all
  FlowOptions flow;
};

struct SceneCalibration {
  double mm_per_px = 0, mm_per_px_sigma = 0;
  std::string scale_source;  // "experiment" or "inferred"
  double scale_from_diameter = 0, scale_from_diameter_sigma = 0;
  double scale_from_piston = 0, scale_from_piston_sigma = 0;
  double base_y_px = 0, base_y_sigma_px = 0;
  std::string base_source;  // "experiment", "inferred" or "none"
  double axis_x_px = 0, tube_width_px = 0;
  std::string Summary() const;
};

struct TrackedFrame {
  int frame = 0;
  double t_s = 0;
  double piston_y_px = 0, piston_y_err_px = 0;  // NaN if not found
  double base_shift_px = 0;
  double inlier_fraction = 0, residual_rms = 0;
};

struct TrackResult {
  std::filesystem::path video;
  std::vector<TrackedFrame> frames;
  SceneCalibration calibration;
  std::string damage;  // empty if the source decoded to its end
  std::string timestamps_from;
  double exposure = 0;  // fitted, fraction of the frame period (motion blur)
  double decode_seconds = 0, wall_seconds = 0;
  // Where the wall time goes: frame 0's scene geometry, the per-frame registration (summed over
  // frames, waits for the decoder excluded) and the refinement after the last frame.
  double setup_seconds = 0, frame_work_seconds = 0, refine_seconds = 0;
};

// InputError for unreadable sources, scenes that contradict the experiment file, or a piston
// that cannot be found in frame 0.
TrackResult TrackVideo(const std::filesystem::path& video, const Experiment& e,
                       const TrackOptions& options = {});

// The measurement run: frame, t_s, piston_y_px, piston_y_err_px, base_shift_px, h_mm, Q_per_s,
// Q_err_per_s, Q_half_window, quality, flags; calibration, phases and the experiment file.
Run MakeMeasurementRun(const TrackResult& tracked, const Experiment& e, const std::string& name,
                       const FlowOptions& flow = {});

}  // namespace silotwin::vision
