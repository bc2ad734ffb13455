// Putting a scene's grains into the tube (FillMethod, or an imported packing) and what follows
// from how they were put there: the speed of their first impacts (for the time step's Hertz
// limit) and how long they must settle at least before the kinetic-energy criterion may end it.
#pragma once

#include <cstddef>
#include <cstdint>

#include "silo.hpp"
#include "silotwin/twin/scene.hpp"

namespace silotwin::twin {

// The fastest impact the fill expects: a lattice's top falls by its excess height over the packed
// column; deposited and imported grains start at rest where they will stay (0.5 m/s at least,
// about what leaves the orifice).
double ExpectedImpactSpeed(const Scene& s);

// Adds the grains to the engine: read from [fill] packing, or placed by [fill] method. InputError
// for a packing from another geometry or grains that do not fit.
void InsertGrains(const Scene& s, Twin& t);

// The settling time before which the kinetic energy criterion does not count, for grains just
// inserted: a lattice must first fall its height (sqrt(2 top / g)); packed grains (deposited or
// imported) only need their contacts loaded, many collision times (kPackedSettleMin_s).
double MinimumSettleTime(const Scene& s, const dem::Engine& e);
// The same from the scene alone, before insertion (the lattice's height for its top).
double ExpectedMinimumSettleTime(const Scene& s);

// The settling aid of a deposited column. Its contacts start unloaded, so under gravity the whole
// column first falls onto the plug and then rings: a 190 mm column of Y = 70 MPa glass rings
// with a period of about 28 ms (its elastic transit), weakly damped at e = 0.95, and its kinetic
// energy passes through the criterion at every turn (measured: 1e-10 J per grain at 14 ms,
// 7e-10 J 2 ms later). So a deposited column settles with a kinetic quench (as in quick-min
// energy minimisation): every kQuenchEvery steps, if the grains move against the net force on
// them (sum (F + m g).v < 0: past the equilibrium, climbing out of it), every velocity is set to
// zero. And it counts as settled only when the kinetic energy stays below the criterion over
// kCalmChecks checks in a row, not at one turning point.
inline constexpr std::uint64_t kQuenchEvery = 100;
inline constexpr std::size_t kCalmChecks = 3;
bool SettlesWithQuench(const Scene& s);
// Quenches (true) if the grains move against the net force on them.
bool QuenchIfRebounding(dem::Engine& e);
inline constexpr double kPackedSettleMin_s = 5e-3;

}  // namespace silotwin::twin
