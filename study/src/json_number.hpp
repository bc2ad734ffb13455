// A number in the study's JSON files (summary, claims): a value that is not there (NaN) is null,
// since JSON has no NaN, and null reads back as NaN.
#pragma once

#include <cmath>

#include <nlohmann/json.hpp>

#include "silotwin/core/statistics.hpp"

namespace silotwin::study {

inline nlohmann::json Number(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}
inline double Number(const nlohmann::json& j) { return j.is_number() ? j.get<double>() : kNaN; }

}  // namespace silotwin::study
