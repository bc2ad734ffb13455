// The published study's claims (docs/physics.md, docs/study.md) measured over a finished sweep:
// every finished run of DIR/summary.json, read back from DIR/runs, described by what the run itself
// states (grain density, friction, load, orifice, tube), so any sweep can be analysed.
//
// Per run, over its flowing window (calibration/flow_window.hpp: the flowing part, 15 % cut at each
// end): mean Q; the "top" and "low" thirds of the window (the tall and the short column) give the
// rise of Q, Q_low / Q_top - 1, and the change of the bottom pressure, each mean with its
// error (batch means over blocks of two Q windows, at least a sliding window's own) and the rise's error
// propagated; a run's onset height is the column height (in Ds) at which Q, binned in h, first
// lies kOnsetRise above the tall column's Q.
//   (a) unforced Q does not depend on the column height (each unforced rise against 0) nor, for
//       friction >= 0.4, on the material (the unforced runs at one orifice against their weighted
//       mean: chi^2 and the largest deviation);
//   (b) forced Q rises as the column shortens (each forced rise against 0), more and earlier with a
//       heavier load (rise, heavier minus lighter, and onset height, per material);
//   (c) that rise is smaller for the denser grains (per friction and load) and for a higher friction
//       (per density and load, consecutive frictions);
//   (d) the bottom pressure falls in unforced and rises in forced discharges;
//   (e) W_D* against 4 h / Ds for every run, the master curve W_D* = mu_0 (4 h/Ds + alpha) fitted
//       (calib::FitMasterCurve, the fit of `silotwin fit mastercurve`) over the runs with friction
//       >= 0.4, and how far the others' points lie from it (mean relative deviation per run).
// A verdict says "holds", "does not hold", "not resolved" or why it cannot be measured, with the
// numbers that support or contradict it: each comparison counts beyond kSigmas standard errors for
// or against the claim, and their inverse-variance mean must lie beyond kSigmas in the claimed
// direction for a claim to hold (with no comparison significantly against it).
#pragma once

#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "silotwin/calibration/fitted_laws.hpp"

namespace silotwin::study {

inline constexpr double kSigmas = 3.0;
// A forced run's onset of the rise: where Q is this much above the tall column's.
inline constexpr double kOnsetRise = 0.10;
// Friction below which the master curve is not expected to hold (docs/physics.md).
inline constexpr double kMasterCurveMinFriction = 0.4;

struct Measured {
  double value = std::numeric_limits<double>::quiet_NaN();
  double error = std::numeric_limits<double>::quiet_NaN();  // one standard error
};

// A binned curve against h / Ds, for the plots.
struct Curve {
  std::vector<double> h_over_Ds, values;
};

struct RunMeasures {
  std::string row;
  double density_kg_m3 = 0, friction = 0, load_g = 0, orifice_mm = 0, tube_mm = 0;
  double piston_friction = 0;  // the piston face's (the walls' unless the scene gave its own)
  bool forced = false;
  Measured Q;                         // grains/s over the window
  Measured Q_top, Q_low;              // first and last third of the window
  double h_top_mm = 0, h_low_mm = 0;  // their mean column heights
  Measured rise;                      // Q_low / Q_top - 1
  double onset_h_over_Ds = std::numeric_limits<double>::quiet_NaN();  // NaN: never kOnsetRise
  Measured P_top, P_low, P_change;  // bottom pressure, Pa; P_low / P_top - 1
  Curve Q_of_h, P_of_h;
  std::vector<calib::MasterCurvePoint> master;  // empty if the run has no energy tallies
  Measured master_deviation;     // its points' mean relative deviation from the fitted curve
  std::string material() const;  // "rho 2500, mu 0.5" (and the piston's friction if its own)
};

struct Claim {
  std::string id;
  std::string statement;
  std::string verdict;
  std::vector<std::string> evidence;  // one line per number
};

struct ClaimsAnalysis {
  std::filesystem::path dir;
  std::string study;
  std::vector<RunMeasures> runs;
  std::vector<std::string> skipped;  // "row: why"
  std::optional<calib::MasterCurveFit> master_curve;
  std::string master_curve_note;  // which runs it holds, or why there is none
  std::vector<Claim> claims;
};

// InputError if DIR holds no sweep summary, or no finished run could be read.
ClaimsAnalysis AnalyseClaims(const std::filesystem::path& dir);

}  // namespace silotwin::study
