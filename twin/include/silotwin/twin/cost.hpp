// What a replay will cost, before anyone waits for it: the particle-steps (grains present x steps,
// summed) of its fill and of its discharge, and the wall time they take on this machine at the
// scene's threads, projected from a short measured calibration of the engine's speed (cached).
//
// Particle-steps, from the scene alone:
//   settle     the parcels x ExpectedSettleTime / dt (nothing when the packing is reused: the
//              caller knows whether it is cached)
//   piston     the parcels x [piston] settle_s / dt, with a piston
//   discharge  Beverloo's Q (the experiment's C and k) drains the column at a steady rate, so the
//              grains in the silo fall linearly from N0 to 0 over T = N0 / Q and the sum over
//              steps is N0 T / (2 dt); [run] duration_s and the stop rule bound it. A forced
//              discharge's Q rises above Beverloo's (docs/physics.md), so for it this is an upper
//              bound; an orifice Beverloo gives no flow through runs to duration_s.
// Speed: particle-steps per second of this build on this machine at the scene's threads, without
// tallies (settling, the piston, a replay without the energy balance) and with the energy balance's
// tally (a discharge with it, silotwin simulate's default), measured on a deposited column of the
// scene's own parcels, walls and contact law, as many parcels as the scene has (rounded to two
// significant digits, so that scenes alike share it): the rate falls once the engine's arrays
// outgrow the caches (the full reference column, 268,128 parcels, runs at 0.77x a column of
// 20,000), so a column of another size would project another machine. The plain and the tallied
// passes alternate over kCalibrationRounds rounds of kCalibrationWork particle-steps each
// (kCalibrationMinSteps to kCalibrationMaxSteps steps; medians; seconds for a small scene,
// about 15 s for the full column, most of it the deposition), and the result is cached in
// CostOptions::cache_dir, one file per key: the build (a hash of the running executable), the
// machine (host name, CPU model, logical CPUs), the calibration's parcel count, the thread count
// and the contact law's variant (rolling resistance, a second material for the walls). Another
// build, machine, size, thread count or variant measures afresh. The discharge is projected at the
// full column's rate throughout, though the column shrinks and runs faster as it drains: an upper
// bound. On a shared machine the wall rate depends on the load: the entry keeps the load it was
// measured under and the rate per CPU-second, and is measured again when the machine is now calmer
// by a whole process.
#pragma once

#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>

#include "silotwin/twin/scene.hpp"

namespace silotwin::twin {

inline constexpr double kCalibrationWork = 1e7;   // particle-steps per pass
inline constexpr int kCalibrationMinSteps = 20;   // per pass, for the largest columns
inline constexpr int kCalibrationMaxSteps = 150;  // per pass, for the smaller ones
inline constexpr int kCalibrationRounds = 5;

// The calibration column's size for a scene of `parcels` parcels (see above).
long long CalibrationParcels(long long parcels);

// $SILOTWIN_CACHE_DIR, else $XDG_CACHE_HOME/silotwin, else $HOME/.cache/silotwin, else a
// silotwin folder in the system's temporary directory.
std::filesystem::path DefaultCostCacheDir();

struct EngineSpeed {
  double plain_per_s = 0;    // particle-steps per second of wall time, without tallies
  double tallied_per_s = 0;  // with the exact energy tally
  // per second of CPU time (all threads): what the machine's load takes from the wall rates
  double plain_per_cpu_s = 0, tallied_per_cpu_s = 0;
  double load_average = 0;  // the machine's 1-minute load when it was measured
  int threads = 1;
  std::size_t parcels = 0;  // in the calibration column
  std::string key;          // what the cache entry is keyed by
  std::filesystem::path cache_file;
  bool from_cache = false;
};

// The scene's speed on this machine: the cached measurement for its key, or a fresh one (then
// cached, atomically). RunError if the engine refuses the scene (its time step, say).
EngineSpeed MeasureEngineSpeed(const Scene& scene, const std::filesystem::path& cache_dir);

struct PhaseEstimate {
  double simulated_s = 0;
  double particle_steps = 0;
  double wall_s = 0;  // projected; NaN without a measured speed
};

struct ReplayCost {
  double dt_s = 0;
  long long parcels = 0;
  PhaseEstimate settle, piston, discharge;
  double beverloo_Q_per_s = 0;  // the steady rate the discharge is projected with (real grains/s)
  std::string discharge_basis;  // how the discharge's length was projected, in words
  std::optional<EngineSpeed> speed;
  bool energy_balance = true;  // the discharge's speed is the tallied one
  double particle_steps() const;
  double wall_s() const;  // NaN without a measured speed
  double cpu_s() const;   // CPU time (all threads), NaN without a measured speed
};

struct CostOptions {
  bool energy_balance = true;  // the discharge tallies energies (silotwin simulate's default)
  bool measure = true;         // calibrate the speed (or read it from the cache); else steps only
  std::filesystem::path cache_dir = DefaultCostCacheDir();
};

// The projected cost of `scene`'s replay from a fresh fill. For a sweep: call it per row; rows
// that share threads and contact-law variant share one calibration.
ReplayCost EstimateCost(const Scene& scene, const CostOptions& options = {});

// The simulated settling time to expect after insertion: MinimumSettleTime's (for a lattice, the
// fall of its top), then the kinetic energy's decay to the criterion (kSettleDecay_s, measured
// on the scenes of bench/full_size); at most [fill] settle_max_s.
double ExpectedSettleTime(const Scene& scene);

}  // namespace silotwin::twin
