#include "silotwin/study/sweep.hpp"

#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <string_view>
#include <utility>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include "json_number.hpp"
#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/paths.hpp"
#include "silotwin/core/progress.hpp"
#include "silotwin/core/toml_reader.hpp"
#include "silotwin/core/version.hpp"
#include "silotwin/parallel/wire.hpp"
#include "silotwin/twin/simulate.hpp"

namespace silotwin::study {

namespace {

using nlohmann::json;
using parallel::WireReader;
using parallel::WireWriter;

// The statuses as the summary names them.
constexpr std::pair<RowStatus, std::string_view> kStatusNames[] = {
    {RowStatus::kPending, "pending"},
    {RowStatus::kFinished, "finished"},
    {RowStatus::kFailed, "failed"},
    {RowStatus::kInterrupted, "interrupted"}};

// ---- one row as a job --------------------------------------------------------------------------

struct RowJob {
  std::string scene_file, output, packings;
  int threads = 0;
  bool energy_balance = true;

  std::string Encode() const {
    WireWriter w;
    w.str(scene_file).str(output).str(packings).u64(static_cast<std::uint64_t>(threads));
    w.u64(energy_balance ? 1 : 0);
    return w.take();
  }
  static RowJob Decode(const std::string& bytes) {
    WireReader r(bytes);
    RowJob j;
    j.scene_file = r.str();
    j.output = r.str();
    j.packings = r.str();
    j.threads = static_cast<int>(r.u64());
    j.energy_balance = r.u64() != 0;
    r.expect_end();
    return j;
  }
};

// A row's result on the wire: how it ended (Ended), its figures, and the whole run's cost over
// the invocations that made it. Its CPU time is known only for a run of one thread: the engine
// runs a one-thread team on the thread that meets it, whose clock then is the run's own, where
// the process's holds the other rows of a local pool.
enum class Ended : std::uint64_t { kInterrupted = 0, kFinished = 1, kFailed = 2 };

void EncodeCost(WireWriter& w, const twin::RunCost& cost, int threads) {
  w.u64(static_cast<std::uint64_t>(threads)).f64(cost.particle_steps).f64(cost.wall_s);
  w.f64(threads == 1 ? cost.cpu_s : kNaN).u64(static_cast<std::uint64_t>(cost.pieces));
}

std::string EncodeSummary(const twin::SimulateSummary& s, int threads) {
  WireWriter w;
  w.u64(static_cast<std::uint64_t>(s.finished ? Ended::kFinished : Ended::kInterrupted));
  w.str(s.stop_reason).f64(s.mean_Q_per_s).f64(s.t_end_s);
  w.f64(s.grains_out).f64(s.closure_error).u64(s.packing_reused ? 1 : 0);
  EncodeCost(w, s.run, threads);
  return w.take();
}

// A run a watchdog (or the settle limit) stopped: its error, and what it had cost up to the state
// it saved (unknown if it saved none).
std::string EncodeFailure(const std::string& error, const std::optional<twin::RunCost>& cost,
                          int threads) {
  WireWriter w;
  w.u64(static_cast<std::uint64_t>(Ended::kFailed)).str(error).f64(kNaN).f64(kNaN);
  w.f64(kNaN).f64(kNaN).u64(0);
  EncodeCost(w, cost.value_or(twin::RunCost{0, kNaN, kNaN, kNaN}), threads);
  return w.take();
}

void DecodeSummary(const std::string& bytes, RowRecord& r) {
  WireReader in(bytes);
  const auto ended = static_cast<Ended>(in.u64());
  r.status = ended == Ended::kFinished ? RowStatus::kFinished
             : ended == Ended::kFailed ? RowStatus::kFailed
                                       : RowStatus::kInterrupted;
  (ended == Ended::kFailed ? r.error : r.stop_reason) = in.str();
  r.mean_Q_per_s = in.f64();
  r.discharge_time_s = in.f64();
  r.grains_out = in.f64();
  r.energy_closure = in.f64();
  r.packing_reused = in.u64() != 0;
  r.threads = static_cast<int>(in.u64());
  r.particle_steps = in.f64();
  r.wall_s = in.f64();
  r.cpu_s = in.f64();
  r.pieces = static_cast<int>(in.u64());
  in.expect_end();
}

twin::SimulateSummary SimulateRow(const RowJob& job, const std::atomic<bool>* interrupt,
                                  int* threads) {
  twin::Scene scene = twin::LoadScene(job.scene_file);
  if (job.threads > 0) scene.run.threads = job.threads;
  *threads = scene.run.threads;
  twin::SimulateOptions o;
  o.output = job.output;
  o.packing_cache = job.packings;
  o.packing_scope = twin::PackingScope::kAnyBuild;  // the sweep's own, across builds
  o.progress = false;
  o.energy_balance = job.energy_balance;
  o.interrupt = interrupt;
  o.cpu_clock = scene.run.threads == 1 ? twin::CpuClock::kThread : twin::CpuClock::kProcess;
  o.resume = PathExists(twin::ResumeFileFor(o.output));
  if (!o.resume) return twin::Simulate(scene, o);
  try {
    return twin::Simulate(scene, o);
  } catch (const InputError& e) {  // saved by other files or settings: start afresh
    spdlog::warn("{}: {}; running it afresh", job.output, e.what());
    std::filesystem::remove(twin::ResumeFileFor(o.output));
    o.resume = false;
    return twin::Simulate(scene, o);
  }
}

// ---- the summary -------------------------------------------------------------------------------

json ToJson(const RowRecord& r) {
  return {{"name", r.name},
          {"identity", r.identity},
          {"labels", r.labels},
          {"settings", r.settings},
          {"status", ToString(r.status)},
          {"error", r.error},
          {"stop_reason", r.stop_reason},
          {"mean_Q_per_s", Number(r.mean_Q_per_s)},
          {"discharge_time_s", Number(r.discharge_time_s)},
          {"grains_out", Number(r.grains_out)},
          {"energy_closure", Number(r.energy_closure)},
          {"wall_s", Number(r.wall_s)},
          {"cpu_s", Number(r.cpu_s)},
          {"particle_steps", Number(r.particle_steps)},
          {"pieces", r.pieces},
          {"threads", r.threads},
          {"packing_reused", r.packing_reused},
          {"tool_version", r.tool_version},
          {"run_file", r.run_file}};
}

RowStatus StatusFrom(const std::string& s, const std::string& file) {
  for (const auto& [status, name] : kStatusNames)
    if (name == s) return status;
  throw InputError(fmt::format("{}: unknown row status '{}'", file, s));
}

RowRecord FromJson(const json& j, const std::string& file) {
  RowRecord r;
  r.name = j.at("name").get<std::string>();
  r.identity = j.at("identity").get<std::string>();
  r.labels = j.at("labels").get<std::map<std::string, std::string>>();
  r.settings = j.at("settings").get<std::map<std::string, std::string>>();
  r.status = StatusFrom(j.at("status").get<std::string>(), file);
  r.error = j.at("error").get<std::string>();
  r.stop_reason = j.at("stop_reason").get<std::string>();
  r.mean_Q_per_s = Number(j.at("mean_Q_per_s"));
  r.discharge_time_s = Number(j.at("discharge_time_s"));
  r.grains_out = Number(j.at("grains_out"));
  r.energy_closure = Number(j.at("energy_closure"));
  r.wall_s = Number(j.at("wall_s"));
  r.cpu_s = Number(j.value("cpu_s", json()));
  r.particle_steps = Number(j.value("particle_steps", json()));
  r.pieces = j.value("pieces", 0);
  r.threads = j.at("threads").get<int>();
  r.packing_reused = j.at("packing_reused").get<bool>();
  r.tool_version = j.at("tool_version").get<std::string>();
  r.run_file = j.at("run_file").get<std::string>();
  return r;
}

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

std::string Csv(const Study& study, const std::vector<RowRecord>& rows) {
  std::vector<std::string> header = {"row"};
  for (const auto& a : study.axes) header.push_back(a);
  for (const auto& p : study.parameters) header.push_back(p);
  for (const char* c :
       {"status", "mean_Q_per_s", "discharge_time_s", "grains_out", "energy_closure", "wall_s",
        "cpu_s", "particle_steps", "pieces", "threads", "run_file", "stop_reason_or_error"})
    header.emplace_back(c);
  std::string out;
  auto line = [&](const std::vector<std::string>& cells) {
    for (std::size_t i = 0; i < cells.size(); ++i) out += (i ? "," : "") + CsvField(cells[i]);
    out += "\n";
  };
  line(header);
  auto num = [](double v) { return std::isfinite(v) ? fmt::format("{}", v) : std::string(); };
  for (const auto& r : rows) {
    std::vector<std::string> cells = {r.name};
    for (const auto& a : study.axes) cells.push_back(r.labels.count(a) ? r.labels.at(a) : "");
    for (const auto& p : study.parameters)
      cells.push_back(r.settings.count(p) ? r.settings.at(p) : "");
    const bool ran = r.status == RowStatus::kFinished;
    const bool costed = r.status != RowStatus::kPending;  // NaN where it is not known
    cells.insert(cells.end(), {ToString(r.status), ran ? num(r.mean_Q_per_s) : "",
                               ran ? num(r.discharge_time_s) : "", ran ? num(r.grains_out) : "",
                               ran ? num(r.energy_closure) : "", costed ? num(r.wall_s) : "",
                               costed ? num(r.cpu_s) : "", costed ? num(r.particle_steps) : "",
                               costed && r.pieces ? fmt::format("{}", r.pieces) : "",
                               r.threads ? fmt::format("{}", r.threads) : "", r.run_file,
                               r.status == RowStatus::kFailed ? r.error : r.stop_reason});
    line(cells);
  }
  return out;
}

void WriteSummary(const Study& study, const std::filesystem::path& dir,
                  const std::vector<RowRecord>& rows) {
  json j = {{"silotwin_format", "sweep_summary"},
            {"format_version", 1},
            {"study", study.name},
            {"study_file", study.source_path},
            {"axes", study.axes},
            {"parameters", study.parameters},
            {"energy_balance", study.energy_balance},
            {"rows", json::array()}};
  for (const auto& r : rows) j["rows"].push_back(ToJson(r));
  WriteFileAtomically(dir / "summary.json", j.dump(1) + "\n");
  WriteFileAtomically(dir / "summary.csv", Csv(study, rows));
}

// ---- planning ----------------------------------------------------------------------------------

RowRecord FreshRecord(const Study& study, const StudyRow& row) {
  RowRecord r;
  r.name = row.name;
  r.identity = row.identity;
  for (std::size_t a = 0; a < row.labels.size(); ++a) r.labels[study.axes[a]] = row.labels[a];
  for (const auto& [k, v] : row.settings) r.settings[std::string(k.str())] = ValueText(v);
  r.run_file = "runs/" + row.name + ".h5";
  return r;
}

// Keeps what an earlier sweep in `dir` finished (or failed, unless retried) with the same files.
std::vector<RowRecord> Plan(const Study& study, const SweepOptions& o, SweepOutcome& outcome) {
  std::map<std::string, RowRecord> earlier;
  if (PathExists(o.dir / "summary.json"))
    for (auto& r : ReadSummary(o.dir).rows) earlier[r.name] = std::move(r);
  std::vector<RowRecord> records;
  for (const auto& row : study.rows) {
    RowRecord fresh = FreshRecord(study, row);
    const auto it = earlier.find(row.name);
    if (it != earlier.end() && it->second.identity == row.identity &&
        (it->second.status == RowStatus::kFinished ||
         (it->second.status == RowStatus::kFailed && !o.retry_failed))) {
      records.push_back(it->second);
      ++outcome.kept;
    } else {
      if (it != earlier.end() && it->second.identity != row.identity &&
          it->second.status != RowStatus::kPending)
        spdlog::warn("row {}: its settings changed since the earlier sweep; running it again",
                     row.name);
      records.push_back(std::move(fresh));
    }
    if (it != earlier.end()) earlier.erase(it);
  }
  for (const auto& [name, r] : earlier)
    spdlog::warn(
        "{}: row {} of an earlier sweep is not in this study; its files stay, the "
        "summary drops it",
        o.dir.string(), name);
  return records;
}

// The jobs of the rows still to run; a row whose packing no finished row has settled waits for
// the first row of its packing.
std::vector<parallel::Job> Jobs(const Study& study, const SweepOptions& o,
                                const std::vector<RowRecord>& records,
                                std::vector<std::size_t>& job_row) {
  std::map<std::string, std::optional<std::size_t>> settler;  // packing key -> job settling it
  std::map<std::string, bool> settled;
  std::vector<std::string> keys(study.rows.size());
  for (std::size_t i = 0; i < study.rows.size(); ++i) {
    twin::Scene scene = study.rows[i].scene;
    if (o.threads_per_run > 0) scene.run.threads = o.threads_per_run;
    keys[i] = twin::PackingKey(scene, twin::SceneTimeStep(scene), twin::PackingScope::kAnyBuild);
    if (records[i].status == RowStatus::kFinished) settled[keys[i]] = true;
  }
  std::vector<parallel::Job> jobs;
  for (std::size_t i = 0; i < study.rows.size(); ++i) {
    if (records[i].status == RowStatus::kFinished || records[i].status == RowStatus::kFailed)
      continue;
    RowJob job;
    job.scene_file = (o.dir / "inputs" / study.rows[i].name / "scene.toml").string();
    job.output = (o.dir / records[i].run_file).string();
    job.packings = (o.dir / "packings").string();
    job.threads = o.threads_per_run;
    job.energy_balance = study.energy_balance;
    parallel::Job j{job.Encode(), std::nullopt};
    if (!settled[keys[i]]) {
      auto& first = settler[keys[i]];
      if (first)
        j.after = *first;
      else
        first = jobs.size();
    }
    jobs.push_back(std::move(j));
    job_row.push_back(i);
  }
  return jobs;
}

// One line per run on stdout, as it ends (the runs' own logs are quiet in a sweep).
void Report(const RowRecord& r, std::size_t done, std::size_t total, unsigned worker) {
  const std::string at = fmt::format("[{}/{}] {} (worker {})", done, total, r.name, worker);
  if (r.status == RowStatus::kFinished)
    fmt::print("{}: finished in {:.0f} s{}: mean Q = {:.4g} grains/s, {:.3f} s of discharge; {}\n",
               at, r.wall_s, r.pieces > 1 ? fmt::format(" ({} pieces)", r.pieces) : "",
               r.mean_Q_per_s, r.discharge_time_s, r.stop_reason);
  else if (r.status == RowStatus::kFailed)
    fmt::print("{}: FAILED{}: {}\n", at,
               std::isfinite(r.wall_s) ? fmt::format(" after {:.0f} s", r.wall_s) : "", r.error);
  else
    fmt::print("{}: interrupted; its state is saved and the next sweep continues it\n", at);
  std::fflush(stdout);
}

}  // namespace

std::string ToString(RowStatus status) {
  for (const auto& [st, name] : kStatusNames)
    if (st == status) return std::string(name);
  return "?";
}

parallel::JobHandler RunRowHandler(const std::atomic<bool>* interrupt) {
  return [interrupt](const std::string& input) {
    const RowJob job = RowJob::Decode(input);
    int threads = 0;
    try {
      const twin::SimulateSummary s = SimulateRow(job, interrupt, &threads);  // sets threads
      return EncodeSummary(s, threads);
    } catch (const RunError& e) {
      return EncodeFailure(e.what(), twin::SavedRunCost(twin::WatchdogFileFor(job.output)),
                           threads);
    }
  };
}

SweepSummary ReadSummary(const std::filesystem::path& dir) {
  const std::filesystem::path file = dir / "summary.json";
  if (!IsRegularFile(file))
    throw InputError(fmt::format("{}: not found (not the directory of a sweep?)", file.string()));
  SweepSummary summary;
  try {
    const json j = json::parse(ReadTextFile(file));
    if (j.value("silotwin_format", "") != "sweep_summary")
      throw InputError(fmt::format("{}: not a sweep summary", file.string()));
    summary.study = j.at("study").get<std::string>();
    for (const auto& r : j.at("rows")) summary.rows.push_back(FromJson(r, file.string()));
  } catch (const json::exception& e) {
    throw InputError(fmt::format("{}: unreadable sweep summary: {}", file.string(), e.what()));
  }
  return summary;
}

SweepOutcome RunSweep(const Study& study, const SweepOptions& o, parallel::JobPool& pool) {
  SweepOutcome outcome;
  std::filesystem::create_directories(o.dir / "runs");
  std::filesystem::create_directories(o.dir / "packings");
  WriteFileAtomically(o.dir / "study.toml", study.source_text);
  for (const auto& row : study.rows) WriteRowFiles(row, o.dir / "inputs" / row.name);
  outcome.rows = Plan(study, o, outcome);
  std::vector<std::size_t> job_row;
  const std::vector<parallel::Job> jobs = Jobs(study, o, outcome.rows, job_row);
  for (std::size_t k = 0; k < jobs.size(); ++k)
    outcome.rows[job_row[k]].status = RowStatus::kPending;
  WriteSummary(study, o.dir, outcome.rows);
  fmt::print("{}: {} rows, {} kept from an earlier sweep, {} to run on a {}\n", study.name,
             study.rows.size(), outcome.kept, jobs.size(), pool.Describe());
  std::fflush(stdout);

  Progress progress("sweep", static_cast<double>(jobs.size()));
  std::size_t done = 0;
  pool.Run(
      jobs,
      [&](std::size_t k, parallel::JobResult result) {
        RowRecord& r = outcome.rows[job_row[k]];
        r.tool_version = Version();
        if (result.status == parallel::JobStatus::kDone) {
          DecodeSummary(result.output, r);
        } else {  // the handler threw (bad input) or its rank died: its cost is not known
          r.status = RowStatus::kFailed;
          r.error = result.output;
          r.wall_s = r.cpu_s = r.particle_steps = kNaN;
          r.pieces = 0;
        }
        ++(r.status == RowStatus::kFinished ? outcome.finished
           : r.status == RowStatus::kFailed ? outcome.failed
                                            : outcome.interrupted);
        WriteSummary(study, o.dir, outcome.rows);
        Report(r, ++done, jobs.size(), result.worker);
        progress.update(static_cast<double>(done), r.name);
      },
      o.interrupt);
  progress.finish();
  outcome.not_started = jobs.size() - done;
  return outcome;
}

}  // namespace silotwin::study
