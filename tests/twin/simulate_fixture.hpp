// Small silo scenes for the twin's tests: a 16 mm tube of 1 mm grains, stiffness softened 100x
// (Beverloo's Q does not depend on stiffness; the step grows 10x), written to a per-test folder.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <optional>
#include <string>

#include <fmt/format.h>

#include "silotwin/core/timeseries.hpp"
#include "silotwin/twin/scene.hpp"
#include "silotwin/twin/simulate.hpp"

namespace silotwin::twin {

// Every column of two runs equal bit for bit (NaN where the other is NaN).
inline void ExpectSameSeries(const silotwin::Run& a, const silotwin::Run& b,
                             const std::string& what) {
  ASSERT_EQ(a.rows(), b.rows()) << what;
  for (const auto& col : a.columns) {
    const auto& other = b.at(col.name).values;
    for (std::size_t i = 0; i < col.values.size(); ++i) {
      if (std::isnan(col.values[i]))
        EXPECT_TRUE(std::isnan(other[i])) << what << ": " << col.name << " row " << i;
      else
        ASSERT_EQ(col.values[i], other[i]) << what << ": " << col.name << " row " << i;
    }
  }
}

struct SceneOptions {
  double orifice_mm = 6.0;
  double fill_mm = 12.0;
  double silo_mm = 16.0;
  double fraction = 0.6;
  double duration_s = 0.3;
  std::string until = "time";
  bool piston = false;
  double overweight_g = 0;
  long long seed = 1;
  int threads = 1;
  double softening = 100;
  double interval_s = 0.01;
  double Q_window_s = 0.05;
  std::string fill_method = "lattice";
  std::optional<double> checkpoint_min;  // [output] checkpoint_min, unset: the default
};

class SimulateTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("silotwin_simulate_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) std::filesystem::remove_all(dir_);
  }

  Scene MakeScene(const SceneOptions& o, const std::string& name) {
    const std::string exp = name + "_exp.toml";
    std::ofstream(dir_ / exp) << fmt::format(
        "[silo]\ndiameter_mm = {}\norifice_mm = {}\nheight_mm = 80.0\n[grains]\ndiameter_mm = 1.0\n"
        "density_kg_m3 = 2500.0\nbulk_density_kg_m3 = 1475.0\n[piston]\nheight_mm = 10.0\n"
        "diameter_mm = {}\nmass_g = 10.0\n",
        o.silo_mm, o.orifice_mm, o.silo_mm - 0.5);
    std::string text = fmt::format(
        "experiment = \"{}\"\n[material]\nyoung_modulus_Pa = 70e6\npoisson_ratio = 0.25\n"
        "restitution = 0.95\nfriction = 0.5\n[time_step]\nfraction_of_limit = {}\n[fill]\n"
        "height_mm = {}\n{}seed = {}\n[run]\nuntil = \"{}\"\nduration_s = {}\n"
        "stall_s = {}\nthreads = {}\n[output]\ninterval_s = {}\nQ_window_s = {}\n{}[scaling]\n"
        "stiffness_softening = {}\n",
        exp, o.fraction, o.fill_mm,
        o.fill_method == "lattice" ? "" : fmt::format("method = \"{}\"\n", o.fill_method), o.seed,
        o.until, o.duration_s, std::min(0.05, o.duration_s / 2), o.threads, o.interval_s,
        o.Q_window_s,
        o.checkpoint_min ? fmt::format("checkpoint_min = {}\n", *o.checkpoint_min) : "",
        o.softening);
    if (o.piston)
      text += fmt::format("[piston]\npresent = true\noverweight_g = {}\nsettle_s = 0.02\n",
                          o.overweight_g);
    std::ofstream(dir_ / (name + ".toml")) << text;
    return LoadScene(dir_ / (name + ".toml"));
  }

  SimulateSummary Run(const Scene& scene, const std::string& out,
                      std::optional<double> interrupt_after_s = std::nullopt, bool resume = false) {
    SimulateOptions o;
    o.output = dir_ / out;
    o.packing_cache = dir_ / "packings";
    o.interrupt_after_s = interrupt_after_s;
    o.resume = resume;
    o.cost_cache = dir_ / "cost_cache";
    o.exact_dissipation = exact_dissipation_;
    o.stop_below_h_mm = stop_below_h_mm_;
    o.packing_scope = packing_scope_;
    return Simulate(scene, o);
  }
  // W_D from the engine's exact per-contact tally (the validation mode) instead of the balance.
  bool exact_dissipation_ = false;
  // Stop once the column is this short (SimulateOptions::stop_below_h_mm).
  std::optional<double> stop_below_h_mm_;
  PackingScope packing_scope_ = PackingScope::kThisBuild;  // kAnyBuild: as a sweep keeps them
  silotwin::Run Series(const std::string& out) { return ReadRuns(dir_ / out).at(0); }

  std::filesystem::path dir_;
};

// Count of crossings of a run between two times, from its Q and the window (Q integrates back to
// the counts only approximately; we use the recorded number of grains in the silo instead).
inline double GrainsOut(const silotwin::Run& r, double t0, double t1) {
  const auto& t = r.at("t_s").values;
  const auto& n = r.at("N_in_silo").values;
  auto at = [&](double time) {
    const auto it = std::lower_bound(t.begin(), t.end(), time - 1e-9);
    return n[static_cast<std::size_t>(
        std::min<std::ptrdiff_t>(it - t.begin(), static_cast<std::ptrdiff_t>(t.size()) - 1))];
  };
  return at(t0) - at(t1);
}

// Mean flow rate out of the silo over [t0, t1] from grain counts n(t) sampled at times t, with
// its standard error from the scatter of the counts in `blocks` equal blocks (batch means: honest
// whether the flow is Poisson-like, more regular, or bursty, as long as a block outlasts the
// correlation time of the flow, a few ms here).
struct RateWithError {
  double rate = 0, std_error = 0;
};
inline RateWithError BlockRate(const std::vector<double>& t, const std::vector<double>& n,
                               double t0, double t1, int blocks) {
  auto at = [&](double time) {  // n at the first sample at or after `time`
    const auto it = std::lower_bound(t.begin(), t.end(), time - 1e-9);
    return n[static_cast<std::size_t>(
        std::min<std::ptrdiff_t>(it - t.begin(), static_cast<std::ptrdiff_t>(t.size()) - 1))];
  };
  const double len = (t1 - t0) / blocks;
  double sum = 0, sum2 = 0;
  for (int b = 0; b < blocks; ++b) {
    const double out = at(t0 + b * len) - at(t0 + (b + 1) * len);
    sum += out;
    sum2 += out * out;
  }
  const double mean = sum / blocks;
  const double var = (sum2 - blocks * mean * mean) / (blocks - 1);
  return {mean / len, std::sqrt(var / blocks) / len};
}

inline double MeanOf(const silotwin::Run& r, const std::string& column, double t0, double t1) {
  const auto& t = r.at("t_s").values;
  const auto& v = r.at(column).values;
  double sum = 0;
  int n = 0;
  for (std::size_t i = 0; i < t.size(); ++i)
    if (t[i] >= t0 && t[i] <= t1) sum += v[i], ++n;
  return n ? sum / n : std::nan("");
}

}  // namespace silotwin::twin
