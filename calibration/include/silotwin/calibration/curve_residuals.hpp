// Residuals that compare a simulated run with a measured one like with like.
//
// Q(h): the window (flow_window.hpp) of the measured run fixes a range of column height
// [h_bottom, h_top]; it is cut into `h_cells` equal cells, bottom to top, and in each cell the
// measured and the simulated Q are the means of their samples whose h falls in it, with the
// standard error of that mean (core/curves.hpp: the run's Q_err_per_s column where it has one,
// else the samples' scatter, over the effective number of samples). The simulated mean has the
// same kind of noise; its error, taken once from the start point's replay (so that the weights do
// not move with the parameters), is added in quadrature.
//
// h(t) (optional): the time each run takes to fall from h_top to h at the same cell heights,
// weighted by the error of h (h_err_mm column, else one camera pixel) over the local descent speed.
// It is the integral of 1/Q(h), so using both double-counts the same information; Q(h) is the
// default.
//
// Bottom pressure (where the measured run has a P_bottom_Pa column): the mean P_bottom in the same
// h cells, with errors made the same way as Q's (P_bottom_err_Pa column, else the scatter). It
// sees the friction through the wall's screening of the load, which Q sees only weakly.
//
// Repeats: the measured runs of one load make one target, their mean over the h range all their
// windows cover (each cell's error that of the mean). A calibration replays each load once per
// point and compares the replay with that mean, instead of replaying every repeat: the same
// information for a fraction of the replays (the repeats' spread still says how much a measured
// curve shifts as a whole, calibration/src/curve_modes.hpp), so more repeats cost nothing but
// their measurement.
#pragma once

#include <optional>
#include <span>
#include <string>
#include <vector>

#include "silotwin/calibration/flow_window.hpp"
#include "silotwin/calibration/replay_model.hpp"
#include "silotwin/core/curves.hpp"
#include "silotwin/core/timeseries.hpp"

namespace silotwin::calib {

struct ResidualOptions {
  WindowOptions window;
  std::size_t h_cells = 20;
  bool use_Q_of_h = true;
  bool use_h_of_t = false;
  bool use_P_bottom = true;  // where the measured run has P_bottom_Pa
};

// One measured run's own cell means on its target's grid.
struct MeasuredRun {
  std::string run;
  CellMeans Q;
  std::optional<CellMeans> P_bottom;
};

// What a replay of one load is compared with: the mean of that load's measured runs (one or more
// repeats) over the h range all their windows cover.
struct MeasuredTarget {
  std::string run;  // the runs' names, "a + b" for repeats
  ReplayCondition condition;
  double h_top_mm = 0, h_bottom_mm = 0;
  HeightCells cells;  // Spanning [h_bottom, h_top]
  std::vector<MeasuredRun> repeats;
  CellMeans measured;  // Q, the repeats' mean
  std::optional<CellMeans> measured_P_bottom;
  double h_err_mm = 0;            // for h(t)
  std::vector<double> sim_Q_err;  // the simulation's own noise per cell (set from the start replay)
  std::vector<double> sim_P_err;  // the same for P_bottom
  ReplayStop stop;                // a replay may stop once the window is covered
  std::size_t residual_count(const ResidualOptions& o) const;
};

// The cell means of a run's `column` (core/curves.hpp), each sample's error from `error_column`
// where the run has it; RunError naming the run if a cell holds no sample (the run does not cover
// the window). Needs t_s, h_mm and the column.
CellMeans MeansOverCells(const Run& run, const HeightCells& cells,
                         const std::string& column = "Q_per_s",
                         const std::string& error_column = "Q_err_per_s");
// The same over `cells` equal cells spanning [h_bottom, h_top].
CellMeans MeansOverCells(const Run& run, double h_bottom_mm, double h_top_mm, std::size_t cells,
                         const std::string& column = "Q_per_s",
                         const std::string& error_column = "Q_err_per_s");

// The start replay's own noise per cell, for Q and (if the target has it) P_bottom.
void SetReplayNoise(MeasuredTarget& target, const Run& replay);

// The condition a measured run was taken under: its experiment (InputError without one) and load.
ReplayCondition MeasuredCondition(const Run& measured);

// The target of one load from its measured repeats (runs of the same experiment and load; the
// caller groups them). InputError naming the run for a missing experiment, an unusable window
// (empty, all transient), missing columns, or repeats that share no part of their windows.
MeasuredTarget MakeTarget(std::span<const Run> repeats, const ResidualOptions& options);
inline MeasuredTarget MakeTarget(const Run& measured, const ResidualOptions& options) {
  return MakeTarget(std::span<const Run>(&measured, 1), options);
}

// What a simulation gives in the target's cells: Q, the time since the top cell (the first the
// discharge passes), P_bottom (where the target has it).
struct SimulatedCells {
  std::vector<double> Q, dt, P;
};

// RunError if the simulated run does not cover the window, or lacks a P_bottom the target has.
SimulatedCells SimulatedOverCells(const MeasuredTarget& target, const Run& simulated);

// Weighted residuals (simulated - measured) / error: Q(h), then h(t), then P_bottom(h), of the
// given measured cells (the target's mean, or one of its repeats with its own h error) against
// the simulation's, each error the measured cell's and the replay's noise in quadrature.
std::vector<double> WeightedResiduals(const MeasuredTarget& target, const CellMeans& measured_Q,
                                      const std::optional<CellMeans>& measured_P, double h_err_mm,
                                      const SimulatedCells& sim, const ResidualOptions& options);

// The target's mean against a simulated run. RunError as SimulatedOverCells.
std::vector<double> WeightedResiduals(const MeasuredTarget& target, const Run& simulated,
                                      const ResidualOptions& options);

}  // namespace silotwin::calib
