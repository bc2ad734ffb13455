#include "silotwin/core/calibration_file.hpp"

#include <cmath>
#include <type_traits>

#include <fmt/format.h>

#include "silotwin/core/error.hpp"
#include "silotwin/core/hdf5.hpp"

namespace silotwin {

namespace {

// The per-parameter numbers of the search, by their attribute names.
template <class Parameter, class F>
void ForEachSearchNumber(Parameter& p, F&& f) {
  f("derivative_step", p.derivative_step);
  f("derivative_signal_to_noise", p.derivative_signal_to_noise);
  f("surface_box", p.surface_box);
}

}  // namespace

std::string DescribeSearch(const CalibrationDiagnostics& d) {
  std::string out;
  auto add = [&](const std::string& part) { out += (out.empty() ? "" : "; ") + part; };
  if (std::isfinite(d.final_cost))
    add(std::isfinite(d.start_cost)
            ? fmt::format("cost {:.4g} (start {:.4g})", d.final_cost, d.start_cost)
            : fmt::format("cost {:.4g}", d.final_cost));
  if (d.evaluations > 0) {
    std::string effort = fmt::format("{} evaluations", d.evaluations);
    if (d.replays_run > 0)
      effort += std::isfinite(d.mean_replay_wall_s)
                    ? fmt::format(", {} replays run ({:.3g} s each on average)", d.replays_run,
                                  d.mean_replay_wall_s)
                    : fmt::format(", {} replays run", d.replays_run);
    if (d.replays_from_cache_file > 0)
      effort += fmt::format(", {} from the cache file", d.replays_from_cache_file);
    effort += fmt::format(", {} failed", d.failed_evaluations);
    add(effort);
  }
  if (d.ceres_iterations > 0) add(fmt::format("{} Ceres iterations", d.ceres_iterations));
  if (d.surface_points > 0)
    add(fmt::format("response surface over {} replays ({} designs{})", d.surface_points,
                    d.surface_designs,
                    std::isfinite(d.replay_share_of_variance)
                        ? fmt::format("; the replays' noise {:.0f} % of the largest variance",
                                      100 * d.replay_share_of_variance)
                        : std::string()));
  return out;
}

void WriteCalibration(const std::filesystem::path& file, const CalibrationResult& r) {
  const std::size_t n = r.parameters.size();
  if (r.correlation.size() != n * n)
    throw RunError(fmt::format("{}: correlation has {} entries for {} parameters", file.string(),
                               r.correlation.size(), n));
  r.history.validate();
  auto h5file = h5::H5File::Create(file);
  const h5::Group root = h5file.root();
  root.set_attr("silotwin_format", "calibration");
  root.set_attr("format_version", 1.0);
  // What was not computed is left out (NaN, an empty text), so a reader sees it as absent.
  auto write = [](const h5::Group& g) {
    return [&g](const std::string& key, const auto& value) {
      using T = std::decay_t<decltype(value)>;
      if constexpr (std::is_same_v<T, std::string>) {
        if (!value.empty()) g.set_attr(key, value);
      } else if constexpr (std::is_same_v<T, double>) {
        if (!std::isnan(value)) g.set_attr(key, value);
      } else {
        g.set_attr(key, static_cast<double>(value));
      }
    };
  };
  ForEachField(r, write(root));

  const h5::Group params = root.create_group("parameters");
  std::string order;
  for (const auto& p : r.parameters) {
    const h5::Group g = params.create_group(p.name);
    g.set_attr("unit", p.unit);
    g.set_attr("value", p.value);
    g.set_attr("std_error", p.std_error);
    g.set_attr("start", p.start);
    g.set_attr("lower", p.lower);
    g.set_attr("upper", p.upper);
    g.set_attr("identifiable", p.identifiable ? 1.0 : 0.0);
    g.set_attr("note", p.note);
    ForEachSearchNumber(p, write(g));
    order += (order.empty() ? "" : ",") + p.name;
  }
  root.set_attr("parameter_order", order);
  root.write_matrix("correlation", r.correlation, n, n);

  const h5::Group history = root.create_group("history");
  for (const auto& c : r.history.columns) {
    history.write(c.name, c.values);
    history.set_attr("units", c.unit, c.name);
    history.set_attr("description", c.description, c.name);
  }
  const h5::Group residuals = root.create_group("residuals");
  // A run's name may hold '/' (the CLI names a run "FILE.h5:RUN"), which HDF5 reads as a path: the
  // group is the run's index, its name an attribute.
  for (std::size_t i = 0; i < r.residuals.size(); ++i) {
    const RunResidual& res = r.residuals[i];
    const h5::Group g = residuals.create_group(fmt::format("{:04d}", i));
    g.set_attr("run", res.run);
    g.set_attr("rms", res.rms);
    g.set_attr("max_rel", res.max_rel);
    g.set_attr("n_points", res.n_points);
  }
  const h5::Group files = root.create_group("files");
  for (const auto& [name, text] : r.files) files.write_string(name, text);
  h5file.commit();
}

namespace {

// Reads the fields `ForEachField` lists from a group's attributes; an absent one keeps its default.
auto ReadInto(const h5::Group& g) {
  return [&g](const std::string& key, auto& value) {
    using T = std::decay_t<decltype(value)>;
    if constexpr (std::is_same_v<T, std::string>) {
      if (auto v = g.string_attr(key)) value = *v;
    } else if (auto v = g.double_attr(key)) {
      if constexpr (std::is_same_v<T, bool>)
        value = *v != 0;
      else
        value = static_cast<T>(*v);
    }
  };
}

}  // namespace

CalibrationResult ReadCalibration(const std::filesystem::path& file) {
  auto h5file = h5::H5File::Open(file);
  const h5::Group root = h5file.root();
  const auto format = root.string_attr("silotwin_format");
  if (!format || *format != "calibration")
    throw InputError(
        fmt::format("{}: not a silotwin calibration file (no silotwin_format = "
                    "\"calibration\" attribute)",
                    file.string()));
  CalibrationResult r;
  try {
    ForEachField(r, ReadInto(root));
    const h5::Group params = root.open_group("parameters");
    for (const auto& name : params.children()) {
      const h5::Group g = params.open_group(name);
      FittedParameter p;
      p.name = name;
      p.unit = g.string_attr("unit").value_or("1");
      p.value = g.double_attr("value").value_or(0);
      p.std_error = g.double_attr("std_error").value_or(0);
      p.start = g.double_attr("start").value_or(0);
      p.lower = g.double_attr("lower").value_or(0);
      p.upper = g.double_attr("upper").value_or(0);
      p.identifiable = g.double_attr("identifiable").value_or(1) != 0;
      p.note = g.string_attr("note").value_or("");
      ForEachSearchNumber(p, ReadInto(g));
      r.parameters.push_back(p);
    }
    std::size_t rows = 0, cols = 0;
    r.correlation = root.read_matrix("correlation", rows, cols);
    if (r.parameters.empty())
      r.correlation.clear();
    else if (rows != r.parameters.size() || cols != r.parameters.size())
      throw InputError(
          fmt::format("correlation is {}x{} for {} parameters", rows, cols, r.parameters.size()));
    const h5::Group history = root.open_group("history");
    r.history.name = "history";
    r.history.kind = "calibration_history";
    for (const auto& c : history.children())
      r.history.add(c, history.read_doubles(c), history.string_attr("description", c).value_or(""),
                    history.string_attr("units", c).value_or(""));
    r.history.validate();
    const h5::Group residuals = root.open_group("residuals");
    for (const auto& run : residuals.children()) {
      const h5::Group g = residuals.open_group(run);
      r.residuals.push_back(
          RunResidual{g.string_attr("run").value_or(run), g.double_attr("rms").value_or(0),
                      g.double_attr("max_rel").value_or(0), g.double_attr("n_points").value_or(0)});
    }
    const h5::Group files = root.open_group("files");
    for (const auto& name : files.children()) r.files[name] = files.read_string(name);
  } catch (const InputError& e) {
    throw InputError(fmt::format("{}: {}", file.string(), e.what()));
  }
  return r;
}

}  // namespace silotwin
