// Forced-discharge scenes for the twin's tests: scaled versions of the reference experiment
// (docs/physics.md) with the piston and its overweight scaled with the tube's volume, so that their
// pressure keeps the reference's ratio to the Janssen pressure of the column's weight, rho_b g Ds
// (the 130 g piston on the 40 mm tube: 1015 Pa against 577 Pa). Read the series of each run and
// measure its flow and bottom pressure over bands of the column height.
#pragma once

#include <algorithm>
#include <cmath>
#include <fstream>
#include <vector>

#include <fmt/format.h>

#include "simulate_fixture.hpp"

namespace silotwin::twin {

struct ForcedOptions {
  double silo_mm = 12.0;
  double orifice_mm = 6.0;
  double fill_mm = 18.0;
  double piston_mass_g = 3.5;  // 130 g x (Ds / 40 mm)^3
  double overweight_g = 3.5;
  long long seed = 1;
  int threads = 1;
  double softening = 30;  // see data_samples/scenes/forced_small.toml
  double duration_s = 2.0;
};

// Writes `<name>_exp.toml` and `<name>.toml` into `dir` and loads the scene.
inline Scene MakeForcedScene(const std::filesystem::path& dir, const ForcedOptions& o,
                             const std::string& name) {
  const std::string exp = name + "_exp.toml";
  std::ofstream(dir / exp) << fmt::format(
      "[silo]\ndiameter_mm = {}\norifice_mm = {}\nheight_mm = 60.0\n[grains]\ndiameter_mm = 1.0\n"
      "density_kg_m3 = 2500.0\nbulk_density_kg_m3 = 1470.0\n[piston]\nheight_mm = 10.0\n"
      "diameter_mm = {}\nmass_g = {}\noverweight_g = {}\n",
      o.silo_mm, o.orifice_mm, o.silo_mm - 0.5, o.piston_mass_g, o.overweight_g);
  std::ofstream(dir / (name + ".toml")) << fmt::format(
      "experiment = \"{}\"\n[material]\nyoung_modulus_Pa = 70e6\npoisson_ratio = 0.25\n"
      "restitution = 0.95\nfriction = 0.5\n[time_step]\nfraction_of_limit = 0.6\n[fill]\n"
      "height_mm = {}\nseed = {}\n[piston]\npresent = true\nsettle_s = 0.02\n[run]\n"
      "until = \"piston_landed\"\nduration_s = {}\nstall_s = 0.05\nthreads = {}\n[output]\n"
      "interval_s = 0.01\nQ_window_s = 0.05\n[scaling]\nstiffness_softening = {}\n",
      exp, o.fill_mm, o.seed, o.duration_s, o.threads, o.softening);
  return LoadScene(dir / (name + ".toml"));
}

// A run's flow and bottom pressure over a band of column heights [h_lo, h_hi] (mm): Q from the
// grains that left while h was in the band over the time it took (continuity needs no window), and
// the mean of the output-interval averages of P_bottom_Pa in the band.
struct Band {
  double Q_per_s = std::nan(""), P_bottom_Pa = std::nan(""), grains = 0;
};

inline Band InHeightBand(const silotwin::Run& r, double h_lo, double h_hi) {
  const auto& t = r.at("t_s").values;
  const auto& h = r.at("h_mm").values;
  const auto& n = r.at("N_in_silo").values;
  const auto& p = r.at("P_bottom_Pa").values;
  std::size_t first = t.size(), last = 0;
  double p_sum = 0;
  int p_count = 0;
  for (std::size_t i = 0; i < t.size(); ++i)
    if (h[i] >= h_lo && h[i] <= h_hi) {
      first = std::min(first, i), last = std::max(last, i);
      p_sum += p[i], ++p_count;
    }
  Band b;
  if (p_count < 2 || t[last] <= t[first]) return b;
  b.grains = n[first] - n[last];
  b.Q_per_s = b.grains / (t[last] - t[first]);
  b.P_bottom_Pa = p_sum / p_count;
  return b;
}

}  // namespace silotwin::twin
