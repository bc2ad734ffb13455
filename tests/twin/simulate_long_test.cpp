// The silo twin against published laws and LIGGGHTS, in runs too long for the sanitizer suite
// (label `long`; Release CI runs them): the unforced flow's steady rate and falling pressure,
// Beverloo's law over five orifices and the LIGGGHTS anchor scene's flow rate (the forced
// discharge is in forced_long_test.cpp). Quicker checks of the same machinery run unlabelled in
// simulate_test.cpp.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <numeric>

#include "silotwin/calibration/fitted_laws.hpp"
#include "silotwin/core/toml_reader.hpp"
#include "simulate_fixture.hpp"

namespace silotwin::twin {
namespace {

// In the long suite: 10 s in Release but 90 s under the sanitizers, where the chaotic discharge
// also differs in the last bits; Release CI runs it (scripts/test runs every test). Unforced: Q is
// constant over the middle of the discharge and the bottom pressure falls.
TEST_F(SimulateTest, UnforcedFlowIsSteadyAndBottomPressureFalls) {
  SceneOptions o;
  o.fill_mm = 16;
  o.duration_s = 0.85;
  const Scene scene = MakeScene(o, "unforced");
  ASSERT_TRUE(Run(scene, "unforced.h5").finished);
  const silotwin::Run r = Series("unforced.h5");
  // Two halves of the middle of the discharge (after the 0.05 s start-up): equal counts within
  // 3 sigma of their difference, sigma = sqrt(n1 + n2) for Poisson-like counts.
  const double n1 = GrainsOut(r, 0.05, 0.25), n2 = GrainsOut(r, 0.25, 0.45);
  EXPECT_GT(n1, 200);
  EXPECT_LT(std::abs(n1 - n2), 3 * std::sqrt(n1 + n2)) << n1 << " vs " << n2;
  // Bottom pressure: the mean over 0.75-0.85 s is below the mean over 0.05-0.15 s by more than
  // 10 %. While the column is taller than about a Janssen length (lambda = Ds / (4 K mu_w) ~ Ds =
  // 16 mm) the base hardly feels the height: measured flat at 160-165 Pa while h fell from 16.4 to
  // 12.6 mm, so a short run cannot show the fall. By 0.8 s h is ~7 mm, where Janssen's
  // 1 - exp(-h / lambda) has fallen by ~45 %.
  const double p_early = MeanOf(r, "P_bottom_Pa", 0.05, 0.15);
  const double p_late = MeanOf(r, "P_bottom_Pa", 0.75, 0.85);
  EXPECT_GT(p_early, 0);
  EXPECT_LT(p_late, 0.9 * p_early) << p_early << " -> " << p_late;
  // Height falls with the grains: h and N both decrease.
  EXPECT_LT(r.at("h_mm").values.back(), r.at("h_mm").values.front() - 2.0);
}

// Beverloo: unforced Q through five orifices (D = 5-9 mm, d = 1 mm) fits
// Q = C (rho_b/m) sqrt(g) (D - k d)^(5/2) with C and k in the published ranges (C 0.5-0.7,
// k 1.4-3), by the calibration module's Ceres fit with its uncertainties.
//
// The set-up is what Beverloo's law needs and what the first attempt (16 mm tube, D = 5-7 mm,
// C = 0.47, k = 1.28) lacked: a tube 2.7-4.8 orifices wide (Ds = 24 mm) filled above its diameter
// (26 mm), rho_b the settled column's own (the run's packing_number_density_per_m3, phi ~ 0.58,
// rather than the experiment file's nominal 0.59), Q in 5 ms windows (each sample its own count,
// so that the batch-means error of the fit's observations is honest) over 0.05-0.3 s, after the
// start-up. The stiffness is softened 100x (Q does not depend on it; the step grows 10x).
// D = 4 mm is left out: it clogs (20 grains in 0.3 s; arches form at D/d = 4 for monodisperse
// frictional spheres), and Beverloo's law is for continuous flow.
// Measured (2026-12-13, these scenes run by `silotwin simulate` on the engine before its exact
// tally; ~55 CPU-s per orifice): Q = 1372 +- 36, 2540 +- 64, 4160 +- 66, 6244 +- 77, 9148 +- 82 /s
// for D = 5-9 mm, phi = 0.5847; C = 0.531 +- 0.014, k = 1.49 +- 0.06 (corr 0.97), chi^2 = 3.0 / 3.
// The fit drifts with the orifices it sees (D = 5-7: C 0.51, k 1.42; 6-9: C 0.54, k 1.56): the
// first attempt's three small orifices, fitted unweighted, were the main cause of its low C and k;
// the same three here gave Q within 4 % of the 16 mm tube's. This test on the engine with the
// exact tally (another realisation of the same chaotic flow; 511 s wall at load ~5-10): Q = 1340,
// 2460, 4136, 6384, 9404 /s -> C = 0.576 +- 0.018, k = 1.67 +- 0.07, chi^2 = 3.8 / 3. The two
// realisations differ by ~2 sigma in C: the batch-means errors may be somewhat optimistic.
TEST_F(SimulateTest, BeverlooLawOverFiveOrifices) {
  std::vector<calib::BeverlooObservation> observations;
  for (double d : {6.0, 5.0, 8.0, 7.0, 9.0}) {
    SceneOptions o;
    o.silo_mm = 24;
    o.orifice_mm = d;
    o.fill_mm = 26;
    o.duration_s = 0.3;
    o.interval_s = 0.005;
    o.Q_window_s = 0.005;
    const Scene scene = MakeScene(o, fmt::format("bev{}", d));
    const SimulateSummary s = Run(scene, fmt::format("bev{}.h5", d));
    ASSERT_TRUE(s.finished);
    EXPECT_EQ(s.packing_reused, d != 6.0);  // the orifice is not part of the packing's key
    const silotwin::Run r = Series(fmt::format("bev{}.h5", d));
    calib::WindowOptions window;
    window.t_begin_s = 0.05;
    window.t_end_s = 0.3;
    calib::BeverlooObservation ob = calib::ObserveBeverloo(r, window);
    ob.number_density_per_m3 = r.numbers.at("packing_number_density_per_m3");
    // A random packing of frictional spheres: between random loose (~0.55) and random close (0.64).
    EXPECT_GT(r.numbers.at("packing_fraction"), 0.55);
    EXPECT_LT(r.numbers.at("packing_fraction"), 0.64);
    std::printf("D = %.0f mm: Q = %.0f +- %.0f /s, packing fraction %.4f\n", d, ob.Q_per_s,
                ob.Q_err_per_s, r.numbers.at("packing_fraction"));
    observations.push_back(ob);
  }
  const calib::BeverlooFit fit = calib::FitBeverloo(observations);
  std::printf("Beverloo fit: C = %.3f +- %.3f, k = %.2f +- %.2f (corr %.2f), chi2 = %.1f / %d\n",
              fit.C.value, fit.C.std_error, fit.k.value, fit.k.std_error, fit.correlation, fit.chi2,
              fit.dof);
  RecordProperty("beverloo_C", std::to_string(fit.C.value));
  RecordProperty("beverloo_k", std::to_string(fit.k.value));
  // In the published ranges within two standard errors.
  EXPECT_GT(fit.C.value + 2 * fit.C.std_error, 0.5);
  EXPECT_LT(fit.C.value - 2 * fit.C.std_error, 0.7);
  EXPECT_GT(fit.k.value + 2 * fit.k.std_error, 1.4);
  EXPECT_LT(fit.k.value - 2 * fit.k.std_error, 3.0);
  // And the law describes the five rates: chi^2 below its 99.9 % point for 3 degrees of freedom.
  EXPECT_LT(fit.chi2, 16.3);
}

// The LIGGGHTS anchor scene (data_samples/scenes/liggghts_reference.toml: LIGGGHTS' own settled
// packing of 15,000 grains, the same contact law, walls and step, unsoftened) discharges at
// LIGGGHTS' rate. The golden file is LIGGGHTS' n_in_silo(t) (bench/twin/liggghts_reference.sh;
// it records no pressure or height to compare). Both rates are the grains out over 0.02-0.15 s
// (the flow starts at 6 ms and is steady from ~20 ms in both), each with its standard error from
// the scatter of its counts in 13 blocks of 10 ms; they must agree within 3 combined sigma.
// 0.15 s of this scene is 1.2e9 particle-steps. Measured (2026-12-13, this scene with 1 thread by
// `silotwin simulate`, 302 CPU-s on the loaded machine): silotwin 2254 +- 82 /s, LIGGGHTS
// 2285 +- 86 /s, 0.26 sigma apart; energy closure 0.003 %.
TEST_F(SimulateTest, LiggghtsAnchorSceneGivesTheSameFlowRate) {
  const std::filesystem::path scenes = SILOTWIN_SOURCE_DIR "/data_samples/scenes";
  std::string text = ReadTextFile(scenes / "liggghts_reference.toml");
  const std::string full = "duration_s = 0.3";
  ASSERT_NE(text.find(full), std::string::npos);
  text.replace(text.find(full), full.size(), "duration_s = 0.15");
  const Scene scene = ParseScene(text, (scenes / "liggghts_reference.toml").string(), scenes);
  ASSERT_TRUE(Run(scene, "ref.h5").finished);
  const silotwin::Run r = Series("ref.h5");

  std::vector<double> lt, ln;
  std::ifstream golden(SILOTWIN_SOURCE_DIR "/tests/twin/golden/liggghts_dis_D6.csv");
  std::string line;
  std::getline(golden, line);  // header t_s,n_in_silo,n_atoms_in_box
  while (std::getline(golden, line)) {
    double t = 0, n = 0;
    if (std::sscanf(line.c_str(), "%lf,%lf", &t, &n) == 2) lt.push_back(t), ln.push_back(n);
  }
  ASSERT_GT(lt.size(), 300u);
  const double t0 = 0.02, t1 = 0.15;
  const int blocks = 13;
  const RateWithError liggghts = BlockRate(lt, ln, t0, t1, blocks);
  const RateWithError twin =
      BlockRate(r.at("t_s").values, r.at("N_in_silo").values, t0, t1, blocks);
  const double sigma = std::hypot(liggghts.std_error, twin.std_error);
  std::printf(
      "anchor scene Q over %.2f-%.2f s: silotwin %.0f +- %.0f /s, LIGGGHTS %.0f +- %.0f /s "
      "(difference %.1f sigma)\n",
      t0, t1, twin.rate, twin.std_error, liggghts.rate, liggghts.std_error,
      (twin.rate - liggghts.rate) / sigma);
  RecordProperty("Q_silotwin", std::to_string(twin.rate));
  RecordProperty("Q_liggghts", std::to_string(liggghts.rate));
  EXPECT_GT(liggghts.rate, 2000);  // the golden itself: 2,353 /s over 0.05-0.3 s
  EXPECT_LT(std::abs(twin.rate - liggghts.rate), 3 * sigma);
}

}  // namespace
}  // namespace silotwin::twin
