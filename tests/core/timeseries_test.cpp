// The shared time-series format: HDF5 and CSV round trips must be lossless.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>

#include "silotwin/core/error.hpp"
#include "silotwin/core/hdf5.hpp"
#include "silotwin/core/timeseries.hpp"

namespace silotwin {
namespace {

namespace fs = std::filesystem;

class TimeSeriesTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("silotwin_ts_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

// Values that a lossy text or float32 path would change.
std::vector<double> AwkwardValues(std::size_t n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1e3, 1e3);
  std::vector<double> v(n);
  for (auto& x : v) x = u(rng) * std::exp(u(rng) / 50.0);
  if (n > 4) {
    v[0] = 0.1;
    v[1] = std::numeric_limits<double>::denorm_min();
    v[2] = -0.0;
    v[3] = std::numeric_limits<double>::quiet_NaN();  // a sample that was not measured
  }
  return v;
}

Run SampleRun(const std::string& name, std::size_t n) {
  Run run;
  run.name = name;
  run.kind = "measurement";
  run.add("t_s", AwkwardValues(n, 1), "time since the first frame");
  run.add("h_mm", AwkwardValues(n, 2), "column height above the base");
  run.add("Q_per_s", AwkwardValues(n, 3), "flow rate");
  run.files["experiment.toml"] = "[silo]\ndiameter_mm = 40.0  # ünïcode comment\n";
  run.info["note"] = "repeat 3 of 6";
  run.numbers["Q_window_s"] = 0.4;
  run.stamp(Provenance{"0.1.0 (test)", "silotwin track a.mp4", "2026-12-13T00:00:00Z"});
  return run;
}

void ExpectBitEqual(const std::vector<double>& a, const std::vector<double>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    std::uint64_t x, y;
    std::memcpy(&x, &a[i], 8);
    std::memcpy(&y, &b[i], 8);
    EXPECT_EQ(x, y) << "row " << i;
  }
}

TEST_F(TimeSeriesTest, Hdf5RoundTripIsLossless) {
  const fs::path file = dir_ / "run.h5";
  const std::vector<silotwin::Run> runs = {SampleRun("repeat_1", 1000), SampleRun("repeat_2", 3)};
  WriteRuns(file, runs);
  const std::vector<silotwin::Run> back = ReadRuns(file);
  ASSERT_EQ(back.size(), 2u);
  for (std::size_t r = 0; r < 2; ++r) {
    EXPECT_EQ(back[r].name, runs[r].name);
    EXPECT_EQ(back[r].kind, "measurement");
    ASSERT_EQ(back[r].columns.size(), 3u);
    for (std::size_t c = 0; c < 3; ++c) {
      EXPECT_EQ(back[r].columns[c].name, runs[r].columns[c].name);  // order kept
      EXPECT_EQ(back[r].columns[c].unit, runs[r].columns[c].unit);
      EXPECT_EQ(back[r].columns[c].description, runs[r].columns[c].description);
      ExpectBitEqual(back[r].columns[c].values, runs[r].columns[c].values);
    }
    EXPECT_EQ(back[r].files, runs[r].files);
    EXPECT_EQ(back[r].info, runs[r].info);
    EXPECT_EQ(back[r].numbers, runs[r].numbers);
  }
  EXPECT_EQ(back[0].at("Q_per_s").unit, "1/s");
  EXPECT_EQ(back[0].at("h_mm").unit, "mm");
  for (const auto& entry : fs::directory_iterator(file.parent_path()))  // no temporary left
    EXPECT_EQ(entry.path().string().find(file.filename().string() + ".tmp-"), std::string::npos)
        << entry.path();
}

TEST_F(TimeSeriesTest, H5dumpReadsUnitsAndVerbatimFiles) {
  const fs::path file = dir_ / "run.h5";
  WriteRuns(file, {SampleRun("r", 5)});
  const fs::path dump = dir_ / "dump.txt";
  const std::string cmd = "h5dump -A " + file.string() + " > " + dump.string() + " 2>&1";
  if (std::system("command -v h5dump > /dev/null") != 0) GTEST_SKIP() << "h5dump not installed";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  std::ifstream in(dump);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("\"1/s\""), std::string::npos);
  EXPECT_NE(text.find("silotwin track a.mp4"), std::string::npos);
  EXPECT_NE(text.find("DATASET \"experiment.toml\""), std::string::npos);
}

