// One replay of a scene (Simulate's implementation): the engine, the run's bookkeeping, the series
// and the snapshots, driven phase by phase. simulate.cpp holds the run, the fill phases, the
// checkpoints and the resume file; discharge.cpp the discharge and its observables.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <string>

#include "clocks.hpp"
#include "run_state.hpp"
#include "silo.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/twin/series.hpp"
#include "silotwin/twin/simulate.hpp"
#include "silotwin/twin/snapshot.hpp"

namespace silotwin::twin {

// The tally an energy-balance run keeps: W_D from the balance itself (the default), or from the
// exact per-contact tally that validates it.
inline dem::TallyMode EnergyTally(const SimulateOptions& o) {
  return o.exact_dissipation ? dem::TallyMode::kExact : dem::TallyMode::kBalance;
}

class Simulation {
 public:
  Simulation(const Scene& scene, const SimulateOptions& options);
  SimulateSummary run();

 private:
  // ---- the run (simulate.cpp) ----
  bool interrupted() const {
    if (o_.interrupt && o_.interrupt->load()) return true;
    return o_.interrupt_after_s && t_.engine.time_s() >= *o_.interrupt_after_s;
  }
  std::filesystem::path packing_file() const;
  void start_fresh();
  bool settle();
  bool settle_piston();
  void save_packing() const;
  // The full state (engine, bookkeeping, series so far) in the resume format, to `file`.
  void save_resume(const std::filesystem::path& file) const;
  void save_resume() const { save_resume(ResumeFileFor(o_.output)); }
  void load_resume();
  // Every checkpoint period of wall time: the resume state (and the series so far) written.
  void checkpoint_if_due();
  SimulateSummary summary(bool finished);
  void write_outputs(const std::string& status) const;  // "finished", "interrupted", ...
  // A watchdog (or the settle limit) stopped the run: keep what it had (the state at that moment in
  // WatchdogFileFor(output), the series so far) and rethrow, saying where.
  [[noreturn]] void stop_by_watchdog(const RunError& err);
  void step();
  // Wall time of the phase now running, booked when it ends or the run stops.
  void book_wall_time();
  double cpu_seconds() const { return CpuSeconds(o_.cpu_clock); }
  // The whole run's cost up to now: the earlier invocations' (from the resume file) and this one's.
  RunCost run_cost(double wall_s) const;

  // ---- the discharge (discharge.cpp) ----
  bool discharge();
  void open_orifice();
  void set_stress_region();
  void scan_crossings();
  void remove_fallen();
  void sample();
  void accumulate_pressures();
  void snapshot();
  bool stop_rule_met();
  bool piston_landed(double t);
  EnergyBalance balance() const;
  double since_open() const { return t_.engine.time_s() - b_.t_open_s; }

  const Scene& s_;
  const SimulateOptions& o_;
  double dt_;
  Twin t_;
  Bookkeeping b_;
  DischargeRecorder rec_;
  SnapshotWriter snapshots_;
  double area_, tube_radius_;
  std::string stop_reason_;
  // this invocation's accounting
  PhaseCost cost_[3];  // settle, piston, discharge
  Clock::time_point start_ = Clock::now(), phase_clock_ = Clock::now();
  double start_cpu_s_ = 0;  // cpu_seconds() when the run began
  double phase_cpu_s_ = 0;  // cpu_seconds() when the phase's booking began
  // What the invocations before this one cost (a resumed run; none for a fresh one). pieces 0:
  // the resume file did not record it.
  RunCost earlier_{0, 0, 0, 0};
  double engine_bytes_ = 0;
  double checkpoint_period_s_ = 0;
  Clock::time_point last_checkpoint_ = Clock::now();
  int checkpoints_ = 0;
  double checkpoint_wall_s_ = 0;
};

}  // namespace silotwin::twin
