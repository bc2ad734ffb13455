// The report of the sample set (sample_runs.hpp), made by the silotwin CLI and rendered in headless
// Chromium driven through its command line (no Node tooling needed in CI): the page loads without
// errors, every chart is drawn with the expected number of series, each of them non-empty, and a
// screenshot is produced. The CLI also refuses inconsistent inputs with exit status 2.
//
// A copy of the page gets a checking script at the top of <head>: it records every error, failed
// promise and console.error/warn, waits for window.silotwinReady (all charts drawn) and writes
// what it found into the DOM, which --dump-dom prints.
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "sample_runs.hpp"
#include "support/cli_runner.hpp"

namespace silotwin::report {
namespace {

namespace fs = std::filesystem;

const char* kChromium = "/usr/bin/chromium";

using testing::ReadFile;
using testing::Shell;

// Headless Chromium as the brief prescribes for root in a container; a fresh profile each time.
std::string Chromium(const fs::path& dir, const std::string& what) {
  const fs::path profile = dir / ("chromium-profile-" + what);
  fs::remove_all(profile);
  fs::create_directories(profile);
  return fmt::format(
      "timeout 120 {} --headless --no-sandbox --disable-gpu --disable-quic --no-first-run "
      "--disable-background-networking --disable-component-update --disable-sync "
      "--user-data-dir={} --enable-logging=stderr --v=0 --hide-scrollbars "
      "--virtual-time-budget=5000",
      kChromium, fs::absolute(profile).string());
}

const char* kCheckScript = R"js(<script>
window.silotwinCheck = {errors: []};
window.addEventListener('error', function (e) { silotwinCheck.errors.push('error: ' + e.message); });
window.addEventListener('unhandledrejection', function (e) {
  silotwinCheck.errors.push('unhandled rejection: ' + e.reason); });
['error', 'warn'].forEach(function (level) {
  var original = console[level];
  console[level] = function () {
    silotwinCheck.errors.push('console.' + level + ': ' + Array.prototype.join.call(arguments, ' '));
    original.apply(console, arguments);
  };
});
document.addEventListener('DOMContentLoaded', function () {
  function done(result) {
    result.errors = silotwinCheck.errors;
    var pre = document.createElement('pre');
    pre.id = 'silotwin-check';
    pre.hidden = true;  // in the DOM dump, not in the screenshot
    pre.textContent = JSON.stringify(result);
    document.body.appendChild(pre);
  }
  if (!window.silotwinReady) return done({ready: false});
  window.silotwinReady.then(function () {
    var charts = {};
    document.querySelectorAll('.chart').forEach(function (div) {
      var traces = div.querySelectorAll('.scatterlayer .trace');
      var empty = 0;
      traces.forEach(function (t) {
        var marks = t.querySelectorAll('.point').length;
        t.querySelectorAll('path.js-line, path.js-fill').forEach(function (p) {
          var d = p.getAttribute('d');
          if (d && d.length > 2) marks++;
        });
        if (marks === 0) empty++;
      });
      var box = div.getBoundingClientRect();
      charts[div.id] = {traces: traces.length, empty: empty,
                        legend: div.querySelectorAll('.legend .traces').length,
                        width: box.width, height: box.height,
                        xtitle: (div.querySelector('.g-xtitle') || {}).textContent || '',
                        ytitle: (div.querySelector('.g-ytitle') || {}).textContent || ''};
    });
    // The vector export the toolbar's camera button makes, for one chart.
    return Plotly.toImage('q-vs-h', {format: 'svg', width: 960, height: 560}).then(function (url) {
      var svg = decodeURIComponent(url.substring(url.indexOf(',') + 1));
      done({ready: true, charts: charts, height: document.body.scrollHeight,
            svg: {type: url.substring(0, url.indexOf(',')), length: svg.length,
                  paths: (svg.match(/<path/g) || []).length,
                  has_axis_title: svg.indexOf('flow rate Q') >= 0}});
    });
  }).catch(function (e) { done({ready: false, failure: String(e)}); });
});
</script>
)js";

// The text of a <pre> as the DOM serialiser escapes it.
std::string Unescape(const std::string& s) {
  static const std::pair<std::string, char> kEntities[] = {
      {"&lt;", '<'}, {"&gt;", '>'}, {"&quot;", '"'}, {"&amp;", '&'}, {"&nbsp;", ' '}};
  std::string out;
  for (std::size_t i = 0; i < s.size();) {
    bool replaced = false;
    for (const auto& [entity, c] : kEntities)
      if (s.compare(i, entity.size(), entity) == 0) {
        out += c;
        i += entity.size();
        replaced = true;
        break;
      }
    if (!replaced) out += s[i++];
  }
  return out;
}

class BrowserTest : public ::testing::Test {
 protected:
  // A folder per test (ctest runs them in parallel): report_sample/ holds the sample report and
  // its screenshot after a run, report_refusal/ the refused mixes.
  void SetUp() override {
    const std::string name = ::testing::UnitTest::GetInstance()->current_test_info()->name();
    dir_ = fs::absolute(name == "SampleReportRendersEveryChartWithItsSeries" ? "report_sample"
                                                                             : "report_refusal");
    fs::remove_all(dir_);
    files_ = samples::WriteSampleSet(dir_);
  }
  fs::path dir_;
  samples::SampleFiles files_;
};

TEST_F(BrowserTest, SampleReportRendersEveryChartWithItsSeries) {
  ASSERT_TRUE(fs::exists(kChromium)) << kChromium << " is not installed (Debian package chromium)";
  const fs::path html = dir_ / "report.html";
  const std::string report = fmt::format(
      "report --measured {} {} --simulated {} --calibration {} -o {} --title 'silotwin sample "
      "report'",
      files_.measured_repeats.string(), files_.measured_average.string(), files_.simulated.string(),
      files_.calibration.string(), html.string());
  const auto made = silotwin::testing::RunCli(report);
  ASSERT_EQ(made.status, 0) << made.output;
  // Self-contained and small: plotly.js (1.2 MB) plus the data.
  EXPECT_LT(fs::file_size(html), 3'000'000u);
  const std::string page = ReadFile(html);
  EXPECT_EQ(page.find("src=\"http"), std::string::npos);  // nothing loaded from the network
  EXPECT_EQ(page.find("<link"), std::string::npos);

  // The checked copy.
  std::string checked = page;
  checked.insert(checked.find("<head>") + 6, kCheckScript);
  const fs::path check_html = dir_ / "report_check.html";
  std::ofstream(check_html, std::ios::binary) << checked;
  // One Chromium run (its start-up dominates the test's time) dumps the DOM and takes the
  // screenshot; the window is taller than the page (asserted below), so the shot holds all of it.
  const fs::path dom = dir_ / "dom.html", log = dir_ / "chromium.log", png = dir_ / "report.png";
  fs::remove(png);
  const int window_height = 8000;
  ASSERT_EQ(Shell(fmt::format("{} --window-size=1280,{} --screenshot={} --dump-dom file://{} > {} "
                              "2> {}",
                              Chromium(dir_, "dom"), window_height, png.string(),
                              check_html.string(), dom.string(), log.string())),
            0)
      << ReadFile(log);
  const std::string dumped = ReadFile(dom);
  const auto open = dumped.find("<pre id=\"silotwin-check\"");
  ASSERT_NE(open, std::string::npos) << "the checking script did not finish:\n" << ReadFile(log);
  const auto start = dumped.find('>', open) + 1;
  const auto result =
      nlohmann::json::parse(Unescape(dumped.substr(start, dumped.find("</pre>", start) - start)));
  ASSERT_TRUE(result["ready"].get<bool>()) << result.dump(2);
  EXPECT_TRUE(result["errors"].empty()) << result["errors"].dump(2);
  EXPECT_EQ(ReadFile(log).find("Uncaught"), std::string::npos) << ReadFile(log);

  // Expected series, from the sample set: conditions 130 g (three repeats) and 0 g (an average
  // run); simulations dem_130g (all columns, friction 0.5) and dem_0g (no P_bottom_Pa, W_D* from
  // W_D_W, friction 0.3).
  const std::map<std::string, int> expected = {
      {"q-vs-h", 2 + 2 + 1},     // two conditions, two simulations, Beverloo (one apparatus)
      {"h-vs-t", 1 + 2},         // the average run has no time axis
      {"p-bottom", 1 + 1},       // dem_130g and its piston load
      {"p-mean", 2 + 2},         // both, and the load of each overweight
      {"wd-star", 2 + 1},        // both, and the master curve
      {"residual", 2 + 2},       // a spread band and a residual per comparison
      {"calibration-cost", 2}};  // cost per evaluation and the lowest so far
  const auto& charts = result["charts"];
  EXPECT_EQ(charts.size(), expected.size()) << charts.dump(2);
  for (const auto& [id, series] : expected) {
    SCOPED_TRACE(id);
    ASSERT_TRUE(charts.contains(id)) << charts.dump(2);
    const auto& c = charts[id];
    EXPECT_EQ(c["traces"].get<int>(), series);
    EXPECT_EQ(c["legend"].get<int>(), series);
    EXPECT_EQ(c["empty"].get<int>(), 0);
    EXPECT_GT(c["width"].get<double>(), 400);
    EXPECT_GT(c["height"].get<double>(), 300);
    EXPECT_NE(c["xtitle"].get<std::string>(), "");
    EXPECT_NE(c["ytitle"].get<std::string>(), "");
  }
  EXPECT_NE(charts["q-vs-h"]["ytitle"].get<std::string>().find("grains/s"), std::string::npos);
  // SVG export: a vector image with the chart's paths and its axis title as text.
  EXPECT_EQ(result["svg"]["type"], "data:image/svg+xml") << result["svg"].dump();
  EXPECT_GT(result["svg"]["paths"].get<int>(), 10);
  EXPECT_TRUE(result["svg"]["has_axis_title"].get<bool>());
  std::cout << "page height " << result["height"] << " px\n";

  // The screenshot (PNG: signature, then the IHDR width and height).
  EXPECT_LT(result["height"].get<int>(), window_height) << "the screenshot cuts the page off";
  const std::string image = ReadFile(png);
  ASSERT_GT(image.size(), 24u);
  EXPECT_EQ(image.substr(1, 3), "PNG");
  auto be32 = [&](std::size_t at) {
    return (static_cast<unsigned char>(image[at]) << 24) |
           (static_cast<unsigned char>(image[at + 1]) << 16) |
           (static_cast<unsigned char>(image[at + 2]) << 8) |
           static_cast<unsigned char>(image[at + 3]);
  };
  EXPECT_EQ(be32(16), 1280);
  EXPECT_EQ(be32(20), window_height);
  EXPECT_GT(image.size(), 100'000u);  // charts, not a blank page
}

TEST_F(BrowserTest, CliRefusesInconsistentInputsWithExitStatusTwo) {
  // A simulation of lighter grains mixed with the glass-bead measurement, without saying so.
  WriteRuns(
      dir_ / "light.h5",
      {samples::SimulatedRun("light", samples::ExperimentText(130, 1000),
                             {samples::ParsedExperiment(0).beverloo_flow_per_s()}, {}, {}, "")});
  const auto refused = silotwin::testing::RunCli(
      fmt::format("report --measured {} --simulated {} -o {}", files_.measured_repeats.string(),
                  (dir_ / "light.h5").string(), (dir_ / "mixed.html").string()));
  EXPECT_EQ(refused.status, 2);
  const std::string& message = refused.output;
  EXPECT_NE(message.find("light.h5: run 'light' was recorded on a different apparatus"),
            std::string::npos)
      << message;
  EXPECT_FALSE(fs::exists(dir_ / "mixed.html"));
  // Saying so makes the page, with the mix stated on it.
  const auto allowed = silotwin::testing::RunCli(
      fmt::format("report --measured {} --simulated {} -o {} --allow-different-apparatus",
                  files_.measured_repeats.string(), (dir_ / "light.h5").string(),
                  (dir_ / "mixed.html").string()));
  EXPECT_EQ(allowed.status, 0) << allowed.output;
  EXPECT_NE(ReadFile(dir_ / "mixed.html").find("Runs of different apparatus are shown together"),
            std::string::npos);
}

}  // namespace
}  // namespace silotwin::report
