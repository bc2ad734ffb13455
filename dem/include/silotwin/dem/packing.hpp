// Plain-text packings: one sphere per line, "x y z r" in metres, whitespace separated — what other
// DEM codes export (LIGGGHTS `write_dump ... custom x y z radius` without its header). Lines that
// are empty or start with '#' are skipped. Any other malformed line is an InputError naming the
// file and line and the rule.
#pragma once

#include <filesystem>
#include <vector>

#include "silotwin/dem/vec3.hpp"

namespace silotwin::dem {

struct PackedSphere {
  Vec3 position;
  double radius_m;
};

std::vector<PackedSphere> ReadPacking(const std::filesystem::path& file);
// Atomic write, 17 significant digits (round-trips doubles exactly).
void WritePacking(const std::filesystem::path& file, const std::vector<PackedSphere>& spheres);

}  // namespace silotwin::dem
