// Snapshots of the grains and the piston: one HDF5 file per snapshot under a folder, and one XDMF
// file (a temporal collection) beside them that ParaView and VTK open directly.
//
//   RUN.xdmf                       Xdmf 3 temporal collection; one spatial collection per snapshot
//   RUN.snapshots/snap_NNNNNN.h5   the grains as a VTKHDF 1.0 unstructured grid of vertex cells:
//                                  /VTKHDF/Points (N x 3, m), /VTKHDF/PointData/{velocity (N x 3,
//                                  m/s), radius (m), id, contacts}; the piston face as
//                                  /piston/{face (K x 3, m), z_m, velocity_m_s}; attribute time_s
// So the same file opens with VTK's vtkHDFReader (ParaView's "VTKHDF" reader) as well as through
// the XDMF file (ParaView's Xdmf3 readers), which adds the time axis and the piston. Every file is
// written atomically, and the XDMF is rewritten after each snapshot, so an interrupted run leaves a
// valid series of everything written so far.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace silotwin::twin {

struct GrainFrame {
  double time_s = 0;
  std::vector<double> position;  // x0 y0 z0 x1 ..., m
  std::vector<double> velocity;  // m/s
  std::vector<double> radius;    // m
  std::vector<std::int64_t> id;
  std::vector<std::int64_t> contacts;  // contacts per grain (grains and walls)
  // The piston face as a horizontal disk, if a piston is in the scene.
  struct Piston {
    double z_m = 0, velocity_m_s = 0, radius_m = 0;
  };
  std::optional<Piston> piston;
  std::size_t size() const { return radius.size(); }
};

class SnapshotWriter {
 public:
  // `xdmf_path` is RUN.xdmf; the snapshot files go to RUN.snapshots/ beside it. A resumed run
  // restores the entries of the interrupted one and continues the series.
  explicit SnapshotWriter(std::filesystem::path xdmf_path);
  void write(const GrainFrame& frame);
  std::size_t count() const { return entries_.size(); }
  const std::filesystem::path& xdmf_path() const { return xdmf_path_; }
  std::filesystem::path folder() const;
  // The snapshot times written so far and their grain counts, to carry over a resume.
  struct Entry {
    double time_s;
    std::size_t grains;
    bool piston;
  };
  const std::vector<Entry>& entries() const { return entries_; }
  void restore(std::vector<Entry> entries) { entries_ = std::move(entries); }

 private:
  std::string file_name(std::size_t index) const;
  void write_xdmf() const;
  std::filesystem::path xdmf_path_;
  std::vector<Entry> entries_;
};

// Points of the piston face polygon used in snapshots (K vertices on its rim).
inline constexpr int kPistonFaceVertices = 48;

}  // namespace silotwin::twin
