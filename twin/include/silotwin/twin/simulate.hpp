// The silo twin: a scene replayed in the DEM engine, from the fill to the end of the discharge.
//
//   fill       the parcels are placed at once on a jittered loose lattice in the tube (or imported
//              from an "x y z r" packing) and fall onto the plug (a full plane at the base) until
//              the kinetic energy per parcel is below the scene's criterion. The settled packing is
//              saved in the packing cache under a key of everything that determines it (the build
//              included, but in a sweep's own packings: PackingScope); a later run with the same
//              key starts from it.
//   piston     (if present) placed just above the highest grain and released onto the column with a
//              viscous drag on it for [piston] settle_s, the plug still closed.
//   discharge  the plug is swapped for the base plate with its orifice; grains whose centre crosses
//              the base plane are counted at their (interpolated) crossing time and removed once
//              they are a diameter below it; samples every [output] interval_s; stops by [run]
//              until.
// The energy balance (work of gravity and load = dissipation + change of kinetic and elastic energy
// + kinetic energy carried out by removed grains) is computed from the opening on and reported
// (unless SimulateOptions::energy_balance is off).
//
// A DEM watchdog (non-finite state, overlap, speed, kinetic energy) stops the run with a RunError
// that names the grain and where the state at that moment and the series so far were saved.
// Interruption (the flag, e.g. set by SIGINT/SIGTERM) saves the full state to RUN.h5.resume and the
// series so far to RUN.h5; `resume` continues bit-exactly from that state (same scene, same
// threads). Checkpoints ([output] checkpoint_min; by default every kAutoCheckpointMin minutes of
// wall time for a run EstimateCost projects past kAutoCheckpointAboveMin) write the same state
// to the same file, atomically, while the run goes on (and the series so far to RUN.h5, status
// "checkpoint"), so that a run killed without warning (SIGKILL, out of memory, a lost node)
// resumes from its last checkpoint, bit-exactly as well.
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

#include "silotwin/twin/cost.hpp"
#include "silotwin/twin/scene.hpp"

