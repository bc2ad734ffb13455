// silotwin check FILE...: validates experiment files and prints what follows from them.
#include <cstdio>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"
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
      "mu_wall = {:g}, mu_roll = {:g}\n",
      s.material.young_modulus_Pa, s.young_modulus_used_Pa(), s.material.poisson_ratio,
      s.material.restitution, s.material.friction, s.material.wall_friction,
      s.material.rolling_friction);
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
             twin::ToString(s.run.until), s.run.duration_s, s.run.thread_count());
}

}  // namespace

CommandRunner SetupCheck(CLI::App& cmd) {
  auto files = std::make_shared<std::vector<std::string>>();
  cmd.add_option("files", *files, "experiment or scene (.toml) files to validate")->required();
  cmd.footer(
      "Examples:\n"
      "  silotwin check data_samples/reference/experiment.toml\n"
      "  silotwin check data_samples/*/experiment.toml\n"
      "Every file is checked; the exit status is 2 if any of them breaks a rule.");
  return [files]() {
    int status = kExitOk;
    for (const auto& file : *files) {
      try {
        if (twin::LooksLikeScene(file))
          PrintScene(twin::LoadScene(file));
        else
          PrintExperiment(LoadExperiment(file));
      } catch (const InputError& e) {
        spdlog::error("{}", e.what());
        status = kExitBadInput;
      }
    }
    return status;
  };
}

}  // namespace silotwin::cli
