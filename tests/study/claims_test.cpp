// The claims analysis (claims.hpp) on synthetic sweeps with a known truth: forced runs whose Q(h)
// rises as Q0 (1 + A exp(-h / lambda)), unforced ones flat, bottom pressures falling or rising, and
// W_D* on a master curve (30 % above it for friction 0.3), with correlated noise. The measured rises
// must agree with the noise-free truth within their errors, the master curve's constants must be
// recovered, and each claim's verdict must follow from the truth it was given.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/study/claims.hpp"
#include "silotwin/study/claims_page.hpp"
#include "support/cli_runner.hpp"

namespace silotwin::study {
namespace {

using silotwin::testing::TempDir;

constexpr double kTube = 30, kMu0 = 0.3, kAlpha = 2.0;

struct Truth {
  std::string row;
  double density = 2500, friction = 0.5, load_g = 0;  // 0: unforced
  double rise_amplitude = 0;                          // A
  double noise = 0.02;
  unsigned seed = 1;
  double piston_friction = std::nan("");  // NaN: the run records none (it follows the walls')
};

std::string ExperimentToml(double density) {
  return fmt::format(
      "[silo]\ndiameter_mm = {}\norifice_mm = 15.0\nheight_mm = 300.0\n[grains]\n"
      "diameter_mm = 1.0\ndensity_kg_m3 = {}\nbulk_density_kg_m3 = {}\n[piston]\n"
      "height_mm = 37.0\ndiameter_mm = 29.5\nmass_g = 10.0\n",
      kTube, density, 0.588 * density);
}

// A discharge from h = 4 Ds: the rate by the law, the grains' crossings a Poisson process at that
// rate, Q their count in a centred 0.05 s window sampled every 0.005 s (as the twin counts them),
// h by continuity, the pressures and W_D by their laws with short-correlated noise (`noise` 0:
// none, and Q the rate itself).
silotwin::Run Discharge(const Truth& truth) {
  const std::string toml = ExperimentToml(truth.density);
  const Experiment e = ParseExperiment(toml, truth.row);
  std::mt19937_64 rng(truth.seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  const double dt = 0.005, window = 0.05, q0 = 4e4, lambda = 30;
  const bool forced = truth.load_g > 0;
  std::vector<double> t, h, q, pb, pm, wd, rates, crossings;
  double height = 4 * kTube, next_crossing = 0, p_noise = 0, wd_noise = 0;
  for (int i = 0; height > 0.5; ++i) {
    const double time = i * dt;
    const double envelope = std::min({1.0, time / 0.1, height / 3.0});
    const double rate = q0 * (1 + truth.rise_amplitude * std::exp(-height / lambda)) * envelope;
    // The crossings of this interval, at the interval's rate.
    if (rate > 0) {
      std::exponential_distribution<double> gap(rate);
      for (next_crossing = std::max(next_crossing, time); next_crossing < time + dt;
           next_crossing += gap(rng))
        crossings.push_back(next_crossing);
    }
    p_noise = 0.5 * p_noise + std::sqrt(0.75) * truth.noise * normal(rng);
    wd_noise = 0.5 * wd_noise + std::sqrt(0.75) * (truth.noise > 0 ? 0.05 : 0.0) * normal(rng);
    const double p_bottom = (forced ? 1500 + 20000 / (height + 10) : 8 * height) * (1 + p_noise);
    const double p_mean = 0.5 * p_bottom + 50;
    const double w_star = kMu0 * (4 * height / kTube + kAlpha) * (truth.friction < 0.4 ? 1.3 : 1.0);
    t.push_back(time);
    h.push_back(height);
    rates.push_back(rate);
    pb.push_back(p_bottom);
    pm.push_back(p_mean);
    // The power dissipated at the true rate; the analysis divides by the counted Q.
    wd.push_back(w_star * p_mean * rate / e.number_density_per_m3() * (1 + wd_noise));
    height -= std::max(rate, 0.02 * q0) * dt / e.grains_per_mm();
  }
  // Counted in the window, or (a noise-free truth) the rate itself.
  for (std::size_t i = 0; i < t.size(); ++i) {
    const auto lo = std::lower_bound(crossings.begin(), crossings.end(), t[i] - window / 2);
    const auto hi = std::lower_bound(crossings.begin(), crossings.end(), t[i] + window / 2);
    q.push_back(truth.noise > 0 ? static_cast<double>(hi - lo) / window : rates[i]);
  }
  silotwin::Run run;
  run.name = truth.row;
  run.kind = "simulation";
  run.files["experiment.toml"] = toml;
  run.add("t_s", t);
  run.add("h_mm", h);
  run.add("Q_per_s", q);
  run.add("P_bottom_Pa", pb);
  run.add("P_mean_Pa", pm);
  run.add("W_D_W", wd);
  run.numbers = {{"friction", truth.friction},
                 {"piston_present", forced ? 1.0 : 0.0},
                 {"overweight_g", std::max(0.0, truth.load_g - 10)},
                 {"Q_window_s", window},
                 {"output_interval_s", dt}};
  if (!std::isnan(truth.piston_friction)) run.numbers["piston_friction"] = truth.piston_friction;
  return run;
}

// A sweep's directory as `silotwin sweep` leaves it: the runs and a summary naming them.
void WriteSweep(const std::filesystem::path& dir, const std::vector<Truth>& truths) {
  std::filesystem::create_directories(dir / "runs");
  nlohmann::json rows = nlohmann::json::array();
  for (const auto& truth : truths) {
    WriteRuns(dir / "runs" / (truth.row + ".h5"), {Discharge(truth)});
    rows.push_back({{"name", truth.row},
                    {"identity", "x"},
                    {"labels", nlohmann::json::object()},
                    {"settings", nlohmann::json::object()},
                    {"status", "finished"},
                    {"error", ""},
                    {"stop_reason", "empty"},
                    {"mean_Q_per_s", 4e4},
                    {"discharge_time_s", 1.0},
                    {"grains_out", 1e5},
                    {"energy_closure", 0.001},
                    {"wall_s", 1.0},
                    {"threads", 1},
                    {"packing_reused", false},
                    {"tool_version", "test"},
                    {"run_file", "runs/" + truth.row + ".h5"}});
  }
  std::ofstream(dir / "summary.json") << nlohmann::json{
      {"silotwin_format", "sweep_summary"},
      {"format_version", 1},
      {"study", "synthetic"},
      {"rows", rows}}.dump();
}

// The study's claims as truth: denser and stickier grains rise less, a heavier load more.
std::vector<Truth> PublishedTruth(double noise) {
  std::vector<Truth> out;
  unsigned seed = 1;
  for (double rho : {2500.0, 1000.0})
    for (double mu : {0.3, 0.5, 1.0}) {
      const std::string material = fmt::format("rho{}_mu{}", rho, mu);
      out.push_back({material + "_unforced", rho, mu, 0, 0, noise, seed++});
      for (double load : {50.0, 130.0}) {
        const double a = 0.6 * (load / 130) * (rho == 2500 ? 0.5 : 1.0) / (mu + 0.2);
        out.push_back({fmt::format("{}_F{}", material, load), rho, mu, load, a, noise, seed++});
      }
    }
  return out;
}

const Claim& ClaimOf(const ClaimsAnalysis& a, const std::string& id) {
  for (const auto& c : a.claims)
    if (c.id == id) return c;
  throw std::runtime_error("no claim " + id);
}

TEST(Claims, MeasuredRisesAgreeWithTheNoiseFreeTruthWithinTheirErrors) {
  TempDir noisy("claims_noisy"), exact("claims_exact");
  WriteSweep(noisy.path(), PublishedTruth(0.02));
  WriteSweep(exact.path(), PublishedTruth(0));
  const ClaimsAnalysis a = AnalyseClaims(noisy.path()), b = AnalyseClaims(exact.path());
  ASSERT_EQ(a.runs.size(), 18u);
  ASSERT_EQ(b.runs.size(), 18u);
  int within_two = 0;
  for (std::size_t i = 0; i < a.runs.size(); ++i) {
    SCOPED_TRACE(a.runs[i].row);
    const double pull = (a.runs[i].rise.value - b.runs[i].rise.value) / a.runs[i].rise.error;
    EXPECT_LT(std::abs(pull), 4.0);
    within_two += std::abs(pull) < 2;
    // An unforced run's truth is flat: its rise is 0 up to the (noise-free) start-up.
    if (!a.runs[i].forced) {
      EXPECT_NEAR(b.runs[i].rise.value, 0.0, 1e-3);
    }
    EXPECT_EQ(a.runs[i].density_kg_m3, b.runs[i].density_kg_m3);
  }
  // Honest errors: most pulls (95 % for Gaussian ones) within 2; 14 of 18 allows for batch means'
  // own scatter.
  EXPECT_GE(within_two, 14);
}

TEST(Claims, TheStudysTruthGivesEveryClaimAndTheMasterCurve) {
  TempDir dir("claims_truth");
  WriteSweep(dir.path(), PublishedTruth(0.02));
  const ClaimsAnalysis a = AnalyseClaims(dir.path());
  EXPECT_EQ(a.study, "synthetic");
  EXPECT_EQ(ClaimOf(a, "a").verdict, "holds") << ClaimsText(a);
  for (const char* id : {"b", "c", "d"})
    EXPECT_TRUE(ClaimOf(a, id).verdict.starts_with("holds (")) << ClaimsText(a);
  ASSERT_TRUE(a.master_curve.has_value());
  EXPECT_NEAR(a.master_curve->mu_0.value, kMu0, 3 * a.master_curve->mu_0.std_error);
  EXPECT_NEAR(a.master_curve->alpha.value, kAlpha, 3 * a.master_curve->alpha.std_error);
  for (const auto& m : a.runs) {
    SCOPED_TRACE(m.row);
    if (m.friction < kMasterCurveMinFriction)
      EXPECT_NEAR(m.master_deviation.value, 0.3, 0.05);  // 30 % above the curve, by construction
    else
      EXPECT_NEAR(m.master_deviation.value, 0.0, 0.05);
  }
}

TEST(Claims, AClaimTheRunsContradictIsSaidNotToHold) {
  TempDir dir("claims_contradicted");
  std::vector<Truth> truth = PublishedTruth(0.02);
  for (auto& t : truth) {
    if (t.load_g == 0 && t.friction == 1.0) t.rise_amplitude = 0.5;  // unforced Q rising with h
    if (t.load_g > 0 && t.density == 2500) t.rise_amplitude *= 6;    // denser grains rise more
  }
  WriteSweep(dir.path(), truth);
  const ClaimsAnalysis a = AnalyseClaims(dir.path());
  EXPECT_TRUE(ClaimOf(a, "a").verdict.starts_with("does not hold")) << ClaimsText(a);
  EXPECT_TRUE(ClaimOf(a, "c").verdict.starts_with("denser grains: does not hold")) << ClaimsText(a);
}

// The studies' extra rows: the friction-1.0 forced runs again under a piston of friction 0.5,
// beside the grid's. Such runs are a material of their own for the loads (claim b), and the
// friction comparison (claim c) sets each run at 1.0 against those at 0.5, never one piston
// against the other.
TEST(Claims, RunsUnderAPistonOfItsOwnFrictionAreAMaterialOfTheirOwn) {
  TempDir dir("claims_piston");
  std::vector<Truth> truth = PublishedTruth(0.02);
  unsigned seed = 100;
  for (const Truth& t : PublishedTruth(0.02))
    if (t.friction == 1.0 && t.load_g > 0) {
      Truth own = t;
      own.row += "_piston0.5";
      own.piston_friction = 0.5;
      own.seed = seed++;
      truth.push_back(own);
    }
  WriteSweep(dir.path(), truth);
  const ClaimsAnalysis a = AnalyseClaims(dir.path());
  ASSERT_EQ(a.runs.size(), 22u);
  const auto has = [](const Claim& c, const std::string& text) {
    return std::any_of(c.evidence.begin(), c.evidence.end(),
                       [&](const std::string& line) { return line.find(text) != line.npos; });
  };
  const Claim& b = ClaimOf(a, "b");
  EXPECT_TRUE(has(b, "130 g against 50 g (rho 2500, mu 1, piston mu 0.5)")) << ClaimsText(a);
  EXPECT_TRUE(has(b, "130 g against 50 g (rho 2500, mu 1)")) << ClaimsText(a);
  EXPECT_FALSE(has(b, "130 g against 130 g")) << ClaimsText(a);
  const Claim& c = ClaimOf(a, "c");
  EXPECT_TRUE(has(c, "friction 1, piston mu 0.5 against 0.5 (rho 2500, 130 g)")) << ClaimsText(a);
  EXPECT_TRUE(has(c, "friction 1 against 0.5 (rho 2500, 130 g)")) << ClaimsText(a);
  EXPECT_FALSE(has(c, "friction 1 against 1")) << ClaimsText(a);
  EXPECT_FALSE(has(c, "0.5 against 1")) << ClaimsText(a);
  EXPECT_TRUE(has(c, "density 2500 against 1000 (mu 1, piston mu 0.5, 130 g)")) << ClaimsText(a);
  for (const char* id : {"b", "c"})
    EXPECT_TRUE(ClaimOf(a, id).verdict.starts_with("holds (")) << ClaimsText(a);
}

TEST(Claims, ADirectoryWithoutASweepIsBadInput) {
  TempDir dir("claims_empty");
  EXPECT_THROW(AnalyseClaims(dir.path()), InputError);
}

}  // namespace
}  // namespace silotwin::study
