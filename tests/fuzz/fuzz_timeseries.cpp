// Fuzzes the time-series reader. Raw bytes would mostly exercise libhdf5's own parser (not ours),
// so this target is structure-aware: the bytes drive the construction of a real HDF5 file — groups,
// datasets of random type, rank and length, attributes of random type, files, missing pieces — and
// ReadRuns must either load it or refuse it with an InputError.
#include <hdf5.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "silotwin/core/error.hpp"
#include "silotwin/core/hdf5.hpp"
#include "silotwin/core/timeseries.hpp"

namespace {

class Bytes {
 public:
  Bytes(const std::uint8_t* d, std::size_t n) : d_(d), n_(n) {}
  bool empty() const { return i_ >= n_; }
  std::uint8_t next() { return i_ < n_ ? d_[i_++] : 0; }
  std::string name() {
    static const char* kNames[] = {"t_s", "h_mm",  "Q_per_s",         "columns", "files", "kind",
                                   "run", "units", "experiment.toml", "x",       "",      "a/b"};
    return kNames[next() % 12];
  }

 private:
  const std::uint8_t* d_;
  std::size_t n_;
  std::size_t i_ = 0;
};

void Build(Bytes& in, hid_t group, int depth) {
  const int items = in.next() % 6;
  for (int k = 0; k < items && !in.empty(); ++k) {
    const std::string name = in.name();
    if (name.empty() || name.find('/') != std::string::npos) continue;
    if (H5Lexists(group, name.c_str(), H5P_DEFAULT) > 0) continue;
    switch (in.next() % 5) {
      case 0:
        if (depth < 3) {
          const hid_t g = H5Gcreate2(group, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
          if (g >= 0) {
            Build(in, g, depth + 1);
            H5Gclose(g);
          }
        }
        break;
      case 1:
      case 2: {  // numeric dataset: double or int, rank 1 or 2, random length
        const hsize_t dims[2] = {static_cast<hsize_t>(in.next() % 9),
                                 static_cast<hsize_t>(1 + in.next() % 3)};
        const int rank = 1 + (in.next() % 4 == 0);
        const hid_t type = in.next() % 3 == 0 ? H5T_NATIVE_INT : H5T_NATIVE_DOUBLE;
        const hid_t space = H5Screate_simple(rank, dims, nullptr);
        const hid_t ds =
            H5Dcreate2(group, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        if (ds >= 0) {
          std::vector<double> v(dims[0] * dims[1]);
          for (auto& x : v) x = static_cast<double>(static_cast<std::int8_t>(in.next()));
          if (!v.empty()) H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
          H5Dclose(ds);
        }
        H5Sclose(space);
        break;
      }
      case 3: {  // string attribute on this group
        const hid_t type = H5Tcopy(H5T_C_S1);
        H5Tset_size(type, H5T_VARIABLE);
        const hid_t space = H5Screate(H5S_SCALAR);
        if (H5Aexists(group, name.c_str()) <= 0) {
          const hid_t a = H5Acreate2(group, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
          const char* value = in.next() % 2 ? "timeseries" : "measurement";
          if (a >= 0) {
            H5Awrite(a, type, &value);
            H5Aclose(a);
          }
        }
        H5Sclose(space);
        H5Tclose(type);
        break;
      }
      case 4: {  // string dataset (a verbatim file) or a numeric attribute
        silotwin::h5::Group g(silotwin::h5::Handle(H5Gopen2(group, ".", H5P_DEFAULT), H5Gclose),
                              "/");
        try {
          if (in.next() % 2)
            g.write_string(name, "[silo]\n");
          else
            g.set_attr(name, static_cast<double>(in.next()));
        } catch (const silotwin::RunError&) {
        }
        break;
      }
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path kFile =
      std::filesystem::temp_directory_path() / ("fuzz_ts_" + std::to_string(getpid()) + ".h5");
  Bytes in(data, size);
  {
    // A plain H5Fcreate, not h5::H5File::Create: its atomic commit fsyncs, which would cap the
    // fuzzer at ~20 inputs/s, and the writer is not what is fuzzed here.
    const silotwin::h5::Handle file(
        H5Fcreate(kFile.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose);
    if (!file) return 0;
    const silotwin::h5::Group root(
        silotwin::h5::Handle(H5Gopen2(file.get(), "/", H5P_DEFAULT), H5Gclose), "/");
    if (in.next() % 4) root.set_attr("silotwin_format", "timeseries");
    Build(in, root.id(), 0);
  }
  try {
    const auto runs = silotwin::ReadRuns(kFile);
    for (const auto& run : runs) run.validate();  // what was accepted must be consistent
  } catch (const silotwin::InputError&) {
  }
  return 0;
}
