// silotwin sweep STUDY.toml -o DIR: every row of a study replayed by the twin, on a local pool of
// threads or, under mpirun / srun, over MPI ranks (study/sweep.hpp); resumable.
#include <cstdio>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "interrupt.hpp"
#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/toml_reader.hpp"
#include "silotwin/parallel/job_pool.hpp"
#include "silotwin/report/report.hpp"
#include "silotwin/study/claims.hpp"
#include "silotwin/study/claims_page.hpp"
#include "silotwin/study/study.hpp"
#include "silotwin/study/sweep.hpp"

namespace silotwin::cli {

namespace {

struct SweepArgs {
  std::string study;
  std::string output;
  std::string analyse;  // a finished sweep's directory
  std::string plotly_js;
  unsigned jobs = 0;
  int threads_per_rank = 0;
  bool retry_failed = false;
};

// Local workers: as many runs as the cores hold at their thread count.
unsigned LocalJobs(const SweepArgs& a, const study::Study& s) {
  if (a.jobs > 0) return a.jobs;
  const int threads =
      a.threads_per_rank > 0 ? a.threads_per_rank : s.rows.front().scene.run.threads;
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  return std::max(1u, cores / static_cast<unsigned>(std::max(1, threads)));
}

// The claims over a sweep's directory: the text on stdout, claims.json and claims.html in it.
int RunAnalyse(const SweepArgs& a) {
  const std::filesystem::path dir = a.analyse;
  const study::ClaimsAnalysis claims = study::AnalyseClaims(dir);
  fmt::print("{}", study::ClaimsText(claims));
  WriteFileAtomically(dir / "claims.json", study::ClaimsJson(claims).dump(1) + "\n");
  const auto plotly = report::FindPlotlyJs(
      a.plotly_js.empty() ? std::nullopt : std::optional<std::filesystem::path>(a.plotly_js));
  WriteFileAtomically(
      dir / "claims.html",
      report::RenderFigurePage(fmt::format("The claims of the study in {}", dir.string()),
                               study::ClaimsPage(claims), ReadTextFile(plotly)));
  fmt::print("  written          {}, {}\n", (dir / "claims.json").string(),
             (dir / "claims.html").string());
  return kExitOk;
}

int RunSweepCommand(const SweepArgs& a) {
  if (!a.analyse.empty()) return RunAnalyse(a);
  if (a.study.empty() || a.output.empty())
    throw InputError("sweep: give STUDY.toml and -o DIR (or --analyse DIR)");
  // Every rank reads the study, so that bad input ends them all alike (status 2) before MPI
  // starts; the workers need nothing of it after that.
  const study::Study s = study::LoadStudy(a.study);
  // The runs' own progress logs would interleave: a sweep reports one line per run instead.
  spdlog::set_level(spdlog::level::warn);
  const InterruptGuard interrupt;
  const auto pool = parallel::StartJobPool(study::RunRowHandler(interrupt.flag()), LocalJobs(a, s));
  if (!pool) return kExitOk;  // an MPI worker rank: it served its runs
  study::SweepOptions o;
  o.dir = a.output;
  o.threads_per_run = a.threads_per_rank;
  o.retry_failed = a.retry_failed;
  o.interrupt = interrupt.flag();
  const study::SweepOutcome out = study::RunSweep(s, o, *pool);
  fmt::print("{}: {} finished, {} failed, {} interrupted, {} not started; {} kept from before\n",
             s.name, out.finished, out.failed, out.interrupted, out.not_started, out.kept);
  fmt::print("  summary          {}/summary.csv (and summary.json)\n", a.output);
  std::fflush(stdout);
  if (out.interrupted + out.not_started > 0) {
    spdlog::warn("interrupted: run the same command again to continue the sweep");
    return kExitRunFailure;
  }
  std::size_t failed = 0;
  for (const auto& r : out.rows) failed += r.status == study::RowStatus::kFailed;
  if (failed > 0) {
    spdlog::error("{} row(s) failed (errors in the summary); --retry-failed runs them again",
                  failed);
    return kExitRunFailure;
  }
  return kExitOk;
}

}  // namespace

CommandRunner SetupSweep(CLI::App& cmd) {
  auto a = std::make_shared<SweepArgs>();
  auto* study =
      cmd.add_option("study", a->study, "study file (.toml): a base scene and its variations")
          ->check(CLI::ExistingFile);
  auto* output = cmd.add_option(
      "-o,--output", a->output,
      "the sweep's directory: summary, runs, inputs, packings (resumes what is there)");
  auto* analyse =
      cmd.add_option(
             "--analyse", a->analyse,
             "measure the study's claims over a finished sweep's directory (its finished runs): "
             "the text, DIR/claims.json and DIR/claims.html")
          ->check(CLI::ExistingDirectory);
  analyse->excludes(study)->excludes(output);
  cmd.add_option("--plotly-js", a->plotly_js, "with --analyse: the plotly.js bundle to inline");
  cmd.add_option("-j,--jobs", a->jobs,
                 "runs at once without MPI (default: cores / threads per run); under mpirun or "
                 "srun one run per rank")
      ->check(CLI::Range(1, 1024));
  cmd.add_option("--threads-per-rank", a->threads_per_rank,
                 "engine threads of each run, in a rank or a local job (default: the scene's "
                 "[run] threads); a run's result is reproducible for a given count")
      ->check(CLI::Range(1, 1024));
  cmd.add_flag("--retry-failed", a->retry_failed, "run the rows that failed before again");
  cmd.footer(
      "Examples:\n"
      "  silotwin check data_samples/studies/small.toml          (the rows and their cost)\n"
      "  silotwin sweep data_samples/studies/small.toml -o small\n"
      "  mpirun -np 4 silotwin sweep data_samples/studies/reduced.toml -o reduced\n"
      "  srun -n 32 -c 2 silotwin sweep data_samples/studies/full.toml -o full "
      "--threads-per-rank 2\n"
      "  silotwin sweep --analyse small        (the claims, with plots: small/claims.html)\n"
      "Running the same command again resumes: finished rows are kept, interrupted runs continue "
      "from their saved state. Ctrl-C or SIGTERM saves the running runs' state (exit status 1).");
  return [a]() { return RunSweepCommand(*a); };
}

}  // namespace silotwin::cli
