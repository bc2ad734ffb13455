// A small RAII layer over the HDF5 C API: files, groups, 1-D/2-D numeric datasets, strings and
// attributes. Every silotwin HDF5 file (time series, snapshots, calibrations) is written through
// it, so that they share conventions: datasets of doubles or int64, a "units" attribute on each
// column, UTF-8 variable-length strings.
//
// Writes are atomic: H5File::Create writes to "<path>.tmp-<pid>-<n>" and commit() renames it into
// place; a file that is never committed (an exception, a crash) is removed and the old file
// survives.
#pragma once

#include <hdf5.h>

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace silotwin::h5 {

// Owns one HDF5 identifier and closes it with the right H5*close.
class Handle {
 public:
  Handle() = default;
  Handle(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  Handle(Handle&& o) noexcept : id_(o.id_), close_(o.close_) { o.id_ = H5I_INVALID_HID; }
  Handle& operator=(Handle&& o) noexcept;
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() { reset(); }
  void reset();
  hid_t get() const { return id_; }
  explicit operator bool() const { return id_ >= 0; }

 private:
  hid_t id_ = H5I_INVALID_HID;
  herr_t (*close_)(hid_t) = nullptr;
};

class Group {
 public:
  explicit Group(Handle h, std::string path) : h_(std::move(h)), path_(std::move(path)) {}
  hid_t id() const { return h_.get(); }
  const std::string& path() const { return path_; }

  Group create_group(const std::string& name) const;
  Group open_group(const std::string& name) const;
  bool has(const std::string& name) const;
  std::vector<std::string> children() const;  // in creation order

  void write(const std::string& name, const std::vector<double>& values) const;
  void write(const std::string& name, const std::vector<std::int64_t>& values) const;
  // Row-major rows x cols matrix.
  void write_matrix(const std::string& name, const std::vector<double>& values, std::size_t rows,
                    std::size_t cols) const;
  void write_string(const std::string& name, const std::string& text) const;

  std::vector<double> read_doubles(const std::string& name) const;
  std::vector<std::int64_t> read_int64(const std::string& name) const;
  // Returns the values and fills rows/cols.
  std::vector<double> read_matrix(const std::string& name, std::size_t& rows,
                                  std::size_t& cols) const;
  std::string read_string(const std::string& name) const;

  // Attributes on this group, or on the child object `object` when given.
  void set_attr(const std::string& key, const std::string& value,
                const std::string& object = "") const;
  void set_attr(const std::string& key, double value, const std::string& object = "") const;
  std::optional<std::string> string_attr(const std::string& key,
                                         const std::string& object = "") const;
  std::optional<double> double_attr(const std::string& key, const std::string& object = "") const;
  std::map<std::string, std::string> string_attrs(const std::string& object = "") const;
  std::map<std::string, double> double_attrs(const std::string& object = "") const;

 private:
  Handle h_;
  std::string path_;
};

class H5File {
 public:
  // A new file at a temporary path next to `path`; nothing appears at `path` before commit().
  static H5File Create(const std::filesystem::path& path);
  // An existing file, read-only. InputError naming the file if it is missing or not HDF5.
  static H5File Open(const std::filesystem::path& path);
  H5File(H5File&&) noexcept = default;
  ~H5File();

  Group root() const;
  // Flushes, closes and renames the temporary file into place.
  void commit();
  const std::filesystem::path& path() const { return path_; }

 private:
  H5File() = default;
  Handle file_;
  std::filesystem::path path_;
  std::filesystem::path temp_path_;  // empty for files opened for reading
  bool committed_ = false;
};

}  // namespace silotwin::h5
