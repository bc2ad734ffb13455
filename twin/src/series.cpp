#include "silotwin/twin/series.hpp"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace silotwin::twin {

double EnergyBalance::closure_error() const {
  const double out = dissipated_J + delta_kinetic_J + delta_elastic_J + removed_kinetic_J;
  return work_in_J != 0 ? std::abs(work_in_J - out) / std::abs(work_in_J) : 0.0;
}

std::vector<double> FlowFromCrossings(const std::vector<double>& crossings_s,
                                      const std::vector<double>& t_s, double window_s,
                                      double t_begin_s, double t_end_s,
                                      double grains_per_crossing) {
  std::vector<double> sorted = crossings_s;
  std::sort(sorted.begin(), sorted.end());
  std::vector<double> q;
  q.reserve(t_s.size());
  for (double t : t_s) {
    const double lo = std::max(t_begin_s, t - window_s / 2);
    const double hi = std::min(t_end_s, t + window_s / 2);
    if (hi <= lo) {
      q.push_back(0.0);
      continue;
    }
    const auto n = std::upper_bound(sorted.begin(), sorted.end(), hi) -
                   std::lower_bound(sorted.begin(), sorted.end(), lo);
    q.push_back(grains_per_crossing * static_cast<double>(n) / (hi - lo));
  }
  return q;
}

Run DischargeRecorder::build(const Scene& scene, double t_end_s,
                             const std::optional<EnergyBalance>& balance) const {
  const Experiment& e = scene.experiment;
  Run run;
  run.name = scene.name;
  run.kind = "simulation";
  auto column = [&](auto field) {
    std::vector<double> v;
    v.reserve(samples_.size());
    for (const Sample& s : samples_) v.push_back(field(s));
    return v;
  };
  const std::vector<double> t = column([](const Sample& s) { return s.t_s; });
  const double w = scene.output.Q_window_s;
  const std::vector<double> q =
      FlowFromCrossings(crossings_, t, w, 0.0, t_end_s, scene.grains_per_parcel());
  const std::vector<double> p_mean = column([](const Sample& s) { return s.P_mean_Pa; });
  const std::vector<double> w_d = column([](const Sample& s) { return s.W_D_W; });
  std::vector<double> w_star(t.size());
  for (std::size_t i = 0; i < t.size(); ++i)
    w_star[i] = (p_mean[i] > 0 && q[i] > 0)
                    ? e.number_density_per_m3() * w_d[i] / (p_mean[i] * q[i])
                    : std::nan("");

  const std::string grains =
      scene.scaling.coarse_graining > 1
          ? fmt::format(" (real grains: simulated parcels x {:g})", scene.grains_per_parcel())
          : "";
  run.add("t_s", t, "simulated time since the plug was removed");
  run.add("h_mm", column([](const Sample& s) { return s.h_mm; }),
          scene.piston.present
              ? "column height: the piston's bottom face above the base"
              : "column height: the free surface, the mean over a square grid of 2 d cells inside "
                "the tube of the highest grain top (z + r) in each cell");
  run.add("Q_per_s", q,
          fmt::format("flow rate in grains/s{}: grains whose centre crossed the base plane, "
                      "counted at their crossing times in a centred window of {:g} s (clipped to "
                      "the run at its ends)",
                      grains, w));
  run.add("N_in_silo", column([](const Sample& s) { return s.N_in_silo; }),
          "grains with their centre above the base" + grains, "1");
  run.add("piston_z_mm", column([](const Sample& s) { return s.piston_z_mm; }),
          "height of the piston's bottom face above the base (NaN: no piston)");
  run.add("piston_v_mm_s", column([](const Sample& s) { return s.piston_v_mm_s; }),
          "vertical piston velocity, negative downwards (NaN: no piston)");
  run.add("P_bottom_Pa", column([](const Sample& s) { return s.P_bottom_Pa; }),
          "vertical contact force of the grains on the base plate (and plug) over the silo "
          "cross-section A_s, averaged over the output interval");
  run.add("E_kin_J", column([](const Sample& s) { return s.E_kin_J; }),
          "kinetic energy of the grains (translation and rotation) and the piston");
  if (balance) {
    run.add(
        "P_mean_Pa", p_mean,
        "mean pressure trace(sigma)/3 of the grains in the column 0 < z < h, from the contact "
        "stress tensor sum over contacts of l (x) f over the column volume A_s h, averaged over "
        "the output interval");
    run.add("W_D_W", w_d,
            "power dissipated at the contacts (normal and tangential damping, Coulomb sliding, "
            "rolling), summed exactly per contact and step, over the output interval");
    run.add("W_in_W", column([](const Sample& s) { return s.W_in_W; }),
            "power put in by gravity on grains and piston and by the piston load, over the output "
            "interval");
    run.add("E_el_J", column([](const Sample& s) { return s.E_el_J; }),
            "elastic energy stored in the contacts (Hertz normal 2/5 kn delta^2, tangential "
            "1/2 kt s^2)");
    run.add("W_D_star", w_star, "scaled dissipation (rho_b/m) W_D / (P_mean Q), dimensionless",
            "1");
  }

  run.files["experiment.toml"] = e.source_text;
  run.files["scene.toml"] = scene.source_text;
  run.info["scene"] = scene.source_path;
  run.info["experiment"] = scene.experiment_path.string();
  run.info["stop_rule"] = ToString(scene.run.until);
  run.info["size_distribution"] = ToString(scene.fill.size_distribution);
  run.numbers["Q_window_s"] = w;
  run.numbers["output_interval_s"] = scene.output.interval_s;
  run.numbers["stiffness_softening"] = scene.scaling.stiffness_softening;
  run.numbers["coarse_graining"] = scene.scaling.coarse_graining;
  run.numbers["young_modulus_used_Pa"] = scene.young_modulus_used_Pa();
  run.numbers["friction"] = scene.material.friction;
  run.numbers["wall_friction"] = scene.material.wall_friction;
  run.numbers["piston_friction"] = scene.material.piston_friction_used();
  run.numbers["restitution"] = scene.material.restitution;
  run.numbers["overweight_g"] = scene.piston.present ? scene.piston.overweight_g : 0.0;
  run.numbers["piston_present"] = scene.piston.present ? 1.0 : 0.0;
  run.numbers["grains_out"] = static_cast<double>(crossings_.size()) * scene.grains_per_parcel();
  run.numbers["t_end_s"] = t_end_s;
  if (balance) {
    run.numbers["energy_in_J"] = balance->work_in_J;
    run.numbers["energy_dissipated_J"] = balance->dissipated_J;
    run.numbers["energy_delta_kinetic_J"] = balance->delta_kinetic_J;
    run.numbers["energy_delta_elastic_J"] = balance->delta_elastic_J;
    run.numbers["energy_removed_kinetic_J"] = balance->removed_kinetic_J;
    run.numbers["energy_closure_error"] = balance->closure_error();
  }
  run.stamp(Provenance::Current());
  run.validate();
  return run;
}

}  // namespace silotwin::twin
