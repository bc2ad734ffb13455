#include "run_state.hpp"

#include <cstdint>
#include <map>
#include <string>
#include <type_traits>

#include <fmt/format.h>

#include "silotwin/core/error.hpp"

namespace silotwin::twin {

namespace {

double Attribute(const h5::Group& g, const char* key) {
  const auto v = g.double_attr(key);
  if (!v) throw InputError(fmt::format("{}: attribute {} is missing", g.path(), key));
  return *v;
}

// A column of `g` with `rows` values, or InputError naming it.
std::vector<double> Column(const h5::Group& g, const char* name, std::size_t rows) {
  if (!g.has(name)) throw InputError(fmt::format("{}: dataset {} is missing", g.path(), name));
  std::vector<double> v = g.read_doubles(name);
  if (v.size() != rows)
    throw InputError(fmt::format("{}/{}: {} values, expected {}", g.path(), name, v.size(), rows));
  return v;
}

}  // namespace

void WriteBookkeeping(const h5::Group& g, const Bookkeeping& b) {
  VisitBookkeeping(b, [&](const char* name, const auto& v) {
    using T = std::decay_t<decltype(v)>;
    if constexpr (std::is_same_v<T, std::vector<dem::GrainId>>)
      g.write(name, std::vector<std::int64_t>(v.begin(), v.end()));
    else if constexpr (std::is_same_v<T, std::vector<double>>)
      g.write(name, v);
    else if constexpr (std::is_enum_v<T>)
      g.set_attr(name, static_cast<double>(static_cast<int>(v)));
    else
      g.set_attr(name, static_cast<double>(v));
  });
}

Bookkeeping ReadBookkeeping(const h5::Group& g) {
  Bookkeeping b;
  VisitBookkeeping(b, [&](const char* name, auto& v) {
    using T = std::decay_t<decltype(v)>;
    if constexpr (std::is_same_v<T, std::vector<dem::GrainId>>) {
      for (std::int64_t id : g.read_int64(name)) v.push_back(static_cast<dem::GrainId>(id));
    } else if constexpr (std::is_same_v<T, std::vector<double>>) {
      v = g.read_doubles(name);
    } else if constexpr (std::is_enum_v<T>) {
      v = static_cast<T>(static_cast<int>(Attribute(g, name)));
    } else if constexpr (std::is_same_v<T, bool>) {
      v = Attribute(g, name) != 0;
    } else {
      v = static_cast<T>(Attribute(g, name));
    }
  });
  return b;
}

namespace {
const Sample kFieldNames{};  // a Sample to visit for its field names
}  // namespace

void WriteSamples(const h5::Group& g, const std::vector<Sample>& samples) {
  std::map<std::string, std::vector<double>> columns;
  g.set_attr("rows", static_cast<double>(samples.size()));
  for (const Sample& s : samples)
    VisitSample(s, [&](const char* name, double v) { columns[name].push_back(v); });
  VisitSample(kFieldNames, [&](const char* name, double) { g.write(name, columns[name]); });
}

std::vector<Sample> ReadSamples(const h5::Group& g) {
  const auto rows = static_cast<std::size_t>(Attribute(g, "rows"));
  std::map<std::string, std::vector<double>> columns;
  VisitSample(kFieldNames,
              [&](const char* name, double) { columns[name] = Column(g, name, rows); });
  std::vector<Sample> out(rows);
  for (std::size_t i = 0; i < rows; ++i)
    VisitSample(out[i], [&](const char* name, double& v) { v = columns[name][i]; });
  return out;
}

void WriteSnapshotEntries(const h5::Group& g, const std::vector<SnapshotWriter::Entry>& entries) {
  std::vector<double> time, grains, piston;
  for (const auto& e : entries) {
    time.push_back(e.time_s);
    grains.push_back(static_cast<double>(e.grains));
    piston.push_back(e.piston ? 1.0 : 0.0);
  }
  g.set_attr("rows", static_cast<double>(entries.size()));
  g.write("time_s", time);
  g.write("grains", grains);
  g.write("piston", piston);
}

std::vector<SnapshotWriter::Entry> ReadSnapshotEntries(const h5::Group& g) {
  const auto rows = static_cast<std::size_t>(Attribute(g, "rows"));
  const auto time = Column(g, "time_s", rows), grains = Column(g, "grains", rows),
             piston = Column(g, "piston", rows);
  std::vector<SnapshotWriter::Entry> out;
  for (std::size_t i = 0; i < rows; ++i)
    out.push_back({time[i], static_cast<std::size_t>(grains[i]), piston[i] != 0});
  return out;
}

}  // namespace silotwin::twin
