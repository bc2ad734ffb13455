// The reference apparatus of docs/physics.md (40 mm tube, 15 mm orifice, 1 mm glass beads, the 130
// g Plexiglas piston), as experiment-file text: the one definition the experiment-file tests parse
// and the vision tests and the tracking benchmark render and track (with a 150 mm fill, which keeps
// the piston in view). `camera_lines` follow `[camera] fps = 25.0`.
#pragma once

#include <string>

#include <fmt/format.h>

namespace silotwin::testing {

inline std::string ReferenceApparatusToml(const std::string& name, double overweight_g,
                                          const std::string& camera_lines,
                                          double fill_height_mm = 150.0) {
  return fmt::format(R"(name = "{}"
[silo]
diameter_mm = 40.0
orifice_mm = 15.0
height_mm = 300.0
fill_height_mm = {:.1f}
[grains]
diameter_mm = 1.0
density_kg_m3 = 2500.0
bulk_density_kg_m3 = 1470.0
[piston]
height_mm = 37.0
diameter_mm = 39.5
mass_g = 130.0
overweight_g = {:.1f}
[camera]
fps = 25.0
{})",
                     name, fill_height_mm, overweight_g, camera_lines);
}

}  // namespace silotwin::testing
