// A silotwin snapshot (RUN.snapshots/snap_NNNNNN.h5, twin/snapshot.hpp) as a LIGGGHTS data file:
// the grains' positions, diameters, density and velocities, in a box around a tube of the given
// radius from below the base to above the piston. Prints one line: "grains=N piston_z_m=Z
// piston_v_m_s=V" (the piston's face, for the LIGGGHTS input to place its mesh).
//   full_size_liggghts_data SNAPSHOT.h5 OUT.data --density 2500 --tube-radius 0.02
#include <cstdio>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <fmt/os.h>
#include <CLI/CLI.hpp>

#include "silotwin/core/hdf5.hpp"

int main(int argc, char** argv) {
  CLI::App app{"silotwin snapshot -> LIGGGHTS data file"};
  std::string snapshot, out;
  double density = 2500, tube_radius = 0.02;
  app.add_option("snapshot", snapshot, "snapshot file (VTKHDF)")->required();
  app.add_option("out", out, "LIGGGHTS data file to write")->required();
  app.add_option("--density", density, "grain density, kg/m^3");
  app.add_option("--tube-radius", tube_radius, "tube radius, m");
  CLI11_PARSE(app, argc, argv);

  const auto f = silotwin::h5::H5File::Open(snapshot);
  const auto vtk = f.root().open_group("VTKHDF");
  std::size_t rows = 0, cols = 0;
  const std::vector<double> x = vtk.read_matrix("Points", rows, cols);
  const auto data = vtk.open_group("PointData");
  const std::vector<double> v = data.read_matrix("velocity", rows, cols);
  const std::vector<double> r = data.read_doubles("radius");
  const auto piston = f.root().open_group("piston");
  const double zp = piston.read_doubles("z_m").at(0),
               vp = piston.read_doubles("velocity_m_s").at(0);

  const double half = tube_radius + 1.5e-3;
  auto file = fmt::output_file(out);
  file.print("LIGGGHTS data file from silotwin snapshot {}\n\n{} atoms\n1 atom types\n\n", snapshot,
             r.size());
  file.print("{:.9g} {:.9g} xlo xhi\n{:.9g} {:.9g} ylo yhi\n{:.9g} {:.9g} zlo zhi\n\nAtoms\n\n",
             -half, half, -half, half, -0.02, zp + 0.03);
  for (std::size_t i = 0; i < r.size(); ++i)  // atom-ID type diameter density x y z
    file.print("{} 1 {:.17g} {:.17g} {:.17g} {:.17g} {:.17g}\n", i + 1, 2 * r[i], density, x[3 * i],
               x[3 * i + 1], x[3 * i + 2]);
  file.print("\nVelocities\n\n");
  for (std::size_t i = 0; i < r.size(); ++i)  // atom-ID vx vy vz wx wy wz
    file.print("{} {:.17g} {:.17g} {:.17g} 0 0 0\n", i + 1, v[3 * i], v[3 * i + 1], v[3 * i + 2]);
  file.close();
  std::printf("grains=%zu piston_z_m=%.17g piston_v_m_s=%.17g\n", r.size(), zp, vp);
  return 0;
}
