// The rows of a study with the numbers that set their cost: parcels, time step, the discharge at
// Beverloo's flow, and which rows share a settled packing (settled once, by the first of them).
#include "sweep_check.hpp"

#include <map>

#include <fmt/format.h>

#include "silotwin/twin/simulate.hpp"

namespace silotwin::cli {

void PrintStudy(const study::Study& s) {
  fmt::print("{}: valid study file ({}): {} rows over the base scene {}\n", s.source_path, s.name,
             s.rows.size(), s.base_scene.string());
  fmt::print("  energy balance   {}\n", s.energy_balance ? "on (W_D, P_mean, closure)" : "off");
  std::map<std::string, char> packings;  // packing key -> its letter
  double parcel_steps = 0, simulated_s = 0;
  fmt::print("  {:<34} {:>8} {:>9} {:>11} {:>9} {:>10}  {}\n", "row", "parcels", "dt s",
             "Q_Bev 1/s", "T_Bev s", "steps", "packing");
  for (const auto& row : s.rows) {
    const twin::Scene& scene = row.scene;
    const double dt = twin::SceneTimeStep(scene);
    const std::string key = twin::PackingKey(scene, dt);
    const bool first = !packings.count(key);
    if (first) packings[key] = static_cast<char>('A' + packings.size() % 26);
    // The discharge at Beverloo's flow of the real grains (a forced one flows faster), bounded by
    // the scene's own limit.
    const double q = scene.experiment.beverloo_flow_per_s();
    const double grains = static_cast<double>(scene.parcel_count()) * scene.grains_per_parcel();
    const double t = q > 0 ? std::min(grains / q, scene.run.duration_s) : scene.run.duration_s;
    const double steps = t / dt;
    // While it empties, the column holds half its parcels on average.
    parcel_steps += 0.5 * static_cast<double>(scene.parcel_count()) * steps;
    simulated_s += t;
    fmt::print("  {:<34} {:>8} {:>9.3g} {:>11.4g} {:>9.3g} {:>10.3g}  {}{}\n", row.name,
               scene.parcel_count(), dt, q, t, steps, packings[key], first ? " (settles it)" : "");
  }
  fmt::print("  packings         {} to settle (rows of one material and fill share one)\n",
             packings.size());
  fmt::print(
      "  discharges       {:.3g} s simulated, {:.3g} parcel-steps at Beverloo's flow "
      "(settling not included)\n",
      simulated_s, parcel_steps);
}

}  // namespace silotwin::cli
