// The report's plotly building blocks: figures, series styles, traces and axes, so that every
// figure of the page looks alike (report/src/figures.cpp draws them).
#pragma once

#include <initializer_list>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "silotwin/report/report.hpp"

namespace silotwin::report::charts {

Figure NewFigure(std::string id, std::string section, std::string title, std::string caption);

// Colour-blind-safe colours (Okabe & Ito) and marker shapes: every series gets its own pair.
struct Style {
  std::string colour, marker;
};
Style StyleOf(std::size_t series);
// "#RRGGBB" -> "rgba(r,g,b,alpha)": a band in the colour of the series it belongs to.
std::string Translucent(const std::string& hex, double alpha);

// Six significant digits (a chart needs no more); non-finite -> null, a gap in the line.
nlohmann::json Value(double v);
nlohmann::json Values(const std::vector<double>& v);

// The points where every one of `keep` is finite, and the values of `v` at them.
std::vector<std::size_t> FiniteRows(std::initializer_list<const std::vector<double>*> keep);
std::vector<double> Pick(const std::vector<double>& v, const std::vector<std::size_t>& rows);

// Markers with error bars (`err` may be empty): a measurement.
nlohmann::json MeasuredTrace(const std::string& name, const Style& s, const std::vector<double>& x,
                             const std::vector<double>& y, const std::vector<double>& err);
// A line with open markers, thinned to a few hundred points: a simulation.
nlohmann::json SimulatedTrace(const std::string& name, const Style& s, const std::vector<double>& x,
                              const std::vector<double>& y);
// A horizontal grey line from x0 to x1 at y.
nlohmann::json ReferenceLine(const std::string& name, double x0, double x1, double y,
                             const char* dash);
// Axes titled, framed and gridded alike, the legend above the plot.
nlohmann::json Layout(const std::string& x_title, const std::string& y_title);

}  // namespace silotwin::report::charts
