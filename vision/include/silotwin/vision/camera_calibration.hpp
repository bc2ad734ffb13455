// Camera calibration from a planar checkerboard: roll_deg, k1 and mm_per_px of our camera model
// (camera.hpp: recorded = Distort(Roll(ideal)) about the image centre), fitted with Ceres to the
// board's inner corners -- not cv::calibrateCamera, whose pinhole model is not ours.
//
// The board lies in the tube's plane (held against the tube, parallel to the sensor), so the side
// camera sees it at the experiment's scale, with its rows level (square to the tube axis): a turn
// of the board in its own plane cannot be told from camera roll, so the fitted roll is the angle
// of the board's rows in the ideal-to-recorded mapping. Each view adds its own board position
// (x0, y0 in the ideal image); roll, k1 and mm_per_px are shared by all views. Residuals are
// corner positions in the recorded image (px); standard errors come from the Ceres covariance
// scaled by the residual variance. Several views at different places in the frame constrain k1
// best (the apparent square size changes as 1 + 3 k1 r^2 radially).
#pragma once

#include <string>
#include <vector>

#include <opencv2/core/mat.hpp>
#include <opencv2/core/types.hpp>

namespace silotwin::vision {

struct BoardSpec {
  cv::Size inner_corners;  // corners per row x rows, e.g. 9x6
  double square_mm = 0;
  // "9x6" and the square size; InputError naming `what` (the option) on a malformed size.
  static BoardSpec Parse(const std::string& size, double square_mm, const std::string& what);
};

// The inner corners found in one image, in canonical order: row-major, ix growing with the
// recorded x and iy with the recorded y (whichever way round the detector numbered them).
struct BoardView {
  std::string source;  // "file" or "file, frame N": named in every message about this view
  cv::Size image_size;
  cv::Size grid;                     // corners along x, along y (the board may be turned 90 deg)
  std::vector<cv::Point2d> corners;  // recorded image, px; grid.width * grid.height of them
};

// Finds the board (cv::findChessboardCorners, refined by cv::cornerSubPix) in an 8- or 16-bit
// gray image. InputError naming `source` if no board with these inner corners is found.
BoardView FindBoard(const cv::Mat& gray, const BoardSpec& board, const std::string& source);

struct CalibrationOptions {
  // A corner further from a robust (Cauchy) fit than this many robust standard deviations (median
  // residual / 1.1774, Rayleigh) and than 0.05 px is an outlier: reported and left out of the
  // final fit. 4 sigma: a Gaussian corner exceeds it with odds 3e-4 (0.1 of 270 corners).
  double outlier_sigmas = 4.0;
  // Refuse boards that cannot determine k1: the k1 uncertainty the corner layout alone allows,
  // at this corner precision, must not exceed max_k1_sigma. 0.002 is the k1 error that moves a
  // point halfway to the image corner by 0.1 px (0.002 * 0.5^3 * half-diagonal of 410 px), the
  // tracker's bar under distortion.
  double assumed_corner_precision_px = 0.05;
  double max_k1_sigma = 0.002;
};

struct CornerOutlier {
  std::string source;
  int ix = 0, iy = 0;  // canonical corner index
  double residual_px = 0;
};

struct CameraCalibration {
  double roll_deg = 0, roll_sigma_deg = 0;
  double k1 = 0, k1_sigma = 0;
  double mm_per_px = 0, mm_per_px_sigma = 0;
  double rms_px = 0;  // RMS corner residual of the final fit (px, per coordinate pair)
  int views = 0, corners = 0;
  cv::Size image_size;
  std::vector<cv::Point2d> board_origin_px;  // per view: ideal position of corner (0, 0)
  std::vector<CornerOutlier> outliers;
  // A [camera] fragment for experiment.toml: roll_deg, k1, mm_per_px, the errors as comments.
  std::string TomlFragment() const;
};

// Fits roll, k1 and mm_per_px to the views. InputError naming the file for views of different
// image sizes or a layout too small to constrain k1 (saying by how much); RunError if the model
// does not fit (more than a fifth of the corners are outliers) or Ceres fails.
CameraCalibration CalibrateCamera(const std::vector<BoardView>& views, const BoardSpec& board,
                                  const CalibrationOptions& options = {});

}  // namespace silotwin::vision