TEST_F(TimeSeriesTest, CsvRoundTripIsBitExact) {
  silotwin::Run run = SampleRun("r", 200);
  const fs::path file = dir_ / "run.csv";
  WriteCsv(file, run);
  std::ifstream in(file);
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header, "t_s,h_mm,Q_per_s");
  std::vector<std::vector<double>> cols(3);
  std::string line;
  while (std::getline(in, line)) {
    std::size_t start = 0;
    for (int c = 0; c < 3; ++c) {
      const std::size_t end = line.find(',', start);
      cols[c].push_back(std::strtod(line.substr(start, end - start).c_str(), nullptr));
      start = end + 1;
    }
  }
  for (int c = 0; c < 3; ++c) {
    // strtod gives a NaN of the canonical payload; compare NaN by class, the rest bit for bit.
    auto expected = run.columns[c].values;
    for (std::size_t i = 0; i < expected.size(); ++i)
      if (std::isnan(expected[i])) {
        EXPECT_TRUE(std::isnan(cols[c][i]));
        expected[i] = cols[c][i];
      }
    ExpectBitEqual(cols[c], expected);
  }
}

TEST_F(TimeSeriesTest, RejectsColumnsOfDifferentLength) {
  silotwin::Run run = SampleRun("r", 10);
  run.columns[1].values.pop_back();
  try {
    WriteRuns(dir_ / "bad.h5", {run});
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("h_mm"), std::string::npos);
  }
  EXPECT_FALSE(fs::exists(dir_ / "bad.h5"));
}

TEST_F(TimeSeriesTest, FailedWriteKeepsTheOldFile) {
  const fs::path file = dir_ / "run.h5";
  WriteRuns(file, {SampleRun("good", 4)});
  silotwin::Run twice = SampleRun("dup", 4);
  EXPECT_THROW(WriteRuns(file, {twice, twice}), InputError);
  const auto back = ReadRuns(file);
  ASSERT_EQ(back.size(), 1u);
  EXPECT_EQ(back[0].name, "good");
  for (const auto& entry : fs::directory_iterator(dir_))
    EXPECT_EQ(entry.path().string().find(".tmp-"), std::string::npos) << entry.path();
}

TEST_F(TimeSeriesTest, ReaderRefusesForeignFiles) {
  const fs::path text = dir_ / "not.h5";
  std::ofstream(text) << "hello";
  EXPECT_THROW(ReadRuns(text), InputError);
  EXPECT_THROW(ReadRuns(dir_ / "missing.h5"), InputError);
  // A valid HDF5 file that is not ours.
  auto f = h5::H5File::Create(dir_ / "other.h5");
  f.root().write("x", std::vector<double>{1, 2});
  f.commit();
  try {
    ReadRuns(dir_ / "other.h5");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("not a silotwin time-series file"), std::string::npos);
  }
}

TEST(UnitFromName, Suffixes) {
  EXPECT_EQ(UnitFromName("t_s"), "s");
  EXPECT_EQ(UnitFromName("Q_per_s"), "1/s");
  EXPECT_EQ(UnitFromName("piston_v_mm_s"), "mm/s");
  EXPECT_EQ(UnitFromName("P_mean_Pa"), "Pa");
  EXPECT_EQ(UnitFromName("W_D_W"), "W");
  EXPECT_EQ(UnitFromName("piston_y_px"), "px");
  EXPECT_EQ(UnitFromName("W_D_star"), "1");
  EXPECT_EQ(UnitFromName("frame"), "1");
}

}  // namespace
}  // namespace silotwin
