// AnalyseReport: numbers and plotly figures from checked inputs (see report.hpp).
#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <set>

#include <fmt/format.h>

#include "silotwin/report/plot.hpp"
#include "silotwin/report/report.hpp"

namespace silotwin::report {

namespace {

using nlohmann::json;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// A run's column, or an empty vector when the run does not have it.
const std::vector<double>* ColumnOf(const ReportRun& r, const std::string& name) {
  const Column* c = r.run.find(name);
  return c ? &c->values : nullptr;
}

// W_D* of a simulation: its W_D_star column, or (rho_b/m) W_D / (P Q) from W_D_W, P_mean_Pa and
// Q_per_s (docs/physics.md). Empty if it has neither.
std::vector<double> ScaledDissipation(const ReportRun& r) {
  if (auto* w = ColumnOf(r, "W_D_star")) return *w;
  auto *wd = ColumnOf(r, "W_D_W"), *p = ColumnOf(r, "P_mean_Pa"), *q = ColumnOf(r, "Q_per_s");
  if (!wd || !p || !q) return {};
  const double n = r.experiment.number_density_per_m3();
  std::vector<double> out(wd->size(), kNaN);
  for (std::size_t i = 0; i < out.size(); ++i)
    if ((*p)[i] > 0 && (*q)[i] > 0) out[i] = n * (*wd)[i] / ((*p)[i] * (*q)[i]);
  return out;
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

// Per-condition and per-simulation curves on the shared bins.
struct ConditionCurves {
  RepeatStatistics Q;
  std::optional<FlowingSpan> span;
  std::size_t style = 0;
};
struct SimulationCurves {
  std::vector<double> Q;
  std::optional<FlowingSpan> span;
  std::size_t style = 0;
};

}  // namespace

ReportAnalysis AnalyseReport(const ReportInputs& in) {
  ReportAnalysis a;
  const bool mixed = in.mixed_apparatus;
  if (mixed)
    a.warnings.emplace_back(
        "Runs of different apparatus are shown together (--allow-different-apparatus); each "
        "simulation is compared only with measurements of its own apparatus and overweight.");

  // Shared bins over every run's heights.
  double h_min = std::numeric_limits<double>::infinity(), h_max = -h_min;
  for (const auto* runs : {&in.measured, &in.simulated})
    for (const auto& r : *runs)
      for (double h : r.run.at("h_mm").values)
        if (std::isfinite(h)) h_min = std::min(h_min, h), h_max = std::max(h_max, h);
  a.bins = HeightBins::Covering(std::min(h_min, 0.0), h_max, in.request.bin_width_mm);
  const std::vector<double> centers = a.bins.centers_mm();
  auto binned = [&](const ReportRun& r, const std::string& column) {
    return BinMeans(a.bins, r.run.at("h_mm").values, r.run.at(column).values);
  };

  std::size_t next_style = 0;
  std::vector<ConditionCurves> conditions;
  for (const auto& c : in.conditions) {
    ConditionCurves cc;
    cc.style = next_style++;
    std::vector<std::vector<double>> per_run;
    for (auto i : (c.repeats.empty() ? c.averages : c.repeats))
      per_run.push_back(binned(in.measured[i], "Q_per_s"));
    cc.Q = AcrossRepeats(per_run);
    // An average run carries the spread of repeats not given here.
    if (c.repeats.empty() && c.averages.size() == 1 &&
        in.measured[c.averages[0]].run.find("Q_std_per_s"))
      cc.Q.std = binned(in.measured[c.averages[0]], "Q_std_per_s");
    cc.span = FindFlowingSpan(centers, cc.Q.mean);
    conditions.push_back(std::move(cc));
  }
  std::vector<SimulationCurves> simulations;
  for (const auto& r : in.simulated) {
    SimulationCurves sc;
    sc.style = next_style++;
    sc.Q = binned(r, "Q_per_s");
    sc.span = FindFlowingSpan(centers, sc.Q);
    simulations.push_back(std::move(sc));
  }

  // ---- comparisons ----
  for (std::size_t s = 0; s < in.simulated.size(); ++s) {
    const ReportRun& sim = in.simulated[s];
    const auto match = std::find_if(in.conditions.begin(), in.conditions.end(), [&](const auto& c) {
      return SameApparatus(c.experiment, sim.experiment) &&
             c.experiment.piston.overweight_g == sim.experiment.piston.overweight_g;
    });
    if (match == in.conditions.end()) {
      if (!in.measured.empty())
        a.warnings.push_back(fmt::format(
            "Simulation {} has no measured runs of its apparatus and overweight ({:g} g): it is "
            "not compared.",
            sim.label, sim.experiment.piston.overweight_g));
      continue;
    }
    const auto c = static_cast<std::size_t>(match - in.conditions.begin());
    std::optional<FlowingSpan> span;
    if (conditions[c].span && simulations[s].span)
      span = Intersect(*conditions[c].span, *simulations[s].span);
    if (!span) {
      a.warnings.push_back(
          fmt::format("Simulation {} and {} do not flow over a common range of h: "
                      "not compared.",
                      sim.label, match->label));
      continue;
    }
    Comparison cmp;
    cmp.simulated = sim.label;
    cmp.measured = match->label;
    cmp.flow = CompareFlow(a.bins, conditions[c].Q.mean, simulations[s].Q, *span);
    if (cmp.flow.bins_compared == 0) {
      a.warnings.push_back(
          fmt::format("Simulation {} and {} share no height bin with data on both "
                      "inside their common flowing part: not compared.",
                      sim.label, match->label));
      continue;
    }
    cmp.span = {cmp.flow.h_bottom_mm, cmp.flow.h_top_mm};
    auto discharge_time = [&](const ReportRun& r) -> std::optional<double> {
      const auto& t = r.run.at("t_s").values;
      const auto& h = r.run.at("h_mm").values;
      auto top = TimeAtHeight(t, h, cmp.span.h_top_mm);
      auto bottom = TimeAtHeight(t, h, cmp.span.h_bottom_mm);
      if (!top || !bottom) return std::nullopt;
      return *bottom - *top;
    };
    cmp.simulated_time_s = discharge_time(sim);
    std::vector<std::vector<double>> times;
    for (auto i : match->repeats)
      if (auto t = discharge_time(in.measured[i])) times.push_back({*t});
    if (!times.empty()) {
      const RepeatStatistics st = AcrossRepeats(times);
      cmp.measured_time_s = st.mean[0];
      cmp.measured_time_std_s = st.std[0];
      cmp.measured_time_repeats = st.repeats[0];
    }
    a.comparisons.push_back(std::move(cmp));
  }

  // ---- Q against h ----
  {
    Figure f = NewFigure(
        "q-vs-h", "Flow rate", "Flow rate Q against column height h",
        fmt::format("Measured: mean of the repeats in {:g} mm bins of h, error bars one "
                    "standard deviation between repeats. Simulated: the same bins. Dashed: "
                    "the Beverloo prediction for unforced discharge.",
                    a.bins.width_mm));
    for (std::size_t c = 0; c < in.conditions.size(); ++c) {
      const auto& cond = in.conditions[c];
      const std::size_t n = cond.repeats.empty() ? cond.averages.size() : cond.repeats.size();
      const std::string name = cond.repeats.empty()
                                   ? fmt::format("{} (average run)", cond.label)
                                   : fmt::format("{} ({} run{})", cond.label, n, n == 1 ? "" : "s");
      f.data.push_back(MeasuredTrace(name, StyleOf(conditions[c].style), centers,
                                     conditions[c].Q.mean, conditions[c].Q.std));
    }
    for (std::size_t s = 0; s < in.simulated.size(); ++s)
      f.data.push_back(SimulatedTrace(SimulationLegend(in.simulated[s], mixed),
                                      StyleOf(simulations[s].style), centers, simulations[s].Q));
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
                        a.bins.lower_mm, h_max, q, "dash"));
    }
    f.layout = Layout("column height h (mm)", "flow rate Q (grains/s)");
    a.figures.push_back(std::move(f));
  }

  // ---- h against t ----
  {
    // t = 0 where each run passes the highest height at which every run flows.
    double h_ref = std::numeric_limits<double>::infinity();
    for (std::size_t c = 0; c < in.conditions.size(); ++c)
      if (!in.conditions[c].repeats.empty() && conditions[c].span)
        h_ref = std::min(h_ref, conditions[c].span->h_top_mm);
    for (const auto& s : simulations)
      if (s.span) h_ref = std::min(h_ref, s.span->h_top_mm);
    Figure f = NewFigure(
        "h-vs-t", "Flow rate", "Column height h against time t",
        std::isfinite(h_ref)
            ? fmt::format("Time origin: where each run passes h = {:.1f} mm, the highest "
                          "height at which every run flows. Measured: mean of the repeats, "
                          "error bars one standard deviation.",
                          h_ref)
            : std::string());
    for (std::size_t c = 0; c < in.conditions.size(); ++c) {
      const auto& cond = in.conditions[c];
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
        for (std::size_t k = 0; k < grid.size(); ++k) h[k] = HeightAt(r.t, r.h, grid[k]);
        heights.push_back(std::move(h));
      }
      const RepeatStatistics st = AcrossRepeats(heights);
      f.data.push_back(MeasuredTrace(
          fmt::format("{} ({} run{})", cond.label, runs.size(), runs.size() == 1 ? "" : "s"),
          StyleOf(conditions[c].style), grid, st.mean, st.std));
    }
    for (std::size_t s = 0; s < in.simulated.size(); ++s) {
      const AlignedRun r = Align(in.simulated[s], h_ref);
      f.data.push_back(SimulatedTrace(SimulationLegend(in.simulated[s], mixed),
                                      StyleOf(simulations[s].style), r.t, r.h));
    }
    if (f.data.empty()) f.missing = "No run with a time axis (t_s): average runs have none.";
    f.layout = Layout("time t (s)", "column height h (mm)");
    a.figures.push_back(std::move(f));
  }

  // ---- pressures against h ----
  struct PressureChart {
    const char *column, *id, *title, *axis;
  };
  const PressureChart pressures[] = {
      {"P_bottom_Pa", "p-bottom", "Bottom pressure against h", "bottom pressure P_bottom (Pa)"},
      {"P_mean_Pa", "p-mean", "Mean pressure in the column against h", "mean pressure P (Pa)"}};
  for (const auto& [column, id, title, axis] : pressures) {
    Figure f = NewFigure(
        id, "Pressure", title,
        fmt::format("Simulations, {:g} mm bins of h. Dotted: the piston's load (piston and "
                    "overweight weight over the silo cross-section).",
                    a.bins.width_mm));
    // Overweight -> piston pressure and the style of the first run with it: a load line takes the
    // colour of its run, so two overweights' lines are told apart.
    std::map<double, std::pair<double, std::size_t>> loads;
    for (std::size_t s = 0; s < in.simulated.size(); ++s) {
      const ReportRun& r = in.simulated[s];
      if (!r.run.find(column)) continue;
      f.data.push_back(SimulatedTrace(SimulationLegend(r, mixed), StyleOf(simulations[s].style),
                                      centers, binned(r, column)));
      loads.try_emplace(r.experiment.piston.overweight_g, r.experiment.piston_pressure_Pa(),
                        simulations[s].style);
    }
    if (f.data.empty()) {
      f.missing = in.simulated.empty() ? "No simulated runs given (--simulated)."
                                       : fmt::format("No simulated run has the column {}.", column);
    } else {
      for (const auto& [overweight, load] : loads) {
        f.data.push_back(ReferenceLine(fmt::format("piston load, {:g} g overweight", overweight),
                                       a.bins.lower_mm, h_max, load.first, "dot"));
        f.data.back()["line"]["color"] = StyleOf(load.second).colour;
      }
    }
    f.layout = Layout("column height h (mm)", axis);
    a.figures.push_back(std::move(f));
  }

  // ---- scaled dissipation against h/Ds, with the master curve ----
  {
    Figure f = NewFigure(
        "wd-star", "Dissipation", "Scaled dissipation W_D* = (ρ_b/m) W_D / (P Q) against h/Ds",
        fmt::format("Simulations, {:g} mm bins of h. Line: the master curve W_D* = μ0 (4 h/Ds "
                    "+ α) fitted (Ceres, least squares) to the bins inside each run's "
                    "flowing part, runs with grain friction below 0.4 left out.",
                    a.bins.width_mm));
    std::vector<double> fit_x, fit_y;
    std::vector<std::string> fitted, excluded;
    for (std::size_t s = 0; s < in.simulated.size(); ++s) {
      const ReportRun& r = in.simulated[s];
      const std::vector<double> w = ScaledDissipation(r);
      if (w.empty()) continue;
      const auto& h = r.run.at("h_mm").values;
      const std::vector<double> wb = BinMeans(a.bins, h, w);
      // At the mean height of each bin's samples, not its centre: W_D* is linear in h, so the
      // fitted constants then carry no binning error however unevenly a bin is sampled.
      std::vector<double> x = BinMeans(a.bins, h, h);
      for (double& v : x) v /= r.experiment.silo.diameter_mm;
      f.data.push_back(
          SimulatedTrace(SimulationLegend(r, mixed), StyleOf(simulations[s].style), x, wb));
      f.data.back()["mode"] = "markers";
      if (r.friction && *r.friction < 0.4) {
        excluded.push_back(r.label);
        continue;
      }
      if (!simulations[s].span) continue;
      bool any = false;
      for (std::size_t i = 0; i < centers.size(); ++i) {
        const double lo = centers[i] - 0.5 * a.bins.width_mm,
                     hi = centers[i] + 0.5 * a.bins.width_mm;
        if (lo < simulations[s].span->h_bottom_mm || hi > simulations[s].span->h_top_mm) continue;
        if (!std::isfinite(wb[i])) continue;
        fit_x.push_back(x[i]);
        fit_y.push_back(wb[i]);
        any = true;
      }
      if (any) fitted.push_back(r.label);
    }
    if (f.data.empty()) {
      f.missing = in.simulated.empty()
                      ? "No simulated runs given (--simulated)."
                      : "No simulated run has W_D_star, nor W_D_W with P_mean_Pa to compute it.";
      a.master_curve_runs = "no simulation gives W_D*";
    } else {
      std::string why;
      a.master_curve = FitMasterCurve(fit_x, fit_y, &why);
      if (a.master_curve) {
        const auto [x0, x1] = std::minmax_element(fit_x.begin(), fit_x.end());
        json line =
            ReferenceLine(fmt::format("master curve: μ0 = {:.3g} ± {:.2g}, α = {:.3g} ± {:.2g}",
                                      a.master_curve->mu_0, a.master_curve->mu_0_std,
                                      a.master_curve->alpha, a.master_curve->alpha_std),
                          *x0, *x1, 0, "solid");
        line["y"] = {Value((*a.master_curve)(*x0)), Value((*a.master_curve)(*x1))};
        line["line"]["color"] = "#000000";
        line["line"]["width"] = 2.5;
        f.data.push_back(line);
        a.master_curve_runs =
            fmt::format("fitted to {} bins of {}", a.master_curve->points, fmt::join(fitted, ", "));
      } else {
        a.master_curve_runs = "not fitted: " + why;
        a.warnings.push_back("The dissipation master curve is not fitted: " + why + ".");
      }
      if (!excluded.empty())
        a.master_curve_runs +=
            fmt::format("; left out (friction < 0.4): {}", fmt::join(excluded, ", "));
    }
    f.layout = Layout("h / Ds", "W_D* (1)");
    a.figures.push_back(std::move(f));
  }

  // ---- residual along h ----
  {
    Figure f =
        NewFigure("residual", "Experiment against simulation",
                  "Relative difference of Q, simulation against measurement, along h",
                  "(Q_sim − Q_meas) / Q_meas over the common flowing part, bin by bin. Shaded: the "
                  "measured spread between repeats (± one standard deviation over the mean).");
    std::set<std::string> banded;
    for (const auto& cmp : a.comparisons) {
      const auto c = static_cast<std::size_t>(
          std::find_if(in.conditions.begin(), in.conditions.end(),
                       [&](const auto& x) { return x.label == cmp.measured; }) -
          in.conditions.begin());
      if (!banded.insert(cmp.measured).second) continue;
      std::vector<double> x, upper;
      for (std::size_t i = 0; i < centers.size(); ++i) {
        const double m = conditions[c].Q.mean[i], sd = conditions[c].Q.std[i];
        if (std::isfinite(m) && std::isfinite(sd) && m > 0 && centers[i] >= cmp.span.h_bottom_mm &&
            centers[i] <= cmp.span.h_top_mm)
          x.push_back(centers[i]), upper.push_back(100 * sd / m);
      }
      if (x.size() < 2) continue;
      std::vector<double> px = x, py = upper;
      for (std::size_t k = x.size(); k-- > 0;) px.push_back(x[k]), py.push_back(-upper[k]);
      const std::string fill = Translucent(StyleOf(conditions[c].style).colour, 0.18);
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
    for (const auto& cmp : a.comparisons) {
      const auto s = static_cast<std::size_t>(
          std::find_if(in.simulated.begin(), in.simulated.end(),
                       [&](const auto& r) { return r.label == cmp.simulated; }) -
          in.simulated.begin());
      std::vector<double> percent(cmp.flow.relative.size());
      for (std::size_t i = 0; i < percent.size(); ++i) percent[i] = 100 * cmp.flow.relative[i];
      f.data.push_back(SimulatedTrace(fmt::format("{} vs {}", cmp.simulated, cmp.measured),
                                      StyleOf(simulations[s].style), centers, percent));
    }
    if (a.comparisons.empty())
      f.missing = in.measured.empty() || in.simulated.empty()
                      ? "Needs both measured (--measured) and simulated (--simulated) runs."
                      : "No simulation shares apparatus, overweight and a flowing range with a "
                        "measurement.";
    f.layout = Layout("column height h (mm)", "ΔQ / Q_meas (%)");
    f.layout["yaxis"]["zeroline"] = true;
    f.layout["yaxis"]["zerolinecolor"] = "#888";
    a.figures.push_back(std::move(f));
  }

  // ---- calibration: cost against evaluation ----
  if (in.calibration) {
    Figure f = NewFigure("calibration-cost", "Calibration", "Calibration cost against evaluation",
                         "One point per DEM evaluation; line: the lowest cost so far.");
    const Column* cost = in.calibration->history.find("cost");
    if (!cost || cost->values.empty()) {
      f.missing = "The calibration file has no evaluation history (history/cost).";
    } else {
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
      f.layout = Layout("evaluation", "cost");
      f.layout["yaxis"]["type"] = "log";
    }
    if (f.layout.empty()) f.layout = Layout("evaluation", "cost");
    a.figures.push_back(std::move(f));
  }

  // The page's order: the flow curves and their residual first (is the twin right?), then what
  // only the simulation knows, then the calibration.
  const std::vector<std::string> order = {"q-vs-h", "h-vs-t",  "residual",        "p-bottom",
                                          "p-mean", "wd-star", "calibration-cost"};
  std::stable_sort(a.figures.begin(), a.figures.end(), [&](const Figure& x, const Figure& y) {
    return std::find(order.begin(), order.end(), x.id) <
           std::find(order.begin(), order.end(), y.id);
  });
  return a;
}

}  // namespace silotwin::report
