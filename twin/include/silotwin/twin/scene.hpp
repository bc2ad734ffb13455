// The scene file (scene.toml): what a DEM replay of an experiment needs beyond the experiment file.
//
// A scene names its experiment.toml (relative to the scene file) for the geometry, grains and
// piston, and adds materials, time step, fill, settling, piston use, stopping rule, outputs,
// threads and the explicit scaling knobs. Every key is checked on load with the experiment file's
// standard: a missing, mistyped, non-finite, out-of-range or inconsistent value, and any unknown
// key, is an InputError
// "<file>: [<table>] <key>: <rule>". Values are kept in the file's units; SI helpers are methods.
//
//   experiment = "experiment.toml"
//   [material]   young_modulus_Pa, poisson_ratio, restitution, friction, wall_friction (optional:
//                else the friction's, and follows it), piston_friction (optional: else the
//                wall's, and follows it), rolling_friction (optional, 0 = off)
//   [time_step]  step_s  |  fraction_of_limit      (exactly one), allow_above_limit = false
//   [fill]       height_mm | grains (else the experiment's fill_height_mm), method = "lattice" |
//                "deposition", size_distribution, size_spread, seed, settle_ke_per_grain_J,
//                settle_max_s, packing (an "x y z r" file, instead of a method), packing_unit
//   [piston]     present, overweight_g (else the experiment's), settle_s
//   [run]        until = "empty" | "piston_landed" | "time", duration_s, stall_s, threads,
//                spring_precision = "float" | "double", balance_every (steps, >= 1)
//   [output]     interval_s, Q_window_s, checkpoint_min (0 = none; default: every 5 min for a
//                run projected past 10 min)
//   [snapshots]  interval_s (0 = none), during_fill
//   [scaling]    stiffness_softening (>= 1: Y used = Y / softening), coarse_graining (>= 1)
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

#include "silotwin/core/experiment.hpp"

