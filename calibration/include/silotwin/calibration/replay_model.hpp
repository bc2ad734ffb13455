// What the DEM calibration needs from a replay of the experiment, and nothing more.
//
// A ReplayModel simulates one measured condition (the experiment of a measured run: its overweight)
// at given values of the fitted material parameters and returns the simulated run in the shared
// time-series schema (t_s, h_mm, Q_per_s at least). The calibration calls Simulate concurrently
// from several threads, so an implementation must be safe for concurrent const calls, and it should
// start every call from the same settled packing, so that the parameters — not a new packing — make
// the difference between two calls. A call that fails throws; the calibration records the failure
// and goes on (a failed trial step is rejected; a failed start is a RunError).
#pragma once

#include <span>
#include <string>

#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"

namespace silotwin::calib {

// When a replay may stop: as soon as the column has fallen below `h_below_mm` (the fitted window is
// then covered), or at `max_time_s` of discharge, whichever comes first.
struct ReplayStop {
  double h_below_mm = 0;
  double max_time_s = 0;
};

// One measured condition to replay: the measured run's name and experiment (same apparatus as the
// model's; the overweight may differ). The load on the column is the run's own: a simulated run
// states it (numbers overweight_g, piston_present), a measured one through its experiment file.
// Repeats of one load are one condition: the calibration compares one replay with their mean.
struct ReplayCondition {
  std::string name;
  Experiment experiment;
  double overweight_g = 0;
  bool piston_present = true;
};

class ReplayModel {
 public:
  virtual ~ReplayModel() = default;
  // The apparatus the model replays; every measured run must match it (SameApparatus).
  virtual const Experiment& experiment() const = 0;
  // Everything besides the parameters that determines a replay (scene text, engine version): the
  // evaluation cache is keyed by it, so that a changed scene never reuses an old evaluation.
  virtual std::string identity() const = 0;
  // Parameters the model can vary, e.g. "friction", "young_modulus_Pa".
  virtual bool has_parameter(const std::string& name) const = 0;
  // The value a parameter has in the model's own scene (the default start of a calibration).
  virtual double parameter_value(const std::string& name) const = 0;
  virtual Run Simulate(const ReplayCondition& condition, std::span<const std::string> names,
                       std::span<const double> values, const ReplayStop& stop) const = 0;
  // The scene file with the parameters set, ready for `silotwin simulate`.
  virtual std::string SceneWith(std::span<const std::string> names,
                                std::span<const double> values) const = 0;
};

}  // namespace silotwin::calib
