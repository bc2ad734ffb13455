// The calibration result file (CALIB.h5) written by `silotwin calibrate` and read by `silotwin
// report`.
//
// HDF5 layout:
//   /                    attrs silotwin_format = "calibration", format_version = 1, the provenance
//                        (tool_version, command_line, created_utc, scene_file, wall_friction) and
//                        the search's diagnostics, one attribute per field (ForEachField below)
//   /parameters/<name>   a group per fitted parameter, attrs value, std_error, lower, upper, start,
//                        unit, identifiable (1 or 0), note (why it is not identifiable),
//                        derivative_step, derivative_signal_to_noise, surface_box
//   /correlation         n x n matrix (row-major) in the order of attr "parameter_order" (comma
//                        list)
//   /history/...         the evaluation history as a time-series-like table: one column per
//                        parameter, then cost, wall_s (and any others), one row per DEM evaluation
//   /residuals/<index>   attrs run, rms, max_rel, n_points: the fit quality per measured run
//   /files/<name>        verbatim files: the calibrated scene (calibrated_scene.toml), inputs
//
// A value the calibration did not produce (a field of an older file, a curve the data lack) is NaN
// in memory and absent from the file.
#pragma once

#include <cstddef>
#include <filesystem>
#include <initializer_list>
#include <limits>
#include <map>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "silotwin/core/timeseries.hpp"

namespace silotwin {

inline constexpr double kNotComputed = std::numeric_limits<double>::quiet_NaN();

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
  // How the search measured it, in the parameter's own scale (ln for a log-scaled one): the last
  // derivative step, the change it produced over the replay noise, the response surface's box.
  double derivative_step = kNotComputed;
  double derivative_signal_to_noise = kNotComputed;
  double surface_box = kNotComputed;
};

struct RunResidual {
  std::string run;
  double rms = 0;      // RMS of the weighted residuals
  double max_rel = 0;  // maximum relative difference of Q over the window
  double n_points = 0;
};

// A realisation's common modes of a whole curve (calibration/dem_calibration.hpp): one standard
// deviation of its relative offset, tilt and bend over the window.
struct CurveModes {
  double offset = kNotComputed, tilt = kNotComputed, bend = kNotComputed;
};
// What the calibration learnt about one kind of curve's noise: a measured run's modes, one
// replay's, and the cells' own noise as the replays scatter over what their samples' scatter says.
struct CurveNoise {
  CurveModes measured, replay;
  double cell_noise_scale = kNotComputed;
};

// How the search went: its cost, its effort, the response surface it ended on and the noise model.
struct CalibrationDiagnostics {
  double start_cost = kNotComputed;
  double final_cost = kNotComputed;
  std::size_t evaluations = 0;
  std::size_t replays_run = 0;
  std::size_t replays_from_cache_file = 0;
  std::size_t failed_evaluations = 0;
  double mean_replay_wall_s = kNotComputed;
  std::size_t ceres_iterations = 0;
  std::size_t residuals = 0;        // weighted residuals per evaluation
  std::size_t surface_points = 0;   // replays the response surface is fitted to
  std::size_t surface_designs = 0;  // composite designs it evaluated
  bool final_point_replayed = false;
  double replay_share_of_variance = kNotComputed;    // the largest over the parameters
  double smallest_eigenvalue_scaled = kNotComputed;  // of the information, in resolution units
  double largest_eigenvalue_scaled = kNotComputed;
  CurveNoise Q, P_bottom;
  std::string ceres_termination, ceres_message;
  std::string derivatives;  // how the derivatives and the loss were made
  std::string model;        // the replay model's identity
};

// Who made the result, from what.
struct CalibrationProvenance {
  std::string tool_version, command_line, created_utc;
  std::string scene_file;
  std::string wall_friction;  // how the walls' friction was set, if not as a fitted parameter
};

// (name, field) pairs of one type, for ForEachField.
template <class T, bool kConst>
using FieldList =
    std::initializer_list<std::pair<const char*, std::conditional_t<kConst, const T, T>*>>;

struct CalibrationResult {
  std::vector<FittedParameter> parameters;
  std::vector<double> correlation;  // n x n row-major, n = parameters.size()
  Run history;                      // columns: parameters..., cost, wall_s, ...
  std::vector<RunResidual> residuals;
  std::map<std::string, std::string> files;  // "calibrated_scene.toml" and inputs, verbatim
  CalibrationDiagnostics diagnostics;
  CalibrationProvenance provenance;
};

// Every scalar field of the diagnostics and the provenance by its name in the file, the one list
// that writing and reading go through: f(name, field) with field a double&, std::size_t&, bool& or
// std::string& (const for a const result).
template <class Result, class F>
void ForEachField(Result& r, F&& f) {
  // A type's fields as (name, pointer) pairs; const for a const result.
  constexpr bool kConst = std::is_const_v<Result>;
  auto each = [&f](auto fields) {
    for (auto [name, field] : fields) f(name, *field);
  };
  auto& d = r.diagnostics;
  auto& p = r.provenance;
  each(FieldList<double, kConst>{{"start_cost", &d.start_cost},
                                 {"final_cost", &d.final_cost},
                                 {"mean_replay_wall_s", &d.mean_replay_wall_s},
                                 {"replay_share_of_variance", &d.replay_share_of_variance},
                                 {"smallest_eigenvalue_scaled", &d.smallest_eigenvalue_scaled},
                                 {"largest_eigenvalue_scaled", &d.largest_eigenvalue_scaled}});
  each(FieldList<std::size_t, kConst>{{"evaluations", &d.evaluations},
                                      {"replays_run", &d.replays_run},
                                      {"replays_from_cache_file", &d.replays_from_cache_file},
                                      {"failed_evaluations", &d.failed_evaluations},
                                      {"ceres_iterations", &d.ceres_iterations},
                                      {"residuals", &d.residuals},
                                      {"surface_points", &d.surface_points},
                                      {"surface_designs", &d.surface_designs}});
  f("final_point_replayed", d.final_point_replayed);
  for (auto* curve : {&d.Q, &d.P_bottom}) {
    const std::string kind = curve == &d.Q ? "Q" : "P_bottom";
    for (auto [side, modes] :
         {std::pair{"measured", &curve->measured}, std::pair{"replay", &curve->replay}}) {
      f("curve_offset_" + kind + "_" + side, modes->offset);
      f("curve_tilt_" + kind + "_" + side, modes->tilt);
      f("curve_bend_" + kind + "_" + side, modes->bend);
    }
    f("cell_noise_scale_" + kind, curve->cell_noise_scale);
  }
  each(FieldList<std::string, kConst>{{"ceres_termination", &d.ceres_termination},
                                      {"ceres_message", &d.ceres_message},
                                      {"derivatives", &d.derivatives},
                                      {"model", &d.model},
                                      {"tool_version", &p.tool_version},
                                      {"command_line", &p.command_line},
                                      {"created_utc", &p.created_utc},
                                      {"scene_file", &p.scene_file},
                                      {"wall_friction", &p.wall_friction}});
}

// One line on how the search went: cost, evaluations and replays, failures, Ceres iterations and
// the response surface (fields not computed are left out).
std::string DescribeSearch(const CalibrationDiagnostics& d);

void WriteCalibration(const std::filesystem::path& file, const CalibrationResult& result);
CalibrationResult ReadCalibration(const std::filesystem::path& file);

}  // namespace silotwin
