#include "silotwin/core/timeseries.hpp"

#include <chrono>
#include <ctime>
#include <set>

#include <fmt/format.h>

#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/hdf5.hpp"
#include "silotwin/core/version.hpp"

namespace silotwin {

namespace {
std::string& CommandLine() {
  static std::string line;
  return line;
}

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() &&
         s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}
}  // namespace

std::string UnitFromName(const std::string& n) {
  // Longest suffixes first: "_mm_s" before "_s", "_per_s" before "_s".
  static const std::vector<std::pair<std::string, std::string>> kSuffixes = {
      {"_per_s", "1/s"},    {"_mm_s", "mm/s"}, {"_m_s", "m/s"}, {"_px_s", "px/s"},
      {"_kg_m3", "kg/m^3"}, {"_Pa", "Pa"},     {"_W", "W"},     {"_J", "J"},
      {"_N", "N"},          {"_mm", "mm"},     {"_m", "m"},     {"_px", "px"},
      {"_s", "s"},          {"_kg", "kg"},     {"_g", "g"},     {"_deg", "deg"}};
  for (const auto& [suffix, unit] : kSuffixes)
    if (EndsWith(n, suffix)) return unit;
  return "1";
}

void SetCommandLine(int argc, const char* const* argv) {
  std::string line;
  for (int i = 0; i < argc; ++i) {
    if (i) line += ' ';
    const std::string arg = argv[i];
    const bool quote = arg.empty() || arg.find_first_of(" \t\"'") != std::string::npos;
    line += quote ? "'" + arg + "'" : arg;
  }
  CommandLine() = line;
}

Provenance Provenance::Current() {
  const std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm utc{};
  gmtime_r(&now, &utc);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &utc);
  return Provenance{VersionDetail(), CommandLine(), buf};
}

Column& Run::add(std::string column_name, std::vector<double> values, std::string description,
                 std::string unit) {
  if (unit.empty()) unit = UnitFromName(column_name);
  columns.push_back(
      Column{std::move(column_name), std::move(unit), std::move(description), std::move(values)});
  return columns.back();
}

const Column* Run::find(const std::string& column_name) const {
  for (const auto& c : columns)
    if (c.name == column_name) return &c;
  return nullptr;
}

const Column& Run::at(const std::string& column_name) const {
  if (const Column* c = find(column_name)) return *c;
  throw InputError(fmt::format("run '{}': no column '{}'", name, column_name));
}

void Run::stamp(const Provenance& p) {
  info["tool_version"] = p.tool_version;
  info["command_line"] = p.command_line;
  info["created_utc"] = p.created_utc;
}

void Run::validate() const {
  if (name.empty() || name.find('/') != std::string::npos || name == "." || name == "..")
    throw InputError(fmt::format("run name '{}' must be non-empty and contain no '/'", name));
  std::set<std::string> seen;
  for (const auto& c : columns) {
    if (c.name.empty() || c.name.find('/') != std::string::npos)
      throw InputError(fmt::format("run '{}': bad column name '{}'", name, c.name));
    if (!seen.insert(c.name).second)
      throw InputError(fmt::format("run '{}': column '{}' appears twice", name, c.name));
    if (c.values.size() != rows())
      throw InputError(fmt::format("run '{}': column '{}' has {} rows, '{}' has {}", name, c.name,
                                   c.values.size(), columns.front().name, rows()));
  }
}

void WriteRuns(const std::filesystem::path& file, const std::vector<Run>& runs) {
  std::set<std::string> names;
  for (const auto& run : runs) {
    run.validate();
    if (!names.insert(run.name).second)
      throw InputError(fmt::format("{}: two runs are named '{}'", file.string(), run.name));
  }
  auto h5file = h5::H5File::Create(file);
  const h5::Group root = h5file.root();
  root.set_attr("silotwin_format", "timeseries");
  root.set_attr("format_version", 1.0);
  for (const auto& run : runs) {
    const h5::Group g = root.create_group(run.name);
    g.set_attr("kind", run.kind);
    for (const auto& [k, v] : run.info) g.set_attr(k, v);
    for (const auto& [k, v] : run.numbers) g.set_attr(k, v);
    const h5::Group cols = g.create_group("columns");
    for (const auto& c : run.columns) {
      cols.write(c.name, c.values);
      cols.set_attr("units", c.unit, c.name);
      cols.set_attr("description", c.description, c.name);
    }
    const h5::Group files = g.create_group("files");
    for (const auto& [fname, text] : run.files) files.write_string(fname, text);
  }
  h5file.commit();
}

std::vector<Run> ReadRuns(const std::filesystem::path& file) {
  auto h5file = h5::H5File::Open(file);
  const h5::Group root = h5file.root();
  const auto format = root.string_attr("silotwin_format");
  if (!format || *format != "timeseries")
    throw InputError(
        fmt::format("{}: not a silotwin time-series file (no silotwin_format = "
                    "\"timeseries\" attribute)",
                    file.string()));
  std::vector<Run> runs;
  try {
    for (const auto& name : root.children()) {
      const h5::Group g = root.open_group(name);
      Run run;
      run.name = name;
      run.info = g.string_attrs();
      run.numbers = g.double_attrs();
      run.kind = run.info["kind"];
      run.info.erase("kind");
      const h5::Group cols = g.open_group("columns");
      for (const auto& cname : cols.children()) {
        Column c;
        c.name = cname;
        c.values = cols.read_doubles(cname);
        c.unit = cols.string_attr("units", cname).value_or(UnitFromName(cname));
        c.description = cols.string_attr("description", cname).value_or("");
        run.columns.push_back(std::move(c));
      }
      if (g.has("files")) {
        const h5::Group files = g.open_group("files");
        for (const auto& fname : files.children()) run.files[fname] = files.read_string(fname);
      }
      run.validate();
      runs.push_back(std::move(run));
    }
  } catch (const std::exception& e) {
    throw InputError(fmt::format("{}: {}", file.string(), e.what()));
  }
  return runs;
}

std::string ToCsv(const Run& run) {
  run.validate();
  std::string out;
  for (std::size_t c = 0; c < run.columns.size(); ++c) {
    if (c) out += ',';
    out += run.columns[c].name;
  }
  out += '\n';
  for (std::size_t r = 0; r < run.rows(); ++r) {
    for (std::size_t c = 0; c < run.columns.size(); ++c) {
      if (c) out += ',';
      out += fmt::format("{:.17g}", run.columns[c].values[r]);
    }
    out += '\n';
  }
  return out;
}

void WriteCsv(const std::filesystem::path& file, const Run& run) {
  WriteFileAtomically(file, ToCsv(run));
}

}  // namespace silotwin
