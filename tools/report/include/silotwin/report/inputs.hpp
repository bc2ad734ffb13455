// The inputs of a report, read and checked before anything is drawn.
//
// LoadReportInputs reads the measured and simulated time-series files (core/timeseries.hpp) and an
// optional calibration file, and refuses with an InputError naming the file, the run and the rule
// whatever would make the page mislead: a run of the wrong kind, an empty run, a run without the
// columns its charts need or without its experiment file, and runs of different apparatus mixed
// without saying so (SameApparatus; allow_different_apparatus says so). Measured runs of the same
// apparatus and overweight are repeats of one condition; a simulation is compared with the
// condition of its apparatus and overweight.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "silotwin/core/calibration_file.hpp"
#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"

namespace silotwin::report {

struct ReportRequest {
  std::vector<std::filesystem::path> measured;
  std::vector<std::filesystem::path> simulated;
  std::optional<std::filesystem::path> calibration;
  bool allow_different_apparatus = false;
  double bin_width_mm = 5.0;  // the height bins every curve is reduced onto
  std::string title = "silotwin report";
};

struct InputFile {
  std::filesystem::path path;
  std::string role;  // "measured", "simulated", "calibration"
  std::string sha256;
  std::uintmax_t bytes = 0;
};

struct ReportRun {
  Run run;
  Experiment experiment;           // parsed from the run's files["experiment.toml"]
  std::size_t file = 0;            // index into ReportInputs::files
  std::string label;               // unique name shown in legends and tables
  std::optional<double> friction;  // a `friction` key of the run's scene.toml, if it has one
};

// Measured runs of one apparatus and overweight.
struct MeasuredCondition {
  std::string label;
  Experiment experiment;
  std::vector<std::size_t> repeats;   // kind "measurement", indices into ReportInputs::measured
  std::vector<std::size_t> averages;  // kind "average"
};

struct ReportInputs {
  ReportRequest request;
  std::vector<InputFile> files;
  std::vector<ReportRun> measured;
  std::vector<ReportRun> simulated;
  std::vector<MeasuredCondition> conditions;
  std::optional<CalibrationResult> calibration;
  bool mixed_apparatus = false;  // true only if allowed and the runs do differ
};

ReportInputs LoadReportInputs(const ReportRequest& request);

// What differs between two apparatus ("silo diameter 40 vs 30 mm, grain density 2500 vs 1000
// kg/m^3"), empty if SameApparatus.
std::string ApparatusDifference(const Experiment& a, const Experiment& b);

}  // namespace silotwin::report
