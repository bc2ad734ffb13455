#include "figures.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <set>

#include <fmt/format.h>

#include "silotwin/calibration/fitted_laws.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/statistics.hpp"
#include "silotwin/report/plot.hpp"

namespace silotwin::report {

using nlohmann::json;

namespace {

std::vector<double> OnCells(const SharedCurves& c, const ReportRun& r, const std::string& column) {
  return MeansInCells(c.cells, r.run.at("h_mm").values, r.run.at(column).values).mean;
}

std::string SimulationLegend(const ReportRun& r, bool mixed) {
  std::string s = fmt::format("{}: {}", r.label,
                              r.experiment.piston.overweight_g == 0
                                  ? std::string("no overweight")
                                  : fmt::format("+{:g} g", r.experiment.piston.overweight_g));
  if (mixed) s += fmt::format(", {:g} kg/m³", r.experiment.grains.density_kg_m3);
  if (r.friction) s += fmt::format(", μ {:g}", *r.friction);
  return s;
}

// Interpolates h at time t of a run whose t increases; NaN outside it.
double HeightAt(const std::vector<double>& t, const std::vector<double>& h, double at) {
  if (t.empty() || at < t.front() || at > t.back()) return kNaN;
  auto hi = std::lower_bound(t.begin(), t.end(), at);
  const auto i = static_cast<std::size_t>(hi - t.begin());
  if (i == 0) return h[0];
  const double w = (at - t[i - 1]) / (t[i] - t[i - 1]);
  return h[i - 1] + w * (h[i] - h[i - 1]);
}

// The finite (t, h) samples of a run, t shifted so that 0 is where h passes h_ref (or the first
// sample, if it never does).
struct AlignedRun {
  std::vector<double> t, h;
};
AlignedRun Align(const ReportRun& r, double h_ref) {
  const auto& t = r.run.at("t_s").values;
  const auto& h = r.run.at("h_mm").values;
  AlignedRun a;
  for (auto i : FiniteRows({&t, &h})) a.t.push_back(t[i]), a.h.push_back(h[i]);
  const double t0 = TimeAtHeight(a.t, a.h, h_ref).value_or(a.t.front());
  for (double& x : a.t) x -= t0;
  return a;
}

std::optional<HeightSpan> FlowingSpan(const std::vector<double>& centers,
                                      const std::vector<double>& Q) {
  const auto part = FindFlowingPart(centers, Q);
  if (!part) return std::nullopt;
  return part->span;
}

// The measured condition a simulation is compared with: same apparatus and overweight.
std::optional<std::size_t> ConditionOf(const ReportInputs& in, const ReportRun& sim) {
  const auto match = std::find_if(in.conditions.begin(), in.conditions.end(), [&](const auto& c) {
    return SameApparatus(c.experiment, sim.experiment) &&
           c.experiment.piston.overweight_g == sim.experiment.piston.overweight_g;
  });
  if (match == in.conditions.end()) return std::nullopt;
  return static_cast<std::size_t>(match - in.conditions.begin());
}

// Time to discharge from the span's top to its bottom.
std::optional<double> DischargeTime(const ReportRun& r, const HeightSpan& span) {
  const auto& t = r.run.at("t_s").values;
  const auto& h = r.run.at("h_mm").values;
  auto top = TimeAtHeight(t, h, span.h_top_mm);
  auto bottom = TimeAtHeight(t, h, span.h_bottom_mm);
  if (!top || !bottom) return std::nullopt;
  return *bottom - *top;
}

}  // namespace

SharedCurves ReduceCurves(const ReportInputs& in, double width_mm) {
  SharedCurves c;
  double h_min = std::numeric_limits<double>::infinity(), h_max = -h_min;
  for (const auto* runs : {&in.measured, &in.simulated})
    for (const auto& r : *runs)
      for (double h : r.run.at("h_mm").values)
        if (std::isfinite(h)) h_min = std::min(h_min, h), h_max = std::max(h_max, h);
  c.cells = HeightCells::Covering(std::min(h_min, 0.0), h_max, width_mm);
  c.centers = c.cells.centers_mm();
  c.h_max_mm = h_max;

  std::size_t next_style = 0;
  for (const auto& condition : in.conditions) {
    ConditionCurve cc;
    cc.style = next_style++;
    std::vector<CellMeans> per_run;
    for (auto i : (condition.repeats.empty() ? condition.averages : condition.repeats))
      per_run.push_back(MeansInCells(c.cells, in.measured[i].run.at("h_mm").values,
                                     in.measured[i].run.at("Q_per_s").values));
    cc.Q = AcrossRepeats(per_run);
    // An average run carries the spread of repeats not given here.
    if (condition.repeats.empty() && condition.averages.size() == 1 &&
        in.measured[condition.averages[0]].run.find("Q_std_per_s"))
      cc.Q.spread = OnCells(c, in.measured[condition.averages[0]], "Q_std_per_s");
    cc.span = FlowingSpan(c.centers, cc.Q.mean.mean);
    c.conditions.push_back(std::move(cc));
  }
  for (const auto& r : in.simulated) {
    SimulationCurve sc;
    sc.style = next_style++;
    sc.Q = OnCells(c, r, "Q_per_s");
    sc.span = FlowingSpan(c.centers, sc.Q);
    c.simulations.push_back(std::move(sc));
  }
  return c;
}

std::vector<Comparison> CompareWithMeasurements(const ReportInputs& in, const SharedCurves& curves,
                                                std::vector<std::string>& warnings) {
  std::vector<Comparison> comparisons;
  for (std::size_t s = 0; s < in.simulated.size(); ++s) {
    const ReportRun& sim = in.simulated[s];
    const auto c = ConditionOf(in, sim);
    if (!c) {
      if (!in.measured.empty())
        warnings.push_back(fmt::format(
            "Simulation {} has no measured runs of its apparatus and overweight ({:g} g): it is "
            "not compared.",
            sim.label, sim.experiment.piston.overweight_g));
      continue;
    }
    const MeasuredCondition& condition = in.conditions[*c];
    std::optional<HeightSpan> span;
    if (curves.conditions[*c].span && curves.simulations[s].span)
      span = Intersect(*curves.conditions[*c].span, *curves.simulations[s].span);
    if (!span) {
      warnings.push_back(
          fmt::format("Simulation {} and {} do not flow over a common range of h: "
                      "not compared.",
                      sim.label, condition.label));
      continue;
    }
    Comparison cmp;
    cmp.simulated = sim.label;
    cmp.measured = condition.label;
    cmp.flow = CompareFlow(curves.cells, curves.conditions[*c].Q.mean.mean, curves.simulations[s].Q,
                           *span);
    if (cmp.flow.bins_compared == 0) {
      warnings.push_back(
          fmt::format("Simulation {} and {} share no height bin with data on both "
                      "inside their common flowing part: not compared.",
                      sim.label, condition.label));
      continue;
    }
    cmp.span = {cmp.flow.h_bottom_mm, cmp.flow.h_top_mm};
    cmp.simulated_time_s = DischargeTime(sim, cmp.span);
    std::vector<std::vector<double>> times;
    for (auto i : condition.repeats)
      if (auto t = DischargeTime(in.measured[i], cmp.span)) times.push_back({*t});
    if (!times.empty()) {
      const RepeatAverage st = AcrossRepeats(times);
      cmp.measured_time_s = st.mean.mean[0];
      cmp.measured_time_std_s = st.spread[0];
      cmp.measured_time_repeats = st.repeats[0];
    }
    comparisons.push_back(std::move(cmp));
  }
  return comparisons;
}

Figure FlowRateFigure(const ReportInputs& in, const SharedCurves& c) {
  const bool mixed = in.mixed_apparatus;
  Figure f = NewFigure("q-vs-h", "Flow rate", "Flow rate Q against column height h",
                       fmt::format("Measured: mean of the repeats in {:g} mm bins of h, error bars "
                                   "one standard deviation between repeats. Simulated: the same "
                                   "bins. Dashed: the Beverloo prediction for unforced discharge.",
                                   c.cells.width_mm));
  for (std::size_t k = 0; k < in.conditions.size(); ++k) {
    const auto& cond = in.conditions[k];
    const std::size_t n = cond.repeats.empty() ? cond.averages.size() : cond.repeats.size();
    const std::string name = cond.repeats.empty()
                                 ? fmt::format("{} (average run)", cond.label)
                                 : fmt::format("{} ({} run{})", cond.label, n, n == 1 ? "" : "s");
    f.data.push_back(MeasuredTrace(name, StyleOf(c.conditions[k].style), c.centers,
                                   c.conditions[k].Q.mean.mean, c.conditions[k].Q.spread));
  }
  for (std::size_t s = 0; s < in.simulated.size(); ++s)
    f.data.push_back(SimulatedTrace(SimulationLegend(in.simulated[s], mixed),
                                    StyleOf(c.simulations[s].style), c.centers,
                                    c.simulations[s].Q));
  std::vector<const Experiment*> apparatus;
  for (const auto* runs : {&in.measured, &in.simulated})
    for (const auto& r : *runs)
      if (std::none_of(apparatus.begin(), apparatus.end(),
                       [&](const Experiment* e) { return SameApparatus(*e, r.experiment); }))
        apparatus.push_back(&r.experiment);
  for (const Experiment* e : apparatus) {
    const double q = e->beverloo_flow_per_s();
    if (q <= 0) continue;
    f.data.push_back(
        ReferenceLine(fmt::format("Beverloo{} (C {:g}, k {:g})", mixed ? " " + e->name : "",
                                  e->beverloo.C, e->beverloo.k),
                      c.cells.lower_mm, c.h_max_mm, q, "dash"));
  }
  f.layout = Layout("column height h (mm)", "flow rate Q (grains/s)");
  return f;
}

Figure HeightTimeFigure(const ReportInputs& in, const SharedCurves& c) {
  // t = 0 where each run passes the highest height at which every run flows.
  double h_ref = std::numeric_limits<double>::infinity();
  for (std::size_t k = 0; k < in.conditions.size(); ++k)
    if (!in.conditions[k].repeats.empty() && c.conditions[k].span)
      h_ref = std::min(h_ref, c.conditions[k].span->h_top_mm);
  for (const auto& s : c.simulations)
    if (s.span) h_ref = std::min(h_ref, s.span->h_top_mm);
  Figure f =
      NewFigure("h-vs-t", "Flow rate", "Column height h against time t",
                std::isfinite(h_ref)
                    ? fmt::format("Time origin: where each run passes h = {:.1f} mm, the highest "
                                  "height at which every run flows. Measured: mean of the repeats, "
                                  "error bars one standard deviation.",
                                  h_ref)
                    : std::string());
  for (std::size_t k = 0; k < in.conditions.size(); ++k) {
    const auto& cond = in.conditions[k];
    if (cond.repeats.empty()) continue;  // an average run has no time axis
    std::vector<AlignedRun> runs;
    double t_lo = std::numeric_limits<double>::infinity(), t_hi = -t_lo, dt = t_lo;
    for (auto i : cond.repeats) {
      runs.push_back(Align(in.measured[i], h_ref));
      const auto& t = runs.back().t;
      t_lo = std::min(t_lo, t.front());
      t_hi = std::max(t_hi, t.back());
      if (t.size() > 1)
        dt = std::min(dt, (t.back() - t.front()) / static_cast<double>(t.size() - 1));
    }
    if (!std::isfinite(dt)) dt = 1;
    // About 50 points: error bars stay apart (a mean every video frame would be a smear).
    const double step = std::max(dt, (t_hi - t_lo) / 50.0);
    std::vector<double> grid;
    for (double t = t_lo; t <= t_hi + 1e-9 * step; t += step) grid.push_back(t);
    std::vector<std::vector<double>> heights;
    for (const auto& r : runs) {
      std::vector<double> h(grid.size());
      for (std::size_t j = 0; j < grid.size(); ++j) h[j] = HeightAt(r.t, r.h, grid[j]);
      heights.push_back(std::move(h));
    }
    const RepeatAverage st = AcrossRepeats(heights);
    f.data.push_back(MeasuredTrace(
        fmt::format("{} ({} run{})", cond.label, runs.size(), runs.size() == 1 ? "" : "s"),
        StyleOf(c.conditions[k].style), grid, st.mean.mean, st.spread));
  }
  for (std::size_t s = 0; s < in.simulated.size(); ++s) {
    const AlignedRun r = Align(in.simulated[s], h_ref);
    f.data.push_back(SimulatedTrace(SimulationLegend(in.simulated[s], in.mixed_apparatus),
                                    StyleOf(c.simulations[s].style), r.t, r.h));
  }
  if (f.data.empty()) f.missing = "No run with a time axis (t_s): average runs have none.";
  f.layout = Layout("time t (s)", "column height h (mm)");
  return f;
}

Figure PressureFigure(const ReportInputs& in, const SharedCurves& c, const std::string& column) {
  const bool bottom = column == "P_bottom_Pa";
  Figure f =
      NewFigure(bottom ? "p-bottom" : "p-mean", "Pressure",
                bottom ? "Bottom pressure against h" : "Mean pressure in the column against h",
                fmt::format("Simulations, {:g} mm bins of h. Dotted: the piston's load (piston and "
                            "overweight weight over the silo cross-section).",
                            c.cells.width_mm));
  // Overweight -> piston pressure and the style of the first run with it: a load line takes the
  // colour of its run, so two overweights' lines are told apart.
  std::map<double, std::pair<double, std::size_t>> loads;
  for (std::size_t s = 0; s < in.simulated.size(); ++s) {
    const ReportRun& r = in.simulated[s];
    if (!r.run.find(column)) continue;
    f.data.push_back(SimulatedTrace(SimulationLegend(r, in.mixed_apparatus),
                                    StyleOf(c.simulations[s].style), c.centers,
                                    OnCells(c, r, column)));
    loads.try_emplace(r.experiment.piston.overweight_g, r.experiment.piston_pressure_Pa(),
                      c.simulations[s].style);
  }
  if (f.data.empty()) {
    f.missing = in.simulated.empty() ? "No simulated runs given (--simulated)."
                                     : fmt::format("No simulated run has the column {}.", column);
  } else {
    for (const auto& [overweight, load] : loads) {
      f.data.push_back(ReferenceLine(fmt::format("piston load, {:g} g overweight", overweight),
                                     c.cells.lower_mm, c.h_max_mm, load.first, "dot"));
      f.data.back()["line"]["color"] = StyleOf(load.second).colour;
    }
  }
  f.layout = Layout("column height h (mm)",
                    bottom ? "bottom pressure P_bottom (Pa)" : "mean pressure P (Pa)");
  return f;
}

Figure DissipationFigure(const ReportInputs& in, const SharedCurves& c, ReportAnalysis& a) {
  Figure f = NewFigure(
      "wd-star", "Dissipation", "Scaled dissipation W_D* = (ρ_b/m) W_D / (P Q) against 4 h/Ds",
      "Simulations: W_D* in bins of h over each run's flow window, as `silotwin fit mastercurve` "
      "takes them. Line: the master curve W_D* = μ0 (4 h/Ds + α) fitted to them (Ceres, Huber "
      "loss: the spikes where P and Q vanish pull linearly), runs with grain friction below 0.4 "
      "left out.");
  std::vector<calib::MasterCurvePoint> points;
  std::vector<std::string> fitted, excluded, unusable;
  for (std::size_t s = 0; s < in.simulated.size(); ++s) {
    const ReportRun& r = in.simulated[s];
    if (!calib::CarriesDissipation(r.run)) continue;
    std::vector<calib::MasterCurvePoint> run_points;
    try {
      run_points = calib::ObserveMasterCurve(r.run);
    } catch (const InputError& e) {
      unusable.push_back(fmt::format("{} ({})", r.label, e.what()));
      continue;
    }
    std::vector<double> x, y;
    for (const auto& p : run_points) x.push_back(p.x), y.push_back(p.W_D_star);
    f.data.push_back(SimulatedTrace(SimulationLegend(r, in.mixed_apparatus),
                                    StyleOf(c.simulations[s].style), x, y));
    f.data.back()["mode"] = "markers";
    if (r.friction && *r.friction < 0.4) {
      excluded.push_back(r.label);
      continue;
    }
    points.insert(points.end(), run_points.begin(), run_points.end());
    fitted.push_back(r.label);
  }
  f.layout = Layout("4 h / Ds", "W_D* (1)");
  if (f.data.empty()) {
    f.missing = in.simulated.empty()
                    ? "No simulated runs given (--simulated)."
                    : "No simulated run has W_D_star, nor W_D_W with P_mean_Pa to compute it.";
    a.master_curve_runs = "no simulation gives W_D*";
    if (!unusable.empty()) f.missing += fmt::format(" Not usable: {}.", fmt::join(unusable, "; "));
    return f;
  }
  try {
    a.master_curve = calib::FitMasterCurve(points);
  } catch (const InputError& e) {
    a.master_curve_runs = fmt::format("not fitted: {}", e.what());
    a.warnings.push_back(fmt::format("The dissipation master curve is not fitted: {}.", e.what()));
  }
  if (a.master_curve) {
    const auto& m = *a.master_curve;
    const auto [x0, x1] = std::minmax_element(
        points.begin(), points.end(), [](const auto& p, const auto& q) { return p.x < q.x; });
    json line =
        ReferenceLine(fmt::format("master curve: μ0 = {:.3g} ± {:.2g}, α = {:.3g} ± {:.2g}",
                                  m.mu_0.value, m.mu_0.std_error, m.alpha.value, m.alpha.std_error),
                      x0->x, x1->x, 0, "solid");
    line["y"] = {Value(m(x0->x)), Value(m(x1->x))};
    line["line"]["color"] = "#000000";
    line["line"]["width"] = 2.5;
    f.data.push_back(line);
    a.master_curve_runs = fmt::format("fitted to {} bins of {}", m.points, fmt::join(fitted, ", "));
  }
  if (!excluded.empty())
    a.master_curve_runs +=
        fmt::format("; left out (friction < 0.4): {}", fmt::join(excluded, ", "));
  if (!unusable.empty())
    a.master_curve_runs += fmt::format("; not usable: {}", fmt::join(unusable, "; "));
  return f;
}

Figure ResidualFigure(const ReportInputs& in, const SharedCurves& c,
                      const std::vector<Comparison>& comparisons) {
  Figure f =
      NewFigure("residual", "Experiment against simulation",
                "Relative difference of Q, simulation against measurement, along h",
                "(Q_sim − Q_meas) / Q_meas over the common flowing part, bin by bin. Shaded: the "
                "measured spread between repeats (± one standard deviation over the mean).");
  std::set<std::string> banded;
  for (const auto& cmp : comparisons) {
    const auto k = static_cast<std::size_t>(
        std::find_if(in.conditions.begin(), in.conditions.end(),
                     [&](const auto& x) { return x.label == cmp.measured; }) -
        in.conditions.begin());
    if (!banded.insert(cmp.measured).second) continue;
    std::vector<double> x, upper;
    for (std::size_t i = 0; i < c.centers.size(); ++i) {
      const double m = c.conditions[k].Q.mean.mean[i], sd = c.conditions[k].Q.spread[i];
      if (std::isfinite(m) && std::isfinite(sd) && m > 0 && c.centers[i] >= cmp.span.h_bottom_mm &&
          c.centers[i] <= cmp.span.h_top_mm)
        x.push_back(c.centers[i]), upper.push_back(100 * sd / m);
    }
    if (x.size() < 2) continue;
    std::vector<double> px = x, py = upper;
    for (std::size_t j = x.size(); j-- > 0;) px.push_back(x[j]), py.push_back(-upper[j]);
    const std::string fill = Translucent(StyleOf(c.conditions[k].style).colour, 0.18);
    f.data.push_back({{"type", "scatter"},
                      {"mode", "lines"},
                      {"fill", "toself"},
                      {"name", fmt::format("spread of {}", cmp.measured)},
                      {"x", Values(px)},
                      {"y", Values(py)},
                      {"line", {{"width", 0}, {"color", fill}}},
                      {"fillcolor", fill},
                      {"hoverinfo", "skip"}});
  }
  for (const auto& cmp : comparisons) {
    const auto s = static_cast<std::size_t>(
        std::find_if(in.simulated.begin(), in.simulated.end(),
                     [&](const auto& r) { return r.label == cmp.simulated; }) -
        in.simulated.begin());
    std::vector<double> percent(cmp.flow.relative.size());
    for (std::size_t i = 0; i < percent.size(); ++i) percent[i] = 100 * cmp.flow.relative[i];
    f.data.push_back(SimulatedTrace(fmt::format("{} vs {}", cmp.simulated, cmp.measured),
                                    StyleOf(c.simulations[s].style), c.centers, percent));
  }
  if (comparisons.empty())
    f.missing = in.measured.empty() || in.simulated.empty()
                    ? "Needs both measured (--measured) and simulated (--simulated) runs."
                    : "No simulation shares apparatus, overweight and a flowing range with a "
                      "measurement.";
  f.layout = Layout("column height h (mm)", "ΔQ / Q_meas (%)");
  f.layout["yaxis"]["zeroline"] = true;
  f.layout["yaxis"]["zerolinecolor"] = "#888";
  return f;
}

Figure CalibrationCostFigure(const CalibrationResult& calibration) {
  Figure f = NewFigure("calibration-cost", "Calibration", "Calibration cost against evaluation",
                       "One point per DEM evaluation; line: the lowest cost so far.");
  f.layout = Layout("evaluation", "cost");
  const Column* cost = calibration.history.find("cost");
  if (!cost || cost->values.empty()) {
    f.missing = "The calibration file has no evaluation history (history/cost).";
    return f;
  }
  std::vector<double> evaluation(cost->values.size()), best(cost->values.size());
  double lowest = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < evaluation.size(); ++i) {
    evaluation[i] = static_cast<double>(i + 1);
    if (std::isfinite(cost->values[i])) lowest = std::min(lowest, cost->values[i]);
    best[i] = std::isfinite(lowest) ? lowest : kNaN;
  }
  f.data.push_back(
      MeasuredTrace("cost of each evaluation", StyleOf(0), evaluation, cost->values, {}));
  json line = SimulatedTrace("lowest so far", StyleOf(1), evaluation, best);
  line["mode"] = "lines";
  line["line"]["shape"] = "hv";
  f.data.push_back(line);
  f.layout["yaxis"]["type"] = "log";
  return f;
}

}  // namespace silotwin::report
