// silotwin check FILE...: validates experiment, scene and study files and prints what follows from
// them; for a scene, what its replay will cost, for a study every row's.
#include <cstdio>
#include <map>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"
#include "silotwin/study/study.hpp"
#include "silotwin/twin/cost.hpp"
#include "silotwin/twin/scene.hpp"
#include "silotwin/twin/simulate.hpp"

namespace silotwin::cli {

namespace {

void PrintExperiment(const Experiment& e) {
  const double n = e.number_density_per_m3();
  fmt::print("{}: valid experiment file ({})\n", e.source_path, e.name);
  fmt::print(
      "  silo             Ds = {:g} mm, orifice D = {:g} mm, height {:g} mm, cross-section "
      "A_s = {:.1f} mm^2\n",
      e.silo.diameter_mm, e.silo.orifice_mm, e.silo.height_mm, e.silo_cross_section_m2() * 1e6);
  fmt::print("  grains           d = {:g} mm, mass {:.4g} kg, packing fraction {:.3f}\n",
             e.grains.diameter_mm, e.grain_mass_kg(), e.packing_fraction());
  fmt::print("  number density   rho_b/m = {:.4g} grains/m^3 ({:.1f} grains per mm of column)\n", n,
             e.grains_per_mm());
  if (auto count = e.fill_grain_count())
    fmt::print("  fill             {:g} mm -> {:.4g} grains\n", *e.silo.fill_height_mm, *count);
  else
    fmt::print("  fill             not given ([silo] fill_height_mm)\n");
  const double q = e.beverloo_flow_per_s();
  if (q > 0)
    fmt::print(
        "  Beverloo         Q = {:.4g} grains/s (C = {:g}, k = {:g}) = {:.4g} g/s; "
        "unforced descent {:.3g} mm/s\n",
        q, e.beverloo.C, e.beverloo.k, q * e.grain_mass_kg() * 1e3, q / e.grains_per_mm());
  else
    fmt::print("  Beverloo         not applicable: orifice D = {:g} mm <= k d = {:g} mm\n",
               e.silo.orifice_mm, e.beverloo.k * e.grains.diameter_mm);
  fmt::print("  piston           {:g} g + {:g} g overweight -> {:.4g} Pa on the column\n",
             e.piston.mass_g, e.piston.overweight_g, e.piston_pressure_Pa());
  if (e.camera.fps || e.camera.mm_per_px)
    fmt::print("  camera           {} fps, {}\n",
               e.camera.fps ? fmt::format("{:g}", *e.camera.fps) : std::string("(from video)"),
               e.camera.mm_per_px ? fmt::format("{:g} mm/px, base at row {:g}", *e.camera.mm_per_px,
                                                *e.camera.base_y_px)
                                  : std::string("scale and base inferred from the image"));
}

// A scene file: its experiment, then what the simulation will do.
void PrintScene(const twin::Scene& s) {
  PrintExperiment(s.experiment);
  fmt::print("{}: valid scene file ({})\n", s.source_path, s.name);
  fmt::print(
      "  material         Y = {:g} Pa (used {:g} Pa), nu = {:g}, e = {:g}, mu = {:g}, "
      "mu_wall = {:g}, mu_piston = {:g}, mu_roll = {:g}\n",
      s.material.young_modulus_Pa, s.young_modulus_used_Pa(), s.material.poisson_ratio,
      s.material.restitution, s.material.friction, s.material.wall_friction,
      s.material.piston_friction_used(), s.material.rolling_friction);
  if (s.fill.packing)
    fmt::print("  fill             imported packing {}\n", s.fill.packing->string());
  else
    fmt::print("  fill             {} parcels of {:g} mm ({}), {:.1f} mm of column, seed {}\n",
               s.parcel_count(), 1e3 * s.parcel_diameter_m(),
               twin::ToString(s.fill.size_distribution), s.fill_height_mm(), s.fill.seed);
  fmt::print("  time step        {:.3g} s\n", twin::SceneTimeStep(s));
  fmt::print("  piston           {}\n",
             s.piston.present ? fmt::format("{:g} g + {:g} g overweight",
                                            s.experiment.piston.mass_g, s.piston.overweight_g)
                              : std::string("none (unforced)"));
  fmt::print("  run              until {}, at most {:g} s, {} threads\n",
             twin::ToString(s.run.until), s.run.duration_s, s.run.threads);
}

// "45 s", "12 min", "3.4 h".
std::string Duration(double s) {
  if (s < 120) return fmt::format("{:.0f} s", s);
  if (s < 7200) return fmt::format("{:.0f} min", s / 60);
  return fmt::format("{:.1f} h", s / 3600);
}

// What the replay will cost (twin::EstimateCost), and whether it will checkpoint.
void PrintCost(const twin::Scene& s, bool measure) {
  twin::CostOptions o;
  o.measure = measure;
  const twin::ReplayCost c = twin::EstimateCost(s, o);
  const std::string fill =
      s.fill.packing ? "imported packing" : "fill by " + twin::ToString(s.fill.method);
  fmt::print("  cost, fill       {:.3g} particle-steps: settling ~{:.3g} s simulated ({}){}\n",
             c.settle.particle_steps + c.piston.particle_steps, c.settle.simulated_s, fill,
             s.piston.present ? fmt::format(", piston {:g} s", c.piston.simulated_s) : "");
  fmt::print("  cost, discharge  {:.3g} particle-steps: ~{:.3g} s simulated ({}, Q = {:.4g}/s)\n",
             c.discharge.particle_steps, c.discharge.simulated_s, c.discharge_basis,
             c.beverloo_Q_per_s);
  if (!c.speed) return;
  const twin::EngineSpeed& v = *c.speed;
  o.energy_balance = false;
  const double without = twin::EstimateCost(s, o).wall_s();
  fmt::print(
      "  projected        {} on this machine at {} threads (fill {}, discharge {}; without the "
      "energy balance {}); {} of CPU time\n",
      Duration(c.wall_s()), v.threads, Duration(c.settle.wall_s + c.piston.wall_s),
      Duration(c.discharge.wall_s), Duration(without), Duration(c.cpu_s()));
  fmt::print(
      "  engine speed     {:.3g} particle-steps/s, {:.3g} with the energy tally, at a load of "
      "{:.1f} ({:.3g} and {:.3g} per CPU-second; {} parcels of this scene, {}: {})\n",
      v.plain_per_s, v.tallied_per_s, v.load_average, v.plain_per_cpu_s, v.tallied_per_cpu_s,
      v.parcels, v.from_cache ? "cached" : "measured now", v.cache_file.string());
  const double period_min = s.output.checkpoint_min.value_or(
      c.wall_s() > 60 * twin::kAutoCheckpointAboveMin ? twin::kAutoCheckpointMin : 0);
  fmt::print("  checkpoints      {}\n",
             period_min > 0 ? fmt::format("every {:g} min of wall time (RUN.h5.resume)", period_min)
                            : std::string("none"));
}

// A study's rows with what each costs (twin::EstimateCost, the scene's own estimate): rows of one
// material and fill share a settled packing, which only the first of them settles.
void PrintStudy(const study::Study& s, bool measure) {
  fmt::print("{}: valid study file ({}): {} rows over the base scene {}\n", s.source_path, s.name,
             s.rows.size(), s.base_scene.string());
  fmt::print("  energy balance   {}\n", s.energy_balance ? "on (W_D, P_mean, closure)" : "off");
  twin::CostOptions o;
  o.measure = measure;
  o.energy_balance = s.energy_balance;
  std::map<std::string, char> packings;  // packing key -> its letter
  double particle_steps = 0, wall_s = 0, cpu_s = 0;
  fmt::print("  {:<34} {:>8} {:>9} {:>11} {:>9} {:>10} {:>9}  {}\n", "row", "parcels", "dt s",
             "Q_Bev 1/s", "T s", "p-steps", "wall", "packing");
  for (const auto& row : s.rows) {
    const twin::Scene& scene = row.scene;
    const twin::ReplayCost c = twin::EstimateCost(scene, o);
    const std::string key = twin::PackingKey(scene, c.dt_s, twin::PackingScope::kAnyBuild);
    const bool first = !packings.count(key);
    if (first) packings[key] = static_cast<char>('A' + packings.size() % 26);
    // A row that finds its packing settled pays only for the piston and the discharge.
    const double settle_share = first ? 1.0 : 0.0;
    const double steps = settle_share * c.settle.particle_steps + c.piston.particle_steps +
                         c.discharge.particle_steps;
    const double wall = settle_share * c.settle.wall_s + c.piston.wall_s + c.discharge.wall_s;
    particle_steps += steps;
    wall_s += wall;
    if (c.speed) cpu_s += wall * c.cpu_s() / c.wall_s();  // the row's CPU per wall second
    fmt::print("  {:<34} {:>8} {:>9.3g} {:>11.4g} {:>9.3g} {:>10.3g} {:>9}  {}{}\n", row.name,
               c.parcels, c.dt_s, c.beverloo_Q_per_s, c.discharge.simulated_s, steps,
               c.speed ? Duration(wall) : "-", packings[key], first ? " (settles it)" : "");
  }
  fmt::print("  packings         {} to settle (rows of one material and fill share one)\n",
             packings.size());
  fmt::print("  total            {:.3g} particle-steps", particle_steps);
  if (measure)
    fmt::print(": {} one row after another at the scene's threads, {} of CPU time\n",
               Duration(wall_s), Duration(cpu_s));
  else
    fmt::print(" (--no-measure: no projected time)\n");
}
}  // namespace

CommandRunner SetupCheck(CLI::App& cmd) {
  auto files = std::make_shared<std::vector<std::string>>();
  auto no_measure = std::make_shared<bool>(false);
  cmd.add_option("files", *files, "experiment, scene or study (.toml) files to validate")
      ->required();
  cmd.add_flag(
      "--no-measure", *no_measure,
      "scenes and studies: print the particle-steps only, without measuring the engine's speed");
  cmd.footer(
      "Examples:\n"
      "  silotwin check data_samples/reference/experiment.toml\n"
      "  silotwin check data_samples/*/experiment.toml\n"
      "  silotwin check data_samples/scenes/reference_full.toml\n"
      "  silotwin check data_samples/studies/reduced.toml   (every row and its cost)\n"
      "Every file is checked; the exit status is 2 if any of them breaks a rule.\n"
      "For a scene, the cost of its replay is projected from a short measurement of the engine's\n"
      "speed on this machine, on a column of the scene's size (seconds; 15 s at full\n"
      "size), cached per build, machine, size, threads and contact law\n"
      "in $SILOTWIN_CACHE_DIR, else $XDG_CACHE_HOME/silotwin, else ~/.cache/silotwin.");
  return [files, no_measure]() {
    int status = kExitOk;
    for (const auto& file : *files) {
      try {
        if (study::LooksLikeStudy(file)) {
          PrintStudy(study::LoadStudy(file), !*no_measure);
        } else if (twin::LooksLikeScene(file)) {
          const twin::Scene scene = twin::LoadScene(file);
          PrintScene(scene);
          PrintCost(scene, !*no_measure);
        } else {
          PrintExperiment(LoadExperiment(file));
        }
      } catch (const InputError& e) {
        spdlog::error("{}", e.what());
        status = kExitBadInput;
      }
    }
    return status;
  };
}

}  // namespace silotwin::cli
