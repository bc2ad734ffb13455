// Sequential deposition (twin/deposition.hpp) against what a poured packing must be: no sphere
// overlaps another, the wall or the base; every sphere is held, the base under it or contact
// forces that balance its weight without pulling (checked here independently of the rolling that
// found the position: a non-negative combination of its contact normals must give the vertical);
// and the bulk fills 0.58 of the volume, Visscher & Bolsterli's figure for the drop-and-roll
// packing of equal spheres (0.582, Nature 239, 504, 1972; poured glass beads 0.58-0.60).
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <numbers>
#include <optional>
#include <unordered_map>
#include <vector>

#include "silotwin/core/error.hpp"
#include "silotwin/twin/deposition.hpp"
#include "simulate_fixture.hpp"
#include "support/sanitizers.hpp"

namespace silotwin::twin {
namespace {

using dem::Vec3;

constexpr double kR = 0.5e-3;  // grain radius

// The spheres' neighbours within `reach` of each (a cell grid), for the pairwise checks.
class Neighbours {
 public:
  Neighbours(const std::vector<dem::PackedSphere>& s, double reach) : s_(s), h_(reach) {
    for (std::size_t i = 0; i < s.size(); ++i) cells_[key(cell(s[i].position))].push_back(i);
  }
  template <typename F>
  void near(std::size_t i, F&& f) const {
    const auto c = cell(s_[i].position);
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const auto it = cells_.find(key({c[0] + dx, c[1] + dy, c[2] + dz}));
          if (it == cells_.end()) continue;
          for (std::size_t j : it->second)
            if (j != i) f(j);
        }
  }

 private:
  std::array<long, 3> cell(const Vec3& p) const {
    return {std::lround(std::floor(p.x / h_)), std::lround(std::floor(p.y / h_)),
            std::lround(std::floor(p.z / h_))};
  }
  static long key(const std::array<long, 3>& c) {
    return (c[0] + 1000) * 4000000 + (c[1] + 1000) * 2000 + c[2];
  }
  const std::vector<dem::PackedSphere>& s_;
  double h_;
  std::unordered_map<long, std::vector<std::size_t>> cells_;
};

// Is +z a non-negative combination of some of the unit normals? (At most three are needed, by
// Caratheodory: try every single one, pair and triple.)
bool HoldsWeight(const std::vector<Vec3>& n) {
  constexpr double kSlack = 1e-7;
  const Vec3 up{0, 0, 1};
  for (const Vec3& a : n)
    if (a.z > 1 - kSlack) return true;
  for (std::size_t i = 0; i < n.size(); ++i)
    for (std::size_t j = i + 1; j < n.size(); ++j)
      for (std::size_t k = j + 1; k < n.size(); ++k) {
        const double det = dem::Dot(n[i], dem::Cross(n[j], n[k]));
        if (std::abs(det) < 1e-12) continue;
        const double a = dem::Dot(up, dem::Cross(n[j], n[k])) / det;
        const double b = dem::Dot(n[i], dem::Cross(up, n[k])) / det;
        const double c = dem::Dot(n[i], dem::Cross(n[j], up)) / det;
        if (a > -kSlack && b > -kSlack && c > -kSlack) return true;
      }
  // Two contacts hold a sphere where the vertical lies in their plane between them.
  for (std::size_t i = 0; i < n.size(); ++i)
    for (std::size_t j = i + 1; j < n.size(); ++j) {
      const double g = dem::Dot(n[i], n[j]), det = 1 - g * g;
      if (det < 1e-12) continue;
      const double a = (n[i].z - g * n[j].z) / det, b = (n[j].z - g * n[i].z) / det;
      const Vec3 rest = up - n[i] * a - n[j] * b;
      if (a > -kSlack && b > -kSlack && dem::Norm(rest) < 1e-6) return true;
    }
  return false;
}

struct Inspection {
  double worst_overlap = 0;  // over the radius: grains, the wall and the base
  std::size_t unheld = 0;
  double bulk_fraction = 0;  // away from the wall, the base and the top by 3 diameters
  double top = 0;
};

Inspection Inspect(const std::vector<dem::PackedSphere>& s, double tube_radius) {
  Inspection out;
  double rmax = 0;
  for (const auto& p : s) rmax = std::max(rmax, p.radius_m);
  const Neighbours grid(s, 2 * rmax);  // a contact is within one cell
  for (const auto& p : s) out.top = std::max(out.top, p.position.z + p.radius_m);
  double solid = 0;
  const double core = tube_radius - 6 * kR, z0 = 6 * kR, z1 = out.top - 6 * kR;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const Vec3 p = s[i].position;
    const double r = s[i].radius_m, rho = std::hypot(p.x, p.y);
    std::vector<Vec3> normals;
    const double touch = 1e-7 * r;
    out.worst_overlap = std::max({out.worst_overlap, (r - p.z) / r, (rho + r - tube_radius) / r});
    if (p.z - r < touch) normals.push_back({0, 0, 1});
    if (tube_radius - rho - r < touch) normals.push_back({-p.x / rho, -p.y / rho, 0});
    grid.near(i, [&](std::size_t j) {
      const Vec3 d = p - s[j].position;
      const double gap = dem::Norm(d) - r - s[j].radius_m;
      out.worst_overlap = std::max(out.worst_overlap, -gap / r);
      if (gap < touch) normals.push_back(d * (1 / dem::Norm(d)));
    });
    if (!HoldsWeight(normals)) ++out.unheld;
    if (rho < core && p.z > z0 && p.z < z1) solid += 4.0 / 3.0 * std::numbers::pi * r * r * r;
  }
  out.bulk_fraction = solid / (std::numbers::pi * core * core * (z1 - z0));
  return out;
}

