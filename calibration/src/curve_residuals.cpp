#include "silotwin/calibration/curve_residuals.hpp"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "silotwin/calibration/fitted_laws.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::calib {

std::size_t MeasuredTarget::residual_count(const ResidualOptions& o) const {
  return (o.use_Q_of_h ? h_cell_mm.size() : 0) + (o.use_h_of_t ? h_cell_mm.size() : 0) +
         (measured_P_bottom ? h_cell_mm.size() : 0);
}

CellMeans MeansOverCells(const Run& run, double h_bottom_mm, double h_top_mm, std::size_t cells,
                         const std::string& column, const std::string& error_column) {
  const auto& t = run.at("t_s").values;
  const auto& h = run.at("h_mm").values;
  const auto& q = run.at(column).values;
  const Column* q_err = run.find(error_column);
  const double width = (h_top_mm - h_bottom_mm) / static_cast<double>(cells);
  std::vector<std::size_t> cell_of(run.rows(), cells);  // `cells` = outside
  CellMeans m;
  m.mean.assign(cells, 0.0);
  m.t_s.assign(cells, 0.0);
  m.samples.assign(cells, 0);
  std::vector<double> err_sum(cells, 0.0);
  for (std::size_t i = 0; i < run.rows(); ++i) {
    if (!(h[i] <= h_top_mm && h[i] >= h_bottom_mm) || !std::isfinite(q[i])) continue;
    // Cell 0 at the top: the order in which a discharge passes them.
    const auto c = std::min(cells - 1, static_cast<std::size_t>((h_top_mm - h[i]) / width));
    cell_of[i] = c;
    m.mean[c] += q[i];
    m.t_s[c] += t[i];
    if (q_err) err_sum[c] += q_err->values[i];
    ++m.samples[c];
  }
  for (std::size_t c = 0; c < cells; ++c) {
    if (m.samples[c] == 0)
      throw RunError(
          fmt::format("{}: no {} sample with h in {:.4g} .. {:.4g} mm: the run does not "
                      "cover the fitted window",
                      run.name, column, h_top_mm - width * static_cast<double>(c + 1),
                      h_top_mm - width * static_cast<double>(c)));
    m.mean[c] /= static_cast<double>(m.samples[c]);
    m.t_s[c] /= static_cast<double>(m.samples[c]);
  }
  // Scatter about the cell means and its lag-one autocorrelation, pooled over the window.
  double ss = 0, lag = 0;
  std::size_t n = 0, pairs = 0;
  for (std::size_t i = 0; i < run.rows(); ++i) {
    if (cell_of[i] == cells) continue;
    const double d = q[i] - m.mean[cell_of[i]];
    ss += d * d;
    ++n;
    if (i + 1 < run.rows() && cell_of[i + 1] == cell_of[i]) {
      lag += d * (q[i + 1] - m.mean[cell_of[i]]);
      ++pairs;
    }
  }
  const double variance = n > cells ? ss / static_cast<double>(n - cells) : 0.0;
  const double rho =
      (pairs > 0 && ss > 0)
          ? std::clamp(lag / static_cast<double>(pairs) / (ss / static_cast<double>(n)), 0.0, 0.95)
          : 0.0;
  m.error.resize(cells);
  for (std::size_t c = 0; c < cells; ++c) {
    const double n_eff = static_cast<double>(m.samples[c]) * (1 - rho) / (1 + rho);
    const double per_sample =
        q_err ? err_sum[c] / static_cast<double>(m.samples[c]) : std::sqrt(variance);
    m.error[c] = per_sample / std::sqrt(std::max(1.0, n_eff));
  }
  return m;
}

