// The cost estimate (twin/cost.hpp) against the runs it forecasts and against hand arithmetic:
// the discharge's particle-steps of a real run, Beverloo's drain for the reference, the settling
// of the two fills; the speed calibration's cache: read back, keyed, invalidated.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <string>

#include <fmt/format.h>

#include "silotwin/core/toml_reader.hpp"
#include "silotwin/twin/cost.hpp"
#include "simulate_fixture.hpp"

namespace silotwin::twin {
namespace {

class CostTest : public SimulateTest {
 protected:
  CostOptions Options(bool measure) const {
    CostOptions c;
    c.measure = measure;
    c.cache_dir = dir_ / "cost_cache";
    return c;
  }
};

// The reference at full size: N0 = 268,128 grains drain at Beverloo's Q = 4.007e4 /s (C = 0.58,
// k = 1.9, n = 1.123e9 /m^3, D = 15 mm) in T = N0 / Q = 6.69 s: sum N dt / dt = N0 T / 2 / dt, at
// the scene's step, the stable limit 0.2 T_Rayleigh = 3.24e-6 s (docs/engine.md).
TEST_F(CostTest, TheReferenceDrainsAsBeverlooSays) {
  const Scene s = LoadScene(std::filesystem::path(SILOTWIN_SOURCE_DIR) /
                            "data_samples/scenes/reference_full.toml");
  const ReplayCost c = EstimateCost(s, Options(false));
  const double n0 = 268128, q = s.experiment.beverloo_flow_per_s(), t = n0 / q;
  EXPECT_NEAR(q, 4.007e4, 5);
  EXPECT_EQ(c.parcels, 268128);
  EXPECT_NEAR(c.discharge.simulated_s, t + s.run.stall_s, 1e-9);
  EXPECT_NEAR(c.dt_s, 3.24e-6, 0.01e-6);
  EXPECT_NEAR(c.discharge.particle_steps, 0.5 * n0 * t / c.dt_s, 1e-6 * c.discharge.particle_steps);
  EXPECT_NEAR(c.piston.particle_steps, n0 * 0.02 / c.dt_s, 1);
  EXPECT_FALSE(c.speed);
  EXPECT_TRUE(std::isnan(c.wall_s()));
}

// Against a run of a small unforced scene until empty: its discharge particle-steps as the
// engine counted them, and its settling. Beverloo's C and k are the experiment file's, not this
// DEM's, and the tail (the dead zone draining, the stall time) is not modelled: within a factor
// 1.5 (measured: see the printout).
TEST_F(CostTest, ForecastsTheParticleStepsOfARun) {
  SceneOptions o;
  o.fill_mm = 8;
  o.until = "empty";
  o.duration_s = 2;
  const Scene scene = MakeScene(o, "forecast");
  const ReplayCost c = EstimateCost(scene, Options(false));
  const SimulateSummary run = Run(scene, "forecast.h5");
  ASSERT_TRUE(run.finished);
  std::printf(
      "discharge: forecast %.3g particle-steps, run %.3g; settling: forecast %.3g s, run %.3g s\n",
      c.discharge.particle_steps, run.discharge.particle_steps, c.settle.simulated_s,
      run.settle.simulated_s);
  EXPECT_GT(run.discharge.particle_steps / c.discharge.particle_steps, 1 / 1.5);
  EXPECT_LT(run.discharge.particle_steps / c.discharge.particle_steps, 1.5);
  EXPECT_GT(run.settle.simulated_s / c.settle.simulated_s, 1 / 2.0);
  EXPECT_LT(run.settle.simulated_s / c.settle.simulated_s, 2.0);
  // The deposited fill needs a fraction of the lattice's settling, and its forecast says so.
  o.fill_method = "deposition";
  const Scene deposited = MakeScene(o, "deposited");
  EXPECT_LT(EstimateCost(deposited, Options(false)).settle.simulated_s, c.settle.simulated_s / 2);
}

// The calibration column's size: the scene's, to two significant digits (so that the rows of a
// sweep that differ by a few parcels share one measurement), all of a small scene's.
TEST(CalibrationParcels, AreTheScenesToTwoSignificantDigits) {
  EXPECT_EQ(CalibrationParcels(268128), 270000);
  EXPECT_EQ(CalibrationParcels(47427), 47000);
  EXPECT_EQ(CalibrationParcels(20000), 20000);
  EXPECT_EQ(CalibrationParcels(155), 160);
  EXPECT_EQ(CalibrationParcels(99), 99);
  EXPECT_EQ(CalibrationParcels(0), 1);
}

TEST_F(CostTest, TheMeasuredSpeedIsCachedPerThreadsAndLawAndRefusedWhenAltered) {
  SceneOptions o;
  o.fill_mm = 6;
  const Scene scene = MakeScene(o, "speed");
  const EngineSpeed first = MeasureEngineSpeed(scene, dir_ / "cost_cache");
  EXPECT_FALSE(first.from_cache);
  EXPECT_GT(first.plain_per_s, 0);
  EXPECT_GT(first.tallied_per_s, 0);
  ASSERT_TRUE(std::filesystem::exists(first.cache_file));
  EXPECT_NE(first.key.find("executable"), std::string::npos);  // keyed by the build
  EXPECT_NE(first.key.find("threads 1"), std::string::npos);
  // Measured on a column of the scene's own size (the rate depends on it through the caches).
  EXPECT_EQ(static_cast<long long>(first.parcels), CalibrationParcels(scene.parcel_count()));
  EXPECT_NE(first.key.find(fmt::format("{} parcels", first.parcels)), std::string::npos);
  const EngineSpeed again = MeasureEngineSpeed(scene, dir_ / "cost_cache");
  EXPECT_TRUE(again.from_cache);
  EXPECT_EQ(again.plain_per_s, first.plain_per_s);
  // With the energy balance the discharge is projected at the tallied speed, without at the plain.
  const ReplayCost with = EstimateCost(scene, Options(true));
  CostOptions off = Options(true);
  off.energy_balance = false;
  const ReplayCost without = EstimateCost(scene, off);
  EXPECT_DOUBLE_EQ(with.discharge.wall_s, with.discharge.particle_steps / first.tallied_per_s);
  EXPECT_DOUBLE_EQ(without.discharge.wall_s, without.discharge.particle_steps / first.plain_per_s);
  // Another thread count or contact law is another entry.
  o.threads = 2;
  EXPECT_NE(MeasureEngineSpeed(MakeScene(o, "speed2"), dir_ / "cost_cache").cache_file,
            first.cache_file);
  // An entry whose key is not this one's (another build's, hashed alike) is measured afresh, as
  // is one that does not parse.
  std::string text = ReadTextFile(first.cache_file);
  text.replace(text.find("executable"), 10, "Executable");
  std::ofstream(first.cache_file) << text;
  EXPECT_FALSE(MeasureEngineSpeed(scene, dir_ / "cost_cache").from_cache);
  std::ofstream(first.cache_file) << "key = 3\n";
  EXPECT_FALSE(MeasureEngineSpeed(scene, dir_ / "cost_cache").from_cache);
  EXPECT_TRUE(MeasureEngineSpeed(scene, dir_ / "cost_cache").from_cache);
}

}  // namespace
}  // namespace silotwin::twin
