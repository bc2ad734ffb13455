// Synthetic runs with known truth for the calibration tests: an experiment file, and discharges
// whose Q(t) and W_D*(h) follow a law exactly up to noise of a known size and correlation.
#pragma once

#include <algorithm>
#include <cmath>
#include <random>
#include <string>

#include <fmt/format.h>

#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"

namespace silotwin::calib::testing {

inline std::string ExperimentToml(double orifice_mm, double silo_mm = 40.0, double overweight_g = 0,
                                  double grain_mm = 1.0) {
  return fmt::format(
      "name = \"synthetic\"\n[silo]\ndiameter_mm = {}\norifice_mm = {}\nheight_mm = 300.0\n"
      "[grains]\ndiameter_mm = {}\ndensity_kg_m3 = 2500.0\nbulk_density_kg_m3 = 1470.0\n"
      "[piston]\nheight_mm = 37.0\ndiameter_mm = {}\nmass_g = 130.0\noverweight_g = {}\n",
      silo_mm, orifice_mm, grain_mm, silo_mm - 0.5, overweight_g);
}

// An unforced discharge at constant mean flow q_mean: a linear start-up over `ramp_s`, then Q with
// AR(1) noise of marginal relative sd `rel_noise` and lag-one correlation `phi`, then a linear
// collapse over `ramp_s`. h falls by continuity.
inline Run BeverlooRun(const std::string& name, const std::string& experiment_toml, double q_mean,
                       unsigned seed, std::size_t samples = 1500, double dt_s = 0.01,
                       double rel_noise = 0.03, double phi = 0.6, double ramp_s = 0.5) {
  const Experiment e = ParseExperiment(experiment_toml, name);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  Run run;
  run.name = name;
  run.kind = "simulation";
  run.files["experiment.toml"] = experiment_toml;
  std::vector<double> t(samples), q(samples), h(samples);
  const double total_s = dt_s * static_cast<double>(samples - 1);
  double noise = normal(rng) * rel_noise;
  double height = 150.0;
  for (std::size_t i = 0; i < samples; ++i) {
    t[i] = dt_s * static_cast<double>(i);
    noise = phi * noise + std::sqrt(1 - phi * phi) * rel_noise * normal(rng);
    const double envelope = std::min({1.0, t[i] / ramp_s, (total_s - t[i]) / ramp_s});
    q[i] = q_mean * envelope * (1 + noise);
    height -= q[i] * dt_s / e.grains_per_mm();
    h[i] = height;
  }
  run.add("t_s", t);
  run.add("h_mm", h);
  run.add("Q_per_s", q);
  return run;
}

}  // namespace silotwin::calib::testing
