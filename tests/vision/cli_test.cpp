// `silotwin render` then `silotwin track` end to end through the executable.
#include <cstdlib>
#include <fstream>

#include <gtest/gtest.h>

#include "silotwin/core/timeseries.hpp"
#include "vision_fixture.hpp"

namespace silotwin::vision {
namespace {

int Shell(const std::string& command) { return WEXITSTATUS(std::system(command.c_str())); }

TEST(VisionCli, RenderThenTrackTwoRepeatsWritesRunsAndTheirAverage) {
  const auto dir = testing::ScratchDir("cli");
  const auto exp = dir / "experiment.toml";
  std::ofstream(exp) << testing::ExperimentText(true);
  const std::string bin = SILOTWIN_BINARY;
  for (int seed : {1, 2})
    ASSERT_EQ(Shell(fmt::format("{} -q render -e {} --forced-rise 0.5 --seed {} -o {}/rep{}.mkv "
                                "--truth {}/rep{}_truth.csv",
                                bin, exp.string(), seed, dir.string(), seed, dir.string(), seed)),
              0);
  ASSERT_EQ(
      Shell(fmt::format("{} -q track {}/rep1.mkv {}/rep2.mkv -e {} -o {}/out.h5 --csv "
                        "{}/rep1.csv",
                        bin, dir.string(), dir.string(), exp.string(), dir.string(), dir.string())),
      0);
  const auto runs = ReadRuns(dir / "out.h5");
  ASSERT_EQ(runs.size(), 3u);
  EXPECT_EQ(runs[0].kind, "measurement");
  EXPECT_EQ(runs[2].kind, "average");
  EXPECT_EQ(runs[0].files.count("experiment.toml"), 1u);
  for (const char* c : {"frame", "t_s", "piston_y_px", "h_mm", "Q_per_s", "Q_err_per_s", "flags"})
    EXPECT_NE(runs[0].find(c), nullptr) << c;
  // Same trajectory, different textures: the average's spread is small against Q itself.
  const auto& q = runs[2].at("Q_per_s").values;
  const auto& sd = runs[2].at("Q_std_per_s").values;
  ASSERT_GT(q.size(), 20u);
  for (std::size_t i = 0; i < q.size(); ++i) EXPECT_LT(sd[i], 0.02 * q[i]) << "h grid point " << i;
  EXPECT_TRUE(std::filesystem::exists(dir / "rep1.csv"));
  // Bad usage: exit status 2 with a message, nothing written.
  EXPECT_EQ(Shell(fmt::format("{} -q track {}/missing.mkv -e {} -o {}/bad.h5 2>/dev/null", bin,
                              dir.string(), exp.string(), dir.string())),
            2);
  EXPECT_FALSE(std::filesystem::exists(dir / "bad.h5"));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace silotwin::vision