MeasuredTarget MakeTarget(const Run& measured, const ResidualOptions& options) {
  if (!options.use_Q_of_h && !options.use_h_of_t)
    throw InputError("no residuals chosen: use Q(h), h(t) or both");
  if (options.h_cells < 2) throw InputError("the h grid needs at least 2 cells");
  MeasuredTarget target;
  target.run = measured.name;
  target.condition = {measured.name, RunExperiment(measured), 0.0, true};
  const auto ow = measured.numbers.find("overweight_g");
  target.condition.overweight_g =
      ow != measured.numbers.end() ? ow->second : target.condition.experiment.piston.overweight_g;
  if (const auto present = measured.numbers.find("piston_present");
      present != measured.numbers.end())
    target.condition.piston_present = present->second != 0;
  target.window = SelectFlowWindow(measured, options.window);
  const auto& h = measured.at("h_mm").values;
  const auto& t = measured.at("t_s").values;
  target.h_top_mm = -INFINITY;
  target.h_bottom_mm = INFINITY;
  for (std::size_t i = target.window.begin; i < target.window.end; ++i) {
    target.h_top_mm = std::max(target.h_top_mm, h[i]);
    target.h_bottom_mm = std::min(target.h_bottom_mm, h[i]);
  }
  if (!(target.h_top_mm > target.h_bottom_mm))
    throw InputError(
        fmt::format("{}: h_mm does not fall over {}", measured.name, target.window.describe()));
  const double width =
      (target.h_top_mm - target.h_bottom_mm) / static_cast<double>(options.h_cells);
  for (std::size_t c = 0; c < options.h_cells; ++c)
    target.h_cell_mm.push_back(target.h_top_mm - width * (static_cast<double>(c) + 0.5));
  try {
    target.measured =
        MeansOverCells(measured, target.h_bottom_mm, target.h_top_mm, options.h_cells);
  } catch (const RunError& e) {
    throw InputError(fmt::format("{} (use fewer cells)", e.what()));
  }
  for (std::size_t c = 0; c < options.h_cells; ++c)
    if (!(target.measured.error[c] > 0))
      throw InputError(
          fmt::format("{}: Q has no scatter and no Q_err_per_s column near h = {:.4g} "
                      "mm: its error is unknown",
                      measured.name, target.h_cell_mm[c]));
  if (options.use_P_bottom && measured.find("P_bottom_Pa")) {
    try {
      target.measured_P_bottom = MeansOverCells(measured, target.h_bottom_mm, target.h_top_mm,
                                                options.h_cells, "P_bottom_Pa", "P_bottom_err_Pa");
    } catch (const RunError& e) {
      throw InputError(fmt::format("{} (use fewer cells)", e.what()));
    }
    for (std::size_t c = 0; c < options.h_cells; ++c)
      if (!(target.measured_P_bottom->error[c] > 0))
        throw InputError(fmt::format(
            "{}: P_bottom_Pa has no scatter and no P_bottom_err_Pa column near h = {:.4g} mm: "
            "its error is unknown",
            measured.name, target.h_cell_mm[c]));
    target.sim_P_err.assign(options.h_cells, 0.0);
  }
  if (options.use_h_of_t) {
    if (const Column* h_err = measured.find("h_err_mm")) {
      double s = 0;
      for (std::size_t i = target.window.begin; i < target.window.end; ++i) s += h_err->values[i];
      target.h_err_mm = s / static_cast<double>(target.window.size());
    } else if (target.condition.experiment.camera.mm_per_px) {
      target.h_err_mm = *target.condition.experiment.camera.mm_per_px;
    } else {
      throw InputError(
          fmt::format("{}: h(t) residuals need the error of h: an h_err_mm column or "
                      "[camera] mm_per_px in its experiment",
                      measured.name));
    }
  }
  // The replay may stop one cell below the window; allow it three times the measured duration.
  target.stop.h_below_mm = target.h_bottom_mm - width;
  target.stop.max_time_s = 3 * (t[target.window.end - 1] - t.front()) + 1.0;
  target.sim_Q_err.assign(options.h_cells, 0.0);
  return target;
}

void SetReplayNoise(MeasuredTarget& target, const Run& replay) {
  const std::size_t cells = target.h_cell_mm.size();
  target.sim_Q_err = MeansOverCells(replay, target.h_bottom_mm, target.h_top_mm, cells).error;
  if (target.measured_P_bottom) {
    if (!replay.find("P_bottom_Pa"))
      throw RunError(
          fmt::format("{}: the replay has no P_bottom_Pa to compare with the measured "
                      "bottom pressure",
                      replay.name));
    target.sim_P_err = MeansOverCells(replay, target.h_bottom_mm, target.h_top_mm, cells,
                                      "P_bottom_Pa", "P_bottom_err_Pa")
                           .error;
  }
}

std::vector<double> WeightedResiduals(const MeasuredTarget& target, const Run& simulated,
                                      const ResidualOptions& options) {
  const std::size_t cells = target.h_cell_mm.size();
  const CellMeans sim = MeansOverCells(simulated, target.h_bottom_mm, target.h_top_mm, cells);
  std::vector<double> r;
  r.reserve(target.residual_count(options));
  if (options.use_Q_of_h)
    for (std::size_t c = 0; c < cells; ++c)
      r.push_back((sim.mean[c] - target.measured.mean[c]) /
                  std::hypot(target.measured.error[c], target.sim_Q_err[c]));
  if (options.use_h_of_t) {
    // Time since the first cell; an error dh in h is dh / v in time, v = Q / (grains per mm).
    const double grains_per_mm = target.condition.experiment.grains_per_mm();
    for (std::size_t c = 0; c < cells; ++c) {
      const double dt_meas = target.measured.t_s[c] - target.measured.t_s[0];
      const double dt_sim = sim.t_s[c] - sim.t_s[0];
      const double v_mm_s = target.measured.mean[c] / grains_per_mm;
      r.push_back((dt_sim - dt_meas) * v_mm_s / (std::sqrt(2.0) * target.h_err_mm));
    }
  }
  if (const auto& measured_P = target.measured_P_bottom) {
    if (!simulated.find("P_bottom_Pa"))
      throw RunError(fmt::format("{}: the replay has no P_bottom_Pa", simulated.name));
    const CellMeans p = MeansOverCells(simulated, target.h_bottom_mm, target.h_top_mm, cells,
                                       "P_bottom_Pa", "P_bottom_err_Pa");
    for (std::size_t c = 0; c < cells; ++c)
      r.push_back((p.mean[c] - measured_P->mean[c]) /
                  std::hypot(measured_P->error[c], target.sim_P_err[c]));
  }
  return r;
}

}  // namespace silotwin::calib
