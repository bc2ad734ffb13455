// The fitted laws recover known constants from synthetic runs, with uncertainties that are honest:
// over many noise seeds the pulls (estimate - truth) / std_error have mean 0 and sd 1.
#include "silotwin/calibration/fitted_laws.hpp"

#include <cmath>
#include <numeric>

#include <gtest/gtest.h>

#include "silotwin/core/error.hpp"
#include "synthetic_runs.hpp"

namespace silotwin::calib {
namespace {

using testing::BeverlooRun;
using testing::ExperimentToml;

constexpr double kC = 0.58, kK = 1.6;
const double kOrifices_mm[] = {6.0, 8.0, 10.0, 12.0, 15.0};

std::vector<BeverlooObservation> BeverlooObservations(unsigned seed) {
  std::vector<BeverlooObservation> obs;
  for (double d_mm : kOrifices_mm) {
    const std::string toml = ExperimentToml(d_mm);
    const Experiment e = ParseExperiment(toml, "x");
    const double q = e.beverloo_flow_per_s(kC, kK);
    obs.push_back(ObserveBeverloo(
        BeverlooRun(fmt::format("D{}", d_mm), toml, q, seed * 31u + static_cast<unsigned>(d_mm))));
  }
  return obs;
}

struct PullStats {
  double mean = 0, sd = 0;
};
PullStats Stats(const std::vector<double>& v) {
  PullStats s;
  s.mean = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  for (double x : v) s.sd += (x - s.mean) * (x - s.mean);
  s.sd = std::sqrt(s.sd / static_cast<double>(v.size() - 1));
  return s;
}

TEST(BeverlooLaw, MatchesTheExperimentFilesFormula) {
  const Experiment e = ParseExperiment(ExperimentToml(12.0), "x");
  EXPECT_NEAR(BeverlooFlow(0.6, 2.1, 12e-3, 1e-3, e.number_density_per_m3()),
              e.beverloo_flow_per_s(0.6, 2.1), 1e-9 * e.beverloo_flow_per_s(0.6, 2.1));
}

TEST(BeverlooFit, RecoversCAndKWithinTheirUncertainty) {
  for (unsigned seed : {1u, 2u, 3u}) {
    const auto fit = FitBeverloo(BeverlooObservations(seed));
    // 3 sigma: a failure rate of 0.3 % per parameter and seed if the errors are honest.
    EXPECT_NEAR(fit.C.value, kC, 3 * fit.C.std_error) << "seed " << seed;
    EXPECT_NEAR(fit.k.value, kK, 3 * fit.k.std_error) << "seed " << seed;
    // C and k trade off along the data: strongly positively correlated with orifices >> d.
    EXPECT_GT(fit.correlation, 0.5);
    EXPECT_EQ(fit.dof, 3);
    // 3 % noise on ~1000 samples: C to about a percent, not to 1e-6 and not to 50 %.
    EXPECT_LT(fit.C.std_error, 0.05 * kC);
    EXPECT_GT(fit.C.std_error, 1e-4 * kC);
  }
}

TEST(BeverlooFit, UncertaintiesAreHonestOverManySeeds) {
  std::vector<double> pull_C, pull_k, chi2;
  for (unsigned seed = 100; seed < 300; ++seed) {
    const auto fit = FitBeverloo(BeverlooObservations(seed));
    pull_C.push_back((fit.C.value - kC) / fit.C.std_error);
    pull_k.push_back((fit.k.value - kK) / fit.k.std_error);
    chi2.push_back(fit.chi2);
  }
  // 200 seeds: the sample mean of a unit pull has sd 0.07 and its sd has sd 0.05; the batch-means
  // errors (19 dof each) widen the pull by about 5 %. Bounds at ~4 sigma of those.
  for (const auto& pulls : {pull_C, pull_k}) {
    const auto s = Stats(pulls);
    EXPECT_NEAR(s.mean, 0.0, 0.3);
    EXPECT_GT(s.sd, 0.8);
    EXPECT_LT(s.sd, 1.3);
  }
  // chi^2 with 3 dof has mean 3 (sd of the mean over 200 seeds 0.17).
  EXPECT_NEAR(Stats(chi2).mean, 3.0, 0.9);
}

TEST(BeverlooFit, RefusesTooFewOrifices) {
  std::vector<BeverlooObservation> obs;
  for (double d_mm : {10.0, 12.0, 12.0}) {
    const std::string toml = ExperimentToml(d_mm);
    obs.push_back(ObserveBeverloo(BeverlooRun("r", toml, 1000, 5)));
  }
  try {
    FitBeverloo(obs);
    FAIL() << "two orifices accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("3 or more different orifice"), std::string::npos)
        << e.what();
  }
}

TEST(BeverlooFit, RefusesAnOrificeAtOrBelowKd) {
  // k = 1.9 (the experiment file's default) and d = 1 mm: D = 1.8 mm jams.
  EXPECT_THROW(ObserveBeverloo(BeverlooRun("tiny", ExperimentToml(1.8), 10, 1)), InputError);
}

TEST(BeverlooFit, RefusesAFitThatPushesKToTheOrifice) {
  // Runs whose Q does not fall towards a small orifice: the fit would need D - k d -> 0.
  std::vector<BeverlooObservation> obs;
  for (double d_mm : {2.0, 10.0, 15.0}) {
    const std::string toml = ExperimentToml(d_mm);
    const double q = d_mm < 3 ? 3000.0 : ParseExperiment(toml, "x").beverloo_flow_per_s(kC, kK);
    obs.push_back(ObserveBeverloo(BeverlooRun(fmt::format("D{}", d_mm), toml, q, 3)));
  }
  // Either the law is driven to the domain edge (InputError) or it fits with a chi^2 that shows
  // the runs do not follow it; silently accepting a good fit would be wrong.
  try {
    const auto fit = FitBeverloo(obs);
    EXPECT_GT(fit.chi2, 100.0);
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("D <= k d"), std::string::npos) << e.what();
  }
}

TEST(BeverlooFit, RefusesForcedEmptyAndAllTransientRuns) {
  EXPECT_THROW(ObserveBeverloo(BeverlooRun("forced", ExperimentToml(12, 40, 130), 1000, 1)),
               InputError);
  silotwin::Run empty = BeverlooRun("empty", ExperimentToml(12), 1000, 1, 0);
  EXPECT_THROW(ObserveBeverloo(empty), InputError);
  silotwin::Run stopped = BeverlooRun("stopped", ExperimentToml(12), 0.0, 1);
  EXPECT_THROW(ObserveBeverloo(stopped), InputError);
  // 1 s of flow that is ramp-up and collapse only: nothing is left once transients are cut.
  silotwin::Run transient =
      BeverlooRun("transient", ExperimentToml(12), 1000, 1, 60, 0.02, 0.03, 0.6, 0.6);
  EXPECT_THROW(ObserveBeverloo(transient), InputError);
  silotwin::Run no_file = BeverlooRun("nofile", ExperimentToml(12), 1000, 1);
  no_file.files.clear();
  EXPECT_THROW(ObserveBeverloo(no_file), InputError);
}

// ---- master curve ------------------------------------------------------------------------------

constexpr double kMu0 = 0.35, kAlpha = 2.5;

// A discharge from h = 150 mm to 5 mm at constant rate with W_D* on the master curve plus iid noise
// of sd `noise`, and (optionally) a few spikes of 10x, as the ends of a real run produce.
silotwin::Run MasterCurveRun(const std::string& name, double silo_mm, unsigned seed, double noise,
                             bool spikes, bool as_power) {
  const std::string toml = ExperimentToml(12, silo_mm);
  silotwin::Run run = BeverlooRun(name, toml, 1000, seed, 1200, 0.01, 0.0);
  const Experiment e = ParseExperiment(toml, name);
  std::mt19937_64 rng(seed + 7);
  std::normal_distribution<double> normal(0.0, noise);
  auto& h = const_cast<std::vector<double>&>(run.at("h_mm").values);
  const auto& q = run.at("Q_per_s").values;
  std::vector<double> w(run.rows()), p(run.rows()), wd(run.rows());
  for (std::size_t i = 0; i < run.rows(); ++i) {
    h[i] = 150.0 - 145.0 * static_cast<double>(i) / static_cast<double>(run.rows() - 1);
    w[i] = kMu0 * (4 * h[i] / silo_mm + kAlpha) + normal(rng);
    if (spikes && i % 400 == 200) w[i] *= 10;
    p[i] = 200.0 + 5 * h[i];
    wd[i] = w[i] * p[i] * q[i] / e.number_density_per_m3();
  }
  if (as_power) {
    run.add("P_mean_Pa", p);
    run.add("W_D_W", wd);
  } else {
    run.add("W_D_star", w);
  }
  return run;
}

std::vector<MasterCurvePoint> MasterCurvePoints(unsigned seed, double noise, bool spikes,
                                                bool as_power = false) {
  std::vector<MasterCurvePoint> points;
  for (double silo_mm : {30.0, 40.0}) {
    auto p = ObserveMasterCurve(MasterCurveRun(fmt::format("Ds{}", silo_mm), silo_mm,
                                               seed * 17u + static_cast<unsigned>(silo_mm), noise,
                                               spikes, as_power));
    points.insert(points.end(), p.begin(), p.end());
  }
  return points;
}

TEST(MasterCurveFit, RecoversMu0AndAlphaWithinTheirUncertainty) {
  for (unsigned seed : {1u, 2u, 3u}) {
    const auto fit = FitMasterCurve(MasterCurvePoints(seed, 0.3, false));
    EXPECT_NEAR(fit.mu_0.value, kMu0, 3 * fit.mu_0.std_error);
    EXPECT_NEAR(fit.alpha.value, kAlpha, 3 * fit.alpha.std_error);
    EXPECT_EQ(fit.points, 24u);
  }
}

TEST(MasterCurveFit, ComputesWDStarFromPowerPressureAndFlow) {
  const auto direct = FitMasterCurve(MasterCurvePoints(4, 0.3, false, false));
  const auto computed = FitMasterCurve(MasterCurvePoints(4, 0.3, false, true));
  EXPECT_NEAR(direct.mu_0.value, computed.mu_0.value, 1e-9);
  EXPECT_NEAR(direct.alpha.value, computed.alpha.value, 1e-8);
}

TEST(MasterCurveFit, SpikesAreDownweightedNotFitted) {
  // A 10x spike every 400 samples lifts a quarter of the bins by ~0.5 (15 robust sd); Huber
  // keeps mu_0 and alpha within a few per cent and reports the spiked bins as downweighted.
  for (unsigned seed : {5u, 6u}) {
    const auto fit = FitMasterCurve(MasterCurvePoints(seed, 0.3, true));
    EXPECT_NEAR(fit.mu_0.value, kMu0, 0.05 * kMu0);
    EXPECT_NEAR(fit.alpha.value, kAlpha, 0.15 * kAlpha);
    EXPECT_GT(fit.downweighted, 0u);
  }
}

TEST(MasterCurveFit, UncertaintiesAreHonestOverManySeeds) {
  std::vector<double> pull_mu, pull_alpha;
  for (unsigned seed = 1000; seed < 1200; ++seed) {
    const auto fit = FitMasterCurve(MasterCurvePoints(seed, 0.3, false));
    pull_mu.push_back((fit.mu_0.value - kMu0) / fit.mu_0.std_error);
    pull_alpha.push_back((fit.alpha.value - kAlpha) / fit.alpha.std_error);
  }
  // The error scale comes from the MAD of 24 points (a noisier scale than the sd), which widens
  // the pulls by a few per cent; same 4-sigma bounds as for Beverloo.
  for (const auto& pulls : {pull_mu, pull_alpha}) {
    const auto s = Stats(pulls);
    EXPECT_NEAR(s.mean, 0.0, 0.3);
    EXPECT_GT(s.sd, 0.8);
    EXPECT_LT(s.sd, 1.3);
  }
}

TEST(MasterCurveFit, RefusesRunsWithoutTheColumnsOrWithoutARangeOfH) {
  silotwin::Run bare = BeverlooRun("bare", ExperimentToml(12), 1000, 1);
  EXPECT_THROW(ObserveMasterCurve(bare), InputError);
  std::vector<MasterCurvePoint> flat = {{"a", 2.0, 1.0}, {"a", 2.0, 1.1}, {"a", 2.0, 0.9}};
  EXPECT_THROW(FitMasterCurve(flat), InputError);
  EXPECT_THROW(FitMasterCurve(std::span(flat).first(2)), InputError);
}

}  // namespace
}  // namespace silotwin::calib
