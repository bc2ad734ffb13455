#include "silotwin/calibration/evaluation_cache.hpp"

#include <cstdint>
#include <fstream>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include "silotwin/core/error.hpp"
#include "silotwin/core/paths.hpp"

namespace silotwin::calib {

namespace {

const char* const kColumns[] = {"t_s",         "h_mm",        "Q_per_s",
                                "Q_err_per_s", "P_bottom_Pa", "P_bottom_err_Pa"};

// FNV-1a, 64 bit: stable across compilers and runs, unlike std::hash, so a cache outlives a
// rebuild.
std::uint64_t Fnv1a(const std::string& text, std::uint64_t seed) {
  std::uint64_t h = 1469598103934665603ull ^ seed;
  for (unsigned char c : text) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

}  // namespace

EvaluationCache::EvaluationCache(std::filesystem::path file) : file_(std::move(file)) {
  if (file_.empty() || !PathExists(file_)) return;
  std::ifstream in(file_);
  if (!in) throw InputError(fmt::format("{}: cannot read the evaluation cache", file_.string()));
  std::string line;
  std::size_t number = 0, skipped = 0;
  while (std::getline(in, line)) {
    ++number;
    const auto j = nlohmann::json::parse(line, nullptr, /*allow_exceptions=*/false);
    if (j.is_discarded() || !j.contains("key") || !j.contains("columns")) {
      ++skipped;  // a line torn by an interrupted write
      continue;
    }
    CachedReplay replay;
    replay.run.name = j.value("run", "cached");
    replay.run.kind = "simulation";
    replay.wall_s = j.value("wall_s", 0.0);
    try {
      for (const auto& [name, values] : j["columns"].items())
        replay.run.add(name, values.get<std::vector<double>>());
    } catch (const nlohmann::json::exception&) {
      ++skipped;
      continue;
    }
    entries_[j["key"].get<std::string>()] = std::move(replay);
  }
  loaded_ = entries_.size();
  if (skipped > 0)
    spdlog::warn("{}: skipped {} unreadable line(s) of {}", file_.string(), skipped, number);
}

std::string EvaluationCache::Key(const std::string& model_identity,
                                 const ReplayCondition& condition, std::span<const double> values,
                                 const ReplayStop& stop) {
  std::string text =
      model_identity + "\n" + condition.experiment.source_text + "\n" +
      fmt::format("load {:.17g} {}\n", condition.overweight_g, condition.piston_present);
  for (double v : values) text += fmt::format("{:.17g},", v);
  text += fmt::format("stop {:.17g} {:.17g}", stop.h_below_mm, stop.max_time_s);
  // Two differently seeded 64-bit hashes: a collision would silently reuse a wrong replay.
  return fmt::format("{:016x}{:016x}", Fnv1a(text, 0), Fnv1a(text, 0x9e3779b97f4a7c15ull));
}

std::optional<CachedReplay> EvaluationCache::find(const std::string& key) const {
  std::lock_guard lock(mutex_);
  const auto it = entries_.find(key);
  if (it == entries_.end()) return std::nullopt;
  return it->second;
}

void EvaluationCache::store(const std::string& key, std::span<const std::string> names,
                            std::span<const double> values, const CachedReplay& replay) {
  nlohmann::json j;
  j["key"] = key;
  j["run"] = replay.run.name;
  j["wall_s"] = replay.wall_s;
  for (std::size_t i = 0; i < names.size(); ++i) j["parameters"][names[i]] = values[i];
  Run compact;
  compact.name = replay.run.name;
  compact.kind = replay.run.kind;
  for (const char* c : kColumns)
    if (const Column* col = replay.run.find(c)) {
      j["columns"][c] = col->values;
      compact.add(c, col->values);
    }
  std::lock_guard lock(mutex_);
  entries_[key] = {std::move(compact), replay.wall_s};
  if (file_.empty()) return;
  std::ofstream out(file_, std::ios::app);
  out << j.dump() << '\n';
  out.flush();
  if (!out)
    throw RunError(fmt::format("{}: cannot append to the evaluation cache", file_.string()));
}

std::size_t EvaluationCache::size() const {
  std::lock_guard lock(mutex_);
  return entries_.size();
}

}  // namespace silotwin::calib
