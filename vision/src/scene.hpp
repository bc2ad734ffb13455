// The scene in the first frame, from the physics of the picture rather than from one look of it.
//
// Whatever the tube looks like (dark walls of our renderer, or a transparent glass tube with thin
// wall edges, glare streaks and the background seen through it), the piston is a rigid body with
// two straight horizontal faces as wide as the tube, their distance to their width the piston's
// height to its diameter; the column below it is textured (grains), and it ends at the base
// plate, a straight edge wider than the tube. So the scene is found from horizontal edges:
//   1. rows of the ideal image whose vertical gradient is strong over a long run of columns
//      (segments), in the region the user pointed at (--roi) or the whole frame;
//   2. the piston: the pair of segments of the same extent whose distance over width is the
//      piston's aspect (with a scale in the experiment file, also the piston's size in pixels);
//      under an overweight the lowest such pair (the overweight sits on the piston);
//   3. the base: the lowest long segment below the piston that the column's texture reaches,
//      located to a tenth of a pixel by the gradient peak averaged over its whole width.
// Glare streaks and walls are vertical, the ruler's ticks short, the background's lines longer
// than the tube: none of them is a pair of the piston's shape.
#pragma once

#include <optional>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "silotwin/vision/camera.hpp"

namespace silotwin::vision::scene {

// The frame in the ideal image (roll and distortion removed), intensity 0..1, CV_32F.
cv::Mat IdealImage(const cv::Mat& gray, double full, const CameraGeometry& camera);

struct Segment {
  int row = 0;          // the gradient between rows `row` and `row + 1`
  int x0 = 0, x1 = 0;   // columns [x0, x1)
  double strength = 0;  // mean |gradient| over the run, intensity per row
  double centre() const { return 0.5 * (x0 + x1 - 1); }
  int length() const { return x1 - x0; }
};

struct SegmentParams {
  cv::Rect region;          // where to look (ideal image)
  int min_length = 20;      // px
  int max_length = 100000;  // px
  int max_gap = 3;          // columns below the threshold a run may bridge
};
// Horizontal edge segments: runs of columns where the vertical gradient (summed over 3 rows,
// averaged over 7 columns) keeps one sign above 5 robust noise levels.
std::vector<Segment> HorizontalSegments(const cv::Mat& ideal, const SegmentParams& p);

struct PistonGuess {
  Segment top, bottom;
  double axis_x = 0, width_px = 0;
  double score = 0;
};

struct PistonShape {
  double aspect = 1;                 // height / diameter
  std::optional<double> height_px;   // from the experiment's scale
  std::optional<double> width_px;    // the tube's inner diameter at that scale
  std::optional<double> axis_x;      // --axis-x or [camera] axis_x_px
  std::optional<double> bottom_row;  // --piston-y-px
};
// The piston among the segments (see the file comment); nothing if no pair has its shape.
std::optional<PistonGuess> FindPistonBlock(const std::vector<Segment>& segments,
                                           const PistonShape& shape);

struct BaseEdge {
  double row = 0, sigma = 0;  // sub-pixel row of the plate's top edge, ideal image
  int x0 = 0, x1 = 0;         // columns it spans
};
// The base plate's top edge below the piston (see the file comment).
std::optional<BaseEdge> FindBasePlate(const cv::Mat& ideal, const std::vector<Segment>& segments,
                                      const PistonGuess& piston, double band_half_px);

}  // namespace silotwin::vision::scene
