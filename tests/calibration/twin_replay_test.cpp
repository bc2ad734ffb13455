// TwinReplay, the ReplayModel over the real silo twin, on a scene small enough for every build
// (a few hundred grains, 0.12 s of forced discharge): replays run concurrently are the replays run
// one after the other, bit for bit; a replay stops once its window is covered; a friction moves the
// walls' too where the scene gives them none; a replay the twin cannot finish is an error the
// calibration can record, not a crash.
#include "silotwin/calibration/twin_replay.hpp"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <thread>

#include <fmt/format.h>

#include "silotwin/core/error.hpp"
#include "silotwin/twin/scene.hpp"

namespace silotwin::calib {
namespace {

namespace fs = std::filesystem;

class TwinReplayTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("silotwin_twin_replay_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    std::ofstream(dir_ / "exp.toml")
        << "[silo]\ndiameter_mm = 12.0\norifice_mm = 5.0\nheight_mm = 60.0\n[grains]\n"
           "diameter_mm = 1.0\ndensity_kg_m3 = 2500.0\nbulk_density_kg_m3 = 1475.0\n[piston]\n"
           "height_mm = 8.0\ndiameter_mm = 11.5\nmass_g = 5.0\n";
    std::ofstream(dir_ / "scene.toml")
        << "experiment = \"exp.toml\"\n[material]\nyoung_modulus_Pa = 70e6\npoisson_ratio = 0.25\n"
           "restitution = 0.9\nfriction = 0.5\n[time_step]\nfraction_of_limit = 0.6\n[fill]\n"
           "grains = 400\nseed = 3\nsettle_ke_per_grain_J = 1e-9\n[piston]\npresent = true\n"
           "overweight_g = 10.0\nsettle_s = 0.01\n[run]\nuntil = \"time\"\nduration_s = 0.12\n"
           "threads = 1\n[output]\ninterval_s = 0.005\nQ_window_s = 0.02\n[scaling]\n"
           "stiffness_softening = 10.0\n";
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }
  twin::Scene LoadTestScene() const { return twin::LoadScene(dir_ / "scene.toml"); }
  ReplayCondition Condition(const twin::Scene& scene, double overweight_g) const {
    return {fmt::format("ow{}", overweight_g), scene.experiment, overweight_g, true};
  }
  fs::path dir_;
};

void ExpectBitEqual(const silotwin::Run& a, const silotwin::Run& b) {
  ASSERT_EQ(a.columns.size(), b.columns.size());
  for (std::size_t c = 0; c < a.columns.size(); ++c) {
    const auto& x = a.columns[c].values;
    const auto& y = b.columns[c].values;
    ASSERT_EQ(x.size(), y.size()) << a.columns[c].name;
    EXPECT_EQ(std::memcmp(x.data(), y.data(), x.size() * sizeof(double)), 0) << a.columns[c].name;
  }
}

TEST_F(TwinReplayTest, ConcurrentReplaysEqualSequentialOnesBitForBit) {
  const twin::Scene scene = LoadTestScene();
  const std::vector<std::string> names = {"friction", "young_modulus_Pa"};
  const std::vector<double> a_values = {0.5, 70e6}, b_values = {0.4, 70e6};
  // 15 g at most: at 20-30 g the piston's end on the last grains of this 400-grain column trips
  // the overlap watchdog for some packings, with or without the energy tallies (2 and 4 of 8
  // seed x load runs), so the replays here would test the watchdog's margin, not concurrency.
  const ReplayCondition light = Condition(scene, 5), heavy = Condition(scene, 15);
  // Sequential, in one work folder: the second replay of the same material reuses the first one's
  // settled packing.
  const TwinReplay sequential(scene, dir_ / "sequential");
  const silotwin::Run a1 = sequential.Simulate(light, names, a_values, {});
  const silotwin::Run b1 = sequential.Simulate(heavy, names, a_values, {});
  const silotwin::Run c1 = sequential.Simulate(light, names, b_values, {});
  // Concurrent, in a fresh folder: the two replays of one material settle the same packing at the
  // same time (and write it to the same cache file), the third has a material of its own.
  const TwinReplay concurrent(scene, dir_ / "concurrent");
  silotwin::Run a2, b2, c2;
  {
    std::jthread ta([&] { a2 = concurrent.Simulate(light, names, a_values, {}); });
    std::jthread tb([&] { b2 = concurrent.Simulate(heavy, names, a_values, {}); });
    std::jthread tc([&] { c2 = concurrent.Simulate(light, names, b_values, {}); });
  }
  ExpectBitEqual(a1, a2);
  ExpectBitEqual(b1, b2);
  ExpectBitEqual(c1, c2);
  // The replays differ where they should: the load and the friction change the discharge.
  EXPECT_NE(a1.at("h_mm").values.back(), b1.at("h_mm").values.back());
  EXPECT_NE(a1.at("h_mm").values.back(), c1.at("h_mm").values.back());
  // No scratch run or temporary file is left behind.
  for (const auto& entry : fs::recursive_directory_iterator(dir_ / "concurrent")) {
    EXPECT_EQ(entry.path().string().find(".tmp-"), std::string::npos) << entry.path();
    EXPECT_EQ(entry.path().filename().string().rfind("replay_", 0), std::string::npos)
        << entry.path();
  }
}

TEST_F(TwinReplayTest, AReplayStopsOnceTheWindowIsCovered) {
  const twin::Scene scene = LoadTestScene();
  const TwinReplay model(scene, dir_ / "work");
  const ReplayCondition c = Condition(scene, 10);
  const silotwin::Run full = model.Simulate(c, {}, {}, {});
  const auto& h = full.at("h_mm").values;
  const double stop_h = 0.5 * (h.front() + h.back());  // half way down
  ASSERT_LT(h.back(), stop_h - 0.5) << "the full replay must pass the stop height";
  const silotwin::Run stopped = model.Simulate(c, {}, {}, {stop_h, 0});
  const auto& hs = stopped.at("h_mm").values;
  const auto& ts = stopped.at("t_s").values;
  EXPECT_LT(hs.back(), stop_h);
  EXPECT_LT(ts.back(), full.at("t_s").values.back() - 0.01);
  // It ran on for half a Q window (0.01 s) below the stop height, no longer: then Q there counts
  // every crossing of its centred window. Samples every 5 ms.
  std::size_t below = 0;
  for (double x : hs) below += x < stop_h ? 1 : 0;
  EXPECT_GE(below, 2u);
  EXPECT_LE(below, 4u);
  // Up to the stop the stopped replay is the full one (same packing, same steps).
  for (std::size_t i = 0; i + 3 < hs.size(); ++i) EXPECT_EQ(hs[i], h[i]) << i;
}

// A replay reads Q, h and P_bottom: it runs without the energy tallies (the batched pair law).
TEST_F(TwinReplayTest, AReplayHasTheBottomPressureAndNoEnergyTallies) {
  const twin::Scene scene = LoadTestScene();
  const TwinReplay model(scene, dir_ / "work");
  const silotwin::Run r = model.Simulate(Condition(scene, 10), {}, {}, {});
  EXPECT_EQ(r.find("W_D_W"), nullptr);
  EXPECT_NE(r.find("P_bottom_Pa"), nullptr);
}

// A scene without wall_friction has one friction for both contacts: a replay at friction 0.3 is
// the scene with 0.3 against grains and walls, bit for bit, and so is the calibrated scene it
// writes. A scene that gives its wall friction keeps it.
TEST_F(TwinReplayTest, AFrictionWithoutAWallFrictionOfItsOwnMovesTheWallsToo) {
  const twin::Scene scene = LoadTestScene();
  ASSERT_TRUE(scene.material.wall_friction_follows_friction);
  const std::vector<std::string> names = {"friction"};
  const std::vector<double> values = {0.3};
  const ReplayCondition condition = Condition(scene, 10);
  const silotwin::Run tied =
      TwinReplay(scene, dir_ / "work").Simulate(condition, names, values, {});
  twin::Scene both = scene;
  both.material.friction = both.material.wall_friction = 0.3;
  ExpectBitEqual(tied, TwinReplay(both, dir_ / "both").Simulate(condition, {}, {}, {}));
  twin::Scene pinned = scene;
  pinned.material.wall_friction_follows_friction = false;
  const silotwin::Run own = TwinReplay(pinned, dir_ / "own").Simulate(condition, names, values, {});
  EXPECT_NE(own.at("h_mm").values, tied.at("h_mm").values);

  std::ofstream(dir_ / "calibrated.toml")
      << TwinReplay(scene, dir_ / "work").SceneWith(names, values);
  const twin::Scene calibrated = twin::LoadScene(dir_ / "calibrated.toml");
  EXPECT_EQ(calibrated.material.friction, 0.3);
  EXPECT_EQ(calibrated.material.wall_friction, 0.3);
  EXPECT_TRUE(calibrated.material.wall_friction_follows_friction);
}

TEST_F(TwinReplayTest, AReplayTheTwinCannotFinishIsARunError) {
  const twin::Scene scene = LoadTestScene();
  const TwinReplay model(scene, dir_ / "work");
  // Stiffness 1000x lower (7 kPa used): the falling fill overlaps the grains by more than the
  // engine's watchdog allows. The replay throws the twin's RunError, which the calibration records
  // as a failed evaluation (dem_calibration_test.cpp), never a crash.
  const std::vector<std::string> names = {"young_modulus_Pa"};
  const std::vector<double> values = {70e3};
  try {
    (void)model.Simulate(Condition(scene, 30), names, values, {});
    ADD_FAILURE() << "a replay at 7 kPa ran to its end";
  } catch (const RunError& e) {
    EXPECT_NE(std::string(e.what()).find("watchdog"), std::string::npos) << e.what();
  }
  for (const auto& entry : fs::directory_iterator(dir_ / "work"))  // nothing left but packings
    EXPECT_EQ(entry.path().filename(), "packings") << entry.path();
}

}  // namespace
}  // namespace silotwin::calib
