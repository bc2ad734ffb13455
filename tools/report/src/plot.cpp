#include "silotwin/report/plot.hpp"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace silotwin::report {

using nlohmann::json;

namespace {

constexpr std::size_t kMaxLinePoints = 400;  // per trace: smooth on screen, small in the file

// Colour-blind-safe colours (Okabe & Ito) and marker shapes: every series gets its own pair, so
// runs stay apart in print and in grey scale (colour plus marker, as in the field's figures).
const char* const kColours[] = {"#0072B2", "#D55E00", "#009E73", "#CC79A7",
                                "#E69F00", "#56B4E9", "#000000", "#F0E442"};
const char* const kMarkers[] = {"circle",        "square", "diamond", "triangle-up",
                                "triangle-down", "cross",  "x",       "star"};

}  // namespace

Figure NewFigure(std::string id, std::string section, std::string title, std::string caption) {
  Figure f;
  f.id = std::move(id);
  f.section = std::move(section);
  f.title = std::move(title);
  f.caption = std::move(caption);
  return f;
}

Style StyleOf(std::size_t series) {
  return {kColours[series % std::size(kColours)], kMarkers[series % std::size(kMarkers)]};
}

std::string Translucent(const std::string& hex, double alpha) {
  const auto channel = [&](std::size_t at) { return std::stoi(hex.substr(at, 2), nullptr, 16); };
  return fmt::format("rgba({},{},{},{:g})", channel(1), channel(3), channel(5), alpha);
}

json Value(double v) {
  if (!std::isfinite(v)) return nullptr;
  return std::stod(fmt::format("{:.6g}", v));
}
json Values(const std::vector<double>& v) {
  json out = json::array();
  for (double x : v) out.push_back(Value(x));
  return out;
}

std::vector<std::size_t> FiniteRows(std::initializer_list<const std::vector<double>*> keep) {
  std::vector<std::size_t> rows;
  const std::size_t n = (*keep.begin())->size();
  for (std::size_t i = 0; i < n; ++i)
    if (std::all_of(keep.begin(), keep.end(),
                    [i](const auto* v) { return std::isfinite((*v)[i]); }))
      rows.push_back(i);
  return rows;
}
std::vector<double> Pick(const std::vector<double>& v, const std::vector<std::size_t>& rows) {
  std::vector<double> out;
  out.reserve(rows.size());
  for (auto i : rows) out.push_back(v[i]);
  return out;
}
std::vector<std::size_t> Thin(std::vector<std::size_t> rows) {
  if (rows.size() <= kMaxLinePoints) return rows;
  const std::size_t stride = (rows.size() + kMaxLinePoints - 1) / kMaxLinePoints;
  std::vector<std::size_t> out;
  for (std::size_t k = 0; k < rows.size(); k += stride) out.push_back(rows[k]);
  if (out.back() != rows.back()) out.push_back(rows.back());
  return out;
}

json MeasuredTrace(const std::string& name, const Style& s, const std::vector<double>& x,
                   const std::vector<double>& y, const std::vector<double>& err) {
  const auto rows = FiniteRows({&x, &y});
  json t = {{"type", "scatter"},
            {"mode", "markers"},
            {"name", name},
            {"x", Values(Pick(x, rows))},
            {"y", Values(Pick(y, rows))},
            {"marker", {{"color", s.colour}, {"symbol", s.marker}, {"size", 8}}}};
  if (!err.empty()) {
    std::vector<double> e = Pick(err, rows);
    if (std::any_of(e.begin(), e.end(), [](double v) { return std::isfinite(v); }))
      t["error_y"] = {{"type", "data"},    {"array", Values(e)}, {"visible", true},
                      {"color", s.colour}, {"thickness", 1.2},   {"width", 3}};
  }
  return t;
}

json SimulatedTrace(const std::string& name, const Style& s, const std::vector<double>& x,
                    const std::vector<double>& y) {
  const auto rows = Thin(FiniteRows({&x, &y}));
  return {
      {"type", "scatter"},
      {"mode", "lines+markers"},
      {"name", name},
      {"x", Values(Pick(x, rows))},
      {"y", Values(Pick(y, rows))},
      {"line", {{"color", s.colour}, {"width", 2}}},
      // Markers name the run in grey print too; 40 are enough for that on a dense line.
      {"marker",
       {{"color", s.colour}, {"symbol", s.marker + "-open"}, {"size", 7}, {"maxdisplayed", 40}}}};
}

json ReferenceLine(const std::string& name, double x0, double x1, double y, const char* dash) {
  return {{"type", "scatter"},
          {"mode", "lines"},
          {"name", name},
          {"x", {Value(x0), Value(x1)}},
          {"y", {Value(y), Value(y)}},
          {"line", {{"color", "#555555"}, {"width", 1.5}, {"dash", dash}}}};
}

json Axis(const std::string& title) {
  return {{"title", {{"text", title}}}, {"showline", true},    {"mirror", true},
          {"ticks", "outside"},         {"linecolor", "#333"}, {"gridcolor", "#e5e5e5"},
          {"zeroline", false},          {"automargin", true}};
}

json Layout(const std::string& x_title, const std::string& y_title) {
  return {{"xaxis", Axis(x_title)},
          {"yaxis", Axis(y_title)},
          {"font", {{"family", "Helvetica, Arial, sans-serif"}, {"size", 15}, {"color", "#222"}}},
          // Above the plot, so the plot keeps the page's width however long the run names are.
          {"legend",
           {{"orientation", "h"},
            {"x", 0},
            {"xanchor", "left"},
            {"y", 1.02},
            {"yanchor", "bottom"},
            {"font", {{"size", 14}}}}},
          {"margin", {{"l", 80}, {"r", 30}, {"t", 30}, {"b", 65}}},
          {"hovermode", "closest"},
          {"plot_bgcolor", "white"},
          {"paper_bgcolor", "white"}};
}

}  // namespace silotwin::report
