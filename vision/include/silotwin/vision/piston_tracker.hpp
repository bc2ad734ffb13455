// PistonTracker: the piston of one video, in OpenCV's tracker shape (Params, Create, Init, Update,
// Refine, Result). TrackVideo (track.hpp) drives it over a video with decoding in a second thread.
//
// Init (frame 0): the scene from the physics of the picture (src/scene.hpp): the piston as the
//   pair of straight horizontal faces of its shape, the axis between them, the base plate's edge
//   below the column; --roi, --axis-x and --piston-y-px narrow the search. The experiment file's
//   mm_per_px and base_y_px are the user's word: the image's own estimate of them only warns,
//   with both numbers. Then the axial profile (the mean across the central band, along ideal rows
//   through the camera model) over both faces becomes the reference.
// Update (each frame): the profile over the piston window registered to the reference (shift,
//   gain, offset; robust), from a constant-velocity prediction, with a wide search where the best
//   correlation is far below the typical frame's (a sudden start or stop); the base likewise
//   (shake). Nothing where no shift fits: that frame is not tracked. Image rows that fit no
//   piston position (a clamp of the stand in front of the tube: static, while the piston moves)
//   are found as the window passes them and left out of every frame from then on.
// Refine (after the last frame): a super-resolved reference (least-squares B-spline, quarter-row
//   knots) fitted to every frame's rows at their registered positions and every stored profile
//   registered again, alternately; frames far off a robust quadratic through their neighbours
//   registered again from it; the registration model and the motion-blur exposure chosen by
//   the smoothness of the track they give (the piston's motion is smooth); the faces located on
//   the reference by a blurred-step fit to the rows outside the piston; each frame's faces
//   checked (one behind the clamp's rows, or fitting far worse than usual, is flagged hidden: the
//   frame is fitted from the visible face and body, the piston being rigid, so h is carried by
//   the other face); the calibration completed.
// Result: every frame's piston row (ideal image, bottom face on the axis), its standard error, a
//   confidence and what was visible, and the scene found.
#pragma once

#include <filesystem>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core/types.hpp>

#include "silotwin/core/experiment.hpp"
#include "silotwin/vision/flow_rate.hpp"
#include "silotwin/vision/profile.hpp"
#include "silotwin/vision/video_source.hpp"

namespace silotwin::vision {

struct TrackOptions {
  double band_fraction = 0.7;  // of the piston's width averaged into the profile
  int face_margin_px = 4;      // rows beyond each face in the registration window
  RegistrationParams registration;
  std::optional<double> piston_y_hint_px;  // approximate bottom-face row in frame 0
  std::optional<cv::Rect> roi;             // --roi: where the tube is (recorded image)
  std::optional<double> axis_x_px;         // --axis-x: the tube's axis (ideal image column)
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
  double scale_from_piston = 0, scale_from_piston_sigma = 0;
  double base_y_px = 0, base_y_sigma_px = 0;
  std::string base_source;  // "experiment", "inferred" or "none"
  double image_base_y_px = std::numeric_limits<double>::quiet_NaN();  // the plate edge seen
  double axis_x_px = 0, piston_width_px = 0;
  std::string Summary() const;
};

// What Init found, in the ideal image: for --inspect and --overlay.
struct SceneGeometry {
  double axis_x_px = 0, band_half_px = 0;
  double top_row = 0, bottom_row = 0;  // piston faces in frame 0 (the reference)
  double window_first = 0, window_last = 0;
  double plate_x0 = 0, plate_x1 = 0;  // columns of the base edge found (0, 0: none)
  cv::Rect region;                    // searched
};

struct TrackedFrame {
  int frame = 0;
  double t_s = 0;
  double piston_y_px = 0, piston_y_err_px = 0;  // NaN if not found
  double base_shift_px = 0;
  double inlier_fraction = 0, residual_rms = 0;
  // 0..1: the share of the window's rows that fit, lowered where the fit is worse than the
  // typical frame's (residual over the median) or a face is hidden
  double confidence = 0;
  bool bottom_visible = true, top_visible = true;
};

struct TrackResult {
  std::filesystem::path video;
  std::vector<TrackedFrame> frames;
  SceneCalibration calibration;
  SceneGeometry scene;
  std::vector<std::string> warnings;  // the image disagreeing with the experiment file, ...
  std::string damage;                 // empty if the source decoded to its end
  std::string timestamps_from;
  double exposure = 0;  // fitted, fraction of the frame period (motion blur)
  std::string model;    // the registration model the refinement chose
  // Median registration residual over the bottom face's contrast: how well the rigid piston
  // profile explains the frames (a few % on clean video)
  double edge_fit_residual = 0;
  double decode_seconds = 0, wall_seconds = 0;
  // Where the wall time goes: frame 0's scene geometry, the per-frame registration (summed over
  // frames, waits for the decoder excluded) and the refinement after the last frame.
  double setup_seconds = 0, frame_work_seconds = 0, refine_seconds = 0;
};

class PistonTracker {
 public:
  using Params = TrackOptions;
  static std::unique_ptr<PistonTracker> Create(const Experiment& e, const Params& params = {});
  PistonTracker(const Experiment& e, const Params& params);
  ~PistonTracker();
  PistonTracker(const PistonTracker&) = delete;
  PistonTracker& operator=(const PistonTracker&) = delete;

  // The scene in frame 0; InputError naming `source_name` if no piston is found in it.
  void Init(const Frame& first, double full_scale, const std::string& source_name);
  // One frame (after Init, in order): its piston row before refinement, or nothing.
  std::optional<double> Update(const Frame& frame);
  // After the last frame.
  void Refine();
  // The frames and scene (complete after Refine; before it, the unrefined rows).
  const TrackResult& Result() const;
  TrackResult& MutableResult();

 private:
  struct State;
  std::unique_ptr<State> s_;
};

}  // namespace silotwin::vision
