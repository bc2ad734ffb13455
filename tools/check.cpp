// silotwin check FILE...: validates experiment files and prints what follows from them.
#include <cstdio>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"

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

}  // namespace

CommandRunner SetupCheck(CLI::App& cmd) {
  auto files = std::make_shared<std::vector<std::string>>();
  cmd.add_option("files", *files, "experiment (.toml) files to validate")->required();
  cmd.footer(
      "Examples:\n"
      "  silotwin check data_samples/reference/experiment.toml\n"
      "  silotwin check data_samples/*/experiment.toml\n"
      "Every file is checked; the exit status is 2 if any of them breaks a rule.");
  return [files]() {
    int status = kExitOk;
    for (const auto& file : *files) {
      try {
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
