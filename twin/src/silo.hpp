// The silo as the DEM engine holds it, and what the twin measures on it: the engine with the
// tube, the plug, the base with its orifice and the piston, set up the same way for every phase
// (so that a saved state restores onto it), and the observables read from the grains.
#pragma once

#include "silotwin/dem/engine.hpp"
#include "silotwin/twin/scene.hpp"

namespace silotwin::twin {

inline constexpr double kG = kStandardGravity_m_s2;

dem::Material GrainMaterial(const Scene& s);
double MaxRadius(const Scene& s);  // of the parcels, with the size spread
double MinRadius(const Scene& s);

struct Twin {
  dem::Engine engine;
  int tube = -1, plug = -1, base = -1, face = -1, piston = -1;
  double park_z = 0;  // where the piston waits above the tube until it is placed
  explicit Twin(const dem::Settings& settings) : engine(settings) {}
};

// The engine of a scene at step dt, its walls and the piston body (parked), without grains: the
// plug closed, the base plate off.
Twin BuildTwin(const Scene& s, double dt);

double TopOfGrains(const dem::Engine& e);
// The free surface: the mean over a square grid of `cell` cells inside the tube of the highest
// grain top in each cell (0 where a cell holds no grain above the base).
double FreeSurface_m(const dem::Engine& e, double tube_radius, double cell);

// The settled column's own packing (Beverloo's rho_b, the experiment file's "mass of the packed
// column over its volume"): the grains whose centre lies in the slab 2 d < z < h - 2 d over the
// slab's volume A_s (h - 4 d), so that the ordered layer on the base and the rough surface do not
// bias it; the whole column below h when it is shorter than 6 d.
struct ColumnPacking {
  double parcels_per_m3 = 0;
  double solid_fraction = 0;
};
ColumnPacking MeasureColumnPacking(const dem::Engine& e, double tube_radius, double h, double d);

}  // namespace silotwin::twin
