// The local job pool and the wire layout: every job runs once, dependencies are honoured, a
// failing job is a result and not a crash, a stop starts nothing more, and bytes (a whole run's
// doubles, NaN payloads included) arrive unchanged. The MPI backend runs the same Schedule; it is
// tested end to end against this pool under mpirun (tests/study).
#include <gtest/gtest.h>

#include <bit>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <mutex>
#include <thread>

#include "silotwin/core/error.hpp"
#include "silotwin/parallel/job_pool.hpp"
#include "silotwin/parallel/wire.hpp"

namespace silotwin::parallel {
namespace {

std::string Square(const std::string& in) {
  WireReader r(in);
  const double x = r.f64();
  r.expect_end();
  std::this_thread::sleep_for(std::chrono::milliseconds(5));
  WireWriter w;
  w.f64(x * x);
  return w.take();
}

std::vector<Job> Numbers(int n) {
  std::vector<Job> jobs;
  for (int i = 0; i < n; ++i) {
    WireWriter w;
    w.f64(i + 0.5);
    jobs.push_back({w.take(), std::nullopt});
  }
  return jobs;
}

TEST(LocalJobPool, RunsEveryJobOnceWithItsOwnResult) {
  auto pool = MakeLocalJobPool(Square, 3);
  const auto jobs = Numbers(20);
  std::vector<int> seen(jobs.size(), 0);
  pool->Run(jobs, [&](std::size_t k, JobResult r) {
    ASSERT_EQ(r.status, JobStatus::kDone);
    WireReader in(r.output);
    const double x = static_cast<double>(k) + 0.5;
    EXPECT_EQ(in.f64(), x * x);
    ++seen[k];
  });
  for (int n : seen) EXPECT_EQ(n, 1);
}

TEST(LocalJobPool, AJobWaitsForTheOneItDependsOn) {
  std::mutex m;
  std::vector<std::string> timeline;
  auto handler = [&](const std::string& in) {
    const std::uint64_t k = WireReader(in).u64();
    {
      std::lock_guard lock(m);
      timeline.push_back("start " + std::to_string(k));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(k == 0 ? 80 : 5));
    std::lock_guard lock(m);
    timeline.push_back("end " + std::to_string(k));
    return std::string();
  };
  // Job 0 is slow; 1 and 3 wait for it, 2 does not: with 4 workers, 2 runs beside 0 and ends
  // first, and 1 and 3 start only once 0 has ended.
  std::vector<Job> jobs;
  for (std::uint64_t k = 0; k < 4; ++k) {
    WireWriter w;
    w.u64(k);
    jobs.push_back({w.take(), (k == 1 || k == 3) ? std::optional<std::size_t>(0) : std::nullopt});
  }
  MakeLocalJobPool(handler, 4)->Run(jobs, [](std::size_t, JobResult) {});
  auto at = [&](const std::string& event) {
    return std::find(timeline.begin(), timeline.end(), event) - timeline.begin();
  };
  ASSERT_EQ(timeline.size(), 8u);
  EXPECT_LT(at("end 2"), at("end 0"));
  EXPECT_LT(at("end 0"), at("start 1"));
  EXPECT_LT(at("end 0"), at("start 3"));
}

TEST(LocalJobPool, AFailingJobIsAResultNamingItsError) {
  auto handler = [](const std::string& in) -> std::string {
    if (in == "bad input") throw InputError("scene.toml: [material] friction: must be >= 0");
    if (in == "blow up") throw RunError("watchdog: grain 7 overlaps");
    return "ok";
  };
  std::map<std::size_t, JobResult> results;
  MakeLocalJobPool(handler, 2)
      ->Run(std::vector<Job>{{"bad input", {}}, {"fine", {}}, {"blow up", {}}},
            [&](std::size_t k, JobResult r) { results[k] = r; });
  ASSERT_EQ(results.size(), 3u);
  EXPECT_EQ(results[0].status, JobStatus::kInputError);
  EXPECT_NE(results[0].output.find("[material] friction"), std::string::npos);
  EXPECT_EQ(results[1].status, JobStatus::kDone);
  EXPECT_EQ(results[1].output, "ok");
  EXPECT_EQ(results[2].status, JobStatus::kRunError);
  EXPECT_NE(results[2].output.find("grain 7"), std::string::npos);
}

TEST(LocalJobPool, AStopStartsNoFurtherJob) {
  std::atomic<bool> stop{false};
  std::atomic<int> ran{0};
  auto handler = [&](const std::string&) {
    ++ran;
    stop = true;  // as a signal handler would
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    return std::string();
  };
  int reported = 0;
  MakeLocalJobPool(handler, 2)
      ->Run(
          Numbers(10), [&](std::size_t, JobResult) { ++reported; }, &stop);
  EXPECT_LE(ran.load(), 2);  // at most the two that had started together
  EXPECT_EQ(reported, ran.load());
}

TEST(LocalJobPool, ACallbackThatThrowsEndsTheBatchCleanly) {
  EXPECT_THROW(MakeLocalJobPool(Square, 2)->Run(
                   Numbers(6), [](std::size_t, JobResult) { throw RunError("disk full"); }),
               RunError);
}

TEST(LocalJobPool, RefusesADependencyOnALaterJob) {
  std::vector<Job> jobs = Numbers(2);
  jobs[0].after = 1;
  EXPECT_THROW(MakeLocalJobPool(Square, 1)->Run(jobs, [](std::size_t, JobResult) {}), InputError);
}

TEST(Wire, ARunArrivesBitForBit) {
  silotwin::Run run;
  run.name = "rho2500_mu0.5";
  run.kind = "simulation";
  const double nan_with_payload = std::bit_cast<double>(0x7ff8000000000abcull);
  run.add("t_s", {0.0, 0.005, 1.0 / 3.0});
  run.add("piston_z_mm", {nan_with_payload, -0.0, std::numeric_limits<double>::denorm_min()},
          "piston bottom", "mm");
  run.files["scene.toml"] = std::string("a = 1\n\0b", 9);
  run.info["status"] = "finished";
  run.numbers["dt_s"] = 3.2e-6;
  WireWriter w;
  WriteRun(w, run);
  WireReader r(w.bytes());
  const silotwin::Run back = ReadRun(r);
  r.expect_end();
  EXPECT_EQ(back.name, run.name);
  EXPECT_EQ(back.kind, run.kind);
  ASSERT_EQ(back.columns.size(), 2u);
  for (std::size_t c = 0; c < 2; ++c) {
    EXPECT_EQ(back.columns[c].name, run.columns[c].name);
    EXPECT_EQ(back.columns[c].unit, run.columns[c].unit);
    EXPECT_EQ(back.columns[c].description, run.columns[c].description);
    ASSERT_EQ(back.columns[c].values.size(), 3u);
    for (std::size_t i = 0; i < 3; ++i)
      EXPECT_EQ(std::bit_cast<std::uint64_t>(back.columns[c].values[i]),
                std::bit_cast<std::uint64_t>(run.columns[c].values[i]));
  }
  EXPECT_EQ(back.files, run.files);
  EXPECT_EQ(back.info, run.info);
  EXPECT_EQ(back.numbers, run.numbers);
}

TEST(Wire, ATruncatedMessageIsAnErrorNotGarbage) {
  WireWriter w;
  w.str("a long enough string");
  const std::string bytes = w.bytes().substr(0, 12);
  WireReader r(bytes);
  EXPECT_THROW(r.str(), RunError);
  WireReader extra(w.bytes());
  extra.u64();
  EXPECT_THROW(extra.expect_end(), RunError);
}

}  // namespace
}  // namespace silotwin::parallel
