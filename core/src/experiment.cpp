#include "silotwin/core/experiment.hpp"

#include <cmath>

#include <fmt/format.h>

#include "silotwin/core/error.hpp"
#include "silotwin/core/toml_reader.hpp"

namespace silotwin {

double Experiment::grain_mass_kg() const {
  const double d = grain_diameter_m();
  return grains.density_kg_m3 * kPi * d * d * d / 6.0;
}

double Experiment::number_density_per_m3() const {
  return grains.bulk_density_kg_m3 / grain_mass_kg();
}

double Experiment::silo_cross_section_m2() const {
  const double D = silo.diameter_mm * 1e-3;
  return kPi * D * D / 4.0;
}

double Experiment::orifice_area_m2() const {
  const double D = silo.orifice_mm * 1e-3;
  return kPi * D * D / 4.0;
}

double Experiment::grains_in_column(double height_mm) const {
  return number_density_per_m3() * silo_cross_section_m2() * height_mm * 1e-3;
}

std::optional<double> Experiment::fill_grain_count() const {
  if (!silo.fill_height_mm) return std::nullopt;
  return grains_in_column(*silo.fill_height_mm);
}

double Experiment::grains_per_mm() const { return grains_in_column(1.0); }

double Experiment::beverloo_flow_per_s(double C, double k) const {
  const double gap_m = (silo.orifice_mm - k * grains.diameter_mm) * 1e-3;
  if (gap_m <= 0) return 0.0;
  return C * number_density_per_m3() * std::sqrt(kStandardGravity_m_s2) * std::pow(gap_m, 2.5);
}

double Experiment::beverloo_flow_per_s() const {
  return beverloo_flow_per_s(beverloo.C, beverloo.k);
}

double Experiment::piston_pressure_Pa() const {
  return piston_total_mass_kg() * kStandardGravity_m_s2 / silo_cross_section_m2();
}

Experiment ReadExperiment(const TomlSection& root, std::string text,
                          const std::string& source_name) {
  Experiment e;
  e.source_path = source_name;
  e.source_text = std::move(text);
  e.name =
      root.optional_string("name").value_or(std::filesystem::path(source_name).stem().string());

  const TomlSection silo = root.table("silo");
  e.silo.diameter_mm = silo.number("diameter_mm", {Positive()});
  e.silo.orifice_mm = silo.number("orifice_mm", {Positive()});
  e.silo.height_mm = silo.number("height_mm", {Positive()});
  e.silo.fill_height_mm = silo.optional_number("fill_height_mm", {Positive()});
  if (e.silo.orifice_mm >= e.silo.diameter_mm)
    silo.fail("orifice_mm", fmt::format("must be smaller than [silo] diameter_mm = {:g} (got {:g})",
                                        e.silo.diameter_mm, e.silo.orifice_mm));

  const TomlSection grains = root.table("grains");
  e.grains.diameter_mm = grains.number("diameter_mm", {Positive()});
  e.grains.density_kg_m3 = grains.number("density_kg_m3", {Positive()});
  e.grains.bulk_density_kg_m3 = grains.number("bulk_density_kg_m3", {Positive()});
  if (e.grains.diameter_mm >= e.silo.orifice_mm)
    grains.fail("diameter_mm",
                fmt::format("must be smaller than [silo] orifice_mm = {:g} (got {:g})",
                            e.silo.orifice_mm, e.grains.diameter_mm));
  // Random packings of spheres lie between loose (~0.55) and close (~0.64); nothing denser than
  // the ordered maximum pi/sqrt(18) = 0.7405 exists, and below 0.3 it is not a packed column.
  const double phi = e.packing_fraction();
  if (phi > 0.7405 || phi < 0.3)
    grains.fail(
        "bulk_density_kg_m3",
        fmt::format("bulk_density_kg_m3 / density_kg_m3 is the packing fraction and must lie "
                    "between 0.3 and 0.7405 (got {:.4f})",
                    phi));

  const TomlSection piston = root.table("piston");
  e.piston.height_mm = piston.number("height_mm", {Positive()});
  e.piston.diameter_mm = piston.number("diameter_mm", {Positive()});
  e.piston.mass_g = piston.number("mass_g", {Positive()});
  e.piston.overweight_g = piston.number_or("overweight_g", 0.0, {NonNegative()});
  if (e.piston.diameter_mm >= e.silo.diameter_mm)
    piston.fail("diameter_mm",
                fmt::format("must be smaller than the tube, [silo] diameter_mm = {:g} "
                            "(got {:g})",
                            e.silo.diameter_mm, e.piston.diameter_mm));
  if (e.silo.fill_height_mm && *e.silo.fill_height_mm + e.piston.height_mm > e.silo.height_mm)
    silo.fail(
        "fill_height_mm",
        fmt::format("the fill ({:g} mm) plus the piston ([piston] height_mm = {:g}) must fit in "
                    "the tube (height_mm = {:g})",
                    *e.silo.fill_height_mm, e.piston.height_mm, e.silo.height_mm));

  if (auto camera = root.optional_table("camera")) {
    e.camera.fps = camera->optional_number("fps", {Positive()});
    e.camera.mm_per_px = camera->optional_number("mm_per_px", {Positive()});
    e.camera.base_y_px = camera->optional_number("base_y_px", {NonNegative()});
    e.camera.axis_x_px = camera->optional_number("axis_x_px", {NonNegative()});
    e.camera.roll_deg = camera->number_or("roll_deg", 0.0, {InRange(-10, 10)});
    e.camera.k1 = camera->number_or("k1", 0.0, {InRange(-0.5, 0.5)});
    if (e.camera.mm_per_px && !e.camera.base_y_px)
      camera->fail("mm_per_px",
                   "a camera scale needs the base row too: add base_y_px (or give "
                   "neither and let the tracker infer both)");
  }

  if (auto bev = root.optional_table("beverloo")) {
    e.beverloo.C = bev->number_or("C", e.beverloo.C, {InOpenRange(0, 2)});
    e.beverloo.k = bev->number_or("k", e.beverloo.k, {InRange(0, 5)});
  }
  return e;
}

Experiment ParseExperiment(std::string text, const std::string& source_name) {
  TomlDocument doc(text, source_name);
  Experiment e = ReadExperiment(doc.root(), std::move(text), source_name);
  doc.finish();
  return e;
}

Experiment LoadExperiment(const std::filesystem::path& file) {
  return ParseExperiment(ReadTextFile(file), file.string());
}

bool SameApparatus(const Experiment& a, const Experiment& b) {
  auto same = [](double x, double y) { return x == y; };
  return same(a.silo.diameter_mm, b.silo.diameter_mm) &&
         same(a.silo.orifice_mm, b.silo.orifice_mm) && same(a.silo.height_mm, b.silo.height_mm) &&
         same(a.grains.diameter_mm, b.grains.diameter_mm) &&
         same(a.grains.density_kg_m3, b.grains.density_kg_m3) &&
         same(a.grains.bulk_density_kg_m3, b.grains.bulk_density_kg_m3) &&
         same(a.piston.height_mm, b.piston.height_mm) &&
         same(a.piston.diameter_mm, b.piston.diameter_mm) && same(a.piston.mass_g, b.piston.mass_g);
}

}  // namespace silotwin
