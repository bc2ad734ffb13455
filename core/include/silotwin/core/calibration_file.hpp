// The calibration result file (CALIB.h5) written by `silotwin calibrate` and read by `silotwin
// report`.
//
// HDF5 layout:
//   /                    attrs silotwin_format = "calibration", format_version = 1, provenance
//   keys,
//                        final_cost, evaluations, and any other metadata
//   /parameters/<name>   scalar-less group per fitted parameter, attrs value, std_error, lower,
//   upper,
//                        start, unit, identifiable (1 or 0), note (why it is not identifiable)
//   /correlation         n x n matrix (row-major) in the order of attr "parameter_order" (comma
//   list) /history/...         the evaluation history as a time-series-like table: one column per
//                        parameter, then cost, wall_s (and any others), one row per DEM evaluation
//   /residuals/<run>     attrs rms, max_rel, n_points: the fit quality per measured run
//   /files/<name>        verbatim files: the calibrated scene (calibrated_scene.toml), inputs
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "silotwin/core/timeseries.hpp"

namespace silotwin {

struct FittedParameter {
  std::string name;  // e.g. "friction", "young_modulus_Pa"
  std::string unit;  // "1", "Pa", ...
  double value = 0;
  double std_error = 0;
  double start = 0;
  double lower = 0;
  double upper = 0;
  bool identifiable = true;
  std::string note;  // for a non-identifiable one: why (flat / degenerate direction)
};

struct RunResidual {
  std::string run;
  double rms = 0;      // RMS of the weighted residuals
  double max_rel = 0;  // maximum relative difference of Q over the window
  double n_points = 0;
};

struct CalibrationResult {
  std::vector<FittedParameter> parameters;
  std::vector<double> correlation;  // n x n row-major, n = parameters.size()
  Run history;                      // columns: parameters..., cost, wall_s, ...
  std::vector<RunResidual> residuals;
  std::map<std::string, std::string> files;  // "calibrated_scene.toml" and inputs, verbatim
  std::map<std::string, std::string> info;   // provenance and text metadata
  std::map<std::string, double> numbers;     // final_cost, evaluations, ...
};

void WriteCalibration(const std::filesystem::path& file, const CalibrationResult& result);
CalibrationResult ReadCalibration(const std::filesystem::path& file);

}  // namespace silotwin
