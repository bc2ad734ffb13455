#include "sample_runs.hpp"

#include <fstream>
#include <random>
#include <regex>
#include <sstream>
#include <stdexcept>

#include <fmt/format.h>

namespace silotwin::report::samples {

namespace {

std::string ReferenceText() {
  std::ifstream in(std::string(SILOTWIN_SOURCE_DIR) + "/data_samples/reference/experiment.toml");
  if (!in) throw std::runtime_error("data_samples/reference/experiment.toml not found");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

Run NewRun(const std::string& name, const std::string& kind, const std::string& experiment_text) {
  Run r;
  r.name = name;
  r.kind = kind;
  r.files["experiment.toml"] = experiment_text;
  r.stamp(Provenance::Current());
  return r;
}

}  // namespace

std::string ExperimentText(double overweight_g, double density_kg_m3) {
  std::string text = ReferenceText();
  text = std::regex_replace(text, std::regex("overweight_g = [0-9.]+"),
                            fmt::format("overweight_g = {:.1f}", overweight_g));
  text = std::regex_replace(text, std::regex("density_kg_m3 = 2500.0"),
                            fmt::format("density_kg_m3 = {:.1f}", density_kg_m3));
  // Same packing fraction (1470 / 2500) for any grain density.
  text = std::regex_replace(text, std::regex("bulk_density_kg_m3 = 1470.0"),
                            fmt::format("bulk_density_kg_m3 = {:.1f}", 0.588 * density_kg_m3));
  return text;
}

Experiment ParsedExperiment(double overweight_g, double density_kg_m3) {
  return ParseExperiment(ExperimentText(overweight_g, density_kg_m3), "sample experiment.toml");
}

Discharge Integrate(const Experiment& e, const FlowLaw& law, const DischargeOptions& o) {
  const double per_mm = e.grains_per_mm();
  auto rate = [&](double t, double h) {  // dh/dt in mm/s
    const double ramp = o.ramp_s > 0 ? 1 - std::exp(-t / o.ramp_s) : 1.0;
    return h > o.h_stop_mm ? -law(h) * ramp / per_mm : 0.0;
  };
  auto flow = [&](double t, double h) { return -rate(t, h) * per_mm; };
  Discharge d;
  double t = 0, h = o.h_start_mm, stopped_at = -1;
  const int substeps = 20;
  const double dt = o.sample_dt_s / substeps;
  while (stopped_at < 0 || t < stopped_at + o.rest_s) {
    d.t_s.push_back(t);
    d.h_mm.push_back(h);
    d.Q_per_s.push_back(flow(t, h));
    for (int k = 0; k < substeps; ++k) {
      const double k1 = rate(t, h), k2 = rate(t + dt / 2, h + dt / 2 * k1);
      const double k3 = rate(t + dt / 2, h + dt / 2 * k2), k4 = rate(t + dt, h + dt * k3);
      h = std::max(o.h_stop_mm, h + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4));
      t += dt;
    }
    if (stopped_at < 0 && h <= o.h_stop_mm) stopped_at = t;
  }
  return d;
}

double DischargeTime(const Experiment& e, const FlowLaw& law, double h_bottom_mm, double h_top_mm) {
  const int n = 2000;
  const double step = (h_top_mm - h_bottom_mm) / n;
  double sum = 0;
  for (int i = 0; i <= n; ++i) {
    const double w = (i == 0 || i == n) ? 1 : (i % 2 ? 4 : 2);
    sum += w * e.grains_per_mm() / law(h_bottom_mm + i * step);
  }
  return sum * step / 3;
}

Run MeasuredRun(const std::string& name, const std::string& experiment_text, const FlowLaw& law,
                const DischargeOptions& o) {
  const Experiment e = ParseExperiment(experiment_text, name);
  DischargeOptions frames = o;
  frames.sample_dt_s = 1.0 / *e.camera.fps;
  const Discharge d = Integrate(e, law, frames);
  Run r = NewRun(name, "measurement", experiment_text);
  std::vector<double> frame, piston_y, err;
  for (std::size_t i = 0; i < d.t_s.size(); ++i) {
    frame.push_back(static_cast<double>(i));
    piston_y.push_back(*e.camera.base_y_px - d.h_mm[i] / *e.camera.mm_per_px);
    err.push_back(0.01 * d.Q_per_s[i]);
  }
  r.add("frame", frame, "video frame index");
  r.add("t_s", d.t_s, "time since the first frame");
  r.add("piston_y_px", piston_y, "image row of the piston's bottom edge", "px");
  r.add("h_mm", d.h_mm, "column height");
  r.add("Q_per_s", d.Q_per_s, "flow rate");
  r.add("Q_err_per_s", err, "one-sigma error of Q");
  return r;
}

Run AverageRun(const std::string& name, const std::string& experiment_text, const FlowLaw& law,
               double relative_std) {
  Run r = NewRun(name, "average", experiment_text);
  std::vector<double> h, q, sd;
  for (double x = 185; x >= 15; x -= 1)
    h.push_back(x), q.push_back(law(x)), sd.push_back(relative_std * law(x));
  r.add("h_mm", h, "column height");
  r.add("Q_per_s", q, "mean flow rate of the repeats");
  r.add("Q_std_per_s", sd, "standard deviation of Q between repeats", "1/s");
  return r;
}

Run SimulatedRun(const std::string& name, const std::string& experiment_text, const FlowLaw& law,
                 const DischargeOptions& o, const SimulationColumns& columns,
                 const std::string& scene_text) {
  const Experiment e = ParseExperiment(experiment_text, name);
  DischargeOptions steps = o;
  steps.sample_dt_s = 0.01;
  const Discharge d = Integrate(e, law, steps);
  Run r = NewRun(name, "simulation", experiment_text);
  r.files["scene.toml"] = scene_text;
  const double rho_g = e.grains.bulk_density_kg_m3 * kStandardGravity_m_s2;
  const double lambda_m = e.silo.diameter_mm * 1e-3 / (4 * 0.25);
  const double load = e.piston_pressure_Pa();
  std::vector<double> n_in, v, p_bottom, p_mean, wd, wd_star, e_kin;
  for (std::size_t i = 0; i < d.t_s.size(); ++i) {
    const double h_m = d.h_mm[i] * 1e-3, q = d.Q_per_s[i];
    const double decay = std::exp(-h_m / lambda_m);
    n_in.push_back(e.grains_in_column(d.h_mm[i]));
    v.push_back(-q / e.grains_per_mm());
    // Janssen under a top load: p(z) = rho g lambda + (load - rho g lambda) exp(-z / lambda).
    p_bottom.push_back(rho_g * lambda_m + (load - rho_g * lambda_m) * decay);
    p_mean.push_back(rho_g * lambda_m + (load - rho_g * lambda_m) * lambda_m / h_m * (1 - decay));
    const double star = columns.mu_0 * (4 * d.h_mm[i] / e.silo.diameter_mm + columns.alpha);
    wd_star.push_back(q > 0 ? star : std::nan(""));
    wd.push_back(star * p_mean.back() * q / e.number_density_per_m3());
    e_kin.push_back(0.5 * n_in.back() * e.grain_mass_kg() * std::pow(v.back() * 1e-3, 2));
  }
  r.add("t_s", d.t_s, "time since the plug was removed");
  r.add("h_mm", d.h_mm, "column height (piston bottom)");
  r.add("Q_per_s", d.Q_per_s, "flow rate through the orifice");
  r.add("N_in_silo", n_in, "grains above the base", "1");
  r.add("piston_z_mm", d.h_mm, "piston bottom height");
  r.add("piston_v_mm_s", v, "piston velocity", "mm/s");
  if (columns.pressures) {
    r.add("P_bottom_Pa", p_bottom, "vertical force on the base over its area");
    r.add("P_mean_Pa", p_mean, "mean pressure in the column");
  } else {
    r.add("P_mean_Pa", p_mean, "mean pressure in the column");
  }
  r.add("W_D_W", wd, "dissipated power");
  r.add("E_kin_J", e_kin, "kinetic energy of the grains");
  if (columns.W_D_star) r.add("W_D_star", wd_star, "scaled dissipation", "1");
  return r;
}

CalibrationResult SampleCalibration() {
  CalibrationResult c;
  c.parameters = {{"friction", "1", 0.52, 0.03, 0.4, 0.1, 1.0, true, ""},
                  {"young_modulus_Pa", "Pa", 7.4e7, 2.1e7, 5e7, 1e7, 5e8, false,
                   "Q(h) is nearly flat along this direction"}};
  c.correlation = {1.0, -0.62, -0.62, 1.0};
  c.history.name = "history";
  c.history.kind = "calibration_history";
  std::vector<double> friction, young, cost, wall;
  for (int i = 0; i < 14; ++i) {
    friction.push_back(0.4 + 0.12 * (1 - std::exp(-0.4 * i)));
    young.push_back(5e7 + 2.4e7 * (1 - std::exp(-0.3 * i)));
    cost.push_back(0.02 + 0.5 * std::exp(-0.5 * i) * (1 + 0.3 * std::sin(1.7 * i)));
    wall.push_back(40 + i % 3);
  }
  c.history.add("friction", friction);
  c.history.add("young_modulus_Pa", young);
  c.history.add("cost", cost);
  c.history.add("wall_s", wall);
  c.residuals = {{"ow130_a", 0.021, 0.048, 34}, {"ow130_b", 0.019, 0.041, 34}};
  c.files["calibrated_scene.toml"] = "[material]\nfriction = 0.52\n";
  c.provenance.tool_version = "test";
  c.diagnostics.final_cost = cost.back();
  c.diagnostics.evaluations = cost.size();
  return c;
}

SampleFiles WriteSampleSet(const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  const std::string forced = ExperimentText(130), unforced = ExperimentText(0);
  const double q_b = ParsedExperiment(0).beverloo_flow_per_s();
  DischargeOptions o;
  o.ramp_s = 0.08;
  SampleFiles f{dir / "measured_130g.h5", dir / "measured_0g_average.h5", dir / "simulated.h5",
                dir / "calibration.h5"};
  // Forced: Q rises by up to 30 % towards the end; the repeats scatter by 2 %.
  std::vector<Run> repeats;
  const double scatter[] = {0.98, 1.0, 1.02};
  const char* names[] = {"ow130_a", "ow130_b", "ow130_c"};
  for (int i = 0; i < 3; ++i)
    repeats.push_back(MeasuredRun(names[i], forced, {q_b, scatter[i], 0.3, 60}, o));
  WriteRuns(f.measured_repeats, repeats);
  WriteRuns(f.measured_average, {AverageRun("ow0_mean", unforced, {q_b, 1.0, 0.03, 60}, 0.025)});
  SimulationColumns with_pressures;
  SimulationColumns without_bottom;
  without_bottom.pressures = false;
  without_bottom.W_D_star = false;
  WriteRuns(f.simulated, {SimulatedRun("dem_130g", forced, {q_b, 1.04, 0.25, 60}, o, with_pressures,
                                       "# synthetic scene\n[material]\nfriction = 0.5\n"),
                          SimulatedRun("dem_0g", unforced, {q_b, 0.97, 0.02, 60}, o, without_bottom,
                                       "# synthetic scene\n[material]\nfriction = 0.3\n")});
  WriteCalibration(f.calibration, SampleCalibration());
  return f;
}

}  // namespace silotwin::report::samples
