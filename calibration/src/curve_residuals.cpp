#include "silotwin/calibration/curve_residuals.hpp"

#include <algorithm>
#include <cmath>
#include <span>

#include <fmt/format.h>

#include "silotwin/calibration/fitted_laws.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::calib {

std::size_t MeasuredTarget::residual_count(const ResidualOptions& o) const {
  return (o.use_Q_of_h ? cells.count : 0) + (o.use_h_of_t ? cells.count : 0) +
         (measured_P_bottom ? cells.count : 0);
}

CellMeans MeansOverCells(const Run& run, const HeightCells& cells, const std::string& column,
                         const std::string& error_column) {
  const Column* err = run.find(error_column);
  CellMeans m = MeansInCells(cells, run.at("h_mm").values, run.at(column).values,
                             err ? std::span<const double>(err->values) : std::span<const double>(),
                             run.at("t_s").values);
  for (std::size_t c = 0; c < cells.count; ++c)
    if (m.samples[c] == 0)
      throw RunError(
          fmt::format("{}: no {} sample with h in {:.4g} .. {:.4g} mm: the run does not "
                      "cover the fitted window",
                      run.name, column, cells.lower_edge_mm(c), cells.lower_edge_mm(c + 1)));
  return m;
}

CellMeans MeansOverCells(const Run& run, double h_bottom_mm, double h_top_mm, std::size_t cells,
                         const std::string& column, const std::string& error_column) {
  return MeansOverCells(run, HeightCells::Spanning(h_bottom_mm, h_top_mm, cells), column,
                        error_column);
}

namespace {

// One run's flowing window as a range of column height.
struct HeightRange {
  double top_mm = -INFINITY, bottom_mm = INFINITY;
  double duration_s = 0;  // from the run's start to the window's end
  FlowWindow window;
};

HeightRange WindowHeights(const Run& run, const WindowOptions& options) {
  const FlowWindow window = SelectFlowWindow(run, options);
  const auto& h = run.at("h_mm").values;
  HeightRange range;
  range.window = window;
  for (std::size_t i = window.begin; i < window.end; ++i) {
    range.top_mm = std::max(range.top_mm, h[i]);
    range.bottom_mm = std::min(range.bottom_mm, h[i]);
  }
  if (!(range.top_mm > range.bottom_mm))
    throw InputError(fmt::format("{}: h_mm does not fall over {}", run.name, window.describe()));
  const auto& t = run.at("t_s").values;
  range.duration_s = t[window.end - 1] - t.front();
  return range;
}

CellMeans MeasuredCells(const Run& run, const MeasuredTarget& target, const std::string& column,
                        const std::string& error_column) {
  CellMeans m;
  try {
    m = MeansOverCells(run, target.cells, column, error_column);
  } catch (const RunError& e) {
    throw InputError(fmt::format("{} (use fewer cells)", e.what()));
  }
  for (std::size_t c = 0; c < m.error.size(); ++c)
    if (!(m.error[c] > 0))
      throw InputError(
          fmt::format("{}: {} has no scatter and no {} column near h = {:.4g} mm: its error is "
                      "unknown",
                      run.name, column, error_column, target.cells.center_mm(c)));
  return m;
}

}  // namespace

ReplayCondition MeasuredCondition(const Run& measured) {
  ReplayCondition c{measured.name, RunExperiment(measured), 0.0, true};
  const auto ow = measured.numbers.find("overweight_g");
  c.overweight_g = ow != measured.numbers.end() ? ow->second : c.experiment.piston.overweight_g;
  if (const auto present = measured.numbers.find("piston_present");
      present != measured.numbers.end())
    c.piston_present = present->second != 0;
  return c;
}

