// The experiment file (experiment.toml): one description of a physical silo-discharge setup, read
// by the tracker, the DEM replay and the calibration alike (format in README.md, design in
// docs/design.md).
//
// Values are stored in the file's units (mm, g, kg/m^3) exactly as written; every derived quantity
// is computed here, in SI, so that no other module re-derives it.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

namespace silotwin {

class TomlSection;

inline constexpr double kStandardGravity_m_s2 = 9.81;  // the value used by the reference study
inline constexpr double kPi = 3.14159265358979323846;

struct SiloGeometry {
  double diameter_mm = 0;
  double orifice_mm = 0;
  double height_mm = 0;
  std::optional<double> fill_height_mm;  // the poured column height, if the experiment states it
};

struct GrainProperties {
  double diameter_mm = 0;
  double density_kg_m3 = 0;       // solid density of one grain
  double bulk_density_kg_m3 = 0;  // mass of the packed column over its volume
};

struct PistonProperties {
  double height_mm = 0;
  double diameter_mm = 0;
  double mass_g = 0;
  double overweight_g = 0;
};

// Side-view camera. Every key is optional: without scale and base the tracker infers them.
struct CameraModel {
  std::optional<double> fps;
  std::optional<double> mm_per_px;
  std::optional<double> base_y_px;  // image row of the base plate's top surface (h = 0)
  std::optional<double> axis_x_px;  // image column of the tube axis
  double roll_deg = 0;              // image rotation: positive turns the tube axis clockwise
  // Radial distortion x_d = x_u (1 + k1 r^2) about the image centre, r in units of the image's
  // half-diagonal (so k1 is independent of resolution).
  double k1 = 0;
};

// Beverloo constants used for predictions (C = 0.58, k = 1.9 unless the file gives them).
struct BeverlooConstants {
  double C = 0.58;
  double k = 1.9;
};

struct Experiment {
  std::string name;         // optional top-level `name`, else the file's stem
  std::string source_path;  // the file it was read from
  std::string source_text;  // the file verbatim, for storing in runs
  SiloGeometry silo;
  GrainProperties grains;
  PistonProperties piston;
  CameraModel camera;
  BeverlooConstants beverloo;

  // ---- derived quantities, SI ----
  double grain_diameter_m() const { return grains.diameter_mm * 1e-3; }
  double grain_mass_kg() const;
  double packing_fraction() const { return grains.bulk_density_kg_m3 / grains.density_kg_m3; }
  // rho_b / m: grains per unit volume of the packed column.
  double number_density_per_m3() const;
  double silo_cross_section_m2() const;  // A_s = pi Ds^2 / 4
  double orifice_area_m2() const;
  // Grains in a packed column of height h (A_s h rho_b/m).
  double grains_in_column(double height_mm) const;
  std::optional<double> fill_grain_count() const;
  // Beverloo Q = C (rho_b/m) sqrt(g) (D - k d)^(5/2), grains/s; 0 if D <= k d.
  double beverloo_flow_per_s() const;
  double beverloo_flow_per_s(double C, double k) const;
  // Weight of piston plus overweight over the silo cross-section, Pa.
  double piston_pressure_Pa() const;
  double piston_total_mass_kg() const { return (piston.mass_g + piston.overweight_g) * 1e-3; }
  // Q = -(rho_b/m) A_s dh/dt: grains per second per (mm/s) of descent.
  double grains_per_mm() const;
};

// Parses and validates an experiment file. Throws InputError "<file>: [<table>] <key>: <rule>".
Experiment LoadExperiment(const std::filesystem::path& file);
Experiment ParseExperiment(std::string text, const std::string& source_name);
// Reads the experiment part from an already-open TOML document section (used by other loaders that
// embed or compare experiments). `doc_finish` is left to the caller.
Experiment ReadExperiment(const TomlSection& root, std::string text,
                          const std::string& source_name);

// True if two experiments describe the same apparatus and grains: silo, grains and piston body
// equal. The overweight, the camera and the name may differ (runs at several overweights belong
// together).
bool SameApparatus(const Experiment& a, const Experiment& b);

}  // namespace silotwin
