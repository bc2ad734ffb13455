// The HTML report: experiment and simulation side by side, in one self-contained page.
//
// AnalyseReport turns checked inputs into numbers and charts: every curve put on shared height
// bins (core/curves.hpp), measured repeats as mean and spread, each simulation compared with its
// measured condition over the flowing part (RMS and maximum relative difference of Q, discharge
// time), the dissipation master curve fitted over the simulations as `silotwin fit mastercurve`
// fits it, and the calibration's parameters and history; one function per figure
// (report/src/figures.hpp). A chart that the inputs cannot give is kept with a note saying why.
// RenderReportHtml writes the page with the plotting library (plotly.js) inlined, so it opens
// offline; each chart saves as SVG from its toolbar.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "silotwin/calibration/fitted_laws.hpp"
#include "silotwin/report/curves.hpp"
#include "silotwin/report/inputs.hpp"

namespace silotwin::report {

// One plotly chart: traces and layout as plotly.js takes them. An empty `data` means not drawn,
// and `missing` says why.
struct Figure {
  std::string id;
  std::string section;
  std::string title;
  std::string caption;
  nlohmann::json data = nlohmann::json::array();
  nlohmann::json layout = nlohmann::json::object();
  std::string missing;
  bool drawn() const { return !data.empty(); }
};

// A simulation against the measured condition of its apparatus and overweight.
struct Comparison {
  std::string simulated;  // run label
  std::string measured;   // condition label
  HeightSpan span;        // the compared bins (inside the common flowing part): figures below
                          // are taken over it
  FlowComparison flow;
  // Time to discharge from span.h_top_mm to span.h_bottom_mm: mean and sample std over the
  // measured repeats that have t_s (std NaN for one repeat), and the simulation's.
  std::optional<double> measured_time_s;
  double measured_time_std_s = 0;
  int measured_time_repeats = 0;
  std::optional<double> simulated_time_s;
};

struct ReportAnalysis {
  HeightCells bins;
  std::vector<Comparison> comparisons;
  // The master curve over the simulations with grain friction 0.4 or more, fitted as `silotwin fit
  // mastercurve` fits it (calibration/fitted_laws.hpp), so the two agree on the same runs.
  std::optional<calib::MasterCurveFit> master_curve;
  std::string master_curve_runs;  // which runs went into the fit, or why there is none
  std::vector<Figure> figures;
  std::vector<std::string> warnings;  // shown at the top of the page
};

ReportAnalysis AnalyseReport(const ReportInputs& inputs);

// The page. `plotly_js` is the minified library's text, inlined verbatim.
std::string RenderReportHtml(const ReportInputs& inputs, const ReportAnalysis& analysis,
                             const std::string& plotly_js);

// A page in the report's style for other results (a study's claims): sections of paragraphs, an
// optional table (its first row the header) and figures, self-contained like the report.
struct PageSection {
  std::string heading;
  std::vector<std::string> paragraphs;
  std::vector<std::vector<std::string>> table;
  std::vector<Figure> figures;
};
std::string RenderFigurePage(const std::string& title, const std::vector<PageSection>& sections,
                             const std::string& plotly_js);

// Where the plotly.js bundle is: `explicit_path` if given, else $SILOTWIN_PLOTLY_JS, else
// <dir of the running executable>/../share/silotwin/plotly-basic.min.js (where the build copies it
// from tools/report/node_modules). RunError listing the places looked in if none exists.
std::filesystem::path FindPlotlyJs(const std::optional<std::filesystem::path>& explicit_path);

}  // namespace silotwin::report
