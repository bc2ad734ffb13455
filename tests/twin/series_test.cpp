// The discharge series: Q from crossing times against known rates, and the run written in the
// shared schema reads back with every column, unit, verbatim file and number.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "silotwin/twin/series.hpp"

namespace silotwin::twin {
namespace {

TEST(FlowFromCrossings, RecoversAConstantRateAndClipsAtTheEnds) {
  // 1000 crossings/s, evenly spaced at (k + 0.5) ms over 1 s.
  std::vector<double> crossings;
  for (int k = 0; k < 1000; ++k) crossings.push_back((k + 0.5) * 1e-3);
  const std::vector<double> t = {0.0, 0.25, 0.5, 1.0};
  const auto q = FlowFromCrossings(crossings, t, 0.1, 0.0, 1.0, 1.0);
  // A 0.1 s window holds 100 +- 1 evenly spaced crossings: 1000 +- 10 /s. At t = 0 and t = 1 the
  // window is clipped to 0.05 s, which must not halve the rate.
  for (double v : q) EXPECT_NEAR(v, 1000.0, 20.0);
  // Coarse-grained: each crossing stands for 8 grains.
  EXPECT_NEAR(FlowFromCrossings(crossings, {0.5}, 0.1, 0.0, 1.0, 8.0)[0], 8000.0, 80.0);
  // No crossings after the flow stopped.
  EXPECT_EQ(FlowFromCrossings(crossings, {1.5}, 0.1, 0.0, 2.0, 1.0)[0], 0.0);
}

TEST(DischargeRecorder, RunReadsBackInTheSharedSchema) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("silotwin_series_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "exp.toml") << "[silo]\ndiameter_mm = 20.0\norifice_mm = 6.0\nheight_mm = "
                                     "100.0\n[grains]\ndiameter_mm = 1.0\ndensity_kg_m3 = 2500.0\n"
                                     "bulk_density_kg_m3 = 1475.0\n[piston]\nheight_mm = 10.0\n"
                                     "diameter_mm = 19.0\nmass_g = 20.0\n";
  const std::string scene_text =
      "experiment = \"exp.toml\"\n[material]\nyoung_modulus_Pa = 7e7\npoisson_ratio = 0.25\n"
      "restitution = 0.95\nfriction = 0.5\n[time_step]\nstep_s = 2e-6\n[fill]\nheight_mm = 30.0\n"
      "[run]\nduration_s = 0.2\n[output]\ninterval_s = 0.01\nQ_window_s = 0.02\n";
  const Scene scene = ParseScene(scene_text, (dir / "s.toml").string(), dir);
  DischargeRecorder rec;
  for (int k = 0; k < 200; ++k) rec.add_crossing(k * 1e-3);  // 1000 /s for 0.2 s
  for (int i = 0; i <= 20; ++i) {
    Sample s;
    s.t_s = 0.01 * i;
    s.h_mm = 30 - 0.1 * i;
    s.P_mean_Pa = 100.0;
    s.W_D_W = 1e-3;
    s.piston_z_mm = s.piston_v_mm_s = std::nan("");
    rec.add_sample(s);
  }
  EnergyBalance b{1.0, 0.9, 0.02, -0.01, 0.08};
  EXPECT_NEAR(b.closure_error(), 0.01, 1e-12);
  WriteRuns(dir / "run.h5", {rec.build(scene, 0.2, b)});
  const auto runs = ReadRuns(dir / "run.h5");
  ASSERT_EQ(runs.size(), 1u);
  const silotwin::Run& r = runs[0];
  EXPECT_EQ(r.kind, "simulation");
  for (const char* c :
       {"t_s", "h_mm", "Q_per_s", "N_in_silo", "piston_z_mm", "piston_v_mm_s", "P_bottom_Pa",
        "P_mean_Pa", "W_D_W", "W_in_W", "E_kin_J", "E_el_J", "W_D_star"})
    EXPECT_NE(r.find(c), nullptr) << c;
  EXPECT_EQ(r.at("Q_per_s").unit, "1/s");
  EXPECT_EQ(r.at("P_mean_Pa").unit, "Pa");
  EXPECT_NE(r.at("Q_per_s").description.find("0.02 s"), std::string::npos);  // the window stated
  EXPECT_NEAR(r.at("Q_per_s").values[10], 1000.0, 1e-6);
  // W_D* = (rho_b/m) W_D / (P Q) with rho_b/m = 1475 / (2500 pi/6 1e-9) grains/m^3.
  const double n = 1475.0 / (2500.0 * M_PI / 6 * 1e-9);
  EXPECT_NEAR(r.at("W_D_star").values[10], n * 1e-3 / (100.0 * 1000.0), 1e-6 * n * 1e-8);
  EXPECT_EQ(r.files.at("scene.toml"), scene_text);
  EXPECT_EQ(r.files.at("experiment.toml"), scene.experiment.source_text);
  EXPECT_EQ(r.numbers.at("energy_closure_error"), b.closure_error());
  EXPECT_EQ(r.numbers.at("Q_window_s"), 0.02);
  EXPECT_EQ(r.numbers.at("coarse_graining"), 1.0);
  EXPECT_TRUE(r.info.count("tool_version"));

  // A run without the energy tallies (a calibration's replay) has no column or number that would
  // need them, and the rest unchanged.
  const silotwin::Run lean = rec.build(scene, 0.2, std::nullopt);
  for (const char* c : {"P_mean_Pa", "W_D_W", "W_in_W", "E_el_J", "W_D_star"})
    EXPECT_EQ(lean.find(c), nullptr) << c;
  for (const char* c : {"energy_in_J", "energy_dissipated_J", "energy_closure_error"})
    EXPECT_EQ(lean.numbers.count(c), 0u) << c;
  for (const char* c : {"t_s", "h_mm", "Q_per_s", "N_in_silo", "P_bottom_Pa", "E_kin_J"})
    ASSERT_NE(lean.find(c), nullptr) << c;
  EXPECT_EQ(lean.at("Q_per_s").values, r.at("Q_per_s").values);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace silotwin::twin
