// A sweep: every row of a study (study.hpp) replayed by the twin on a job pool, into one directory,
// resumable.
//
//   DIR/summary.json   one entry per row: its labels and settings, status (pending, finished,
//   DIR/summary.csv    failed with its error, interrupted), mean Q, discharge time, grains out,
//                      energy closure, wall time; both rewritten atomically after every run
//                      (summary.json is what a resumed sweep and the claims analysis read)
//   DIR/study.toml     the study file as last run
//   DIR/inputs/ROW/    scene.toml and experiment.toml: the files the row ran, for a look or for
//                      `silotwin simulate` by hand
//   DIR/runs/ROW.h5    the run (ROW.h5.resume while interrupted, ROW.h5.watchdog if the DEM
//                      watchdog stopped it)
//   DIR/packings/      settled packings: rows of one material and fill settle once and share it
//
// Resuming is running the same command again: a finished row whose files have not changed is
// kept, a failed one too (unless retry_failed), and the rest run; an interrupted run continues
// from its saved state. A row that fails is recorded with its error and the others go on.
// Every run is one job (parallel::JobPool): the rows that share a packing wait for the first of
// them to settle it. A run's result depends only on its files and its thread count, so it is the
// same bit for bit whichever worker, pool or rank ran it.
#pragma once

#include <atomic>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "silotwin/parallel/job_pool.hpp"
#include "silotwin/study/study.hpp"

namespace silotwin::study {

enum class RowStatus { kPending, kFinished, kFailed, kInterrupted };
std::string ToString(RowStatus status);

struct RowRecord {
  std::string name;
  std::string identity;
  std::map<std::string, std::string> labels;    // axis -> label
  std::map<std::string, std::string> settings;  // key -> value as text (ValueText)
  RowStatus status = RowStatus::kPending;
  std::string error;        // why it failed
  std::string stop_reason;  // the twin's, for a finished run
  double mean_Q_per_s = 0;  // the twin's: 20 % to 80 % of the grains out
  double discharge_time_s = 0;
  double grains_out = 0;
  double energy_closure = 0;  // |in - out| / in (NaN without the energy balance)
  // What the run cost, over every invocation that made it (twin::RunCost: an interrupted run's
  // earlier pieces to the state each saved; a failed run's to the state its watchdog saved):
  // wall seconds, engine particle-steps, and CPU seconds (NaN unless it ran one thread); pieces 1
  // for a run in one, 0 where a piece's cost was not recorded (then the figures are NaN, or, in a
  // summary from a build before 21 Dec 2026, the last piece's alone).
  double wall_s = 0;
  double cpu_s = 0;
  double particle_steps = 0;
  int pieces = 0;
  int threads = 0;
  bool packing_reused = false;
  std::string tool_version;
  std::string run_file;  // relative to DIR
};

struct SweepOptions {
  std::filesystem::path dir;
  int threads_per_run = 0;  // engine threads of each run; 0: the scene's [run] threads
  bool retry_failed = false;
  const std::atomic<bool>* interrupt = nullptr;  // set (by a signal): runs save their state, stop
};

struct SweepOutcome {
  std::size_t kept = 0;  // finished or failed in an earlier sweep
  std::size_t finished = 0, failed = 0, interrupted = 0, not_started = 0;
  std::vector<RowRecord> rows;
};

// The job every worker runs: one row's scene (its files in DIR/inputs) replayed into its run.
parallel::JobHandler RunRowHandler(const std::atomic<bool>* interrupt);

SweepOutcome RunSweep(const Study& study, const SweepOptions& options, parallel::JobPool& pool);

struct SweepSummary {
  std::string study;  // the study's name
  std::vector<RowRecord> rows;
};
// DIR/summary.json (InputError naming the file if it is missing or not a summary).
SweepSummary ReadSummary(const std::filesystem::path& dir);

}  // namespace silotwin::study
