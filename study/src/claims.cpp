#include "silotwin/study/claims.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <map>
#include <set>

#include <fmt/format.h>

#include "silotwin/calibration/flow_window.hpp"
#include "silotwin/core/curves.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/study/sweep.hpp"

namespace silotwin::study {

namespace {

// ---- numbers with errors -----------------------------------------------------------------------

Measured Difference(const Measured& a, const Measured& b) {
  return {a.value - b.value, std::hypot(a.error, b.error)};
}

Measured RelativeChange(const Measured& low, const Measured& top) {  // low / top - 1
  const double r = low.value / top.value;
  return {r - 1, std::abs(r) * std::hypot(low.error / low.value, top.error / top.value)};
}

double Sigmas(const Measured& m) { return m.value / m.error; }
bool Significant(const Measured& m) { return std::abs(Sigmas(m)) > kSigmas; }

// How the comparisons a claim rests on came out: each beyond kSigmas for it or against it, and
// their inverse-variance mean (signed so that the claim says it is positive), which resolves a
// claim that every comparison supports but none alone beyond the noise.
struct Tally {
  std::size_t with = 0, against = 0, total = 0;
  double weight = 0, weighted = 0;
  void add(const Measured& d, bool claimed_positive) {
    ++total;
    const double signed_value = claimed_positive ? d.value : -d.value;
    weight += 1 / (d.error * d.error);
    weighted += signed_value / (d.error * d.error);
    if (Significant(d)) (signed_value > 0 ? with : against) += 1;
  }
  Measured pooled() const { return {weighted / weight, 1 / std::sqrt(weight)}; }
  bool holds() const {
    return against == 0 && total > 0 && pooled().value / pooled().error > kSigmas;
  }
  std::string verdict(const std::string& what) const {
    if (total == 0) return fmt::format("not measurable: no {}", what);
    const Measured p = pooled();
    const std::string counts = fmt::format(
        "{} of {} {} for it beyond {:g} sigma, {} against; pooled {:+.1f} % +- {:.1f} % "
        "({:+.1f} sigma) in the claimed direction",
        with, total, what, kSigmas, against, 100 * p.value, 100 * p.error, p.value / p.error);
    if (holds()) return "holds: " + counts;
    if (against > 0 || p.value / p.error < -kSigmas) return "does not hold: " + counts;
    return "not resolved: " + counts;
  }
};

std::string Percent(const Measured& m) {
  return fmt::format("{:+.1f} % +- {:.1f} % ({:+.1f} sigma)", 100 * m.value, 100 * m.error,
                     Sigmas(m));
}

// The mean of correlated samples: batch means over blocks of 2 `window` samples (2 to 20 of them),
// and at least the error a sliding-window average over `window` samples of an uncorrelated
// process has, sd sqrt(window / n): a few blocks' scatter can be small by chance, and longer
// correlations (intermittent flow) show in the blocks.
Measured Mean(std::span<const double> values, std::size_t window) {
  const std::size_t blocks = std::clamp<std::size_t>(values.size() / (2 * window), 2, 20);
  const calib::MeanWithError m = calib::BatchMean(values, blocks);
  double var = 0;
  for (double v : values) var += (v - m.mean) * (v - m.mean);
  var /= static_cast<double>(values.size() - 1);
  const double floor =
      std::sqrt(var * static_cast<double>(window) / static_cast<double>(values.size()));
  return {m.mean, std::max(m.std_error, floor)};
}

// ---- one run -----------------------------------------------------------------------------------

Curve Binned(const Run& run, const std::string& column, double tube_mm,
             const calib::FlowWindow& w) {
  const auto& h = run.at("h_mm").values;
  const auto& y = run.at(column).values;
  const auto [lo, hi] = std::minmax_element(h.begin() + w.begin, h.begin() + w.end);
  const auto bins = HeightCells::Covering(*lo, *hi, tube_mm / 10);
  const auto span = [&](const std::vector<double>& v) {
    return std::span(v).subspan(w.begin, w.size());
  };
  const std::vector<double> means = MeansInCells(bins, span(h), span(y)).mean;
  Curve c;
  for (std::size_t i = 0; i < bins.count; ++i)
    if (std::isfinite(means[i])) {
      c.h_over_Ds.push_back(bins.center_mm(i) / tube_mm);
      c.values.push_back(means[i]);
    }
  return c;
}

// The first height (from the top) at which binned Q is kOnsetRise above the tall column's Q: a
// fixed threshold, so a rise that is larger or starts higher in the column crosses it higher.
double OnsetHeight(const RunMeasures& m) {
  const double threshold = (1 + kOnsetRise) * m.Q_top.value;
  for (std::size_t i = m.Q_of_h.values.size(); i-- > 0;)
    if (m.Q_of_h.values[i] >= threshold) return m.Q_of_h.h_over_Ds[i];
  return std::nan("");
}

RunMeasures Measure(const Run& run, const std::string& row) {
  const Experiment e = calib::RunExperiment(run);
  RunMeasures m;
  m.row = row;
  m.density_kg_m3 = e.grains.density_kg_m3;
  m.friction = run.numbers.at("friction");
  m.forced = run.numbers.at("piston_present") != 0;
  // Runs written before the piston had a friction of its own record only the wall's (or neither).
  m.piston_friction = m.friction;
  for (const char* key : {"piston_friction", "wall_friction"})
    if (const auto it = run.numbers.find(key); it != run.numbers.end()) {
      m.piston_friction = it->second;
      break;
    }
  m.load_g = m.forced ? e.piston.mass_g + run.numbers.at("overweight_g") : 0.0;
  m.orifice_mm = e.silo.orifice_mm;
  m.tube_mm = e.silo.diameter_mm;
  const calib::FlowWindow w = calib::SelectFlowWindow(run);
  const auto& q = run.at("Q_per_s").values;
  const auto& p = run.at("P_bottom_Pa").values;
  const auto& h = run.at("h_mm").values;
  const std::size_t third = w.size() / 3;
  auto part = [&](const std::vector<double>& v, std::size_t from) {
    return std::span(v).subspan(from, third);
  };
  // Samples of a sliding-window count share crossings over a Q window.
  const auto window = static_cast<std::size_t>(
      std::ceil(run.numbers.at("Q_window_s") / run.numbers.at("output_interval_s")));
  auto mean = [&](std::span<const double> v) { return Mean(v, window); };
  m.Q = mean(std::span(q).subspan(w.begin, w.size()));
  m.Q_top = mean(part(q, w.begin));
  m.Q_low = mean(part(q, w.end - third));
  m.h_top_mm = mean(part(h, w.begin)).value;
  m.h_low_mm = mean(part(h, w.end - third)).value;
  m.rise = RelativeChange(m.Q_low, m.Q_top);
  m.P_top = mean(part(p, w.begin));
  m.P_low = mean(part(p, w.end - third));
  m.P_change = RelativeChange(m.P_low, m.P_top);
  m.Q_of_h = Binned(run, "Q_per_s", m.tube_mm, w);
  m.P_of_h = Binned(run, "P_bottom_Pa", m.tube_mm, w);
  m.onset_h_over_Ds = OnsetHeight(m);
  if (run.find("W_D_W") || run.find("W_D_star")) m.master = calib::ObserveMasterCurve(run);
  return m;
}

std::string Onset(const RunMeasures& m) {
  return std::isfinite(m.onset_h_over_Ds)
             ? fmt::format("; {:.0f} % above its start at h = {:.2f} Ds", 100 * kOnsetRise,
                           m.onset_h_over_Ds)
             : fmt::format("; never {:.0f} % above its start", 100 * kOnsetRise);
}

std::string Where(const RunMeasures& m) {
  return fmt::format("{}: between h = {:.2f} and {:.2f} Ds", m.row, m.h_top_mm / m.tube_mm,
                     m.h_low_mm / m.tube_mm);
}

// ---- the claims --------------------------------------------------------------------------------

std::vector<const RunMeasures*> Select(const ClaimsAnalysis& a,
                                       const std::function<bool(const RunMeasures&)>& keep) {
  std::vector<const RunMeasures*> out;
  for (const auto& m : a.runs)
    if (keep(m)) out.push_back(&m);
  return out;
}

// The orifice most unforced runs share: the material comparison is made at one orifice.
double CommonOrifice(const std::vector<const RunMeasures*>& runs) {
  std::map<double, int> count;
  for (const auto* m : runs) ++count[m->orifice_mm];
  return std::max_element(count.begin(), count.end(),
                          [](const auto& x, const auto& y) { return x.second < y.second; })
      ->first;
}

void MaterialIndependence(const std::vector<const RunMeasures*>& unforced, Claim& c, bool& holds) {
  const double orifice = CommonOrifice(unforced);
  std::vector<const RunMeasures*> sticky, slippery;
  for (const auto* m : unforced)
    if (m->orifice_mm == orifice)
      (m->friction >= kMasterCurveMinFriction ? sticky : slippery).push_back(m);
  if (sticky.size() < 2) {
    c.evidence.push_back(fmt::format(
        "material: fewer than two unforced runs with friction >= {} at D = {:g} mm: not measured",
        kMasterCurveMinFriction, orifice));
    return;
  }
  double sw = 0, swq = 0;
  for (const auto* m : sticky) {
    const double w = 1 / (m->Q.error * m->Q.error);
    sw += w;
    swq += w * m->Q.value;
  }
  const Measured mean{swq / sw, 1 / std::sqrt(sw)};
  double chi2 = 0, worst = 0;
  for (const auto* m : sticky) {
    chi2 += std::pow((m->Q.value - mean.value) / m->Q.error, 2);
    worst = std::max(worst, std::abs(m->Q.value / mean.value - 1));
  }
  const double dof = static_cast<double>(sticky.size() - 1);
  const bool consistent = chi2 <= dof + kSigmas * std::sqrt(2 * dof);
  c.evidence.push_back(fmt::format(
      "material: {} unforced runs with friction >= {} at D = {:g} mm: weighted mean Q = {:.4g} "
      "+- {:.2g} grains/s, chi^2 = {:.1f} for {} dof, largest deviation {:.1f} %",
      sticky.size(), kMasterCurveMinFriction, orifice, mean.value, mean.error, chi2, dof,
      100 * worst));
  for (const auto* m : sticky)
    c.evidence.push_back(fmt::format("  {}: Q = {:.4g} +- {:.2g} ({:+.1f} %)", m->row, m->Q.value,
                                     m->Q.error, 100 * (m->Q.value / mean.value - 1)));
  for (const auto* m : slippery)
    c.evidence.push_back(fmt::format(
        "  {} (friction {:g}, not in the claim): Q = {:.4g} +- {:.2g} "
        "({:+.1f} % from that mean)",
        m->row, m->friction, m->Q.value, m->Q.error, 100 * (m->Q.value / mean.value - 1)));
  holds = holds && (consistent || worst < 0.05);
}

Claim ClaimA(const ClaimsAnalysis& a) {
  Claim c{"a",
          "unforced Q does not depend on the column height and, for friction >= 0.4, not on the "
          "material",
          "",
          {}};
  const auto unforced = Select(a, [](const RunMeasures& m) { return !m.forced; });
  if (unforced.empty()) {
    c.verdict = "not measurable: no unforced run";
    return c;
  }
  std::size_t resolved = 0;
  bool within5 = true;
  for (const auto* m : unforced) {
    c.evidence.push_back(fmt::format("height: {}, Q changes {}", Where(*m), Percent(m->rise)));
    resolved += Significant(m->rise);
    within5 = within5 && std::abs(m->rise.value) < 0.05;
  }
  bool material = true;
  MaterialIndependence(unforced, c, material);
  c.verdict =
      resolved == 0 && material ? "holds"
      : within5 && material
          ? fmt::format("holds to 5 % (Q changes with h beyond {:g} sigma in {} of {} runs)",
                        kSigmas, resolved, unforced.size())
          : fmt::format(
                "does not hold: Q changes with h beyond {:g} sigma in {} of {} "
                "runs{}",
                kSigmas, resolved, unforced.size(), material ? "" : ", and with the material");
  return c;
}

// ", piston mu 0.5" for a forced run whose piston has a friction of its own, else "".
std::string PistonNote(const RunMeasures& m) {
  return m.forced && m.piston_friction != m.friction
             ? fmt::format(", piston mu {:g}", m.piston_friction)
             : std::string();
}

// Forced runs of one material (and one piston), by load.
std::map<std::string, std::vector<const RunMeasures*>> ForcedByMaterial(const ClaimsAnalysis& a) {
  std::map<std::string, std::vector<const RunMeasures*>> out;
  for (const auto& m : a.runs)
    if (m.forced) out[m.material()].push_back(&m);
  for (auto& [k, v] : out)
    std::sort(v.begin(), v.end(), [](auto* x, auto* y) { return x->load_g < y->load_g; });
  return out;
}

Claim ClaimB(const ClaimsAnalysis& a) {
  Claim c{
      "b", "forced Q rises as the column shortens, more and earlier with a heavier load", "", {}};
  Tally rises, more;
  std::size_t earlier = 0, later = 0;
  for (const auto& [material, runs] : ForcedByMaterial(a)) {
    for (const auto* m : runs) {
      c.evidence.push_back(fmt::format("{} (load {:g} g): Q rises {}{}", Where(*m), m->load_g,
                                       Percent(m->rise), Onset(*m)));
      rises.add(m->rise, true);
    }
    for (std::size_t i = 1; i < runs.size(); ++i) {
      const Measured d = Difference(runs[i]->rise, runs[i - 1]->rise);
      more.add(d, true);
      // Earlier: the heavier crosses the onset threshold higher, or it alone crosses it.
      const double heavy = runs[i]->onset_h_over_Ds, light = runs[i - 1]->onset_h_over_Ds;
      if (std::isfinite(heavy) && (!std::isfinite(light) || heavy > light)) ++earlier;
      if (std::isfinite(light) && (!std::isfinite(heavy) || light > heavy)) ++later;
      c.evidence.push_back(
          fmt::format("  {:g} g against {:g} g ({}): rise {:+.1f} % +- {:.1f} % "
                      "({:+.1f} sigma) more",
                      runs[i]->load_g, runs[i - 1]->load_g, runs[i]->material(), 100 * d.value,
                      100 * d.error, Sigmas(d)));
    }
  }
  c.verdict = fmt::format(
      "rise: {}; more with a heavier load: {}; earlier: in {} of {} pairs "
      "(later in {})",
      rises.verdict("forced runs"), more.verdict("load pairs"), earlier, more.total, later);
  if (rises.holds() && more.holds() && later == 0) c.verdict = "holds (" + c.verdict + ")";
  return c;
}

// Rise differences between runs that differ in one property, others equal: each run against
// every run at the next smaller value (several runs at one value differ in their piston, which
// `others` names or, with name_pistons, each side does).
void CompareRises(const ClaimsAnalysis& a, const std::string& what,
                  const std::function<double(const RunMeasures&)>& property,
                  const std::function<std::string(const RunMeasures&)>& others, bool name_pistons,
                  Claim& c, Tally& smaller) {
  const auto piston = [&](const RunMeasures& m) { return name_pistons ? PistonNote(m) : ""; };
  std::map<std::string, std::map<double, std::vector<const RunMeasures*>>> groups;
  for (const auto& m : a.runs)
    if (m.forced) groups[others(m)][property(m)].push_back(&m);
  for (const auto& [key, by_value] : groups)
    for (auto lower = by_value.begin(), upper = std::next(lower);
         lower != by_value.end() && upper != by_value.end(); ++lower, ++upper)
      for (const auto* hi : upper->second)
        for (const auto* lo : lower->second) {
          const Measured d = Difference(hi->rise, lo->rise);
          smaller.add(d, false);
          c.evidence.push_back(fmt::format(
              "{} {:g}{} against {:g}{} ({}): rise {:+.1f} % +- {:.1f} % ({:+.1f} sigma)", what,
              upper->first, piston(*hi), lower->first, piston(*lo), key, 100 * d.value,
              100 * d.error, Sigmas(d)));
        }
}

Claim ClaimC(const ClaimsAnalysis& a) {
  Claim c{
      "c", "the rise of forced Q is smaller for the denser grains and for higher friction", "", {}};
  Tally density, friction;
  CompareRises(
      a, "density", [](const RunMeasures& m) { return m.density_kg_m3; },
      [](const RunMeasures& m) {
        return fmt::format("mu {:g}{}, {:g} g", m.friction, PistonNote(m), m.load_g);
      },
      false, c, density);
  CompareRises(
      a, "friction", [](const RunMeasures& m) { return m.friction; },
      [](const RunMeasures& m) {
        return fmt::format("rho {:g}, {:g} g", m.density_kg_m3, m.load_g);
      },
      true, c, friction);
  c.verdict = fmt::format("denser grains: {}; higher friction: {}",
                          density.verdict("density pairs"), friction.verdict("friction pairs"));
  if (density.holds() && friction.holds()) c.verdict = "holds (" + c.verdict + ")";
  return c;
}

Claim ClaimD(const ClaimsAnalysis& a) {
  Claim c{"d", "the bottom pressure falls in unforced and rises in forced discharges", "", {}};
  Tally unforced, forced;
  for (const auto& m : a.runs) {
    (m.forced ? forced : unforced).add(m.P_change, m.forced);
    c.evidence.push_back(fmt::format("{} ({}): P_bottom {:.4g} -> {:.4g} Pa, {}", Where(m),
                                     m.forced ? "forced" : "unforced", m.P_top.value, m.P_low.value,
                                     Percent(m.P_change)));
  }
  c.verdict = fmt::format("falls unforced: {}; rises forced: {}", unforced.verdict("unforced runs"),
                          forced.verdict("forced runs"));
  if (unforced.holds() && forced.holds() && unforced.with == unforced.total &&
      forced.with == forced.total)
    c.verdict = "holds (" + c.verdict + ")";
  return c;
}

// Each run's points' mean relative deviation from the fitted curve, with its standard error.
Measured Deviation(const std::vector<calib::MasterCurvePoint>& points,
                   const calib::MasterCurveFit& fit) {
  std::vector<double> d;
  for (const auto& p : points) {
    const double curve = fit.mu_0.value * (p.x + fit.alpha.value);
    d.push_back(p.W_D_star / curve - 1);
  }
  double mean = 0, var = 0;
  for (double x : d) mean += x / static_cast<double>(d.size());
  for (double x : d) var += (x - mean) * (x - mean) / static_cast<double>(d.size() - 1);
  return {mean, d.size() > 1 ? std::sqrt(var / static_cast<double>(d.size())) : std::nan("")};
}

Claim ClaimE(ClaimsAnalysis& a) {
  Claim c{"e",
          "W_D* against 4 h/Ds follows one master curve mu_0 (4 h/Ds + alpha) for forced and "
          "unforced runs with friction >= 0.4; friction 0.3 deviates",
          "",
          {}};
  std::vector<calib::MasterCurvePoint> points;
  std::vector<std::string> in;
  for (const auto& m : a.runs)
    if (m.friction >= kMasterCurveMinFriction && !m.master.empty()) {
      points.insert(points.end(), m.master.begin(), m.master.end());
      in.push_back(m.row);
    }
  try {
    a.master_curve = calib::FitMasterCurve(points);
  } catch (const InputError& e) {
    a.master_curve_note = e.what();
    c.verdict = fmt::format("not measurable: {}", e.what());
    return c;
  }
  const calib::MasterCurveFit& fit = *a.master_curve;
  a.master_curve_note =
      fmt::format("fitted over {} runs with friction >= {} ({} points): {}", in.size(),
                  kMasterCurveMinFriction, fit.points, fmt::join(in, ", "));
  c.evidence.push_back(fmt::format(
      "fit over {} runs, {} points: mu_0 = {:.4f} +- {:.4f}, alpha = {:.3f} +- {:.3f} (corr "
      "{:.2f}), robust scatter {:.3g}",
      in.size(), fit.points, fit.mu_0.value, fit.mu_0.std_error, fit.alpha.value,
      fit.alpha.std_error, fit.correlation, fit.residual_scale));
  double fitted_worst = 0, other_worst = 0;
  bool others = false;
  for (auto& m : a.runs) {
    if (m.master.empty()) continue;
    m.master_deviation = Deviation(m.master, fit);
    const bool fitted = m.friction >= kMasterCurveMinFriction;
    (fitted ? fitted_worst : other_worst) =
        std::max(fitted ? fitted_worst : other_worst, std::abs(m.master_deviation.value));
    others = others || !fitted;
    c.evidence.push_back(fmt::format("  {} (friction {:g}{}): points {} from the curve", m.row,
                                     m.friction, fitted ? "" : ", not fitted",
                                     Percent(m.master_deviation)));
  }
  c.verdict = fmt::format(
      "mu_0 = {:.3f} +- {:.3f}, alpha = {:.2f} +- {:.2f}; the fitted runs lie within {:.1f} % "
      "of it{}",
      fit.mu_0.value, fit.mu_0.std_error, fit.alpha.value, fit.alpha.std_error, 100 * fitted_worst,
      others ? fmt::format(", the friction < {} runs up to {:.1f} %", kMasterCurveMinFriction,
                           100 * other_worst)
             : std::string(", no run with friction < 0.4 to compare"));
  return c;
}

}  // namespace

std::string RunMeasures::material() const {
  return fmt::format("rho {:g}, mu {:g}{}", density_kg_m3, friction, PistonNote(*this));
}

ClaimsAnalysis AnalyseClaims(const std::filesystem::path& dir) {
  ClaimsAnalysis a;
  a.dir = dir;
  const SweepSummary summary = ReadSummary(dir);
  a.study = summary.study;
  for (const RowRecord& r : summary.rows) {
    if (r.status != RowStatus::kFinished) {
      a.skipped.push_back(fmt::format("{}: {}", r.name, ToString(r.status)));
      continue;
    }
    try {
      const std::vector<Run> runs = ReadRuns(dir / r.run_file);
      a.runs.push_back(Measure(runs.at(0), r.name));
    } catch (const InputError& e) {
      a.skipped.push_back(fmt::format("{}: {}", r.name, e.what()));
    }
  }
  if (a.runs.empty())
    throw InputError(fmt::format("{}: no finished run could be analysed ({})", dir.string(),
                                 fmt::join(a.skipped, "; ")));
  a.claims = {ClaimA(a), ClaimB(a), ClaimC(a), ClaimD(a), ClaimE(a)};
  return a;
}

}  // namespace silotwin::study
