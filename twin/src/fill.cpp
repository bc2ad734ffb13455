#include "fill.hpp"

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "random.hpp"
#include "silotwin/core/error.hpp"
#include "silotwin/dem/packing.hpp"
#include "silotwin/twin/deposition.hpp"

namespace silotwin::twin {

namespace {

// Loose insertion lattice: spacing 1.1 d leaves a 0.1 d gap that the +-0.04 d jitter cannot close.
constexpr double kLatticeSpacing = 1.1;
constexpr double kJitter = 0.04;

// The loose lattice: its layers' sites and height.
struct Lattice {
  double spacing = 0, margin = 0, z0 = 0;
  std::vector<std::pair<double, double>> layer;  // x, y of the sites of one layer
  double height(std::size_t n) const {
    const std::size_t layers = (n + layer.size() - 1) / std::max<std::size_t>(1, layer.size());
    return z0 + spacing * static_cast<double>(layers);
  }
};

Lattice MakeLattice(const Scene& s) {
  Lattice l;
  const double rmax = MaxRadius(s);
  l.spacing = kLatticeSpacing * 2 * rmax;
  const double reach = 0.5e-3 * s.experiment.silo.diameter_mm - 1.15 * rmax;
  const int k = static_cast<int>(std::floor(reach / l.spacing));
  for (int i = -k; i <= k; ++i)
    for (int j = -k; j <= k; ++j) {
      const double x = i * l.spacing, y = j * l.spacing;
      if (x * x + y * y <= reach * reach) l.layer.emplace_back(x, y);
    }
  l.z0 = 1.1 * rmax;
  return l;
}

void InsertImported(const Scene& s, Twin& t) {
  const auto spheres = dem::ReadPacking(*s.fill.packing);
  const double unit = s.fill.packing_unit_m;
  const double R = 0.5e-3 * s.experiment.silo.diameter_mm;
  for (std::size_t i = 0; i < spheres.size(); ++i) {
    dem::GrainSpec g;
    g.position = spheres[i].position * unit;
    g.radius_m = spheres[i].radius_m * unit;
    g.density_kg_m3 = s.experiment.grains.density_kg_m3;
    const double rho_xy = std::hypot(g.position.x, g.position.y);
    // A sphere outside the tube or below the base is a packing from another geometry.
    if (rho_xy + g.radius_m > R * (1 + 1e-3) || g.position.z < 0)
      throw InputError(
          fmt::format("{}: sphere {} at ({:g}, {:g}, {:g}) m, r = {:g} m lies outside the tube "
                      "(radius {:g} m) "
                      "or below the base; check [fill] packing_unit",
                      s.fill.packing->string(), i + 1, g.position.x, g.position.y, g.position.z,
                      g.radius_m, R));
    t.engine.add_grain(g);
  }
}

// A parcel's radius: the scene's, or uniform within its spread.
double DrawRadius(const Scene& s, std::uint64_t& rng) {
  const double r0 = 0.5 * s.parcel_diameter_m();
  return s.fill.size_distribution == SizeDistribution::kUniform
             ? r0 * (1 + s.fill.size_spread * (2 * Uniform(rng) - 1))
             : r0;
}

void InsertOnLattice(const Scene& s, Twin& t) {
  const Lattice l = MakeLattice(s);
  if (l.layer.empty())
    throw InputError(fmt::format("{}: the grains do not fit in the tube", s.source_path));
  std::uint64_t rng = s.fill.seed;
  const double jitter = kJitter * 2 * MaxRadius(s);
  const auto n = static_cast<std::size_t>(s.parcel_count());
  for (std::size_t k = 0; k < n; ++k) {
    const auto& [x, y] = l.layer[k % l.layer.size()];
    const double z = l.z0 + l.spacing * static_cast<double>(k / l.layer.size());
    dem::GrainSpec g;
    g.position = {x + jitter * (2 * Uniform(rng) - 1), y + jitter * (2 * Uniform(rng) - 1),
                  z + jitter * (2 * Uniform(rng) - 1)};
    g.radius_m = DrawRadius(s, rng);
    g.density_kg_m3 = s.experiment.grains.density_kg_m3;
    t.engine.add_grain(g);
  }
}

void InsertByDeposition(const Scene& s, Twin& t) {
  std::uint64_t rng = s.fill.seed;
  std::vector<double> radii(static_cast<std::size_t>(s.parcel_count()));
  for (double& r : radii) r = DrawRadius(s, rng);
  // The drop points are another stream of the same seed.
  const auto spheres = DepositSpheres(0.5e-3 * s.experiment.silo.diameter_mm, radii, ~s.fill.seed);
  for (const dem::PackedSphere& p : spheres) {
    dem::GrainSpec g;
    g.position = p.position;
    g.radius_m = p.radius_m;
    g.density_kg_m3 = s.experiment.grains.density_kg_m3;
    t.engine.add_grain(g);
  }
}

}  // namespace

double ExpectedImpactSpeed(const Scene& s) {
  if (s.fill.method == FillMethod::kDeposition && !s.fill.packing) return 0.5;
  // The top of the loose lattice falls by about its excess height over the packed column.
  const Lattice l = MakeLattice(s);
  const double drop =
      l.height(static_cast<std::size_t>(s.parcel_count())) - 1e-3 * s.fill_height_mm();
  return std::max(0.5, std::sqrt(2 * kG * std::max(drop, 0.0)));
}

void InsertGrains(const Scene& s, Twin& t) {
  if (s.fill.packing)
    InsertImported(s, t);
  else if (s.fill.method == FillMethod::kDeposition)
    InsertByDeposition(s, t);
  else
    InsertOnLattice(s, t);
}

namespace {
bool Packed(const Scene& s) { return s.fill.packing || s.fill.method == FillMethod::kDeposition; }
double FallTime(double top_m) { return std::sqrt(2 * std::max(top_m, 1e-3) / kG); }
}  // namespace

double MinimumSettleTime(const Scene& s, const dem::Engine& e) {
  return Packed(s) ? kPackedSettleMin_s : FallTime(TopOfGrains(e));
}

bool SettlesWithQuench(const Scene& s) {
  return !s.fill.packing && s.fill.method == FillMethod::kDeposition;
}

bool QuenchIfRebounding(dem::Engine& e) {
  const auto v = e.velocities();
  const auto f = e.forces();
  const dem::Vec3 g = e.settings().gravity;
  double power = 0;
  for (std::size_t i = 0; i < e.size(); ++i) power += dem::Dot(f[i] + g * e.mass(i), v[i]);
  if (power >= 0) return false;
  for (std::size_t i = 0; i < e.size(); ++i) e.set_velocity(i, {}, {});
  return true;
}

double ExpectedMinimumSettleTime(const Scene& s) {
  return Packed(s) ? kPackedSettleMin_s
                   : FallTime(MakeLattice(s).height(static_cast<std::size_t>(s.parcel_count())));
}

}  // namespace silotwin::twin
