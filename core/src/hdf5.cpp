#include "silotwin/core/hdf5.hpp"

#include <fmt/format.h>

#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/paths.hpp"

namespace silotwin::h5 {

namespace {

// HDF5 prints its own error stack to stderr by default; silotwin reports errors itself. The
// thread-safe library keeps that setting per thread, so every thread that opens a file silences
// its own (concurrent calibration replays and sweep runs; a Group closed after a strong file close
// is an error HDF5 would print). A thread also clears its stack when it ends: HDF5 1.10 cannot
// free the records an ended thread left there, and at exit prints "infinite loop closing library".
struct ThreadErrorStack {
  ThreadErrorStack() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }
  ~ThreadErrorStack() { H5Eclear2(H5E_DEFAULT); }
};
void SilenceThisThread() { thread_local const ThreadErrorStack stack; }

hid_t Check(hid_t id, const std::string& what) {
  if (id < 0) throw RunError(fmt::format("HDF5: {} failed", what));
  return id;
}
void Check(herr_t status, const std::string& what, int) {
  if (status < 0) throw RunError(fmt::format("HDF5: {} failed", what));
}

// Group creation properties that keep children in creation order (columns keep their order).
Handle OrderedGroupProps(hid_t cls) {
  Handle p(Check(H5Pcreate(cls), "H5Pcreate"), H5Pclose);
  Check(H5Pset_link_creation_order(p.get(), H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED),
        "H5Pset_link_creation_order", 0);
  return p;
}

Handle Utf8StringType() {
  Handle t(Check(H5Tcopy(H5T_C_S1), "H5Tcopy"), H5Tclose);
  Check(H5Tset_size(t.get(), H5T_VARIABLE), "H5Tset_size", 0);
  Check(H5Tset_cset(t.get(), H5T_CSET_UTF8), "H5Tset_cset", 0);
  return t;
}

std::string Join(const std::string& group, const std::string& name) {
  return group == "/" ? "/" + name : group + "/" + name;
}

// The object an attribute hangs on: the group itself or a named child.
Handle OpenObject(hid_t group, const std::string& object) {
  if (object.empty()) return Handle(Check(H5Oopen(group, ".", H5P_DEFAULT), "H5Oopen"), H5Oclose);
  return Handle(Check(H5Oopen(group, object.c_str(), H5P_DEFAULT), "open " + object), H5Oclose);
}

template <typename T>
void WriteDataset(hid_t group, const std::string& path, const std::string& name, hid_t type,
                  const T* data, std::vector<hsize_t> dims) {
  Handle space(Check(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr),
                     "H5Screate_simple"),
               H5Sclose);
  Handle dcpl(Check(H5Pcreate(H5P_DATASET_CREATE), "H5Pcreate"), H5Pclose);
  hsize_t total = 1;
  for (auto d : dims) total *= d;
  // Compress large arrays (snapshots); chunk along the first dimension.
  if (total >= 4096) {
    std::vector<hsize_t> chunk = dims;
    chunk[0] = std::min<hsize_t>(dims[0], std::max<hsize_t>(1, 65536 / (total / dims[0])));
    Check(H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data()), "H5Pset_chunk",
          0);
    Check(H5Pset_shuffle(dcpl.get()), "H5Pset_shuffle", 0);
    Check(H5Pset_deflate(dcpl.get(), 4), "H5Pset_deflate", 0);
  }
  Handle ds(Check(H5Dcreate2(group, name.c_str(), type, space.get(), H5P_DEFAULT, dcpl.get(),
                             H5P_DEFAULT),
                  "create dataset " + Join(path, name)),
            H5Dclose);
  if (total > 0)
    Check(H5Dwrite(ds.get(), type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data),
          "write dataset " + Join(path, name), 0);
}

