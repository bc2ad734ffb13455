// A cheap stand-in for the DEM twin, for testing the calibration machinery (not the physics):
// a forced discharge whose Q(h) rises as the column shortens, Janssen-like,
//   Q(h) = Q_Beverloo (1 + beta (m_ow / 0.1 kg) exp(-h / lambda)) (1 + eps ln(Y / 70 MPa)),
//   lambda = Ds / (4 K mu), K = 0.5,
// so the overweight's effect is screened more by a higher friction (a smaller rise), an unforced
// run (no overweight) is blind to friction, and stiffness is nearly invisible (eps small). Like a
// DEM replay it is deterministic per parameter point but noisy between points: each sample carries
// AR(1) noise seeded by a hash of the parameters and the condition (and a salt, so "measured" runs
// are an independent realisation), and optionally a packing's offset of the whole curve (a relative
// shift of every sample, `curve_noise` its standard deviation), the DEM's dominant noise. It
// honours ReplayStop, counts its calls, and can be told to fail.
#pragma once

#include <atomic>
#include <cmath>
#include <functional>
#include <limits>
#include <mutex>
#include <random>

#include <fmt/format.h>

#include "silotwin/calibration/replay_model.hpp"
#include "silotwin/core/error.hpp"

namespace silotwin::calib::testing {

class ToyReplay : public ReplayModel {
 public:
  ToyReplay(const std::string& experiment_toml, double friction, double young_Pa, unsigned salt = 0)
      : experiment_(ParseExperiment(experiment_toml, "toy.experiment.toml")),
        friction_(friction),
        young_(young_Pa),
        salt_(salt) {}

  double beta = 0.6;
  double eps = 0.002;
  double rel_noise = 0.02;
  double curve_noise = 0;
  double noise_phi = 0.5;  // the samples' AR(1) coefficient: near 1, noise slower than a cell
  double dt_s = 0.01;
  double fill_mm = 150;
  std::function<bool(double friction, int call)> fails;  // optional failure rule

  const Experiment& experiment() const override { return experiment_; }
  std::string identity() const override {
    return fmt::format("toy v1 beta {} eps {} noise {} phi {} dt {} fill {} salt {}", beta, eps,
                       rel_noise, noise_phi, dt_s, fill_mm, salt_);
  }
  bool has_parameter(const std::string& name) const override {
    return name == "friction" || name == "young_modulus_Pa";
  }
  double parameter_value(const std::string& name) const override {
    return name == "friction" ? friction_ : young_;
  }

  Run Simulate(const ReplayCondition& condition, std::span<const std::string> names,
               std::span<const double> values, const ReplayStop& stop) const override {
    double mu = friction_, young = young_;
    for (std::size_t i = 0; i < names.size(); ++i)
      (names[i] == "friction" ? mu : young) = values[i];
    const int call = ++calls_;
    if (fails && fails(mu, call)) throw RunError(fmt::format("toy replay blew up at mu = {}", mu));
    const Experiment& e = condition.experiment;
    std::string key =
        fmt::format("{:.17g} {:.17g} {:.17g} {}", mu, young, condition.overweight_g, salt_);
    std::mt19937_64 rng(std::hash<std::string>{}(key));
    std::normal_distribution<double> normal(0.0, 1.0);
    const double packing = 1 + curve_noise * normal(rng);
    const double q_b = e.beverloo_flow_per_s();
    const double lambda_mm = e.silo.diameter_mm / (4 * 0.5 * mu);
    const double stiffness = 1 + eps * std::log(young / 70e6);
    const double load = beta * condition.overweight_g / 100.0;
    std::vector<double> t, h, q;
    double height = fill_mm, noise = 0, time = 0;
    const double phi = noise_phi;
    while (height > 0 && height >= stop.h_below_mm &&
           (stop.max_time_s <= 0 || time <= stop.max_time_s)) {
      noise = phi * noise + std::sqrt(1 - phi * phi) * rel_noise * normal(rng);
      // Start-up over 0.3 s after the plug is pulled; the last 5 mm collapse.
      const double envelope = std::min({1.0, time / 0.3, height / 5.0});
      const double rate = q_b * (1 + load * std::exp(-height / lambda_mm)) * stiffness * envelope *
                          (1 + noise) * packing;
      t.push_back(time);
      h.push_back(height);
      q.push_back(rate);
      height -= std::max(rate, 0.02 * q_b) * dt_s / e.grains_per_mm();
      time += dt_s;
    }
    {
      std::lock_guard lock(mutex_);
      lowest_h_mm_ = std::min(lowest_h_mm_, height);
    }
    Run run;
    run.name = condition.name;
    run.kind = "simulation";
    run.files["experiment.toml"] = e.source_text;
    run.add("t_s", t);
    run.add("h_mm", h);
    run.add("Q_per_s", q);
    return run;
  }

  std::string SceneWith(std::span<const std::string> names,
                        std::span<const double> values) const override {
    std::string s = "experiment = \"experiment.toml\"\n[material]\n";
    for (std::size_t i = 0; i < names.size(); ++i)
      s += fmt::format("{} = {:.6g}\n", names[i], values[i]);
    return s;
  }

  int calls() const { return calls_; }
  double lowest_h_mm() const { return lowest_h_mm_; }

 private:
  Experiment experiment_;
  double friction_, young_;
  unsigned salt_;
  mutable std::atomic<int> calls_{0};
  mutable std::mutex mutex_;
  mutable double lowest_h_mm_ = std::numeric_limits<double>::infinity();
};

// A "measured" run: the toy at the truth, another noise realisation, run to the end. The
// condition (its overweight) is the experiment file's.
inline Run MeasuredToyRun(const std::string& name, const std::string& experiment_toml,
                          double friction, double young_Pa, unsigned salt, double curve_noise = 0,
                          double noise_phi = 0.5) {
  ToyReplay truth(experiment_toml, friction, young_Pa, salt);
  truth.curve_noise = curve_noise;
  truth.noise_phi = noise_phi;
  const Experiment e = ParseExperiment(experiment_toml, name + ".experiment.toml");
  const ReplayCondition c{name, e, e.piston.overweight_g, true};
  Run run = truth.Simulate(c, {}, {}, ReplayStop{0, 0});
  run.kind = "measurement";
  return run;
}

}  // namespace silotwin::calib::testing
