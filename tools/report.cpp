// silotwin report: measured and simulated runs (and a calibration) -> one self-contained HTML page.
#include <fstream>
#include <sstream>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/report/report.hpp"

namespace silotwin::cli {

namespace {

struct ReportOptions {
  std::vector<std::string> measured, simulated;
  std::string calibration, output, plotly_js, title = "silotwin report";
  double bin_mm = 5.0;
  bool allow_different_apparatus = false;
};

std::string ReadText(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw RunError(fmt::format("{}: cannot be read", file.string()));
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace

CommandRunner SetupReport(CLI::App& cmd) {
  auto o = std::make_shared<ReportOptions>();
  cmd.add_option("--measured", o->measured,
                 "time-series files of measured runs (kinds measurement, average)");
  cmd.add_option("--simulated", o->simulated,
                 "time-series files of simulated runs (kind simulation)");
  cmd.add_option("--calibration", o->calibration, "a calibration result (CALIB.h5) to show");
  cmd.add_option("-o,--output", o->output, "the HTML file to write")->required();
  cmd.add_option("--title", o->title, "the page's title")->capture_default_str();
  cmd.add_option("--bin-mm", o->bin_mm, "width of the height bins curves are compared in (mm)")
      ->capture_default_str();
  cmd.add_flag("--allow-different-apparatus", o->allow_different_apparatus,
               "compare runs of different silos or grains on one page (refused otherwise)");
  cmd.add_option("--plotly-js", o->plotly_js,
                 "the plotly.js bundle to inline (default: $SILOTWIN_PLOTLY_JS, else "
                 "../share/silotwin/plotly-basic.min.js next to this program)");
  cmd.footer(
      "Examples:\n"
      "  silotwin report --measured runs.h5 --simulated sim.h5 -o report.html\n"
      "  silotwin report --measured ow0.h5 ow130.h5 --simulated sim0.h5 sim130.h5 \\\n"
      "      --calibration calib.h5 -o report.html\n"
      "Measured runs of the same apparatus and overweight are averaged as repeats; each "
      "simulation\n"
      "is compared with the measurement of its apparatus and overweight. Runs of different\n"
      "apparatus are refused unless --allow-different-apparatus says the mix is intended.");
  return [o]() {
    report::ReportRequest request;
    request.measured.assign(o->measured.begin(), o->measured.end());
    request.simulated.assign(o->simulated.begin(), o->simulated.end());
    if (!o->calibration.empty()) request.calibration = o->calibration;
    request.allow_different_apparatus = o->allow_different_apparatus;
    request.bin_width_mm = o->bin_mm;
    request.title = o->title;

    const auto plotly = report::FindPlotlyJs(
        o->plotly_js.empty() ? std::nullopt : std::optional<std::filesystem::path>(o->plotly_js));
    const report::ReportInputs inputs = report::LoadReportInputs(request);
    const report::ReportAnalysis analysis = report::AnalyseReport(inputs);
    const std::string html = report::RenderReportHtml(inputs, analysis, ReadText(plotly));
    WriteFileAtomically(o->output, html);

    for (const auto& w : analysis.warnings) spdlog::warn("{}", w);
    for (const auto& c : analysis.comparisons)
      spdlog::info("{} vs {}: RMS dQ/Q {:.1f} %, max {:.1f} % over h {:.1f}-{:.1f} mm", c.simulated,
                   c.measured, 100 * c.flow.rms_relative, 100 * c.flow.max_abs_relative,
                   c.span.h_bottom_mm, c.span.h_top_mm);
    spdlog::info("wrote {} ({:.2f} MB, {} runs)", o->output, static_cast<double>(html.size()) / 1e6,
                 inputs.measured.size() + inputs.simulated.size());
    return kExitOk;
  };
}

}  // namespace silotwin::cli
