// The time-series format shared by measured (video) and simulated (DEM) runs.
//
// HDF5 layout, one group per run:
//   /                       attrs silotwin_format = "timeseries", format_version = 1
//   /<run>/                 attrs kind ("measurement", "simulation", "average"), tool_version,
//                           command_line, created_utc, and any other text or numeric metadata
//   /<run>/columns/<name>   1-D float64 datasets of equal length, in column order, each with the
//                           attrs units and description
//   /<run>/files/<name>     the input files verbatim (experiment.toml, scene.toml), UTF-8 strings
// Names carry units (t_s, h_mm, Q_per_s); the units attribute states them explicitly.
// A reader loads everything back losslessly; CSV export writes the same columns.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace silotwin {

struct Column {
  std::string name;
  std::string unit;
  std::string description;
  std::vector<double> values;
};

// The unit a column name implies by its suffix (t_s -> "s", Q_per_s -> "1/s", P_mean_Pa -> "Pa"),
// or "1" for a dimensionless name.
std::string UnitFromName(const std::string& column_name);

// Who made a run, how and when: stored with every run.
struct Provenance {
  std::string tool_version;
  std::string command_line;
  std::string created_utc;  // ISO 8601
  // The running program's version, its command line (as registered by SetCommandLine) and now.
  static Provenance Current();
};
void SetCommandLine(int argc, const char* const* argv);

struct Run {
  std::string name;
  std::string kind;  // "measurement", "simulation", "average", ...
  std::vector<Column> columns;
  std::map<std::string, std::string> files;  // verbatim input files by name
  std::map<std::string, std::string> info;   // text metadata (provenance keys included)
  std::map<std::string, double> numbers;     // numeric metadata (windows, errors, parameters)

  // Appends a column; the unit defaults to UnitFromName(name).
  Column& add(std::string column_name, std::vector<double> values, std::string description = "",
              std::string unit = "");
  const Column* find(const std::string& column_name) const;
  // InputError "<run>: no column <name>" if missing.
  const Column& at(const std::string& column_name) const;
  std::size_t rows() const { return columns.empty() ? 0 : columns.front().values.size(); }
  void stamp(const Provenance& p);  // stores p in info
  // InputError unless names are unique and non-empty and all columns have the same length.
  void validate() const;
};

// Writes runs atomically (temporary file, then rename). Run names must be unique.
void WriteRuns(const std::filesystem::path& file, const std::vector<Run>& runs);
// Reads every run of a file; InputError naming the file for anything that is not this format.
std::vector<Run> ReadRuns(const std::filesystem::path& file);

// CSV: a header of column names, then one row per sample, values with 17 significant digits.
std::string ToCsv(const Run& run);
void WriteCsv(const std::filesystem::path& file, const Run& run);

}  // namespace silotwin