template <typename T>
std::vector<T> ReadDataset(hid_t group, const std::string& path, const std::string& name,
                           hid_t mem_type, std::vector<hsize_t>& dims) {
  if (H5Lexists(group, name.c_str(), H5P_DEFAULT) <= 0)
    throw InputError(fmt::format("HDF5 dataset {} is missing", Join(path, name)));
  Handle ds(Check(H5Dopen2(group, name.c_str(), H5P_DEFAULT), "open " + Join(path, name)),
            H5Dclose);
  Handle space(Check(H5Dget_space(ds.get()), "H5Dget_space"), H5Sclose);
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0 || rank > 2)
    throw InputError(fmt::format("HDF5 dataset {}: rank {} not supported", Join(path, name), rank));
  dims.assign(static_cast<std::size_t>(rank), 0);
  H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  hsize_t total = 1;
  for (auto d : dims) total *= d;
  std::vector<T> out(total);
  if (total > 0)
    Check(H5Dread(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()),
          "read " + Join(path, name), 0);
  return out;
}

}  // namespace

// ---- Handle
// --------------------------------------------------------------------------------------

Handle& Handle::operator=(Handle&& o) noexcept {
  if (this != &o) {
    reset();
    id_ = o.id_;
    close_ = o.close_;
    o.id_ = H5I_INVALID_HID;
  }
  return *this;
}

void Handle::reset() {
  if (id_ >= 0 && close_) close_(id_);
  id_ = H5I_INVALID_HID;
}

// ---- Group
// ---------------------------------------------------------------------------------------

Group Group::create_group(const std::string& name) const {
  Handle gcpl = OrderedGroupProps(H5P_GROUP_CREATE);
  return Group(Handle(Check(H5Gcreate2(id(), name.c_str(), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT),
                            "create group " + Join(path_, name)),
                      H5Gclose),
               Join(path_, name));
}

Group Group::open_group(const std::string& name) const {
  if (!has(name)) throw InputError(fmt::format("HDF5 group {} is missing", Join(path_, name)));
  return Group(Handle(Check(H5Gopen2(id(), name.c_str(), H5P_DEFAULT), "open " + Join(path_, name)),
                      H5Gclose),
               Join(path_, name));
}

bool Group::has(const std::string& name) const {
  return H5Lexists(id(), name.c_str(), H5P_DEFAULT) > 0;
}

std::vector<std::string> Group::children() const {
  H5G_info_t info;
  Check(H5Gget_info(id(), &info), "H5Gget_info", 0);
  // Creation order where the file tracks it, else name order.
  unsigned crt_flags = 0;
  Handle gcpl(H5Gget_create_plist(id()), H5Pclose);
  if (gcpl) H5Pget_link_creation_order(gcpl.get(), &crt_flags);
  const H5_index_t index = (crt_flags & H5P_CRT_ORDER_INDEXED) ? H5_INDEX_CRT_ORDER : H5_INDEX_NAME;
  std::vector<std::string> names;
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    const ssize_t n = H5Lget_name_by_idx(id(), ".", index, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
    if (n < 0) continue;
    std::string name(static_cast<std::size_t>(n), '\0');
    H5Lget_name_by_idx(id(), ".", index, H5_ITER_INC, i, name.data(), name.size() + 1, H5P_DEFAULT);
    names.push_back(name);
  }
  return names;
}

void Group::write(const std::string& name, const std::vector<double>& values) const {
  WriteDataset(id(), path_, name, H5T_NATIVE_DOUBLE, values.data(), {values.size()});
}

void Group::write(const std::string& name, const std::vector<std::int64_t>& values) const {
  WriteDataset(id(), path_, name, H5T_NATIVE_INT64, values.data(), {values.size()});
}

void Group::write_matrix(const std::string& name, const std::vector<double>& values,
                         std::size_t rows, std::size_t cols) const {
  if (values.size() != rows * cols)
    throw RunError(fmt::format("HDF5 write {}: {} values for a {}x{} matrix", Join(path_, name),
                               values.size(), rows, cols));
  WriteDataset(id(), path_, name, H5T_NATIVE_DOUBLE, values.data(), {rows, cols});
}

