// Snapshots open in VTK's own readers: vtkHDFReader reads the grains of each snapshot file, and
// (with python3-paraview) the Xdmf3 reader reads the XDMF series with its time steps and the
// piston. The values seen by the reader must be the values written.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <map>
#include <memory>
#include <sstream>

#include "silotwin/core/hdf5.hpp"
#include "silotwin/twin/snapshot.hpp"

namespace silotwin::twin {
namespace {

GrainFrame MakeFrame(std::size_t n, double t) {
  GrainFrame f;
  f.time_s = t;
  for (std::size_t i = 0; i < n; ++i) {
    const double k = static_cast<double>(i);
    f.position.insert(f.position.end(), {1e-3 * k, 2e-3, 0.5e-3 + 1e-3 * k + t});
    f.velocity.insert(f.velocity.end(), {0.0, 0.0, -0.1 * k});
    f.radius.push_back(0.5e-3 + 1e-5 * k);
    f.id.push_back(static_cast<std::int64_t>(100 + i));
    f.contacts.push_back(static_cast<std::int64_t>(i % 7));
  }
  f.piston = GrainFrame::Piston{0.02 + t, -0.01, 0.0095};
  return f;
}

// Runs the reader script and parses its `key value` lines.
std::map<std::string, std::string> ReadWithVtk(const std::filesystem::path& h5,
                                               const std::filesystem::path& xdmf) {
  const std::string python =
      std::filesystem::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  const std::string cmd = python + " " SILOTWIN_SOURCE_DIR "/tests/twin/read_snapshot.py " +
                          h5.string() + " " + xdmf.string() + " 2>&1";
  std::unique_ptr<FILE, int (*)(FILE*)> pipe(popen(cmd.c_str(), "r"), pclose);
  std::map<std::string, std::string> out;
  std::array<char, 512> line{};
  std::string all;
  while (pipe && fgets(line.data(), line.size(), pipe.get())) {
    all += line.data();
    std::istringstream ss(line.data());
    std::string key, value;
    ss >> key;
    std::getline(ss >> std::ws, value);
    out[key] = value;
  }
  out["_all"] = all;
  return out;
}

TEST(Snapshot, VtkReadersSeeTheGrainsAndPiston) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("silotwin_snapshot_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  SnapshotWriter writer(dir / "run.xdmf");
  writer.write(MakeFrame(5, 0.0));
  writer.write(MakeFrame(4, 0.01));  // grains leave between snapshots: sizes differ
  ASSERT_EQ(writer.count(), 2u);
  const auto first = writer.folder() / "snap_000000.h5";
  ASSERT_TRUE(std::filesystem::exists(first));

  // Our own reader first: time and the piston face.
  const h5::H5File f = h5::H5File::Open(writer.folder() / "snap_000001.h5");
  EXPECT_EQ(f.root().double_attr("time_s").value_or(-1), 0.01);
  EXPECT_DOUBLE_EQ(f.root().open_group("piston").read_doubles("z_m").at(0), 0.03);

  const auto seen = ReadWithVtk(first, writer.xdmf_path());
  ASSERT_TRUE(seen.count("hdf_points")) << seen.at("_all");
  EXPECT_EQ(seen.at("hdf_points"), "5");
  EXPECT_EQ(seen.at("hdf_cells"), "5");
  EXPECT_DOUBLE_EQ(std::stod(seen.at("hdf_point2_z")), 2.5e-3);
  EXPECT_DOUBLE_EQ(std::stod(seen.at("hdf_velocity2_z")), -0.2);
  EXPECT_DOUBLE_EQ(std::stod(seen.at("hdf_radius1")), 0.51e-3);
  EXPECT_EQ(seen.at("hdf_contacts3"), "3");
  if (seen.count("xdmf") && seen.at("xdmf") == "unavailable") {
    std::filesystem::remove_all(dir);
    GTEST_SKIP() << "python3-paraview is not installed: the XDMF half of this test needs its "
                    "Xdmf3 reader";
  }
  ASSERT_TRUE(seen.count("xdmf_times")) << seen.at("_all");
  EXPECT_EQ(seen.at("xdmf_times"), "2");
  EXPECT_EQ(seen.at("xdmf_points"), "5");
  EXPECT_EQ(seen.at("xdmf_cells"), "5");  // a vertex per grain, so ParaView draws them
  EXPECT_DOUBLE_EQ(std::stod(seen.at("xdmf_velocity2_z")), -0.2);
  EXPECT_EQ(seen.at("xdmf_piston_points"), std::to_string(kPistonFaceVertices));
  EXPECT_DOUBLE_EQ(std::stod(seen.at("xdmf_piston_z")), 0.02);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace silotwin::twin