namespace silotwin::twin {

// Which builds a settled packing serves. kThisBuild: a cache (a packing settled by another version
// is settled afresh, so that a result does not depend on what the cache held). kAnyBuild: a
// sweep's own packings, kept for every build that resumes the sweep, as its finished rows are, so
// that the rows of one material keep starting from one packing.
enum class PackingScope { kThisBuild, kAnyBuild };

// The CPU time a run books: its process's (all threads), or the calling thread's alone, for a
// one-thread run that shares its process with others (a sweep's local pool).
enum class CpuClock { kProcess, kThread };

struct SimulateOptions {
  std::filesystem::path output;              // RUN.h5 (snapshots: RUN.xdmf, RUN.snapshots/)
  std::optional<std::filesystem::path> csv;  // CSV export of the series
  std::filesystem::path packing_cache;       // folder of settled packings
  PackingScope packing_scope = PackingScope::kThisBuild;
  CpuClock cpu_clock = CpuClock::kProcess;
  bool resume = false;                           // continue from RUN.h5.resume
  const std::atomic<bool>* interrupt = nullptr;  // polled every step: save state and stop
  // Behave as if interrupted once this much simulated time (fill included) has passed (tests).
  std::optional<double> interrupt_after_s;
  // Stop (as finished) once h_mm has been below this for half a Q window, so that Q at that height
  // is complete: a calibration needs a replay only down to its fitted window.
  std::optional<double> stop_below_h_mm;
  bool progress = true;
  // Tally the energies (and the contact stress) from the opening on: the energy balance, W_D, the
  // mean pressure. Off, the run has none of them (no P_mean_Pa, W_D_W, W_in_W, E_el_J, W_D_star
  // columns) and skips the contact stress and elastic energies: for a replay that reads only Q,
  // h and the bottom pressure (a calibration).
  bool energy_balance = true;
  // Validation of W_D: take the dissipation from the engine's exact per-contact tally
  // (dem::TallyMode::kExact, ~1.4x the CPU time) instead of the energy balance itself
  // (kBalance, the default). Then the reported closure error checks the tallies; with kBalance
  // it is zero up to the elastic energy of contacts removed with their grains.
  bool exact_dissipation = false;
  // Where the engine's measured speed is cached (cost.hpp), for the default checkpoint decision.
  std::filesystem::path cost_cache = DefaultCostCacheDir();
};

// What one phase of a run cost this invocation.
struct PhaseCost {
  double simulated_s = 0;
  std::uint64_t steps = 0;
  double particle_steps = 0;  // grains present x steps, summed
  double wall_s = 0;
  double cpu_s = 0;  // CPU time of the process, all threads
  double particle_steps_per_s() const { return wall_s > 0 ? particle_steps / wall_s : 0; }
  double particle_steps_per_cpu_s() const { return cpu_s > 0 ? particle_steps / cpu_s : 0; }
};

// The whole run over every invocation that made it: those interrupted before (each to the state
// it saved, which its successor went on from) and this one. A run killed without warning loses
// the work after its last checkpoint, and with it that work's cost. NaN, and pieces 0, where an
// earlier invocation did not record its cost (a resume file from a build before 21 Dec 2026).
struct RunCost {
  int pieces = 1;  // invocations: 1 for a run in one piece
  double wall_s = 0, cpu_s = 0, particle_steps = 0;
};

struct SimulateSummary {
  bool finished = false;  // false: interrupted, state saved for --resume
  std::string stop_reason;
  std::size_t parcels = 0;  // simulated at the opening of the orifice
  double dt_s = 0;
  std::uint64_t steps = 0;   // engine steps run by this invocation (a reused packing's not counted)
  double fill_time_s = 0;    // simulated time to settle (and place the piston)
  double t_end_s = 0;        // discharge time reached
  double grains_out = 0;     // real grains through the orifice
  double mean_Q_per_s = 0;   // over the middle of the discharge: 20 % to 80 % of the grains out
  double closure_error = 0;  // |in - out| / in of the energy balance (NaN: not tallied)
  double wall_s = 0;         // this invocation
  double particle_steps_per_s = 0;
  PhaseCost settle, piston, discharge;  // this invocation's share of each phase
  RunCost run;                          // the whole run, this invocation and those before it
  double engine_bytes_per_parcel = 0;   // Engine::allocated_bytes over the parcels, at the opening
  double checkpoint_period_s = 0;       // 0: no checkpoints
  int checkpoints = 0;                  // written by this invocation
  double checkpoint_wall_s = 0;         // spent writing them
  bool packing_reused = false;
  std::filesystem::path packing_file;
  std::filesystem::path resume_file;  // where an interrupted run left its state
};

SimulateSummary Simulate(const Scene& scene, const SimulateOptions& options);

// The packing key: a hash of everything that determines the settled packing, and the canonical text
// it hashes (stored in the packing file so that a reader sees what it was made from). With
// kThisBuild the build (version, commit, flags) is part of it.
std::string PackingKeyText(const Scene& scene, double dt_s,
                           PackingScope scope = PackingScope::kThisBuild);
std::string PackingKey(const Scene& scene, double dt_s,
                       PackingScope scope = PackingScope::kThisBuild);
// The time step a scene runs at: [time_step] step_s, or fraction_of_limit of the engine's stable
// step for the scene's smallest grain at its fastest expected impact.
double SceneTimeStep(const Scene& scene);

std::filesystem::path ResumeFileFor(const std::filesystem::path& output);
// Where a run stopped by a DEM watchdog (a RunError) leaves its state at that moment, in the resume
// file's format (engine state under /engine); the series so far, if the discharge had started, is
// in the output with info status "watchdog".
std::filesystem::path WatchdogFileFor(const std::filesystem::path& output);
// What the run had cost up to the state saved in `state_file` (a resume or watchdog file); nothing
// if the file is missing, unreadable or from a build that did not record it.
std::optional<RunCost> SavedRunCost(const std::filesystem::path& state_file);

}  // namespace silotwin::twin
