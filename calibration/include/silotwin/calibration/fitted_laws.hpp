// The two laws silotwin fits to whole sets of runs, as small Ceres problems with uncertainties.
//
// Beverloo: Q = C (rho_b/m) sqrt(g) (D - k d)^(5/2). Each unforced run gives one observation: its
//   mean Q over the flowing window with the batch-means standard error (flow_window.hpp); D, d and
//   rho_b/m come from the experiment file stored in the run. One residual per run, weighted by its
//   error; no robust loss, deliberately: with a handful of runs a robust loss cannot tell an
//   outlier from a trend, so the fit keeps the Gaussian likelihood, reports chi^2 and each run's
//   pull, and leaves a bad run for the user to see. C and k come with their covariance
//   (ceres::Covariance) as it follows from the stated errors (not rescaled by chi^2/dof, which is
//   reported beside it).
//
// Master curve: W_D* = mu_0 (4 h / Ds + alpha), W_D* = (rho_b/m) W_D / (P Q). Each run's samples in
//   its flowing window are averaged in `bins` equal cells of h (core/curves.hpp), each at the mean
//   height of its samples; every cell is one observation of equal weight. The points near the
//   ends of a discharge (P, Q -> 0) produce spikes, so the fit uses a Huber loss at 1.345 robust
//   standard deviations (95 % efficiency for Gaussian scatter), the scale taken from the median
//   absolute deviation of a first linear fit; the covariance is scaled by the robust residual
//   variance, since the scatter of simulated W_D* has no stated error. This is silotwin's one
//   master-curve fit: `silotwin fit mastercurve` and the report both use it, so they agree on the
//   same runs. Plain least squares would let one spiked cell move mu_0 by its whole excess; the
//   Huber loss costs 5 % of the efficiency on clean points and bounds what a spike can do.
#pragma once

#include <span>
#include <string>
#include <vector>

#include "silotwin/calibration/flow_window.hpp"
#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"

namespace silotwin::calib {

struct Estimate {
  double value = 0;
  double std_error = 0;
};

// The experiment a run was made with, from its verbatim experiment.toml (InputError if missing).
Experiment RunExperiment(const Run& run);

// ---- Beverloo ----------------------------------------------------------------------------------
struct BeverlooObservation {
  std::string run;
  double orifice_m = 0;
  double grain_m = 0;
  double number_density_per_m3 = 0;
  double Q_per_s = 0;
  double Q_err_per_s = 0;
  FlowWindow window;
};

// One run's observation. InputError if the run is forced (overweight > 0), has no usable flowing
// window, or its orifice is at or below k d (k of its experiment file): Beverloo does not apply
// there.
BeverlooObservation ObserveBeverloo(const Run& run, const WindowOptions& window = {});

struct BeverlooFit {
  Estimate C, k;
  double correlation = 0;  // corr(C, k)
  double chi2 = 0;
  int dof = 0;
  std::vector<double> pulls;  // (Q_model - Q_obs) / Q_err per observation
  std::vector<BeverlooObservation> observations;
};

// InputError for fewer than 3 distinct orifice diameters, a non-positive error, or a fit that
// drives D - k d of some run to zero. RunError if Ceres fails.
BeverlooFit FitBeverloo(std::span<const BeverlooObservation> observations);

// Q of the law itself, for tests and reports (the same formula as Experiment::beverloo_flow_per_s).
double BeverlooFlow(double C, double k, double orifice_m, double grain_m, double n_per_m3);

// ---- dissipation master curve ------------------------------------------------------------------
struct MasterCurvePoint {
  std::string run;
  double x = 0;  // 4 h / Ds
  double W_D_star = 0;
};

// Whether a run gives W_D*: a W_D_star column, or W_D_W, P_mean_Pa and Q_per_s to compute it from.
bool CarriesDissipation(const Run& run);

// The binned points of one run: W_D_star if the run has that column, else computed from W_D_W,
// P_mean_Pa and Q_per_s; h from h_mm; Ds and rho_b/m from its experiment. InputError naming the
// missing columns, or if no bin holds a finite point.
std::vector<MasterCurvePoint> ObserveMasterCurve(const Run& run, const WindowOptions& window = {},
                                                 std::size_t bins = 12);

struct MasterCurveFit {
  Estimate mu_0, alpha;
  double correlation = 0;
  double residual_scale = 0;  // robust sd of the points about the curve
  std::size_t points = 0;
  std::size_t downweighted = 0;  // points beyond the Huber threshold

  double operator()(double x_4h_over_Ds) const { return mu_0.value * (x_4h_over_Ds + alpha.value); }
};

// InputError for fewer than 3 points or points that span no range of h.
MasterCurveFit FitMasterCurve(std::span<const MasterCurvePoint> points);

}  // namespace silotwin::calib
