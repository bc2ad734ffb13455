// RenderReportHtml and FindPlotlyJs (see report.hpp): the page around the figures.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <map>
#include <set>
#include <sstream>
#include <type_traits>

#include <fmt/format.h>

#include "silotwin/core/error.hpp"
#include "silotwin/core/paths.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/core/version.hpp"
#include "silotwin/report/report.hpp"
#include "silotwin/report/sha256.hpp"

namespace silotwin::report {

namespace {

std::string Escape(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

std::string Number(double v, int digits = 4) {
  if (!std::isfinite(v)) return "–";
  return fmt::format("{:.{}g}", v, digits);
}

// JSON inside <script>: "</" cannot occur outside strings, and "<\/" is the same JSON string.
std::string ScriptSafeJson(const nlohmann::json& j) {
  std::string s = j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  std::string out;
  out.reserve(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) {
    out += s[i];
    if (s[i] == '<' && i + 1 < s.size() && s[i + 1] == '/') out += '\\';
  }
  return out;
}

const char* kStyle = R"css(
body { font-family: Helvetica, Arial, sans-serif; font-size: 15px; color: #222; margin: 0;
       background: #f6f6f4; }
main { max-width: 1180px; margin: 0 auto; padding: 18px 28px 60px; background: white; }
h1 { font-size: 26px; margin: 10px 0 4px; }
h2 { font-size: 21px; border-bottom: 2px solid #0072B2; padding-bottom: 3px; margin-top: 34px; }
h3 { font-size: 17px; margin: 22px 0 4px; }
p.meta { color: #555; margin: 2px 0; font-size: 13px; }
p.caption { color: #444; font-size: 13.5px; margin: 2px 0 6px; max-width: 1000px; }
.chart { width: 100%; height: 500px; border: 1px solid #ddd; }
.missing { background: #fff4e0; border-left: 4px solid #E69F00; padding: 8px 12px; }
.warning { background: #fdecea; border-left: 4px solid #D55E00; padding: 8px 12px; margin: 6px 0; }
table { border-collapse: collapse; margin: 8px 0; font-size: 14px; }
th, td { border: 1px solid #ccc; padding: 4px 9px; text-align: left; vertical-align: top; }
th { background: #eef3f8; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
code, pre, .hash { font-family: "DejaVu Sans Mono", Consolas, monospace; font-size: 12.5px; }
pre { background: #f4f4f4; padding: 8px; overflow-x: auto; }
.hash { word-break: break-all; }
details { margin: 6px 0; }
summary { cursor: pointer; }
)css";

// The page's one script: draw every figure; window.silotwinReady resolves once all are drawn.
const char* kDrawScript = R"js(
(function () {
  var figures = JSON.parse(document.getElementById('silotwin-figures').textContent);
  var plots = figures.map(function (f) {
    return Plotly.newPlot(f.id, f.data, f.layout, {
      responsive: true, displaylogo: false,
      modeBarButtonsToRemove: ['lasso2d', 'select2d'],
      toImageButtonOptions: {format: 'svg', filename: 'silotwin-' + f.id, width: 960, height: 560}
    });
  });
  window.silotwinReady = Promise.all(plots);
})();
)js";

class Page {
 public:
  void raw(std::string_view s) { out_ << s; }
  void text(std::string_view s) { out_ << Escape(s); }
  void tag(std::string_view name, std::string_view content, std::string_view attrs = "") {
    out_ << '<' << name << (attrs.empty() ? "" : " ") << attrs << '>' << Escape(content) << "</"
         << name << ">\n";
  }
  void row(const std::vector<std::string>& cells, bool header = false,
           const std::set<std::size_t>& numeric = {}) {
    out_ << "<tr>";
    for (std::size_t i = 0; i < cells.size(); ++i) {
      const char* cell = header ? "th" : "td";
      out_ << '<' << cell << (numeric.count(i) && !header ? " class=\"num\"" : "") << '>'
           << Escape(cells[i]) << "</" << cell << '>';
    }
    out_ << "</tr>\n";
  }
  std::string str() const { return out_.str(); }

 private:
  std::ostringstream out_;
};

std::string Percent(double fraction) { return fmt::format("{:.1f} %", 100 * fraction); }

void Summary(Page& p, const ReportInputs& in, const ReportAnalysis& a) {
  p.tag("h2", "Summary", "id=\"summary\"");
  for (const auto& w : a.warnings) p.tag("div", w, "class=\"warning\"");
  if (a.comparisons.empty()) {
    p.tag("p", in.measured.empty() || in.simulated.empty()
                   ? "No comparison: the report needs both measured and simulated runs for one."
                   : "No simulation could be compared with a measurement (see above).");
  } else {
    p.tag("p",
          "Each simulation against the measured runs of its apparatus and overweight, over "
          "their common flowing part (where Q reaches half its median, bin by bin). "
          "Discharge time: from the top to the bottom of that part.",
          "class=\"caption\"");
    p.raw("<table>\n");
    p.row({"simulation", "measured", "flowing part h (mm)", "bins", "RMS ΔQ/Q", "max |ΔQ/Q|",
           "discharge time measured (s)", "simulated (s)", "difference"},
          true);
    for (const auto& c : a.comparisons) {
      std::string measured_time = "–", difference = "–";
      if (c.measured_time_s) {
        measured_time = c.measured_time_repeats > 1
                            ? fmt::format("{:.3f} ± {:.3f} ({} runs)", *c.measured_time_s,
                                          c.measured_time_std_s, c.measured_time_repeats)
                            : fmt::format("{:.3f} (1 run)", *c.measured_time_s);
        if (c.simulated_time_s)
          difference =
              fmt::format("{:+.3f} s ({:+.1f} %)", *c.simulated_time_s - *c.measured_time_s,
                          100 * (*c.simulated_time_s / *c.measured_time_s - 1));
      }
      p.row({c.simulated, c.measured,
             fmt::format("{:.1f} – {:.1f}", c.span.h_bottom_mm, c.span.h_top_mm),
             fmt::format("{}", c.flow.bins_compared), Percent(c.flow.rms_relative),
             Percent(c.flow.max_abs_relative), measured_time,
             c.simulated_time_s ? fmt::format("{:.3f}", *c.simulated_time_s) : "–", difference},
            false, {3, 4, 5, 6, 7, 8});
    }
    p.raw("</table>\n");
  }
  if (a.master_curve) {
    const auto& m = *a.master_curve;
    p.tag("p", fmt::format("Dissipation master curve W_D* = μ0 (4 h/Ds + α): μ0 = {:.4g} ± {:.2g}, "
                           "α = {:.4g} ± {:.2g} (correlation {:.2f}; robust scatter of the points "
                           "{:.3g}, {} beyond the Huber threshold; {}).",
                           m.mu_0.value, m.mu_0.std_error, m.alpha.value, m.alpha.std_error,
                           m.correlation, m.residual_scale, m.downweighted, a.master_curve_runs));
  }
}

void Setup(Page& p, const ReportInputs& in) {
  p.tag("h2", "Setup", "id=\"setup\"");
  // Distinct experiment files, in the order runs use them.
  std::vector<std::pair<const Experiment*, std::vector<std::string>>> experiments;
  for (const auto* runs : {&in.measured, &in.simulated})
    for (const auto& r : *runs) {
      auto it = std::find_if(experiments.begin(), experiments.end(), [&](const auto& e) {
        return e.first->source_text == r.experiment.source_text;
      });
      if (it == experiments.end()) {
        experiments.push_back({&r.experiment, {}});
        it = std::prev(experiments.end());
      }
      it->second.push_back(r.label);
    }
  p.raw("<table>\n");
  std::vector<std::string> header = {"experiment"};
  for (const auto& e : experiments)
    header.push_back(
        fmt::format("{}, {:g} g overweight", e.first->name, e.first->piston.overweight_g));
  p.row(header, true);
  auto line = [&](const std::string& what, auto value) {
    std::vector<std::string> cells = {what};
    for (const auto& e : experiments) cells.push_back(value(*e.first));
    std::set<std::size_t> numeric;
    for (std::size_t i = 1; i < cells.size(); ++i) numeric.insert(i);
    p.row(cells, false, numeric);
  };
  line("silo diameter Ds (mm)", [](const Experiment& e) { return Number(e.silo.diameter_mm); });
  line("orifice D (mm)", [](const Experiment& e) { return Number(e.silo.orifice_mm); });
  line("silo height (mm)", [](const Experiment& e) { return Number(e.silo.height_mm); });
  line("fill height (mm)", [](const Experiment& e) {
    return e.silo.fill_height_mm ? Number(*e.silo.fill_height_mm) : std::string("–");
  });
  line("grain diameter d (mm)", [](const Experiment& e) { return Number(e.grains.diameter_mm); });
  line("grain density (kg/m³)", [](const Experiment& e) { return Number(e.grains.density_kg_m3); });
  line("bulk density ρ_b (kg/m³)",
       [](const Experiment& e) { return Number(e.grains.bulk_density_kg_m3); });
  line("piston mass (g)", [](const Experiment& e) { return Number(e.piston.mass_g); });
  line("overweight (g)", [](const Experiment& e) { return Number(e.piston.overweight_g); });
  line("ρ_b/m (grains/m³)", [](const Experiment& e) { return Number(e.number_density_per_m3()); });
  line("grains per mm of column", [](const Experiment& e) { return Number(e.grains_per_mm(), 5); });
  line("Beverloo Q (grains/s)", [](const Experiment& e) {
    return fmt::format("{} (C {:g}, k {:g})", Number(e.beverloo_flow_per_s(), 5), e.beverloo.C,
                       e.beverloo.k);
  });
  line("piston load (Pa)", [](const Experiment& e) { return Number(e.piston_pressure_Pa(), 5); });
  std::vector<std::string> run_cells = {"runs"};
  for (const auto& e : experiments)
    run_cells.push_back(fmt::format("{}", fmt::join(e.second, ", ")));
  p.row(run_cells);
  p.raw("</table>\n");

  // The stored files verbatim, each distinct text once.
  std::map<std::string, std::pair<std::string, std::vector<std::string>>> texts;  // hash -> text
  std::vector<std::string> order;
  for (const auto* runs : {&in.measured, &in.simulated})
    for (const auto& r : *runs)
      for (const auto& [name, text] : r.run.files) {
        const std::string key = name + ":" + Sha256Hex(text);
        if (!texts.count(key)) order.push_back(key), texts[key].first = text;
        texts[key].second.push_back(r.label);
      }
  p.tag("h3", "Stored input files (verbatim)");
  for (const auto& key : order) {
    const auto& [text, runs] = texts[key];
    const std::string name = key.substr(0, key.find(':'));
    p.raw("<details><summary>");
    p.text(fmt::format("{} — SHA-256 {} — in {}", name, key.substr(key.find(':') + 1),
                       fmt::join(runs, ", ")));
    p.raw("</summary><pre>");
    p.text(text);
    p.raw("</pre></details>\n");
  }
}

void FigureBlock(Page& p, const Figure& f) {
  p.tag("h3", f.title);
  if (!f.drawn()) {
    p.tag("p", "Not drawn: " + f.missing, "class=\"missing\"");
    return;
  }
  if (!f.caption.empty()) p.tag("p", f.caption, "class=\"caption\"");
  p.raw(fmt::format("<div class=\"chart\" id=\"{}\"></div>\n", Escape(f.id)));
}

void Calibration(Page& p, const ReportInputs& in, const ReportAnalysis& a) {
  if (!in.calibration) return;
  const CalibrationResult& c = *in.calibration;
  p.tag("h2", "Calibration", "id=\"calibration\"");
  const std::string search = DescribeSearch(c.diagnostics);
  if (!search.empty()) p.tag("p", search + ".", "class=\"meta\"");
  p.raw("<table>\n");
  p.row({"parameter", "value ± std. error", "unit", "start", "bounds", "identifiable"}, true);
  for (const auto& q : c.parameters)
    p.row({q.name, fmt::format("{} ± {}", Number(q.value, 5), Number(q.std_error, 2)), q.unit,
           Number(q.start, 5), fmt::format("[{}, {}]", Number(q.lower), Number(q.upper)),
           q.identifiable ? "yes" : "no: " + q.note},
          false, {1, 3, 4});
  p.raw("</table>\n");
  const std::size_t n = c.parameters.size();
  if (n > 0 && c.correlation.size() == n * n) {
    p.tag("h3", "Correlation of the parameters");
    p.raw("<table>\n<tr><th></th>");
    for (const auto& q : c.parameters) p.raw("<th>" + Escape(q.name) + "</th>");
    p.raw("</tr>\n");
    for (std::size_t i = 0; i < n; ++i) {
      p.raw("<tr><th>" + Escape(c.parameters[i].name) + "</th>");
      for (std::size_t j = 0; j < n; ++j) {
        const double r = c.correlation[i * n + j];
        // Shade by |r|: strongly correlated pairs are what limits identifiability.
        const int shade =
            std::isfinite(r) ? static_cast<int>(255 - 110 * std::min(1.0, std::abs(r))) : 255;
        p.raw(fmt::format("<td class=\"num\" style=\"background:rgb({},{},255)\">{:+.3f}</td>",
                          shade, shade, r));
      }
      p.raw("</tr>\n");
    }
    p.raw("</table>\n");
  } else {
    p.tag("p", "Not shown: the calibration file has no correlation matrix.", "class=\"missing\"");
  }
  for (const auto& f : a.figures)
    if (f.section == "Calibration") FigureBlock(p, f);
  if (!c.residuals.empty()) {
    p.tag("h3", "Fit quality per measured run");
    p.raw("<table>\n");
    p.row({"run", "RMS residual", "max |ΔQ/Q|", "points"}, true);
    for (const auto& r : c.residuals)
      p.row({r.run, Number(r.rms), Percent(r.max_rel), Number(r.n_points)}, false, {1, 2, 3});
    p.raw("</table>\n");
  }
  for (const auto& [name, text] : c.files) {
    p.raw("<details><summary>");
    p.text(fmt::format("{} (from the calibration file)", name));
    p.raw("</summary><pre>");
    p.text(text);
    p.raw("</pre></details>\n");
  }
}

void ProvenanceSection(Page& p, const ReportInputs& in) {
  p.tag("h2", "Provenance", "id=\"provenance\"");
  p.tag("h3", "Input files");
  p.raw("<table>\n");
  p.row({"file", "given as", "bytes", "SHA-256"}, true);
  for (const auto& f : in.files) {
    p.raw("<tr>");
    p.raw("<td>" + Escape(f.path.string()) + "</td><td>" + Escape(f.role) +
          "</td><td class=\"num\">" + std::to_string(f.bytes) + "</td><td class=\"hash\">" +
          Escape(f.sha256) + "</td>");
    p.raw("</tr>\n");
  }
  p.raw("</table>\n");
  p.tag("h3", "Runs");
  p.raw("<table>\n");
  p.row({"run", "kind", "file", "samples", "columns", "made by", "command line", "created (UTC)"},
        true);
  auto info = [](const Run& r, const char* key) {
    auto it = r.info.find(key);
    return it == r.info.end() || it->second.empty() ? std::string("–") : it->second;
  };
  for (const auto* runs : {&in.measured, &in.simulated})
    for (const auto& r : *runs) {
      std::vector<std::string> columns;
      for (const auto& c : r.run.columns) columns.push_back(c.name);
      p.row({r.label, r.run.kind, in.files[r.file].path.filename().string(),
             std::to_string(r.run.rows()), fmt::format("{}", fmt::join(columns, ", ")),
             info(r.run, "tool_version"), info(r.run, "command_line"), info(r.run, "created_utc")},
            false, {3});
    }
  p.raw("</table>\n");
  if (in.calibration) {
    std::vector<std::string> parts;
    ForEachField(*in.calibration, [&parts](const std::string& key, const auto& value) {
      if constexpr (std::is_same_v<std::decay_t<decltype(value)>, std::string>)
        if (!value.empty()) parts.push_back(fmt::format("{}: {}", key, value));
    });
    p.tag("p", fmt::format("Calibration: {}", fmt::join(parts, "; ")), "class=\"meta\"");
  }
}

// The page up to its first section: plotly inlined, the title, who made it and how.
void PageHead(Page& p, const std::string& title, const std::string& plotly_js) {
  if (plotly_js.find("</script") != std::string::npos ||
      plotly_js.find("</SCRIPT") != std::string::npos)
    throw RunError("plotly.js: the bundle contains '</script' and cannot be inlined");
  const Provenance made = Provenance::Current();
  p.raw("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
  p.raw("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n");
  p.raw("<meta name=\"generator\" content=\"silotwin " + Escape(Version()) + "\">\n");
  p.tag("title", title);
  p.raw(fmt::format("<style>{}</style>\n", kStyle));
  p.raw("<script>\n");
  p.raw(plotly_js);
  p.raw("\n</script>\n</head>\n<body>\n<main>\n");
  p.tag("h1", title);
  p.tag("p", fmt::format("Made by silotwin {} on {}.", made.tool_version, made.created_utc),
        "class=\"meta\"");
  p.raw("<p class=\"meta\">Command: <code>");
  p.text(made.command_line);
  p.raw("</code></p>\n");
  p.tag("p", "Every chart saves as a vector figure (SVG) with the camera button of its toolbar.",
        "class=\"meta\"");
}

// The figures' data and the script that draws them, and the end of the page.
void PageTail(Page& p, const std::vector<Figure>& all) {
  nlohmann::json figures = nlohmann::json::array();
  for (const auto& f : all)
    if (f.drawn()) figures.push_back({{"id", f.id}, {"data", f.data}, {"layout", f.layout}});
  p.raw("<script type=\"application/json\" id=\"silotwin-figures\">");
  p.raw(ScriptSafeJson(figures));
  p.raw("</script>\n<script>");
  p.raw(kDrawScript);
  p.raw("</script>\n</main>\n</body>\n</html>\n");
}

}  // namespace

std::string RenderReportHtml(const ReportInputs& in, const ReportAnalysis& a,
                             const std::string& plotly_js) {
  Page p;
  PageHead(p, in.request.title, plotly_js);
  Summary(p, in, a);
  Setup(p, in);
  std::string section;
  for (const auto& f : a.figures) {
    if (f.section == "Calibration") continue;
    if (f.section != section) p.tag("h2", section = f.section);
    FigureBlock(p, f);
  }
  Calibration(p, in, a);
  ProvenanceSection(p, in);
  PageTail(p, a.figures);
  return p.str();
}

std::string RenderFigurePage(const std::string& title, const std::vector<PageSection>& sections,
                             const std::string& plotly_js) {
  Page p;
  PageHead(p, title, plotly_js);
  std::vector<Figure> figures;
  for (const auto& section : sections) {
    p.tag("h2", section.heading);
    for (const auto& paragraph : section.paragraphs) p.tag("p", paragraph);
    if (!section.table.empty()) {
      p.raw("<table>\n");
      for (std::size_t r = 0; r < section.table.size(); ++r) p.row(section.table[r], r == 0);
      p.raw("</table>\n");
    }
    for (const auto& f : section.figures) {
      FigureBlock(p, f);
      figures.push_back(f);
    }
  }
  PageTail(p, figures);
  return p.str();
}

std::filesystem::path FindPlotlyJs(const std::optional<std::filesystem::path>& explicit_path) {
  std::vector<std::filesystem::path> candidates;
  if (explicit_path) {
    candidates.push_back(*explicit_path);
  } else {
    if (const char* env = std::getenv("SILOTWIN_PLOTLY_JS"); env && *env)
      candidates.emplace_back(env);
    std::error_code ec;
    const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec);
    if (!ec)
      candidates.push_back(exe.parent_path().parent_path() / "share" / "silotwin" /
                           "plotly-basic.min.js");
  }
  for (const auto& c : candidates)
    if (IsRegularFile(c)) return c;
  std::vector<std::string> names;
  for (const auto& c : candidates) names.push_back(c.string());
  throw RunError(fmt::format(
      "plotly.js not found (looked for {}); install it with `npm ci --prefix tools/report` and "
      "rebuild, or name the file with --plotly-js",
      names.empty() ? std::string("nothing") : fmt::format("{}", fmt::join(names, ", "))));
}

}  // namespace silotwin::report
