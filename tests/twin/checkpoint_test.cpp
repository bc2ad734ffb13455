// Checkpoints ([output] checkpoint_min) against what they promise: `silotwin simulate`, killed
// with SIGKILL (no handler runs: as out of memory or a lost node) while it settles and again
// while it discharges, resumes each time from its last checkpoint and ends exactly as a run
// never killed; writing the checkpoints changes nothing in the run; the default is on only for
// a run projected past 10 minutes.
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fcntl.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <optional>
#include <thread>

#include "silotwin/core/error.hpp"
#include "silotwin/core/hdf5.hpp"
#include "silotwin/core/paths.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/core/toml_reader.hpp"
#include "simulate_fixture.hpp"

extern char** environ;

namespace silotwin::twin {
namespace {

using Seconds = std::chrono::duration<double>;

// `silotwin simulate` in a child process, quiet, its output to a log file.
class SimulateProcess {
 public:
  SimulateProcess(const std::filesystem::path& scene, const std::filesystem::path& out,
                  const std::filesystem::path& packings, bool resume) {
    std::vector<std::string> args = {
        SILOTWIN_BINARY, "-q",         "simulate",       scene.string(), "-o",
        out.string(),    "--packings", packings.string()};
    if (resume) args.push_back("--resume");
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    const std::string log = out.string() + ".log";
    posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    posix_spawn_file_actions_adddup2(&actions, 1, 2);
    if (posix_spawn(&pid_, argv[0], &actions, nullptr, argv.data(), environ) != 0) pid_ = -1;
    posix_spawn_file_actions_destroy(&actions);
  }
  ~SimulateProcess() {
    if (pid_ > 0) kill_now();
  }
  bool running() {
    if (pid_ <= 0) return false;
    int status = 0;
    const pid_t r = waitpid(pid_, &status, WNOHANG);
    if (r == 0) return true;
    status_ = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    pid_ = -1;
    return false;
  }
  void kill_now() {
    ::kill(pid_, SIGKILL);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
  }
  int wait() {
    while (running()) std::this_thread::sleep_for(std::chrono::milliseconds(20));
    return status_;
  }

