// What a run carries from step to step besides the engine (its bookkeeping) and the series so far:
// the resume file's contents beside the engine state, each field list declared once and stored
// by name.
#pragma once

#include <cstddef>
#include <vector>

#include "silo.hpp"
#include "silotwin/core/hdf5.hpp"
#include "silotwin/twin/series.hpp"
#include "silotwin/twin/snapshot.hpp"

namespace silotwin::twin {

enum class Phase { kSettle = 0, kPiston = 1, kDischarge = 2, kDone = 3 };

struct Bookkeeping {
  Phase phase = Phase::kSettle;
  double phase_start_s = 0;    // engine time when the phase began
  double settle_min_s = 0;     // engine time before which the settle criterion does not count
  double t_open_s = 0;         // engine time of the opening
  double next_sample_s = 0;    // since the opening
  double next_snapshot_s = 0;  // engine time
  double ke0 = 0, el0 = 0;     // at the opening
  double removed_ke = 0;
  double last_sample_t = 0, last_dissipated = 0, last_work = 0;
  double p_bottom_sum = 0, p_mean_sum = 0, avg_steps = 0;
  double mean_steps = 0;       // of avg_steps, those whose stress sum was evaluated (P_mean)
  double column_h_m = 0;       // current h, the stress region's height
  double last_crossing_s = 0;  // since the opening
  double piston_still_since_s = -1;
  double below_stop_h_since_s = -1;  // SimulateOptions::stop_below_h_mm: when h fell below it
  double settle_ke = 0;
  std::size_t calm_checks = 0;  // settling: checks in a row below the criterion
  std::size_t quenches = 0;     // settling: kinetic quenches (SettlesWithQuench)
  // settling, at every check: time (s), kinetic energy per parcel (J), top of the grains (m)
  std::vector<double> settle_history;
  double fill_time_s = 0;
  bool packing_reused = false;
  std::size_t parcels_at_open = 0;
  ColumnPacking packing;              // of the column at the opening
  std::vector<dem::GrainId> counted;  // crossed, not yet removed
};

// Bookkeeping's fields by name: visit(name, field) for each. B is Bookkeeping or const Bookkeeping.
template <typename B, typename Visit>
void VisitBookkeeping(B& b, Visit&& visit) {
  visit("phase", b.phase);
  visit("phase_start_s", b.phase_start_s);
  visit("settle_min_s", b.settle_min_s);
  visit("t_open_s", b.t_open_s);
  visit("next_sample_s", b.next_sample_s);
  visit("next_snapshot_s", b.next_snapshot_s);
  visit("ke0", b.ke0);
  visit("el0", b.el0);
  visit("removed_ke", b.removed_ke);
  visit("last_sample_t", b.last_sample_t);
  visit("last_dissipated", b.last_dissipated);
  visit("last_work", b.last_work);
  visit("p_bottom_sum", b.p_bottom_sum);
  visit("p_mean_sum", b.p_mean_sum);
  visit("avg_steps", b.avg_steps);
  visit("mean_steps", b.mean_steps);
  visit("column_h_m", b.column_h_m);
  visit("last_crossing_s", b.last_crossing_s);
  visit("piston_still_since_s", b.piston_still_since_s);
  visit("below_stop_h_since_s", b.below_stop_h_since_s);
  visit("settle_ke", b.settle_ke);
  visit("calm_checks", b.calm_checks);
  visit("quenches", b.quenches);
  visit("settle_history", b.settle_history);
  visit("fill_time_s", b.fill_time_s);
  visit("packing_reused", b.packing_reused);
  visit("parcels_at_open", b.parcels_at_open);
  visit("packing_parcels_per_m3", b.packing.parcels_per_m3);
  visit("packing_solid_fraction", b.packing.solid_fraction);
  visit("counted", b.counted);
}

// Scalars as attributes of `g` (float64: every value round-trips), lists as datasets. Reading
// throws InputError naming the group and the missing field.
void WriteBookkeeping(const h5::Group& g, const Bookkeeping& b);
Bookkeeping ReadBookkeeping(const h5::Group& g);
// One dataset per Sample field (VisitSample), one per snapshot entry field.
void WriteSamples(const h5::Group& g, const std::vector<Sample>& samples);
std::vector<Sample> ReadSamples(const h5::Group& g);
void WriteSnapshotEntries(const h5::Group& g, const std::vector<SnapshotWriter::Entry>& entries);
std::vector<SnapshotWriter::Entry> ReadSnapshotEntries(const h5::Group& g);

}  // namespace silotwin::twin
