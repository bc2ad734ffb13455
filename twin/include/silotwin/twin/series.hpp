// The discharge's time series in the shared format (silotwin/core/timeseries.hpp): samples taken at
// every output step plus the exact crossing times of the grains leaving through the orifice, from
// which Q is computed with a centred window once the run (or its interruption) ends.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "silotwin/core/timeseries.hpp"
#include "silotwin/twin/scene.hpp"

namespace silotwin::twin {

// One output step. Grain counts are in real grains (parcels x c^3 when coarse-grained).
struct Sample {
  double t_s = 0;   // since the plug was removed
  double h_mm = 0;  // piston bottom, or the free surface when unforced
  double N_in_silo = 0;
  double piston_z_mm = 0;    // NaN without a piston
  double piston_v_mm_s = 0;  // NaN without a piston
  double P_bottom_Pa = 0;    // averaged over the output interval
  double P_mean_Pa = 0;      // averaged over the output interval
  double W_D_W = 0;          // dissipated energy over the interval / its length
  double W_in_W = 0;         // work of gravity and load over the interval / its length
  double E_kin_J = 0;        // grains (translation + rotation) and piston
  double E_el_J = 0;         // normal + tangential springs
};

// Sample's fields by name, in the order above: visit(name, field) for each (the resume file
// stores them so). S is Sample or const Sample.
template <typename S, typename Visit>
void VisitSample(S& s, Visit&& visit) {
  visit("t_s", s.t_s);
  visit("h_mm", s.h_mm);
  visit("N_in_silo", s.N_in_silo);
  visit("piston_z_mm", s.piston_z_mm);
  visit("piston_v_mm_s", s.piston_v_mm_s);
  visit("P_bottom_Pa", s.P_bottom_Pa);
  visit("P_mean_Pa", s.P_mean_Pa);
  visit("W_D_W", s.W_D_W);
  visit("W_in_W", s.W_in_W);
  visit("E_kin_J", s.E_kin_J);
  visit("E_el_J", s.E_el_J);
}

// Energy balance of a discharge, cumulative from the opening of the orifice.
struct EnergyBalance {
  double work_in_J = 0;     // gravity (grains and piston) + external load
  double dissipated_J = 0;  // normal and tangential damping, Coulomb sliding, rolling
  // of what is in the system now, against the start: velocity Verlet's kinetic energy
  // (dem::Engine::verlet_kinetic_energy_J, KE - dt^2/8 sum |F|^2/m), the one the exact tally
  // closes with
  double delta_kinetic_J = 0;
  double delta_elastic_J = 0;
  double removed_kinetic_J = 0;  // carried out by the grains removed below the base (free ones)
  // |in - (dissipated + dKE + dEel + removed)| / in
  double closure_error() const;
};

// Q at times `t` from the crossing times: crossings in [t - w/2, t + w/2] over the window, the
// window clipped to [t_begin, t_end] at the ends of the run. Multiplied by `grains_per_crossing`.
std::vector<double> FlowFromCrossings(const std::vector<double>& crossings_s,
                                      const std::vector<double>& t_s, double window_s,
                                      double t_begin_s, double t_end_s, double grains_per_crossing);

class DischargeRecorder {
 public:
  DischargeRecorder() = default;
  void add_crossing(double t_s) { crossings_.push_back(t_s); }
  void add_sample(const Sample& s) { samples_.push_back(s); }
  const std::vector<Sample>& samples() const { return samples_; }
  const std::vector<double>& crossings() const { return crossings_; }
  void restore(std::vector<Sample> samples, std::vector<double> crossings) {
    samples_ = std::move(samples);
    crossings_ = std::move(crossings);
  }

  // The run in the shared schema: columns with units and descriptions, the experiment and scene
  // verbatim, the scaling knobs and the Q window in numbers, provenance stamped. `t_end_s` is the
  // simulated discharge time reached. Without a `balance` (a run that did not tally energies) the
  // run has no energy or stress-tally columns (P_mean_Pa, W_D_W, W_in_W, E_el_J, W_D_star) and no
  // energy_* numbers.
  Run build(const Scene& scene, double t_end_s, const std::optional<EnergyBalance>& balance) const;

 private:
  std::vector<Sample> samples_;
  std::vector<double> crossings_;  // since the opening, s; one per parcel
};

}  // namespace silotwin::twin