namespace silotwin::twin {

struct MaterialSettings {
  double young_modulus_Pa = 70e6;
  double poisson_ratio = 0.25;
  double restitution = 0.95;
  double friction = 0.5;       // grain-grain Coulomb coefficient
  double wall_friction = 0.5;  // grain-wall (tube, base, plug; the piston's unless it has its own)
  // A scene without wall_friction has one friction for both contacts: whatever changes the
  // friction (a calibration, say) changes the wall's with it.
  bool wall_friction_follows_friction = true;
  // The piston face's own (the reference piston is Plexiglas, the tube glass); unset: the wall
  // friction's, whatever sets that. A grain in the corner of face and tube holds any load on those
  // two contacts alone once piston_friction and wall_friction are both 1 or more (docs/engine.md).
  std::optional<double> piston_friction;
  double piston_friction_used() const { return piston_friction.value_or(wall_friction); }
  double rolling_friction = 0.0;  // constant directional torque coefficient; 0 = model off
};

struct TimeStepSettings {
  std::optional<double> step_s;             // absolute step
  std::optional<double> fraction_of_limit;  // of the engine's stable limit (Rayleigh / Hertz)
  bool allow_above_limit = false;           // run a step the engine would refuse
};

enum class SizeDistribution { kMonodisperse, kUniform };

// How the grains are put into the tube before they settle behind the plug.
//  kLattice     all at once on a jittered loose lattice (spacing 1.1 d) that falls by its excess
//               height over the packed column: simple, but the fall (and the rebound) is most of
//               the settling time, which grows with the square root of the column's height.
//  kDeposition  one by one, each dropped and rolled to rest on what is there (DepositSpheres,
//               deposition.hpp): a poured packing at nearly its final density, so settling only
//               loads the contacts. The quick fill for a full-size column.
enum class FillMethod { kLattice, kDeposition };

struct FillSettings {
  std::optional<double> height_mm;  // packed column height to fill
  std::optional<long long> grains;  // or an explicit count
  FillMethod method = FillMethod::kLattice;
  SizeDistribution size_distribution = SizeDistribution::kMonodisperse;
  double size_spread = 0.0;  // uniform: d in [d (1 - s), d (1 + s)]
  std::uint64_t seed = 1;
  double settle_ke_per_grain_J = 1e-10;
  double settle_max_s = 2.0;  // give up settling (RunError) after this much simulated time
  std::optional<std::filesystem::path> packing;  // imported "x y z r" packing, absolute path
  double packing_unit_m = 1.0;                   // metres per unit of the packing file
};

struct PistonSettings {
  bool present = false;
  double overweight_g = 0.0;  // resolved: the scene's value, else the experiment's
  double settle_s = 0.02;     // plug closed, piston released onto the column for this long
};

enum class StopRule { kEmpty, kPistonLanded, kTime };

struct RunSettings {
  StopRule until = StopRule::kEmpty;
  double duration_s =
      1.0;                // discharge time limit (the only rule for kTime, a bound for the others)
  double stall_s = 0.05;  // empty: no grain crossed for this long; landed: piston still this long
  int threads = 1;        // the file's 0 (all available) is resolved to the machine's count
  bool double_springs = false;  // spring_precision = "double": the engine's springs in double
  // The energy balance evaluated every this many steps and at every sample
  // (dem::Engine::set_balance_interval): W_D and E_el at a sample do not depend on it; the mean
  // pressure averages the stress over the evaluated steps. 10, the default, makes the balance
  // nearly free at 2 threads (bench/README.md, full size); 1 evaluates every step (another
  // realisation of a run: the law without the tally rounds differently).
  std::uint64_t balance_every = 10;
};

struct OutputSettings {
  double interval_s = 0.005;  // time-series sampling
  double Q_window_s = 0.05;   // centred window for Q from the crossing times
  // Minutes of wall time between checkpoints (the resume state, written atomically); 0 = none.
  // Unset: kAutoCheckpointMin for a run projected past kAutoCheckpointAboveMin, else none.
  std::optional<double> checkpoint_min;
};
inline constexpr double kAutoCheckpointMin = 5.0;
inline constexpr double kAutoCheckpointAboveMin = 10.0;

struct SnapshotSettings {
  double interval_s = 0.0;  // 0 = no snapshots
  bool during_fill = false;
};

struct ScalingSettings {
  double stiffness_softening = 1.0;  // Young modulus used = young_modulus_Pa / softening
  double coarse_graining = 1.0;      // simulated parcel diameter = factor x grain diameter
};

struct Scene {
  std::string name;  // optional `name`, else the file's stem
  std::string source_path;
  std::string source_text;  // verbatim, stored in runs
  std::filesystem::path experiment_path;
  Experiment experiment;
  MaterialSettings material;
  TimeStepSettings time_step;
  FillSettings fill;
  PistonSettings piston;
  RunSettings run;
  OutputSettings output;
  SnapshotSettings snapshots;
  ScalingSettings scaling;

  // ---- derived, SI ----
  double young_modulus_used_Pa() const {
    return material.young_modulus_Pa / scaling.stiffness_softening;
  }
  double parcel_diameter_m() const {
    return experiment.grain_diameter_m() * scaling.coarse_graining;
  }
  // Real grains represented by one simulated parcel (c^3).
  double grains_per_parcel() const;
  // Packed column height to fill: the scene's, else from its grain count, else the experiment's.
  double fill_height_mm() const;
  // Number of simulated parcels for the fill (the packed column at the experiment's bulk density).
  long long parcel_count() const;
  double piston_total_mass_kg() const;
};

// Parses and validates; `base_dir` resolves the relative experiment and packing paths.
Scene ParseScene(std::string text, std::string source_name, const std::filesystem::path& base_dir);
Scene LoadScene(const std::filesystem::path& file);

// True if the text looks like a scene file (has a top-level `experiment` key) rather than an
// experiment file; used by `silotwin check` to dispatch.
bool LooksLikeScene(const std::filesystem::path& file);

std::string ToString(StopRule rule);
std::string ToString(SizeDistribution d);
std::string ToString(FillMethod m);

}  // namespace silotwin::twin
