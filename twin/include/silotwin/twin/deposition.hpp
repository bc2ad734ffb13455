// A poured packing without the pour: sequential deposition ("drop and roll", Visscher & Bolsterli,
// Nature 239, 504, 1972) of spheres into a vertical tube closed by a flat base.
//
// Each sphere is dropped at a uniformly random point of the tube's cross-section from above
// everything placed so far. It falls until it touches something, then rolls over what it touches
// along the steepest descent the contacts allow (on one grain: down a meridian; on two: around the
// axis through them; against the wall: along the wall), and stops when it
//   * touches the base (a horizontal plane carries it alone), or
//   * rests on three supports (grains or the wall) whose contact normals hold gravity in their
//     cone (every contact force compressive), or on two at the lowest point their contacts allow
//     while both forces are compressive.
// A support whose force would turn tensile is left, and the sphere rolls on the others or falls
// again. Placed spheres never move, so the packing is built in one pass: O(N) with a cell grid.
//
// What comes out is a random packing with every sphere in contact and none overlapping (to
// rounding), about 0.58 of the volume away from the walls for equal spheres, as poured glass
// beads: DEM then only has to load its contacts (a few collision times of the column), not drop a
// loose lattice by its excess height. Deterministic for a given seed and radius sequence.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "silotwin/dem/packing.hpp"

namespace silotwin::twin {

struct DepositionStats {
  std::size_t on_base = 0;        // resting on the base
  std::size_t on_three = 0;       // on three supports (grains or the wall)
  std::size_t on_two = 0;         // at a stable lowest point of two supports
  std::size_t stage_limited = 0;  // left where they were after kMaxStages rolls (none seen)
};

// Deposits spheres of the given radii (in that order) into a tube of radius `tube_radius_m` whose
// base is the plane z = 0; returns their centres and radii. InputError if a sphere is wider than
// the tube.
std::vector<dem::PackedSphere> DepositSpheres(double tube_radius_m, std::span<const double> radii_m,
                                              std::uint64_t seed, DepositionStats* stats = nullptr);

}  // namespace silotwin::twin