TEST(Deposition, EqualSpheresRestWithoutOverlapAtVisscherBolsterlisDensity) {
  const double tube = 12e-3;  // 24 grain diameters: a bulk far from the wall
  const std::vector<double> radii(12000, kR);
  DepositionStats stats;
  const auto spheres = DepositSpheres(tube, radii, 7, &stats);
  ASSERT_EQ(spheres.size(), radii.size());
  const Inspection in = Inspect(spheres, tube);
  std::printf(
      "bulk packing fraction %.4f, top %.2f mm, worst overlap %.2g r; base %zu, three %zu, "
      "two %zu, limited %zu\n",
      in.bulk_fraction, 1e3 * in.top, in.worst_overlap, stats.on_base, stats.on_three, stats.on_two,
      stats.stage_limited);
  EXPECT_LT(in.worst_overlap, 1e-8);  // rounding of the contact positions only
  EXPECT_EQ(in.unheld, 0u);
  EXPECT_EQ(stats.stage_limited, 0u);
  // Measured 0.583 (seed 7); Visscher & Bolsterli 0.582, other drop-and-roll studies 0.58-0.60.
  EXPECT_GT(in.bulk_fraction, 0.57);
  EXPECT_LT(in.bulk_fraction, 0.60);
  // The first layer lies on the base, every later sphere on three supports.
  EXPECT_EQ(stats.on_base + stats.on_three + stats.on_two, radii.size());
}

TEST(Deposition, MixedSizesInANarrowTubeAreHeldToo) {
  const double tube = 4e-3;  // 8 diameters: the wall supports a large share
  std::vector<double> radii(3000);
  for (std::size_t i = 0; i < radii.size(); ++i)
    radii[i] = kR * (1 + 0.3 * std::sin(1.7 * static_cast<double>(i)));  // 0.7 to 1.3 r
  const auto spheres = DepositSpheres(tube, radii, 3);
  const Inspection in = Inspect(spheres, tube);
  EXPECT_LT(in.worst_overlap, 1e-8);
  EXPECT_EQ(in.unheld, 0u);
}

TEST(Deposition, TheSeedDecidesThePackingAndNothingElse) {
  const std::vector<double> radii(500, kR);
  const auto a = DepositSpheres(5e-3, radii, 1), b = DepositSpheres(5e-3, radii, 1);
  const auto c = DepositSpheres(5e-3, radii, 2);
  bool same = true, differ = false;
  for (std::size_t i = 0; i < radii.size(); ++i) {
    same = same && a[i].position == b[i].position;
    differ = differ || !(a[i].position == c[i].position);
  }
  EXPECT_TRUE(same);
  EXPECT_TRUE(differ);
  EXPECT_THROW(DepositSpheres(4e-4, radii, 1), InputError);  // wider than the tube
}

// The deposited fill ([fill] method = "deposition") against the loose lattice it replaces, on the
// same small unforced silo: it settles in a fraction of the lattice's simulated time (no fall, no
// rebound), into a column of the same packing fraction, which flows at the same rate (within
// three standard errors of the two block-averaged rates).
TEST_F(SimulateTest, DepositedColumnSettlesSoonerAndFlowsLikeTheLatticeOne) {
  SILOTWIN_SKIP_UNDER_SANITIZERS("the Deposition tests (the fill) and the other SimulateTest runs");
  SceneOptions o;
  o.fill_mm = 10;
  o.duration_s = 0.2;
  const SimulateSummary lattice = Run(MakeScene(o, "lattice"), "lattice.h5");
  o.fill_method = "deposition";
  const SimulateSummary deposited = Run(MakeScene(o, "deposited"), "deposited.h5");
  ASSERT_TRUE(lattice.finished && deposited.finished);
  const silotwin::Run a = Series("lattice.h5"), b = Series("deposited.h5");
  const double phi_a = a.numbers.at("packing_fraction"), phi_b = b.numbers.at("packing_fraction");
  const RateWithError qa = BlockRate(a.at("t_s").values, a.at("N_in_silo").values, 0.03, 0.2, 6);
  const RateWithError qb = BlockRate(b.at("t_s").values, b.at("N_in_silo").values, 0.03, 0.2, 6);
  std::printf(
      "settled after %.4f s (lattice) and %.4f s (deposited); packing fraction %.3f and "
      "%.3f; Q %.0f +- %.0f and %.0f +- %.0f /s\n",
      lattice.fill_time_s, deposited.fill_time_s, phi_a, phi_b, qa.rate, qa.std_error, qb.rate,
      qb.std_error);
  EXPECT_LT(deposited.fill_time_s, 0.5 * lattice.fill_time_s);
  EXPECT_NEAR(phi_b, phi_a, 0.02);
  EXPECT_LT(std::abs(qa.rate - qb.rate), 3 * std::hypot(qa.std_error, qb.std_error));
}

}  // namespace
}  // namespace silotwin::twin
