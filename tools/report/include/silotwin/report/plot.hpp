// The report's plot vocabulary, shared by every page that draws with plotly (the report, a study's
// claims): colour-blind-safe styles, traces for measured points and simulated lines, axes and
// layout, all as the JSON plotly.js takes.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "silotwin/report/report.hpp"

namespace silotwin::report {

Figure NewFigure(std::string id, std::string section, std::string title, std::string caption);

// A series' colour and marker (Okabe & Ito colours; distinct markers for grey print).
struct Style {
  std::string colour, marker;
};
Style StyleOf(std::size_t series);

// "#RRGGBB" -> "rgba(r,g,b,alpha)": a band in the colour of the series it belongs to.
std::string Translucent(const std::string& hex, double alpha);

// Six significant digits; non-finite -> null (a gap).
nlohmann::json Value(double v);
nlohmann::json Values(const std::vector<double>& v);

// The rows where every one of `keep` is finite; the values of `v` at `rows`; at most a few hundred
// rows of a long series (the last kept).
std::vector<std::size_t> FiniteRows(std::initializer_list<const std::vector<double>*> keep);
std::vector<double> Pick(const std::vector<double>& v, const std::vector<std::size_t>& rows);
std::vector<std::size_t> Thin(std::vector<std::size_t> rows);

// Markers with optional error bars (`err` empty: none).
nlohmann::json MeasuredTrace(const std::string& name, const Style& s, const std::vector<double>& x,
                             const std::vector<double>& y, const std::vector<double>& err);
// A line with open markers.
nlohmann::json SimulatedTrace(const std::string& name, const Style& s, const std::vector<double>& x,
                              const std::vector<double>& y);
// A horizontal line from x0 to x1 at y.
nlohmann::json ReferenceLine(const std::string& name, double x0, double x1, double y,
                             const char* dash);
nlohmann::json Axis(const std::string& title);
nlohmann::json Layout(const std::string& x_title, const std::string& y_title);

}  // namespace silotwin::report
