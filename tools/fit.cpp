// silotwin fit beverloo|mastercurve RUN.h5...: the fitted laws over sets of runs, with
// uncertainties.
#include <cmath>
#include <memory>
#include <optional>

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "silotwin/calibration/fitted_laws.hpp"
#include "silotwin/core/atomic_file.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/timeseries.hpp"

namespace silotwin::cli {

namespace {

struct FitArgs {
  std::string law;
  std::vector<std::string> files;
  std::string output;  // JSON, optional
  std::optional<double> t_begin, t_end, h_low, h_high;
  double transient = 0.15;
  std::size_t bins = 12;
};

std::vector<Run> LoadAll(const std::vector<std::string>& files) {
  std::vector<Run> runs;
  for (const auto& f : files)
    for (auto& r : ReadRuns(f)) {
      r.name = fmt::format("{}:{}", f, r.name);
      runs.push_back(std::move(r));
    }
  return runs;
}

nlohmann::json ToJson(const calib::Estimate& e) {
  return {{"value", e.value}, {"std_error", e.std_error}};
}

int RunFit(const FitArgs& a) {
  calib::WindowOptions window;
  window.t_begin_s = a.t_begin;
  window.t_end_s = a.t_end;
  window.h_low_mm = a.h_low;
  window.h_high_mm = a.h_high;
  window.transient_fraction = a.transient;
  const std::vector<Run> runs = LoadAll(a.files);
  nlohmann::json out = {{"law", a.law}, {"provenance", Provenance::Current().command_line}};

  if (a.law == "beverloo") {
    std::vector<calib::BeverlooObservation> obs;
    for (const auto& r : runs) obs.push_back(calib::ObserveBeverloo(r, window));
    const auto fit = calib::FitBeverloo(obs);
    fmt::print("Beverloo Q = C (rho_b/m) sqrt(g) (D - k d)^(5/2) over {} unforced runs\n",
               obs.size());
    fmt::print("  {:<40} {:>8} {:>12} {:>10} {:>7}\n", "run", "D mm", "Q 1/s", "+-", "pull");
    for (std::size_t i = 0; i < obs.size(); ++i)
      fmt::print("  {:<40} {:>8.3g} {:>12.5g} {:>10.3g} {:>+7.2f}\n", obs[i].run,
                 obs[i].orifice_m * 1e3, obs[i].Q_per_s, obs[i].Q_err_per_s, fit.pulls[i]);
    fmt::print("  C = {:.4f} +- {:.4f}\n  k = {:.3f} +- {:.3f}\n  corr(C, k) = {:.3f}\n",
               fit.C.value, fit.C.std_error, fit.k.value, fit.k.std_error, fit.correlation);
    fmt::print("  chi^2 = {:.2f} for {} degrees of freedom\n", fit.chi2, fit.dof);
    if (fit.dof > 0 && fit.chi2 > fit.dof + 4 * std::sqrt(2.0 * fit.dof))
      spdlog::warn(
          "chi^2/dof = {:.1f}: the runs scatter more than their errors say; the "
          "uncertainties above assume the stated errors",
          fit.chi2 / fit.dof);
    out["C"] = ToJson(fit.C);
    out["k"] = ToJson(fit.k);
    out["correlation"] = fit.correlation;
    out["chi2"] = fit.chi2;
    out["dof"] = fit.dof;
    for (std::size_t i = 0; i < obs.size(); ++i)
      out["runs"].push_back({{"run", obs[i].run},
                             {"orifice_mm", obs[i].orifice_m * 1e3},
                             {"Q_per_s", obs[i].Q_per_s},
                             {"Q_err_per_s", obs[i].Q_err_per_s},
                             {"pull", fit.pulls[i]},
                             {"window_t_s", {obs[i].window.t_begin_s, obs[i].window.t_end_s}}});
  } else {
    std::vector<calib::MasterCurvePoint> points;
    for (const auto& r : runs) {
      const auto p = calib::ObserveMasterCurve(r, window, a.bins);
      points.insert(points.end(), p.begin(), p.end());
    }
    const auto fit = calib::FitMasterCurve(points);
    fmt::print("Master curve W_D* = mu_0 (4 h / Ds + alpha) over {} runs, {} binned points\n",
               runs.size(), fit.points);
    fmt::print("  mu_0  = {:.4f} +- {:.4f}\n  alpha = {:.3f} +- {:.3f}\n  corr = {:.3f}\n",
               fit.mu_0.value, fit.mu_0.std_error, fit.alpha.value, fit.alpha.std_error,
               fit.correlation);
    fmt::print("  robust scatter of the points {:.3g}; {} points beyond the Huber threshold\n",
               fit.residual_scale, fit.downweighted);
    out["mu_0"] = ToJson(fit.mu_0);
    out["alpha"] = ToJson(fit.alpha);
    out["correlation"] = fit.correlation;
    out["residual_scale"] = fit.residual_scale;
    for (const auto& p : points)
      out["points"].push_back({{"run", p.run}, {"x_4h_over_Ds", p.x}, {"W_D_star", p.W_D_star}});
  }
  if (!a.output.empty()) {
    WriteFileAtomically(a.output, out.dump(2) + "\n");
    spdlog::info("wrote {}", a.output);
  }
  return kExitOk;
}

}  // namespace

CommandRunner SetupFit(CLI::App& cmd) {
  auto a = std::make_shared<FitArgs>();
  cmd.add_option("law", a->law, "the law to fit")
      ->required()
      ->check(CLI::IsMember({"beverloo", "mastercurve"}));
  cmd.add_option("runs", a->files, "time-series files (.h5); every run in them is used")
      ->required()
      ->check(CLI::ExistingFile);
  cmd.add_option("-o,--output", a->output, "also write the result as JSON");
  cmd.add_option("--t-begin", a->t_begin, "window start, s (replaces the default window)");
  cmd.add_option("--t-end", a->t_end, "window end, s");
  cmd.add_option("--h-low", a->h_low, "window: lowest column height, mm");
  cmd.add_option("--h-high", a->h_high, "window: highest column height, mm");
  cmd.add_option("--transient", a->transient,
                 "fraction of the flowing duration cut at each end (default window)")
      ->check(CLI::Range(0.0, 0.45));
  cmd.add_option("--bins", a->bins, "mastercurve: bins of h per run")->check(CLI::Range(3, 1000));
  cmd.footer(
      "Examples:\n"
      "  silotwin fit beverloo D10.h5 D12.h5 D15.h5\n"
      "  silotwin fit mastercurve forced.h5 unforced.h5 -o mastercurve.json\n"
      "Beverloo uses unforced runs at 3 or more orifices: each gives its mean Q over the flowing\n"
      "window (transients cut) with a batch-means error. The master curve uses W_D_star, or\n"
      "W_D_W, P_mean_Pa and Q_per_s, binned in h.");
  return [a]() { return RunFit(*a); };
}

}  // namespace silotwin::cli