void Group::write_string(const std::string& name, const std::string& text) const {
  Handle type = Utf8StringType();
  Handle space(Check(H5Screate(H5S_SCALAR), "H5Screate"), H5Sclose);
  Handle ds(Check(H5Dcreate2(id(), name.c_str(), type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT,
                             H5P_DEFAULT),
                  "create dataset " + Join(path_, name)),
            H5Dclose);
  const char* p = text.c_str();
  Check(H5Dwrite(ds.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, &p),
        "write " + Join(path_, name), 0);
}

std::vector<double> Group::read_doubles(const std::string& name) const {
  std::vector<hsize_t> dims;
  auto v = ReadDataset<double>(id(), path_, name, H5T_NATIVE_DOUBLE, dims);
  if (dims.size() != 1)
    throw InputError(fmt::format("HDF5 dataset {} must be one-dimensional", Join(path_, name)));
  return v;
}

std::vector<std::int64_t> Group::read_int64(const std::string& name) const {
  std::vector<hsize_t> dims;
  auto v = ReadDataset<std::int64_t>(id(), path_, name, H5T_NATIVE_INT64, dims);
  if (dims.size() != 1)
    throw InputError(fmt::format("HDF5 dataset {} must be one-dimensional", Join(path_, name)));
  return v;
}

std::vector<double> Group::read_matrix(const std::string& name, std::size_t& rows,
                                       std::size_t& cols) const {
  std::vector<hsize_t> dims;
  auto v = ReadDataset<double>(id(), path_, name, H5T_NATIVE_DOUBLE, dims);
  rows = dims.empty() ? 0 : dims[0];
  cols = dims.size() == 2 ? dims[1] : 1;
  return v;
}

std::string Group::read_string(const std::string& name) const {
  if (!has(name)) throw InputError(fmt::format("HDF5 dataset {} is missing", Join(path_, name)));
  Handle ds(Check(H5Dopen2(id(), name.c_str(), H5P_DEFAULT), "open " + Join(path_, name)),
            H5Dclose);
  Handle type = Utf8StringType();
  char* p = nullptr;
  Check(H5Dread(ds.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, &p),
        "read " + Join(path_, name), 0);
  std::string s = p ? p : "";
  Handle space(H5Dget_space(ds.get()), H5Sclose);
  H5Dvlen_reclaim(type.get(), space.get(), H5P_DEFAULT, &p);
  return s;
}

