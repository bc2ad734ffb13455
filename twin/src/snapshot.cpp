#include "silotwin/twin/snapshot.hpp"

#include <cmath>

#include <fmt/format.h>

#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"
#include "silotwin/core/hdf5.hpp"

namespace silotwin::twin {

namespace {

// VTKHDF 1.0 header: attributes Version = [1, 0] and Type = "UnstructuredGrid" (a fixed-length
// ASCII string, which is what vtkHDFReader expects).
void WriteVtkHdfHeader(hid_t group) {
  const std::int64_t version[2] = {1, 0};
  const hsize_t two = 2;
  h5::Handle space(H5Screate_simple(1, &two, nullptr), H5Sclose);
  h5::Handle attr(
      H5Acreate2(group, "Version", H5T_STD_I64LE, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (!attr || H5Awrite(attr.get(), H5T_NATIVE_INT64, version) < 0)
    throw RunError("snapshot: cannot write the VTKHDF Version attribute");
  const std::string type = "UnstructuredGrid";
  h5::Handle str(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(str.get(), type.size());
  H5Tset_strpad(str.get(), H5T_STR_NULLPAD);
  h5::Handle scalar(H5Screate(H5S_SCALAR), H5Sclose);
  h5::Handle tattr(H5Acreate2(group, "Type", str.get(), scalar.get(), H5P_DEFAULT, H5P_DEFAULT),
                   H5Aclose);
  if (!tattr || H5Awrite(tattr.get(), str.get(), type.c_str()) < 0)
    throw RunError("snapshot: cannot write the VTKHDF Type attribute");
}

// Cell types as unsigned bytes: every cell a VTK_VERTEX (1).
void WriteVertexTypes(hid_t group, std::size_t n) {
  const std::vector<std::uint8_t> types(n, 1);
  const hsize_t dims = n;
  h5::Handle space(H5Screate_simple(1, &dims, nullptr), H5Sclose);
  h5::Handle set(
      H5Dcreate2(group, "Types", H5T_STD_U8LE, space.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
      H5Dclose);
  if (!set ||
      H5Dwrite(set.get(), H5T_NATIVE_UINT8, H5S_ALL, H5S_ALL, H5P_DEFAULT, types.data()) < 0)
    throw RunError("snapshot: cannot write the VTKHDF Types dataset");
}

}  // namespace

SnapshotWriter::SnapshotWriter(std::filesystem::path xdmf_path)
    : xdmf_path_(std::move(xdmf_path)) {}

std::filesystem::path SnapshotWriter::folder() const {
  std::filesystem::path f = xdmf_path_;
  f.replace_extension(".snapshots");
  return f;
}

std::string SnapshotWriter::file_name(std::size_t index) const {
  return fmt::format("snap_{:06d}.h5", index);
}

void SnapshotWriter::write(const GrainFrame& frame) {
  const std::size_t n = frame.size();
  if (frame.position.size() != 3 * n || frame.velocity.size() != 3 * n || frame.id.size() != n ||
      frame.contacts.size() != n)
    throw RunError("snapshot: grain arrays of unequal length");
  std::filesystem::create_directories(folder());
  const std::filesystem::path file = folder() / file_name(entries_.size());
  h5::H5File h5 = h5::H5File::Create(file);
  const h5::Group root = h5.root();
  root.set_attr("time_s", frame.time_s);
  // The grains as a VTKHDF unstructured grid of vertex cells: VTK's and ParaView's own vtkHDFReader
  // read this file directly, and the XDMF below points at the same datasets.
  const h5::Group vtk = root.create_group("VTKHDF");
  WriteVtkHdfHeader(vtk.id());
  const auto count = static_cast<std::int64_t>(n);
  vtk.write("NumberOfPoints", std::vector<std::int64_t>{count});
  vtk.write("NumberOfCells", std::vector<std::int64_t>{count});
  vtk.write("NumberOfConnectivityIds", std::vector<std::int64_t>{count});
  vtk.write_matrix("Points", frame.position, n, 3);
  vtk.set_attr("units", "m", "Points");
  std::vector<std::int64_t> ids(n), offsets(n + 1);
  for (std::size_t i = 0; i < n; ++i) ids[i] = static_cast<std::int64_t>(i);
  for (std::size_t i = 0; i <= n; ++i) offsets[i] = static_cast<std::int64_t>(i);
  vtk.write("Connectivity", ids);
  vtk.write("Offsets", offsets);
  WriteVertexTypes(vtk.id(), n);
  const h5::Group data = vtk.create_group("PointData");
  data.write_matrix("velocity", frame.velocity, n, 3);
  data.set_attr("units", "m/s", "velocity");
  data.write("radius", frame.radius);
  data.set_attr("units", "m", "radius");
  data.write("id", frame.id);
  data.write("contacts", frame.contacts);
  if (frame.piston) {
    const h5::Group piston = root.create_group("piston");
    std::vector<double> face;
    face.reserve(3 * kPistonFaceVertices);
    for (int k = 0; k < kPistonFaceVertices; ++k) {
      const double a = 2 * kPi * k / kPistonFaceVertices;
      face.insert(face.end(), {frame.piston->radius_m * std::cos(a),
                               frame.piston->radius_m * std::sin(a), frame.piston->z_m});
    }
    piston.write_matrix("face", face, kPistonFaceVertices, 3);
    piston.set_attr("units", "m", "face");
    piston.write("z_m", std::vector<double>{frame.piston->z_m});
    piston.write("velocity_m_s", std::vector<double>{frame.piston->velocity_m_s});
  }
  h5.commit();
  entries_.push_back({frame.time_s, n, frame.piston.has_value()});
  write_xdmf();
}

void SnapshotWriter::write_xdmf() const {
  const std::string dir = folder().filename().string();
  std::string x =
      "<?xml version=\"1.0\" ?>\n"
      "<Xdmf Version=\"3.0\" xmlns:xi=\"http://www.w3.org/2001/XInclude\">\n"
      "  <Domain>\n"
      "    <Grid Name=\"silo\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (std::size_t i = 0; i < entries_.size(); ++i) {
    const Entry& e = entries_[i];
    const std::string h5 = dir + "/" + file_name(i);
    auto item = [&](const std::string& dims, const std::string& type, int precision,
                    const std::string& path) {
      return fmt::format(
          "<DataItem Dimensions=\"{}\" NumberType=\"{}\" Precision=\"{}\" Format=\"HDF\">{}:{}"
          "</DataItem>",
          dims, type, precision, h5, path);
    };
    x += fmt::format(
        "      <Grid Name=\"t{}\" GridType=\"Collection\" CollectionType=\"Spatial\">\n"
        "        <Time Value=\"{:.9g}\"/>\n",
        i, e.time_s);
    x += fmt::format(
        "        <Grid Name=\"grains\" GridType=\"Uniform\">\n"
        "          <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"{0}\" "
        "NodesPerElement=\"1\">{2}</Topology>\n"
        "          <Geometry GeometryType=\"XYZ\">{1}</Geometry>\n",
        e.grains, item(fmt::format("{} 3", e.grains), "Float", 8, "/VTKHDF/Points"),
        item(std::to_string(e.grains), "Int", 8, "/VTKHDF/Connectivity"));
    x += fmt::format(
        "          <Attribute Name=\"velocity\" AttributeType=\"Vector\" Center=\"Node\">"
        "{}</Attribute>\n",
        item(fmt::format("{} 3", e.grains), "Float", 8, "/VTKHDF/PointData/velocity"));
    for (const char* name : {"radius"})
      x += fmt::format(
          "          <Attribute Name=\"{}\" AttributeType=\"Scalar\" Center=\"Node\">"
          "{}</Attribute>\n",
          name,
          item(std::to_string(e.grains), "Float", 8, std::string("/VTKHDF/PointData/") + name));
    for (const char* name : {"id", "contacts"})
      x += fmt::format(
          "          <Attribute Name=\"{}\" AttributeType=\"Scalar\" Center=\"Node\">"
          "{}</Attribute>\n",
          name, item(std::to_string(e.grains), "Int", 8, std::string("/VTKHDF/PointData/") + name));
    x += "        </Grid>\n";
    if (e.piston) {
      std::string ring;
      for (int k = 0; k < kPistonFaceVertices; ++k) ring += fmt::format("{} ", k);
      x += fmt::format(
          "        <Grid Name=\"piston\" GridType=\"Uniform\">\n"
          "          <Topology TopologyType=\"Polygon\" NumberOfElements=\"1\" "
          "NodesPerElement=\"{0}\">\n"
          "            <DataItem Dimensions=\"1 {0}\" NumberType=\"Int\" Format=\"XML\">{1}"
          "</DataItem>\n"
          "          </Topology>\n"
          "          <Geometry GeometryType=\"XYZ\">{2}</Geometry>\n"
          "        </Grid>\n",
          kPistonFaceVertices, ring,
          item(fmt::format("{} 3", kPistonFaceVertices), "Float", 8, "/piston/face"));
    }
    x += "      </Grid>\n";
  }
  x += "    </Grid>\n  </Domain>\n</Xdmf>\n";
  WriteFileAtomically(xdmf_path_, x);
}

}  // namespace silotwin::twin
