#include "silotwin/report/inputs.hpp"

#include <algorithm>
#include <cmath>
#include <set>

#include <fmt/format.h>
#include <toml++/toml.h>

#include "silotwin/core/error.hpp"
#include "silotwin/core/paths.hpp"
#include "silotwin/report/sha256.hpp"

namespace silotwin::report {

namespace {

// The columns each kind of run needs for the report's required charts (Q against h, h against t).
// Other columns are optional: a chart that needs them says so on the page when they are missing.
const std::vector<std::string>& RequiredColumns(const std::string& kind) {
  static const std::vector<std::string> measurement = {"t_s", "h_mm", "Q_per_s"};
  static const std::vector<std::string> average = {"h_mm", "Q_per_s"};
  static const std::vector<std::string> simulation = {"t_s", "h_mm", "Q_per_s"};
  if (kind == "measurement") return measurement;
  if (kind == "average") return average;
  return simulation;
}

bool HasFiniteValue(const Column& c) {
  return std::any_of(c.values.begin(), c.values.end(), [](double v) { return std::isfinite(v); });
}

// A `friction` number at the top of the scene file or in one of its tables, if it has one. The
// scene format belongs to the DEM; the report only uses it to label runs and to keep runs with
// friction below 0.4 out of the master-curve fit (docs/physics.md: the curve holds for mu >= 0.4).
std::optional<double> SceneFriction(const std::string& scene_text) {
  toml::table scene;
  try {
    scene = toml::parse(scene_text);
  } catch (const toml::parse_error&) {
    return std::nullopt;
  }
  if (auto f = scene["friction"].value<double>()) return f;
  for (auto&& [key, node] : scene)
    if (const toml::table* table = node.as_table())
      if (auto f = (*table)["friction"].value<double>()) return f;
  return std::nullopt;
}

std::string RunWhere(const std::filesystem::path& file, const Run& run) {
  return fmt::format("{}: run '{}'", file.string(), run.name);
}

void CheckRun(const std::filesystem::path& file, const Run& run, const std::string& role) {
  const std::string where = RunWhere(file, run);
  try {
    run.validate();
  } catch (const InputError& e) {
    throw InputError(fmt::format("{}: {}", file.string(), e.what()));
  }
  const bool kind_fits = role == "measured" ? (run.kind == "measurement" || run.kind == "average")
                                            : run.kind == "simulation";
  if (!kind_fits)
    throw InputError(fmt::format(
        "{}: is of kind '{}' but was given as {} (--measured takes kinds measurement and average, "
        "--simulated takes kind simulation)",
        where, run.kind, role == "measured" ? "--measured" : "--simulated"));
  if (run.rows() == 0)
    throw InputError(fmt::format("{}: is empty (no samples); there is nothing to report", where));
  for (const auto& name : RequiredColumns(run.kind)) {
    const Column* c = run.find(name);
    if (!c)
      throw InputError(
          fmt::format("{}: lacks column {}, which a run of kind '{}' needs for the "
                      "charts of Q against h and h against t",
                      where, name, run.kind));
    if (!HasFiniteValue(*c))
      throw InputError(fmt::format("{}: column {} has no finite value", where, name));
  }
  if (!run.files.count("experiment.toml"))
    throw InputError(
        fmt::format("{}: has no stored experiment.toml (files/experiment.toml); the "
                    "report cannot tell which apparatus it belongs to",
                    where));
}

std::string OverweightLabel(const Experiment& e) {
  return e.piston.overweight_g == 0 ? std::string("no overweight")
                                    : fmt::format("{:g} g overweight", e.piston.overweight_g);
}

}  // namespace

std::string ApparatusDifference(const Experiment& a, const Experiment& b) {
  std::vector<std::string> diffs;
  auto compare = [&](const char* what, double x, double y, const char* unit) {
    if (x != y) diffs.push_back(fmt::format("{} {:g} vs {:g} {}", what, x, y, unit));
  };
  compare("silo diameter", a.silo.diameter_mm, b.silo.diameter_mm, "mm");
  compare("orifice", a.silo.orifice_mm, b.silo.orifice_mm, "mm");
  compare("silo height", a.silo.height_mm, b.silo.height_mm, "mm");
  compare("grain diameter", a.grains.diameter_mm, b.grains.diameter_mm, "mm");
  compare("grain density", a.grains.density_kg_m3, b.grains.density_kg_m3, "kg/m^3");
  compare("bulk density", a.grains.bulk_density_kg_m3, b.grains.bulk_density_kg_m3, "kg/m^3");
  compare("piston height", a.piston.height_mm, b.piston.height_mm, "mm");
  compare("piston diameter", a.piston.diameter_mm, b.piston.diameter_mm, "mm");
  compare("piston mass", a.piston.mass_g, b.piston.mass_g, "g");
  return fmt::format("{}", fmt::join(diffs, ", "));
}

ReportInputs LoadReportInputs(const ReportRequest& request) {
  if (request.measured.empty() && request.simulated.empty())
    throw InputError("report: no runs given (--measured and/or --simulated)");
  if (!(request.bin_width_mm > 0) || !std::isfinite(request.bin_width_mm))
    throw InputError(fmt::format("report: --bin-mm {:g}: must be > 0", request.bin_width_mm));

  ReportInputs in;
  in.request = request;
  std::set<std::filesystem::path> seen;
  auto add_file = [&](const std::filesystem::path& path, const std::string& role) {
    if (!IsRegularFile(path))
      throw InputError(fmt::format("{}: no such file (given as {})", path.string(), role));
    const auto canonical = std::filesystem::weakly_canonical(path);
    if (!seen.insert(canonical).second)
      throw InputError(
          fmt::format("{}: given twice; each run may appear only once", path.string()));
    in.files.push_back({path, role, Sha256OfFile(path), std::filesystem::file_size(path)});
    return in.files.size() - 1;
  };

  std::set<std::string> labels;
  auto load_runs = [&](const std::vector<std::filesystem::path>& paths, const std::string& role,
                       std::vector<ReportRun>& out) {
    for (const auto& path : paths) {
      const std::size_t file = add_file(path, role);
      std::vector<Run> runs = ReadRuns(path);
      if (runs.empty()) throw InputError(fmt::format("{}: holds no runs", path.string()));
      for (Run& run : runs) {
        CheckRun(path, run, role);
        ReportRun r;
        r.experiment =
            ParseExperiment(run.files.at("experiment.toml"),
                            fmt::format("{}: run '{}': experiment.toml", path.string(), run.name));
        if (auto scene = run.files.find("scene.toml"); scene != run.files.end())
          r.friction = SceneFriction(scene->second);
        r.label = run.name;
        if (!labels.insert(r.label).second) {  // same run name in two files: tell them apart
          r.label = fmt::format("{}/{}", path.stem().string(), run.name);
          labels.insert(r.label);
        }
        r.run = std::move(run);
        r.file = file;
        out.push_back(std::move(r));
      }
    }
  };
  load_runs(request.measured, "measured", in.measured);
  load_runs(request.simulated, "simulated", in.simulated);

  // One apparatus unless the caller says the mix is intended.
  const ReportRun& first = in.measured.empty() ? in.simulated.front() : in.measured.front();
  for (const auto* runs : {&in.measured, &in.simulated})
    for (const ReportRun& r : *runs) {
      if (SameApparatus(first.experiment, r.experiment)) continue;
      if (!request.allow_different_apparatus)
        throw InputError(fmt::format(
            "{} was recorded on a different apparatus than {} ({}); pass "
            "--allow-different-apparatus if comparing them is intended",
            RunWhere(in.files[r.file].path, r.run), RunWhere(in.files[first.file].path, first.run),
            ApparatusDifference(first.experiment, r.experiment)));
      in.mixed_apparatus = true;
    }

  // Measured conditions: repeats share apparatus and overweight.
  for (std::size_t i = 0; i < in.measured.size(); ++i) {
    const ReportRun& r = in.measured[i];
    auto condition = std::find_if(in.conditions.begin(), in.conditions.end(), [&](const auto& c) {
      return SameApparatus(c.experiment, r.experiment) &&
             c.experiment.piston.overweight_g == r.experiment.piston.overweight_g;
    });
    if (condition == in.conditions.end()) {
      MeasuredCondition c;
      c.experiment = r.experiment;
      c.label = in.mixed_apparatus ? fmt::format("measured {}, {}", r.experiment.name,
                                                 OverweightLabel(r.experiment))
                                   : fmt::format("measured, {}", OverweightLabel(r.experiment));
      in.conditions.push_back(std::move(c));
      condition = std::prev(in.conditions.end());
    }
    (r.run.kind == "average" ? condition->averages : condition->repeats).push_back(i);
  }

  if (request.calibration) {
    add_file(*request.calibration, "calibration");
    in.calibration = ReadCalibration(*request.calibration);
  }
  return in;
}

}  // namespace silotwin::report
