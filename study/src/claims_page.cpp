#include "silotwin/study/claims_page.hpp"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "json_number.hpp"
#include "silotwin/report/plot.hpp"

namespace silotwin::study {

namespace {

using nlohmann::json;
using report::Figure;

json ToJson(const Measured& m) { return {{"value", Number(m.value)}, {"error", Number(m.error)}}; }

json ToJson(const RunMeasures& m) {
  return {{"row", m.row},
          {"density_kg_m3", m.density_kg_m3},
          {"friction", m.friction},
          {"forced", m.forced},
          {"load_g", m.load_g},
          {"orifice_mm", m.orifice_mm},
          {"tube_mm", m.tube_mm},
          {"Q_per_s", ToJson(m.Q)},
          {"Q_top_per_s", ToJson(m.Q_top)},
          {"Q_low_per_s", ToJson(m.Q_low)},
          {"h_top_mm", Number(m.h_top_mm)},
          {"h_low_mm", Number(m.h_low_mm)},
          {"rise", ToJson(m.rise)},
          {"onset_h_over_Ds", Number(m.onset_h_over_Ds)},
          {"P_bottom_top_Pa", ToJson(m.P_top)},
          {"P_bottom_low_Pa", ToJson(m.P_low)},
          {"P_bottom_change", ToJson(m.P_change)},
          {"master_curve_deviation", ToJson(m.master_deviation)}};
}

std::string Cell(const Measured& m, double scale = 1, const char* unit = "") {
  if (!std::isfinite(m.value)) return "–";
  return fmt::format("{:.4g} ± {:.2g}{}", scale * m.value, scale * m.error, unit);
}

std::vector<std::vector<std::string>> RunTable(const ClaimsAnalysis& a) {
  std::vector<std::vector<std::string>> t = {{"run", "rho (kg/m³)", "mu", "piston mu", "load (g)",
                                              "D (mm)", "Q (1/s)", "rise of Q", "onset h/Ds",
                                              "ΔP_bottom", "W_D* off the curve"}};
  for (const auto& m : a.runs)
    t.push_back({m.row, fmt::format("{:g}", m.density_kg_m3), fmt::format("{:g}", m.friction),
                 m.forced ? fmt::format("{:g}", m.piston_friction) : "–",
                 m.forced ? fmt::format("{:g}", m.load_g) : "unforced",
                 fmt::format("{:g}", m.orifice_mm), Cell(m.Q), Cell(m.rise, 100, " %"),
                 std::isfinite(m.onset_h_over_Ds) ? fmt::format("{:.2f}", m.onset_h_over_Ds) : "–",
                 Cell(m.P_change, 100, " %"), Cell(m.master_deviation, 100, " %")});
  return t;
}

// One line per run against h / Ds: Q of the unforced or the forced runs (forced ones divided by
// their Q_top), or the bottom pressure of every run.
Figure CurveFigure(const ClaimsAnalysis& a, const std::string& id, const std::string& title,
                   const std::string& caption, bool forced, bool pressure) {
  Figure f = report::NewFigure(id, "", title, caption);
  std::size_t series = 0;
  for (const auto& m : a.runs) {
    if (m.forced != forced && !pressure) continue;
    const Curve& c = pressure ? m.P_of_h : m.Q_of_h;
    std::vector<double> y = c.values;
    if (forced && !pressure)
      for (double& v : y) v /= m.Q_top.value;
    json t = report::SimulatedTrace(m.row, report::StyleOf(series++), c.h_over_Ds, y);
    if (pressure && !m.forced) t["line"]["dash"] = "dot";
    f.data.push_back(std::move(t));
  }
  if (f.data.empty()) f.missing = forced ? "no forced run" : "no unforced run";
  f.layout = report::Layout("column height h / Ds", pressure ? "bottom pressure P_bottom (Pa)"
                                                    : forced ? "Q / Q at the top of the window"
                                                             : "flow rate Q (grains/s)");
  return f;
}

Figure RiseFigure(const ClaimsAnalysis& a) {
  Figure f = report::NewFigure(
      "rise", "", "The rise of Q from the tall to the short column, per run",
      "Q over the last third of each run's window against its first third, minus 1, with the "
      "propagated batch-means errors: near 0 unforced (claim a), positive forced (claims b, c).");
  for (const bool forced : {false, true}) {
    json names = json::array();
    std::vector<double> y, e;
    for (const auto& m : a.runs)
      if (m.forced == forced) {
        names.push_back(m.row);
        y.push_back(100 * m.rise.value);
        e.push_back(100 * m.rise.error);
      }
    const report::Style s = report::StyleOf(f.data.size());
    f.data.push_back(
        {{"type", "scatter"},
         {"mode", "markers"},
         {"name", forced ? "forced" : "unforced"},
         {"x", names},
         {"y", report::Values(y)},
         {"error_y", {{"type", "data"}, {"array", report::Values(e)}, {"visible", true}}},
         {"marker", {{"color", s.colour}, {"symbol", s.marker}, {"size", 9}}}});
  }
  f.layout = report::Layout("run", "rise of Q (%)");
  f.layout["yaxis"]["zeroline"] = true;
  f.layout["yaxis"]["zerolinecolor"] = "#888";
  return f;
}

Figure MasterCurveFigure(const ClaimsAnalysis& a) {
  Figure f = report::NewFigure(
      "master", "", "W_D* against 4 h / Ds for every run, and the master curve",
      "Binned W_D* = (rho_b/m) W_D / (P Q) of each run's window; filled markers the runs with "
      "friction >= 0.4 that the fit uses, open ones the others. " +
          a.master_curve_note);
  std::size_t series = 0;
  double x_max = 0;
  for (const auto& m : a.runs) {
    if (m.master.empty()) continue;
    std::vector<double> x, y;
    for (const auto& p : m.master) {
      x.push_back(p.x);
      y.push_back(p.W_D_star);
      x_max = std::max(x_max, p.x);
    }
    json t = report::MeasuredTrace(m.row, report::StyleOf(series++), x, y, {});
    if (m.friction < kMasterCurveMinFriction)
      t["marker"]["symbol"] = t["marker"]["symbol"].get<std::string>() + "-open";
    f.data.push_back(std::move(t));
  }
  if (a.master_curve) {
    const auto& fit = *a.master_curve;
    f.data.push_back(
        {{"type", "scatter"},
         {"mode", "lines"},
         {"name", fmt::format("mu_0 (x + alpha): mu_0 = {:.3f}, alpha = {:.2f}", fit.mu_0.value,
                              fit.alpha.value)},
         {"x", {0.0, x_max}},
         {"y", {fit.mu_0.value * fit.alpha.value, fit.mu_0.value * (x_max + fit.alpha.value)}},
         {"line", {{"color", "#555555"}, {"width", 2}, {"dash", "dash"}}}});
  }
  if (f.data.empty()) f.missing = "no run has the energy tallies (W_D, P_mean)";
  f.layout = report::Layout("4 h / Ds", "W_D* (1)");
  return f;
}

}  // namespace

std::string ClaimsText(const ClaimsAnalysis& a) {
  std::string out = fmt::format("claims of the study {} over {} runs in {}\n", a.study,
                                a.runs.size(), a.dir.string());
  for (const auto& s : a.skipped) out += fmt::format("  skipped {}\n", s);
  for (const auto& c : a.claims) {
    out += fmt::format("({}) {}\n    {}\n", c.id, c.statement, c.verdict);
    for (const auto& e : c.evidence) out += fmt::format("      {}\n", e);
  }
  return out;
}

json ClaimsJson(const ClaimsAnalysis& a) {
  json j = {{"silotwin_format", "study_claims"},
            {"format_version", 1},
            {"study", a.study},
            {"sigmas", kSigmas},
            {"master_curve_min_friction", kMasterCurveMinFriction},
            {"skipped", a.skipped},
            {"runs", json::array()},
            {"claims", json::array()}};
  for (const auto& m : a.runs) j["runs"].push_back(ToJson(m));
  for (const auto& c : a.claims)
    j["claims"].push_back({{"id", c.id},
                           {"statement", c.statement},
                           {"verdict", c.verdict},
                           {"evidence", c.evidence}});
  if (a.master_curve)
    j["master_curve"] = {
        {"mu_0", ToJson(Measured{a.master_curve->mu_0.value, a.master_curve->mu_0.std_error})},
        {"alpha", ToJson(Measured{a.master_curve->alpha.value, a.master_curve->alpha.std_error})},
        {"correlation", a.master_curve->correlation},
        {"points", a.master_curve->points},
        {"note", a.master_curve_note}};
  return j;
}

std::vector<report::PageSection> ClaimsPage(const ClaimsAnalysis& a) {
  std::vector<report::PageSection> page;
  report::PageSection verdicts{"The claims", {}, {{"claim", "statement", "verdict"}}, {}};
  for (const auto& c : a.claims) verdicts.table.push_back({c.id, c.statement, c.verdict});
  verdicts.paragraphs.push_back(fmt::format(
      "{} finished runs of {}; a difference counts as significant beyond {:g} standard errors "
      "(batch means over each run's flowing window). The evidence for each claim is in "
      "claims.json and in the text `silotwin sweep --analyse` prints.",
      a.runs.size(), a.dir.string(), kSigmas));
  // The rows left out ("row: why"), one line per reason, in the order they first appear.
  std::vector<std::pair<std::string, std::vector<std::string>>> left_out;
  for (const auto& s : a.skipped) {
    const std::size_t colon = s.find(": ");
    const std::string why = s.substr(colon + 2), row = s.substr(0, colon);
    auto it = std::find_if(left_out.begin(), left_out.end(),
                           [&](const auto& reason) { return reason.first == why; });
    if (it == left_out.end()) it = left_out.insert(left_out.end(), {why, {}});
    it->second.push_back(row);
  }
  for (const auto& [why, rows] : left_out)
    verdicts.paragraphs.push_back(fmt::format("Not analysed ({}): {}", why, fmt::join(rows, ", ")));
  page.push_back(std::move(verdicts));
  page.push_back({"The runs", {}, RunTable(a), {}});
  page.push_back(
      {"Flow rate",
       {},
       {},
       {CurveFigure(a, "unforced", "Unforced Q against the column height (claim a)",
                    "Binned over each run's flowing window: flat, and one level for the "
                    "materials with friction >= 0.4.",
                    false, false),
        CurveFigure(a, "forced", "Forced Q against the column height (claims b, c)",
                    "Normalised by the Q of the tall column: the rise as the column shortens.",
                    true, false),
        RiseFigure(a)}});
  page.push_back({"Bottom pressure",
                  {},
                  {},
                  {CurveFigure(a, "pressure", "Bottom pressure against the column height (claim d)",
                               "Unforced runs dotted: it falls as the column empties; forced "
                               "runs solid: it rises.",
                               false, true)}});
  page.push_back({"Dissipation", {}, {}, {MasterCurveFigure(a)}});
  return page;
}

}  // namespace silotwin::study
