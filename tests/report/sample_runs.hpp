// Synthetic but physically consistent runs for the report's tests: a forced discharge whose flow
// rate follows a known law Q(h), integrated through continuity dh/dt = -Q / (grains per mm), and
// observed the way the tracker (25 fps frames) and the DEM (regular output steps) would record it.
// Because the law is known, every figure the report computes has an analytic value to test.
#pragma once

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "silotwin/core/calibration_file.hpp"
#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"

namespace silotwin::report::samples {

// Q(h) = Q_B factor (1 + rise exp(-h / decay)): the flow rate rises as the column shortens, as in a
// forced discharge (docs/physics.md); rise = 0 is the height-independent Beverloo flow.
struct FlowLaw {
  double Q_B_per_s = 0;
  double factor = 1;
  double rise = 0.3;
  double decay_mm = 60;
  double operator()(double h_mm) const {
    return Q_B_per_s * factor * (1 + rise * std::exp(-h_mm / decay_mm));
  }
};

struct DischargeOptions {
  double h_start_mm = 190;
  double h_stop_mm = 12;  // the flow stops here (the dead zone under the piston)
  double rest_s = 0.5;    // recorded after the stop, Q = 0
  double ramp_s = 0;      // opening transient: Q scaled by 1 - exp(-t / ramp_s)
  double sample_dt_s = 0.04;
};

// The reference experiment with another overweight and grain density.
std::string ExperimentText(double overweight_g, double density_kg_m3 = 2500.0);
Experiment ParsedExperiment(double overweight_g, double density_kg_m3 = 2500.0);

// t and h of the discharge, sampled every sample_dt_s (RK4 with a step 20 times finer).
struct Discharge {
  std::vector<double> t_s, h_mm, Q_per_s;
};
Discharge Integrate(const Experiment& e, const FlowLaw& law, const DischargeOptions& o);
// The exact time for the law to take the column from h_top to h_bottom: integral of
// (grains per mm) / Q(h) dh (Simpson, 2000 intervals).
double DischargeTime(const Experiment& e, const FlowLaw& law, double h_bottom_mm, double h_top_mm);

// A tracker-like run (kind "measurement"): frame, t_s, piston_y_px, h_mm, Q_per_s, Q_err_per_s.
Run MeasuredRun(const std::string& name, const std::string& experiment_text, const FlowLaw& law,
                const DischargeOptions& o);
// An averaged run (kind "average"): h_mm, Q_per_s, Q_std_per_s (= relative_std Q) on a 1 mm grid.
Run AverageRun(const std::string& name, const std::string& experiment_text, const FlowLaw& law,
               double relative_std);

// A DEM-like run (kind "simulation") every 0.01 s. Pressures follow Janssen's law under the
// piston's load (lambda = Ds / (4 K mu_w), K mu_w = 0.25); W_D* follows the master curve with mu_0,
// alpha.
struct SimulationColumns {
  bool pressures = true;
  bool W_D_star = true;  // else W_D_W only, the report computes W_D* itself
  double mu_0 = 0.45;
  double alpha = 2.0;
};
Run SimulatedRun(const std::string& name, const std::string& experiment_text, const FlowLaw& law,
                 const DischargeOptions& o, const SimulationColumns& columns,
                 const std::string& scene_text);

// A two-parameter calibration with history, correlation and residuals.
CalibrationResult SampleCalibration();

// The sample set of the browser test: two overweights measured (three repeats at 130 g; an averaged
// run without overweight) and simulated, and a calibration. Returns the files written.
struct SampleFiles {
  std::filesystem::path measured_repeats, measured_average, simulated, calibration;
};
SampleFiles WriteSampleSet(const std::filesystem::path& dir);

}  // namespace silotwin::report::samples
