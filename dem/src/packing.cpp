#include "silotwin/dem/packing.hpp"

#include <cmath>
#include <fstream>
#include <sstream>
#include <string>

#include <fmt/format.h>

#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::dem {

std::vector<PackedSphere> ReadPacking(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw InputError(fmt::format("{}: cannot open the packing file", file.string()));
  std::vector<PackedSphere> spheres;
  std::string line;
  for (std::size_t line_no = 1; std::getline(in, line); ++line_no) {
    const auto first = line.find_first_not_of(" \t\r");
    if (first == std::string::npos || line[first] == '#') continue;
    std::istringstream fields(line);
    double v[4];
    for (int k = 0; k < 4; ++k) {
      if (!(fields >> v[k]))
        throw InputError(fmt::format("{}:{}: expected 4 numbers \"x y z r\" (metres), got \"{}\"",
                                     file.string(), line_no, line));
      if (!std::isfinite(v[k]))
        throw InputError(
            fmt::format("{}:{}: value {} is not finite", file.string(), line_no, k + 1));
    }
    std::string extra;
    if (fields >> extra)
      throw InputError(fmt::format("{}:{}: more than 4 values on the line (\"{}\")", file.string(),
                                   line_no, extra));
    if (v[3] <= 0)
      throw InputError(
          fmt::format("{}:{}: radius r = {} must be > 0", file.string(), line_no, v[3]));
    spheres.push_back({{v[0], v[1], v[2]}, v[3]});
  }
  if (spheres.empty())
    throw InputError(fmt::format("{}: no spheres in the packing", file.string()));
  return spheres;
}

void WritePacking(const std::filesystem::path& file, const std::vector<PackedSphere>& spheres) {
  std::string text = "# x y z r (m)\n";
  for (const auto& s : spheres)
    text += fmt::format("{:.17g} {:.17g} {:.17g} {:.17g}\n", s.position.x, s.position.y,
                        s.position.z, s.radius_m);
  WriteFileAtomically(file, text);
}

}  // namespace silotwin::dem
