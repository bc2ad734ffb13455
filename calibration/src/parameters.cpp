// The parameters a calibration can fit, parsed from the command line, and the search space's
// coordinates (search_space.hpp).
#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>

#include <fmt/format.h>

#include "search_space.hpp"
#include "silotwin/calibration/dem_calibration.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::calib {

// ---- parameters --------------------------------------------------------------------------------

ParameterSpec KnownParameter(const std::string& name, double start) {
  ParameterSpec p;
  p.start = start;
  if (name == "friction" || name == "wall_friction") {
    p = {name, "1", start, 0.05, 1.5, ParameterScale::kLinear, 0.05, 0.2, 0.1};
  } else if (name == "restitution") {
    p = {name, "1", start, 0.1, 0.99, ParameterScale::kLinear, 0.05, 0.2, 0.1};
  } else if (name == "young_modulus_Pa" || name == "young") {
    p = {"young_modulus_Pa",   "Pa",          start,         1e5,          1e11,
         ParameterScale::kLog, std::log(1.5), std::log(8.0), std::log(2.0)};
  } else {
    throw InputError(
        fmt::format("--fit: unknown parameter '{}' (known: friction, wall_friction, "
                    "restitution, young)",
                    name));
  }
  return p;
}

namespace {

std::vector<std::string> Split(const std::string& text, char sep) {
  std::vector<std::string> parts;
  std::stringstream in(text);
  std::string part;
  while (std::getline(in, part, sep))
    if (!part.empty()) parts.push_back(part);
  return parts;
}

double ParseNumber(const std::string& text, const std::string& where) {
  try {
    std::size_t used = 0;
    const double v = std::stod(text, &used);
    if (used == text.size() && std::isfinite(v)) return v;
  } catch (const std::exception&) {
  }
  throw InputError(fmt::format("{}: '{}' is not a number", where, text));
}

// The fitted parameter a --bounds or --start item names ("young" for young_modulus_Pa).
ParameterSpec& NamedSpec(std::vector<ParameterSpec>& specs, std::string name, const char* option) {
  if (name == "young") name = "young_modulus_Pa";
  auto it = std::find_if(specs.begin(), specs.end(), [&](const auto& s) { return s.name == name; });
  if (it == specs.end())
    throw InputError(fmt::format("{}: '{}' is not a fitted parameter", option, name));
  return *it;
}

}  // namespace

void CheckSpec(const ParameterSpec& p) {
  if (!(p.lower < p.upper))
    throw InputError(
        fmt::format("--bounds {}: lower {:g} must be below upper {:g}", p.name, p.lower, p.upper));
  if (p.scale == ParameterScale::kLog && !(p.lower > 0))
    throw InputError(fmt::format("--bounds {}: must be > 0 (fitted on a log scale)", p.name));
  if (!(p.start >= p.lower && p.start <= p.upper))
    throw InputError(fmt::format("--bounds {}: the start {:g} lies outside [{:g}, {:g}]", p.name,
                                 p.start, p.lower, p.upper));
  if (!(p.resolution > 0))
    throw InputError(fmt::format("{}: resolution {:g} must be > 0", p.name, p.resolution));
  if (!(p.step > 0) || !(p.max_step >= p.step))
    throw InputError(fmt::format("{}: derivative step {:g} must be > 0 and <= its maximum {:g}",
                                 p.name, p.step, p.max_step));
}

std::vector<ParameterSpec> ParseParameters(const std::string& fit_list, const std::string& bounds,
                                           const ReplayModel& model, const std::string& starts) {
  std::vector<ParameterSpec> specs;
  std::set<std::string> seen;
  for (const auto& name : Split(fit_list, ',')) {
    ParameterSpec p = KnownParameter(name, 0);
    if (!model.has_parameter(p.name))
      throw InputError(fmt::format("--fit: the scene cannot vary '{}'", p.name));
    if (!seen.insert(p.name).second)
      throw InputError(fmt::format("--fit: '{}' is listed twice", p.name));
    p.start = model.parameter_value(p.name);
    specs.push_back(p);
  }
  if (specs.empty()) throw InputError("--fit: no parameter to fit");
  for (const auto& item : Split(bounds, ',')) {
    const auto eq = item.find('='), colon = item.find(':');
    if (eq == std::string::npos || colon == std::string::npos || colon < eq)
      throw InputError(fmt::format("--bounds: '{}' is not NAME=LOWER:UPPER", item));
    ParameterSpec& p = NamedSpec(specs, item.substr(0, eq), "--bounds");
    p.lower = ParseNumber(item.substr(eq + 1, colon - eq - 1), "--bounds " + p.name);
    p.upper = ParseNumber(item.substr(colon + 1), "--bounds " + p.name);
  }
  for (const auto& item : Split(starts, ',')) {
    const auto eq = item.find('=');
    if (eq == std::string::npos)
      throw InputError(fmt::format("--start: '{}' is not NAME=VALUE", item));
    ParameterSpec& p = NamedSpec(specs, item.substr(0, eq), "--start");
    p.start = ParseNumber(item.substr(eq + 1), "--start " + p.name);
  }
  for (const auto& p : specs) CheckSpec(p);
  return specs;
}

std::vector<double> ToPhysical(const std::vector<ParameterSpec>& specs,
                               const std::vector<double>& u) {
  std::vector<double> values;
  for (std::size_t i = 0; i < specs.size(); ++i) values.push_back(ToPhysical(specs[i], u[i]));
  return values;
}

}  // namespace silotwin::calib