MeasuredTarget MakeTarget(std::span<const Run> repeats, const ResidualOptions& options) {
  if (!options.use_Q_of_h && !options.use_h_of_t)
    throw InputError("no residuals chosen: use Q(h), h(t) or both");
  if (options.h_cells < 2) throw InputError("the h grid needs at least 2 cells");
  if (repeats.empty()) throw InputError("a measured target needs at least one run");
  const Run& first = repeats.front();
  MeasuredTarget target;
  target.condition = MeasuredCondition(first);
  // The repeats share the h range every one of their windows covers.
  target.h_top_mm = INFINITY;
  target.h_bottom_mm = -INFINITY;
  double duration_s = 0;
  std::vector<FlowWindow> windows;
  for (const Run& run : repeats) {
    const HeightRange range = WindowHeights(run, options.window);
    windows.push_back(range.window);
    target.h_top_mm = std::min(target.h_top_mm, range.top_mm);
    target.h_bottom_mm = std::max(target.h_bottom_mm, range.bottom_mm);
    duration_s = std::max(duration_s, range.duration_s);
    target.run += (target.run.empty() ? "" : " + ") + run.name;
  }
  if (!(target.h_top_mm > target.h_bottom_mm))
    throw InputError(fmt::format(
        "the repeats {} of one load share no column height that all their windows cover",
        target.run));
  target.cells = HeightCells::Spanning(target.h_bottom_mm, target.h_top_mm, options.h_cells);
  const bool with_P = options.use_P_bottom && first.find("P_bottom_Pa");
  for (const Run& run : repeats) {
    if (options.use_P_bottom && (run.find("P_bottom_Pa") != nullptr) != with_P)
      throw InputError(fmt::format(
          "{}: {} P_bottom_Pa column but {}, a repeat of the same load, {}: measure the bottom "
          "pressure in every repeat or in none",
          run.name, with_P ? "has no" : "has a", first.name, with_P ? "has" : "has not"));
    MeasuredRun r;
    r.run = run.name;
    r.Q = MeasuredCells(run, target, "Q_per_s", "Q_err_per_s");
    if (with_P) r.P_bottom = MeasuredCells(run, target, "P_bottom_Pa", "P_bottom_err_Pa");
    target.repeats.push_back(std::move(r));
  }
  auto average = [&](auto curve) {
    std::vector<CellMeans> runs;
    for (const MeasuredRun& r : target.repeats) runs.push_back(curve(r));
    return AcrossRepeats(runs).mean;
  };
  target.measured = average([](const MeasuredRun& r) { return r.Q; });
  if (with_P) {
    target.measured_P_bottom = average([](const MeasuredRun& r) { return *r.P_bottom; });
    target.sim_P_err.assign(options.h_cells, 0.0);
  }
  if (options.use_h_of_t) {
    double h_err = 0;  // the repeats' mean, over sqrt(N): the error of their mean time
    for (std::size_t k = 0; k < repeats.size(); ++k) {
      const Run& run = repeats[k];
      const FlowWindow& w = windows[k];
      if (const Column* e = run.find("h_err_mm")) {
        double s = 0;
        for (std::size_t i = w.begin; i < w.end; ++i) s += e->values[i];
        h_err += s / static_cast<double>(w.size());
      } else if (target.condition.experiment.camera.mm_per_px) {
        h_err += *target.condition.experiment.camera.mm_per_px;
      } else {
        throw InputError(
            fmt::format("{}: h(t) residuals need the error of h: an h_err_mm column or "
                        "[camera] mm_per_px in its experiment",
                        run.name));
      }
    }
    const double n = static_cast<double>(repeats.size());
    target.h_err_mm = h_err / n / std::sqrt(n);
  }
  // The replay may stop one cell below the window; allow it three times the measured duration.
  target.stop.h_below_mm = target.h_bottom_mm - target.cells.width_mm;
  target.stop.max_time_s = 3 * duration_s + 1.0;
  target.sim_Q_err.assign(options.h_cells, 0.0);
  return target;
}

void SetReplayNoise(MeasuredTarget& target, const Run& replay) {
  target.sim_Q_err = MeansOverCells(replay, target.cells).error;
  if (target.measured_P_bottom) {
    if (!replay.find("P_bottom_Pa"))
      throw RunError(
          fmt::format("{}: the replay has no P_bottom_Pa to compare with the measured "
                      "bottom pressure",
                      replay.name));
    target.sim_P_err = MeansOverCells(replay, target.cells, "P_bottom_Pa", "P_bottom_err_Pa").error;
  }
}

SimulatedCells SimulatedOverCells(const MeasuredTarget& target, const Run& simulated) {
  const std::size_t cells = target.cells.count;
  const CellMeans q = MeansOverCells(simulated, target.cells);
  SimulatedCells sim;
  sim.Q = q.mean;
  for (std::size_t c = 0; c < cells; ++c) sim.dt.push_back(q.t_s[c] - q.t_s[cells - 1]);
  if (target.measured_P_bottom) {
    if (!simulated.find("P_bottom_Pa"))
      throw RunError(fmt::format("{}: the replay has no P_bottom_Pa", simulated.name));
    sim.P = MeansOverCells(simulated, target.cells, "P_bottom_Pa", "P_bottom_err_Pa").mean;
  }
  return sim;
}

std::vector<double> WeightedResiduals(const MeasuredTarget& target, const CellMeans& measured_Q,
                                      const std::optional<CellMeans>& measured_P, double h_err_mm,
                                      const SimulatedCells& sim, const ResidualOptions& options) {
  const std::size_t cells = target.cells.count;
  std::vector<double> r;
  r.reserve(target.residual_count(options));
  if (options.use_Q_of_h)
    for (std::size_t c = 0; c < cells; ++c)
      r.push_back((sim.Q[c] - measured_Q.mean[c]) /
                  std::hypot(measured_Q.error[c], target.sim_Q_err[c]));
  if (options.use_h_of_t) {
    // Time since the top cell, the first the discharge passes; an error dh in h is dh / v in
    // time, v = Q / (grains per mm).
    const double grains_per_mm = target.condition.experiment.grains_per_mm();
    for (std::size_t c = 0; c < cells; ++c) {
      const double dt_meas = measured_Q.t_s[c] - measured_Q.t_s[cells - 1];
      const double v_mm_s = measured_Q.mean[c] / grains_per_mm;
      r.push_back((sim.dt[c] - dt_meas) * v_mm_s / (std::sqrt(2.0) * h_err_mm));
    }
  }
  if (measured_P)
    for (std::size_t c = 0; c < cells; ++c)
      r.push_back((sim.P[c] - measured_P->mean[c]) /
                  std::hypot(measured_P->error[c], target.sim_P_err[c]));
  return r;
}

std::vector<double> WeightedResiduals(const MeasuredTarget& target, const Run& simulated,
                                      const ResidualOptions& options) {
  return WeightedResiduals(target, target.measured, target.measured_P_bottom, target.h_err_mm,
                           SimulatedOverCells(target, simulated), options);
}

}  // namespace silotwin::calib