void Group::set_attr(const std::string& key, const std::string& value,
                     const std::string& object) const {
  Handle obj = OpenObject(id(), object);
  if (H5Aexists(obj.get(), key.c_str()) > 0) H5Adelete(obj.get(), key.c_str());
  Handle type = Utf8StringType();
  Handle space(Check(H5Screate(H5S_SCALAR), "H5Screate"), H5Sclose);
  Handle attr(
      Check(H5Acreate2(obj.get(), key.c_str(), type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
            "create attribute " + key),
      H5Aclose);
  const char* p = value.c_str();
  Check(H5Awrite(attr.get(), type.get(), &p), "write attribute " + key, 0);
}

void Group::set_attr(const std::string& key, double value, const std::string& object) const {
  Handle obj = OpenObject(id(), object);
  if (H5Aexists(obj.get(), key.c_str()) > 0) H5Adelete(obj.get(), key.c_str());
  Handle space(Check(H5Screate(H5S_SCALAR), "H5Screate"), H5Sclose);
  Handle attr(Check(H5Acreate2(obj.get(), key.c_str(), H5T_NATIVE_DOUBLE, space.get(), H5P_DEFAULT,
                               H5P_DEFAULT),
                    "create attribute " + key),
              H5Aclose);
  Check(H5Awrite(attr.get(), H5T_NATIVE_DOUBLE, &value), "write attribute " + key, 0);
}

namespace {
struct AttrVisit {
  std::map<std::string, std::string>* strings = nullptr;
  std::map<std::string, double>* doubles = nullptr;
};

herr_t VisitAttr(hid_t obj, const char* name, const H5A_info_t*, void* data) {
  auto* visit = static_cast<AttrVisit*>(data);
  Handle attr(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose);
  if (!attr) return 0;
  Handle type(H5Aget_type(attr.get()), H5Tclose);
  const H5T_class_t cls = H5Tget_class(type.get());
  if (cls == H5T_STRING && visit->strings) {
    Handle mem = Utf8StringType();
    char* p = nullptr;
    if (H5Aread(attr.get(), mem.get(), &p) >= 0 && p) {
      (*visit->strings)[name] = p;
      Handle space(H5Aget_space(attr.get()), H5Sclose);
      H5Dvlen_reclaim(mem.get(), space.get(), H5P_DEFAULT, &p);
    }
  } else if ((cls == H5T_FLOAT || cls == H5T_INTEGER) && visit->doubles) {
    double v = 0;
    if (H5Aread(attr.get(), H5T_NATIVE_DOUBLE, &v) >= 0) (*visit->doubles)[name] = v;
  }
  return 0;
}
}  // namespace

std::map<std::string, std::string> Group::string_attrs(const std::string& object) const {
  std::map<std::string, std::string> out;
  Handle obj = OpenObject(id(), object);
  AttrVisit visit{&out, nullptr};
  H5Aiterate2(obj.get(), H5_INDEX_NAME, H5_ITER_INC, nullptr, VisitAttr, &visit);
  return out;
}

std::map<std::string, double> Group::double_attrs(const std::string& object) const {
  std::map<std::string, double> out;
  Handle obj = OpenObject(id(), object);
  AttrVisit visit{nullptr, &out};
  H5Aiterate2(obj.get(), H5_INDEX_NAME, H5_ITER_INC, nullptr, VisitAttr, &visit);
  return out;
}

std::optional<std::string> Group::string_attr(const std::string& key,
                                              const std::string& object) const {
  auto all = string_attrs(object);
  auto it = all.find(key);
  if (it == all.end()) return std::nullopt;
  return it->second;
}

std::optional<double> Group::double_attr(const std::string& key, const std::string& object) const {
  auto all = double_attrs(object);
  auto it = all.find(key);
  if (it == all.end()) return std::nullopt;
  return it->second;
}

// ---- H5File
// --------------------------------------------------------------------------------------

H5File H5File::Create(const std::filesystem::path& path) {
  SilenceThisThread();
  H5File f;
  f.path_ = path;
  f.temp_path_ = TempPathFor(path);
  Handle fcpl = OrderedGroupProps(H5P_FILE_CREATE);
  // Closing the file closes every object still open in it, so commit() can rename at once.
  Handle fapl(Check(H5Pcreate(H5P_FILE_ACCESS), "H5Pcreate"), H5Pclose);
  Check(H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_STRONG), "H5Pset_fclose_degree", 0);
  const hid_t id = H5Fcreate(f.temp_path_.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get());
  if (id < 0) throw RunError(fmt::format("{}: cannot create file", path.string()));
  f.file_ = Handle(id, H5Fclose);
  return f;
}

H5File H5File::Open(const std::filesystem::path& path) {
  SilenceThisThread();
  if (!PathExists(path)) throw InputError(fmt::format("{}: no such file", path.string()));
  if (H5Fis_hdf5(path.c_str()) <= 0)
    throw InputError(fmt::format("{}: not an HDF5 file", path.string()));
  H5File f;
  f.path_ = path;
  const hid_t id = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (id < 0) throw InputError(fmt::format("{}: cannot open HDF5 file", path.string()));
  f.file_ = Handle(id, H5Fclose);
  f.committed_ = true;
  return f;
}

H5File::~H5File() {
  if (!committed_ && !temp_path_.empty()) {
    file_.reset();
    std::error_code ec;
    std::filesystem::remove(temp_path_, ec);
  }
}

Group H5File::root() const {
  return Group(Handle(Check(H5Gopen2(file_.get(), "/", H5P_DEFAULT), "open /"), H5Gclose), "/");
}

void H5File::commit() {
  if (committed_) return;
  Check(H5Fflush(file_.get(), H5F_SCOPE_GLOBAL), "flush " + path_.string(), 0);
  file_.reset();
  CommitTempFile(temp_path_, path_);
  committed_ = true;
}

}  // namespace silotwin::h5
