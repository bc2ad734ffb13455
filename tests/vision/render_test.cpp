// The renderer's inputs: trajectories from a DEM-like time-series HDF5 run (t_s, piston_z_mm) and
// CSV, interpolated monotonically with the derivative that is the truth for Q.
#include <cmath>
#include <fstream>

#include <gtest/gtest.h>

#include "silotwin/core/error.hpp"
#include "silotwin/core/timeseries.hpp"
#include "vision_fixture.hpp"

namespace silotwin::vision {
namespace {

TEST(Trajectory, ReadsADemRunsPistonTrajectoryFromHdf5) {
  const auto dir = testing::ScratchDir("traj");
  silotwin::Run dem;
  dem.name = "dem";
  dem.kind = "simulation";
  std::vector<double> t, z;
  for (int i = 0; i <= 400; ++i)
    t.push_back(i * 0.01), z.push_back(150 - 20 * t.back() - t.back() * t.back());
  dem.add("t_s", t);
  dem.add("piston_z_mm", z);
  WriteRuns(dir / "dem.h5", {dem});
  const Trajectory tr = Trajectory::Load(dir / "dem.h5");
  // Cubic Hermite with Fritsch-Carlson slopes (weighted harmonic means of the secants) on a
  // quadratic sampled every 10 ms: slope error O(h^2 h'') ~ 1e-2 mm/s, value error ~ 1e-5 mm.
  for (double s = 0.105; s < 3.9; s += 0.37) {
    EXPECT_NEAR(tr.h_mm(s), 150 - 20 * s - s * s, 1e-4) << s;
    EXPECT_NEAR(tr.dh_dt(s), -20 - 2 * s, 2e-2) << s;
  }
  EXPECT_EQ(tr.h_mm(-1.0), 150.0);  // constant outside the samples
  EXPECT_THROW(Trajectory::Load(dir / "dem.h5", "nosuchrun"), InputError);
  std::ofstream(dir / "bad.csv") << "time,height\n0,1\n1,2\n";
  EXPECT_THROW(Trajectory::Load(dir / "bad.csv"), InputError);
  std::filesystem::remove_all(dir);
}

TEST(Render, TruthIsTheTrajectoryOnTheCameraGrid) {
  const Experiment e = testing::TestExperiment();
  const auto dir = testing::ScratchDir("truth");
  RenderSettings s = testing::SmallCamera();
  s.duration_s = 1.0;
  const Trajectory tr = Trajectory::ForcedDischarge(e, 0.0);
  const silotwin::Run truth = RenderVideo(e, tr, s, dir / "v.mkv");
  ASSERT_EQ(truth.rows(), 25u);
  const auto& h = truth.at("h_mm").values;
  const auto& y = truth.at("piston_y_px").values;
  const auto& q = truth.at("Q_per_s").values;
  for (std::size_t i = 0; i < h.size(); ++i) {
    EXPECT_NEAR(y[i], 490.0 - h[i] / 0.45, 1e-9);  // piston_y = base - h / scale
    EXPECT_NEAR(q[i], -e.grains_per_mm() * tr.dh_dt(static_cast<double>(i) / 25.0 - 0.4), 1e-6);
  }
  // Beverloo rate once the plug has opened (the model's Q starts at Q_B, then rises)
  EXPECT_NEAR(q[20], e.beverloo_flow_per_s(), 0.05 * e.beverloo_flow_per_s());
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace silotwin::vision
