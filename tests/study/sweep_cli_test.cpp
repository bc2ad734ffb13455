// `silotwin sweep` end to end on the tiny study (tests/study/data): the runs are bit for bit the
// same whether the local pool, two MPI ranks, or a sweep killed (SIGKILL, a rank dying) or
// interrupted (SIGTERM) and resumed made them; a failed row is recorded and the others go on.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <bit>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <regex>
#include <thread>

#include <fmt/format.h>
#include "silotwin/core/timeseries.hpp"
#include "silotwin/core/toml_reader.hpp"
#include "silotwin/study/sweep.hpp"

#include "support/cli_runner.hpp"

namespace silotwin {
namespace {

using silotwin::testing::RunCli;
using silotwin::testing::RunShell;
using silotwin::testing::TempDir;

const std::string kStudy = std::string(SILOTWIN_SOURCE_DIR) + "/tests/study/data/tiny_study.toml";
const char* kRows[] = {"mu0.3", "mu0.6", "mu0.6_forced", "mu0.6_D4.5"};

// mpirun as CI runs it: as root, and two ranks on however many cores; no leak check of Open MPI's
// own allocations in a sanitizer build.
std::string Mpirun(int ranks) {
  return fmt::format(
      "env OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 ASAN_OPTIONS=detect_leaks=0 "
      "mpirun -np {} --oversubscribe --bind-to none ",
      ranks);
}

std::string Sweep(const std::filesystem::path& dir, const std::string& extra = "") {
  return fmt::format("{} sweep {} -o {} {}", SILOTWIN_BINARY, kStudy, dir.string(), extra);
}

// A shell command started in the background (exec'd: the pid is the command's own).
pid_t Start(const std::string& command, const std::filesystem::path& log) {
  const std::string line = "exec " + command + " > " + log.string() + " 2>&1";
  const pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", line.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  return pid;
}

int Wait(pid_t pid) {
  int raw = 0;
  waitpid(pid, &raw, 0);
  return WIFEXITED(raw) ? WEXITSTATUS(raw) : -WTERMSIG(raw);
}

std::size_t FinishedRows(const std::filesystem::path& dir) {
  std::ifstream in(dir / "summary.json");
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::size_t n = 0;
  for (std::size_t at = 0; (at = text.find("\"status\": \"finished\"", at)) != std::string::npos;
       ++at)
    ++n;
  return n;
}

// Waits until `rows` rows are finished; false if the command ended (or 5 minutes passed) first.
bool WaitForFinished(const std::filesystem::path& dir, std::size_t rows, pid_t pid) {
  for (int i = 0; i < 6000; ++i) {
    if (FinishedRows(dir) >= rows) return true;
    if (waitpid(pid, nullptr, WNOHANG) == pid) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

// The rank `rank` process that mpirun `launcher` started (its environment says which).
pid_t RankOf(pid_t launcher, int rank) {
  const std::string want = fmt::format("OMPI_COMM_WORLD_RANK={}", rank);
  for (const auto& entry : std::filesystem::directory_iterator("/proc")) {
    const std::string name = entry.path().filename();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream stat(entry.path() / "stat");
    std::string pid, comm, state, ppid;
    stat >> pid >> comm >> state >> ppid;
    if (ppid != std::to_string(launcher)) continue;
    std::ifstream env(entry.path() / "environ");
    const std::string vars((std::istreambuf_iterator<char>(env)), std::istreambuf_iterator<char>());
    if (vars.find(std::string("\0", 1) + want + std::string("\0", 1)) != std::string::npos ||
        vars.starts_with(want + std::string("\0", 1)))
      return static_cast<pid_t>(std::stol(name));
  }
  return -1;
}

// Every column of every run, and the numbers the twin states, bit for bit.
void ExpectSameRuns(const std::filesystem::path& a, const std::filesystem::path& b) {
  for (const char* row : kRows) {
    SCOPED_TRACE(row);
    const auto file = std::string("runs/") + row + ".h5";
    const std::vector<Run> ra = ReadRuns(a / file), rb = ReadRuns(b / file);
    ASSERT_EQ(ra.size(), 1u);
    ASSERT_EQ(rb.size(), 1u);
    ASSERT_EQ(ra[0].columns.size(), rb[0].columns.size());
    ASSERT_GT(ra[0].rows(), 10u);
    for (std::size_t c = 0; c < ra[0].columns.size(); ++c) {
      const auto& x = ra[0].columns[c].values;
      const auto& y = rb[0].columns[c].values;
      ASSERT_EQ(x.size(), y.size()) << ra[0].columns[c].name;
      for (std::size_t i = 0; i < x.size(); ++i)
        ASSERT_EQ(std::bit_cast<std::uint64_t>(x[i]), std::bit_cast<std::uint64_t>(y[i]))
            << ra[0].columns[c].name << "[" << i << "]";
    }
    EXPECT_EQ(ra[0].numbers, rb[0].numbers);
    EXPECT_EQ(ra[0].info.at("stop_reason"), rb[0].info.at("stop_reason"));
  }
}

TEST(SweepCli, TheLocalPoolRunsEveryRowAndAResumedSweepKeepsThem) {
  TempDir dir("sweep_local");
  const auto r = RunShell(Sweep(dir.path(), "-j 2"));
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_EQ(FinishedRows(dir.path()), 4u);
  EXPECT_NE(r.output.find("4 finished, 0 failed"), std::string::npos) << r.output;
  for (const char* row : kRows) {
    EXPECT_TRUE(std::filesystem::exists(dir / (std::string("runs/") + row + ".h5"))) << row;
    EXPECT_TRUE(std::filesystem::exists(dir / (std::string("inputs/") + row + "/scene.toml")));
  }
  // Two packings (two frictions): the forced and the narrower row reuse mu0.6's.
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir / "packings"),
                          std::filesystem::directory_iterator()),
            2);
  const auto again = RunShell(Sweep(dir.path(), "-j 2"));
  EXPECT_EQ(again.status, 0) << again.output;
  EXPECT_NE(again.output.find("4 kept from an earlier sweep, 0 to run"), std::string::npos)
      << again.output;
}

TEST(SweepCli, AKilledAndAnInterruptedSweepResumeToTheSameRuns) {
  TempDir ref("sweep_resume_ref"), dir("sweep_resume");
  ASSERT_EQ(RunShell(Sweep(ref.path(), "-j 1")).status, 0);
  // SIGKILL once a row is done: the running row is lost, the finished one kept.
  pid_t pid = Start(Sweep(dir.path(), "-j 1"), dir / "log1.txt");
  ASSERT_TRUE(WaitForFinished(dir.path(), 1, pid)) << "the sweep ended before it was killed";
  kill(pid, SIGKILL);
  Wait(pid);
  const std::size_t kept = FinishedRows(dir.path());
  ASSERT_LT(kept, 4u);
  // SIGTERM once another is done: the running row saves its state and the sweep says so.
  pid = Start(Sweep(dir.path(), "-j 1"), dir / "log2.txt");
  ASSERT_TRUE(WaitForFinished(dir.path(), kept + 1, pid)) << "the resumed sweep ended too soon";
  kill(pid, SIGTERM);
  EXPECT_EQ(Wait(pid), 1);
  std::ifstream log(dir / "log2.txt");
  const std::string text((std::istreambuf_iterator<char>(log)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find(fmt::format("{} kept from an earlier sweep", kept)), std::string::npos)
      << text;
  EXPECT_NE(text.find("interrupted"), std::string::npos) << text;
  // The rest, to the end.
  const auto r = RunShell(Sweep(dir.path(), "-j 1"));
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_EQ(FinishedRows(dir.path()), 4u);
  ExpectSameRuns(ref.path(), dir.path());

  // The summary books each run's whole cost: the interrupted row's in its two pieces, whose
  // particle-steps add up to the uninterrupted run's exactly (where both settled their packing
  // or both reused it: the row killed by SIGKILL may have left its packing behind).
  const study::SweepSummary a = study::ReadSummary(ref.path()), b = study::ReadSummary(dir.path());
  ASSERT_EQ(a.rows.size(), 4u);
  ASSERT_EQ(b.rows.size(), 4u);
  int resumed = 0;
  for (std::size_t i = 0; i < 4; ++i) {
    SCOPED_TRACE(b.rows[i].name);
    EXPECT_EQ(a.rows[i].pieces, 1);
    EXPECT_TRUE(b.rows[i].pieces == 1 || b.rows[i].pieces == 2) << b.rows[i].pieces;
    resumed += b.rows[i].pieces == 2 ? 1 : 0;
    EXPECT_GT(b.rows[i].particle_steps, 0);
    EXPECT_GT(b.rows[i].cpu_s, 0);  // one thread per run: its own CPU time
    EXPECT_GT(b.rows[i].wall_s, 0);
    if (a.rows[i].packing_reused == b.rows[i].packing_reused) {
      EXPECT_EQ(a.rows[i].particle_steps, b.rows[i].particle_steps);
    }
  }
  EXPECT_EQ(resumed, 1) << "the row SIGTERM interrupted";
}

TEST(SweepCli, TwoMpiRanksMakeTheLocalPoolsRunsAndARankThatDiesLosesOnlyItsRow) {
  TempDir ref("sweep_mpi_ref"), mpi("sweep_mpi"), died("sweep_mpi_died");
  ASSERT_EQ(RunShell(Sweep(ref.path(), "-j 2")).status, 0);
  const auto r = RunShell(Mpirun(2) + Sweep(mpi.path()));
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("MPI pool of 2 ranks"), std::string::npos) << r.output;
  ExpectSameRuns(ref.path(), mpi.path());

  const pid_t launcher = Start(Mpirun(2) + Sweep(died.path()), died / "log.txt");
  ASSERT_TRUE(WaitForFinished(died.path(), 1, launcher)) << "the sweep ended before a rank died";
  const pid_t rank1 = RankOf(launcher, 1);
  ASSERT_GT(rank1, 0);
  kill(rank1, SIGKILL);
  EXPECT_NE(Wait(launcher), 0);  // Open MPI ends the job
  const std::size_t kept = FinishedRows(died.path());
  EXPECT_GE(kept, 1u);
  EXPECT_LT(kept, 4u);
  const auto resumed = RunShell(Mpirun(2) + Sweep(died.path()));
  ASSERT_EQ(resumed.status, 0) << resumed.output;
  EXPECT_NE(resumed.output.find(fmt::format("{} kept from an earlier sweep", kept)),
            std::string::npos)
      << resumed.output;
  ExpectSameRuns(ref.path(), died.path());
}

TEST(SweepCli, AFailedRowIsRecordedWithItsErrorAndTheOthersGoOn) {
  TempDir dir("sweep_failed");
  std::ofstream(dir / "study.toml")
      << "scene = \"" << SILOTWIN_SOURCE_DIR << "/tests/study/data/tiny_scene.toml\"\n"
      << "energy_balance = false\n"
      << "[[axis]]\nname = \"settle\"\nkey = \"fill.settle_max_s\"\nvalues = [2.0, 0.001]\n";
  const auto r = RunShell(fmt::format("{} sweep {} -o {} -j 2", SILOTWIN_BINARY,
                                      (dir / "study.toml").string(), (dir / "out").string()));
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_NE(r.output.find("1 finished, 1 failed"), std::string::npos) << r.output;
  std::ifstream in(dir / "out/summary.csv");
  const std::string csv((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_TRUE(std::regex_search(csv, std::regex("settle0.001,.*,failed,.*did not settle"))) << csv;
  EXPECT_TRUE(std::regex_search(csv, std::regex("settle2,.*,finished,[0-9.e+]+,"))) << csv;
  // The failed row's cost, up to the state it saved when it stopped: one piece, its settling.
  const study::SweepSummary summary = study::ReadSummary(dir / "out");
  ASSERT_EQ(summary.rows.size(), 2u);
  const study::RowRecord& failed = summary.rows[1];
  ASSERT_EQ(failed.name, "settle0.001");
  EXPECT_EQ(failed.status, study::RowStatus::kFailed);
  EXPECT_EQ(failed.pieces, 1);
  EXPECT_GT(failed.particle_steps, 0);
  EXPECT_LT(failed.particle_steps, summary.rows[0].particle_steps);
  EXPECT_GT(failed.wall_s, 0);
}

TEST(SweepCli, ABadStudyIsBadInputNamingItsKey) {
  TempDir dir("sweep_bad");
  std::ofstream(dir / "study.toml")
      << "scene = \"" << SILOTWIN_SOURCE_DIR << "/tests/study/data/tiny_scene.toml\"\n"
      << "[[axis]]\nname = \"mu\"\nkey = \"material.frction\"\nvalues = [0.3]\n";
  const auto r = RunShell(fmt::format("{} sweep {} -o {}", SILOTWIN_BINARY,
                                      (dir / "study.toml").string(), (dir / "out").string()));
  EXPECT_EQ(r.status, 2) << r.output;
  EXPECT_NE(r.output.find("row mu0.3: [material] frction: unknown key"), std::string::npos)
      << r.output;
  EXPECT_FALSE(std::filesystem::exists(dir / "out"));  // nothing written for bad input
}

TEST(SweepCli, CheckListsTheRowsAndTheirSharedPackings) {
  const auto r = RunCli("check --no-measure " + kStudy);
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("4 rows"), std::string::npos) << r.output;
  EXPECT_TRUE(std::regex_search(r.output, std::regex("mu0.3 +[0-9]+ .* A \\(settles it\\)")))
      << r.output;
  EXPECT_TRUE(std::regex_search(r.output, std::regex("mu0.6_D4.5 +[0-9]+ .* B\n"))) << r.output;
  EXPECT_NE(r.output.find("2 to settle"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace silotwin