 private:
  pid_t pid_ = -1;
  int status_ = -1;
};

// The phase recorded in a checkpoint (0 settle, 1 piston, 2 discharge), or nothing.
std::optional<int> CheckpointPhase(const std::filesystem::path& resume_file) {
  if (!PathExists(resume_file)) return std::nullopt;
  try {
    const h5::H5File f = h5::H5File::Open(resume_file);
    const auto phase = f.root().open_group("bookkeeping").double_attr("phase");
    if (phase) return static_cast<int>(*phase);
  } catch (const InputError&) {  // replaced while we opened it: look again
  }
  return std::nullopt;
}

// Waits until the running process has checkpointed in `phase` (a checkpoint file of that phase,
// newer than any seen before), at most `limit_s`; false if it ended or timed out first.
bool WaitForCheckpoint(SimulateProcess& p, const std::filesystem::path& resume_file, int phase,
                       double limit_s) {
  const auto start = std::chrono::steady_clock::now();
  while (Seconds(std::chrono::steady_clock::now() - start).count() < limit_s) {
    if (!p.running()) return false;
    if (CheckpointPhase(resume_file) == phase) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

class CheckpointTest : public SimulateTest {};

TEST_F(CheckpointTest, RunKilledWithSigkillResumesFromItsLastCheckpointBitExactly) {
  SceneOptions o;
  o.fill_mm = 6;
  o.duration_s = 0.08;
  o.checkpoint_min = 0.001;  // every 60 ms of wall time: many per run, even on a quiet machine
  const Scene scene = MakeScene(o, "killed");
  const std::filesystem::path scene_file = dir_ / "killed.toml";

  // The run never killed, checkpointing all the same.
  SimulateProcess whole(scene_file, dir_ / "whole.h5", dir_ / "packings_whole", false);
  ASSERT_EQ(whole.wait(), 0) << ReadTextFile(dir_ / "whole.h5.log");

  // Killed while settling, resumed, killed while discharging, resumed to the end.
  const std::filesystem::path out = dir_ / "cut.h5", resume = ResumeFileFor(out);
  const std::filesystem::path packings = dir_ / "packings_cut";
  {
    SimulateProcess run(scene_file, out, packings, false);
    ASSERT_TRUE(WaitForCheckpoint(run, resume, 0, 120)) << "no checkpoint while settling";
    run.kill_now();
  }
  EXPECT_TRUE(PathExists(resume));
  {
    SimulateProcess run(scene_file, out, packings, true);
    ASSERT_TRUE(WaitForCheckpoint(run, resume, 2, 120)) << ReadTextFile(out.string() + ".log");
    run.kill_now();
  }
  // The series up to the last checkpoint is there, marked as such.
  const silotwin::Run partial = ReadRuns(out).at(0);
  EXPECT_EQ(partial.info.at("status"), "checkpoint");
  EXPECT_GE(partial.rows(), 1u);
  {
    SimulateProcess run(scene_file, out, packings, true);
    ASSERT_EQ(run.wait(), 0) << ReadTextFile(out.string() + ".log");
  }
  EXPECT_FALSE(PathExists(resume));

  const silotwin::Run a = ReadRuns(dir_ / "whole.h5").at(0), b = ReadRuns(out).at(0);
  EXPECT_GT(a.numbers.at("grains_out"), 20);
  // Every column, the tallies too: the resume state holds every tally and its memories.
  ExpectSameSeries(a, b, "killed twice and resumed");
  EXPECT_EQ(a.numbers.at("fill_time_s"), b.numbers.at("fill_time_s"));
  EXPECT_EQ(a.numbers.at("grains_out"), b.numbers.at("grains_out"));
}

// A checkpoint changes nothing: the same scene run in-process with and without them gives the
// same series, bit for bit (tallies included: nothing is resumed here).
TEST_F(CheckpointTest, WritingCheckpointsChangesNothing) {
  SceneOptions o;
  o.fill_mm = 6;
  o.duration_s = 0.04;
  o.checkpoint_min = 0;
  const SimulateSummary none = Run(MakeScene(o, "none"), "none.h5");
  o.checkpoint_min = 2e-4;  // every 12 ms of wall time
  const SimulateSummary many = Run(MakeScene(o, "many"), "many.h5");
  EXPECT_EQ(none.checkpoints, 0);
  EXPECT_GT(many.checkpoints, 10);
  const silotwin::Run a = Series("none.h5"), b = Series("many.h5");
  for (const auto& col : a.columns)
    for (std::size_t i = 0; i < col.values.size(); ++i) {
      if (std::isnan(col.values[i])) continue;  // no piston: NaN columns
      ASSERT_EQ(col.values[i], b.at(col.name).values[i]) << col.name << " row " << i;
    }
}

// By default a run checkpoints every kAutoCheckpointMin only if EstimateCost projects it past
// kAutoCheckpointAboveMin; an explicit checkpoint_min = 0 turns them off even then.
TEST_F(CheckpointTest, DefaultIsOnOnlyForRunsProjectedPastTenMinutes) {
  SceneOptions small;
  small.fill_mm = 6;
  EXPECT_EQ(Run(MakeScene(small, "small"), "small.h5", 0.0).checkpoint_period_s, 0);
  // 30 cm of grains in a 30 mm tube at the full stiffness: hours at any speed this engine has.
  SceneOptions tall;
  tall.silo_mm = 30;
  tall.fill_mm = 60;
  tall.softening = 1;
  tall.duration_s = 10;
  const Scene big = MakeScene(tall, "big");
  CostOptions c;
  c.cache_dir = dir_ / "cost_cache";
  ASSERT_GT(EstimateCost(big, c).wall_s(), 60 * kAutoCheckpointAboveMin);
  EXPECT_EQ(Run(big, "big.h5", 0.0).checkpoint_period_s, 60 * kAutoCheckpointMin);
  tall.checkpoint_min = 0;
  EXPECT_EQ(Run(MakeScene(tall, "big_off"), "big_off.h5", 0.0).checkpoint_period_s, 0);
}

}  // namespace
}  // namespace silotwin::twin
