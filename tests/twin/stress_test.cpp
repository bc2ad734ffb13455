// Numerical stress tests (issue 8): time steps up to and beyond the stable limit, very large
// overweights on a piston, friction 0 and 10, restitution 0.01 and 0.999, strongly overlapping
// initial grains. Each case either runs stably — the energy balance of the tallies closes within a
// stated bound, the physics it must show holds — or stops with the watchdog's message, and then the
// message is checked against the state it left: the grain it names is where it says, with the
// overlap it says, and that state survives an HDF5 round trip and restores into a fresh engine.
//
// The scenes are small (80 grains in a 5 mm tube, softened glass Y = 0.7 MPa as the twin's scenes
// use) so the whole file runs in seconds.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numbers>
#include <optional>
#include <random>
#include <regex>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "silotwin/core/error.hpp"
#include "silotwin/core/hdf5.hpp"
#include "silotwin/core/timeseries.hpp"
#include "silotwin/dem/engine.hpp"
#include "silotwin/twin/state_io.hpp"
#include "simulate_fixture.hpp"

namespace silotwin::dem {
namespace {

constexpr double kR = 0.5e-3, kRho = 2500.0, kG = 9.81;
constexpr double kTubeR = 2.5e-3;   // 5 mm tube: 10 grains per layer
constexpr double kPistonKg = 5e-5;  // a light piston: the weight of ~40 of the 80 grains

Material SoftGlass(double restitution = 0.9, double friction = 0.5) {
  Material m;
  m.young_Pa = 0.7e6;  // 70 MPa softened 100x
  m.poisson = 0.25;
  m.restitution = restitution;
  m.friction = friction;
  return m;
}

// Hertz overlap of a grain pressed on a wall of the same material by force F: F = 4/3 E* sqrt(R)
// delta^(3/2) with E* = Y / (2 (1 - nu^2)) (both bodies elastic, docs/engine.md's law).
double HertzWallOverlap(const Material& m, double force_N) {
  const double e_star = m.young_Pa / (2 * (1 - m.poisson * m.poisson));
  return std::pow(3 * force_N / (4 * e_star * std::sqrt(kR)), 2.0 / 3.0);
}

struct ColumnOptions {
  Material material = SoftGlass();
  double step_fraction = 0.5;  // of StableStep
  bool force_step = false;
  int layers = 8;
  std::optional<double> piston_load_N;  // a piston on the column with this extra load
  unsigned seed = 3;
};

struct Column {
  Engine engine;
  int base = -1, tube = -1, piston = -1, face = -1;
};

// Grains on a jittered square lattice (spacing 2.2 r) inside a tube of radius 2.5 mm on a base,
// falling under gravity; optionally a piston (a body with a disk face) just above them.
Column MakeColumn(const ColumnOptions& o) {
  Settings s;
  s.skin_m = 0.2 * kR;
  s.dt_s = o.step_fraction * StableStep(o.material, kR, kRho, 1.0);
  s.force_step = o.force_step;
  Column c{Engine(s)};
  Engine& e = c.engine;
  const int mat = e.add_material(o.material);
  CylinderWall tube;
  tube.radius = kTubeR;
  c.tube = e.add_wall(tube, mat);
  c.base = e.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, mat);
  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> jitter(-0.05 * kR, 0.05 * kR);
  const double a = 2.2 * kR;
  double top = 0;
  for (int k = 0; k < o.layers; ++k)
    for (int i = -3; i <= 3; ++i)
      for (int j = -3; j <= 3; ++j) {
        const double x = i * a + jitter(rng), y = j * a + jitter(rng);
        if (std::hypot(x, y) > kTubeR - 1.1 * kR) continue;
        GrainSpec g;
        g.position = {x, y, kR * 1.1 + k * a};
        g.radius_m = kR;
        g.density_kg_m3 = kRho;
        e.add_grain(g);
        top = std::max(top, g.position.z + kR);
      }
  if (o.piston_load_N) {
    BodySpec p;
    p.mass_kg = kPistonKg;
    p.z_m = top + 0.05 * kR;
    p.load_N = -*o.piston_load_N;
    c.piston = e.add_body(p);
    DiskWall face;
    face.z = p.z_m;
    face.radius = kTubeR;
    c.face = e.add_wall(face, mat, c.piston);
  }
  e.enable_tallies(true);
  return c;
}

// |d(KE + E_el) - (W_gravity + W_load - dissipated)| / (W_gravity + W_load) since the tallies
// were enabled (KE includes the piston's; its walls' work on the grains is internal).
struct Balance {
  double ke0 = 0, el0 = 0;
  explicit Balance(const Engine& e)
      : ke0(e.kinetic_energy_J()),
        el0(e.tallies().elastic_normal_J + e.tallies().elastic_tangential_J) {}
  double closure(const Engine& e) const { return std::abs(signed_closure(e)); }
  // (out - in) / in: positive if the tallies account for more energy than was put in.
  double signed_closure(const Engine& e) const {
    const Tallies& t = e.tallies();
    const double in = t.work_gravity_J + t.work_load_J;
    const double change = e.kinetic_energy_J() - ke0 + t.elastic_normal_J + t.elastic_tangential_J -
                          el0 + t.total_dissipated_J();
    return (change - in) / in;
  }
};

// What a watchdog message claims about its grain, parsed from Engine's "where" text.
struct Named {
  GrainId id = 0;
  std::size_t index = 0;
  Vec3 position;
  double time_s = 0;
};

Named ParseWhere(const std::string& msg) {
  static const std::regex kWhere(
      R"(grain id (\d+) \(index (\d+)\) at \(([-+0-9.e]+), ([-+0-9.e]+), ([-+0-9.e]+)\) m, t = ([-+0-9.e]+) s)");
  std::smatch m;
  EXPECT_TRUE(std::regex_search(msg, m, kWhere)) << msg;
  if (m.empty()) return {};
  return {std::stoull(m[1]),
          std::stoul(m[2]),
          {std::stod(m[3]), std::stod(m[4]), std::stod(m[5])},
          std::stod(m[6])};
}

double FirstNumberAfter(const std::string& msg, const std::string& key) {
  const auto at = msg.find(key);
  EXPECT_NE(at, std::string::npos) << msg;
  return at == std::string::npos ? NAN : std::stod(msg.substr(at + key.size()));
}

// The watchdog stopped `e` with `msg`: the grain it names is at the index and position it gives at
// the engine's time, and the state it left survives HDF5 and restores into `fresh` (set up alike).
void CheckStoppedState(const Engine& e, const std::string& msg, Engine& fresh,
                       const std::string& file_tag) {
  SCOPED_TRACE(msg);
  EXPECT_NE(msg.find("DEM watchdog"), std::string::npos);
  const Named n = ParseWhere(msg);
  ASSERT_LT(n.index, e.size());
  EXPECT_EQ(e.ids()[n.index], n.id);
  const Vec3 p = e.positions()[n.index];
  // The message prints 6 significant digits.
  for (double d : {p.x - n.position.x, p.y - n.position.y, p.z - n.position.z})
    EXPECT_LE(std::abs(d), 1e-5 * std::max(Norm(p), kR));
  EXPECT_NEAR(n.time_s, e.time_s(), 1e-8 * e.time_s());

  const auto file = std::filesystem::temp_directory_path() /
                    fmt::format("silotwin_stress_{}_{}.h5", file_tag, ::getpid());
  {
    auto f = h5::H5File::Create(file);
    twin::WriteEngineState(f.root().create_group("engine"), e.save_state());
    f.commit();
  }
  const auto f = h5::H5File::Open(file);
  const EngineState back = twin::ReadEngineState(f.root().open_group("engine"));
  std::filesystem::remove(file);
  ASSERT_EQ(back.x.size(), e.size());
  EXPECT_EQ(back.time_s, e.time_s());
  for (std::size_t i = 0; i < e.size(); ++i) ASSERT_EQ(back.x[i], e.positions()[i]) << i;
  fresh.restore_state(back);
  EXPECT_EQ(fresh.size(), e.size());
  EXPECT_EQ(fresh.positions()[n.index], p);
}

// KE per grain of a pile at rest: 1e-12 J is 1 mm/s for these grains (the twin settles to 1e-10).
constexpr double kRestKe = 1e-12;

// Runs until the KE per grain is below kRestKe (not before 0.03 s, the lattice's fall) or for
// `max_s`; returns the wall forces (N, z) averaged over 2,000 steps after that, keyed by wall
// index, and the piston's contact force last. A pile that moves again during those steps (a
// grain slipping: the settled pile stirs itself up to ~5e-12 J, seen with the AVX-512 build)
// settles on and is averaged again, so the forces are a pile's at rest.
std::vector<double> Settle(Engine& e, double max_s) {
  const auto at_rest = [&] {
    return e.kinetic_energy_J() / static_cast<double>(e.size()) < kRestKe && e.time_s() > 0.03;
  };
  std::vector<double> mean;
  while (true) {
    while (e.time_s() < max_s && !at_rest()) e.run(500);
    mean.assign(e.wall_count() + 1, 0.0);
    const int n = 2000;
    for (int k = 0; k < n; ++k) {
      e.step();
      for (std::size_t w = 0; w < e.wall_count(); ++w)
        mean[w] += e.wall_force(static_cast<int>(w)).z / n;
      if (e.wall_count() > 2) mean.back() += e.body(0).contact_force_N / n;
    }
    if (at_rest() || e.time_s() >= max_s) return mean;
  }
}

// ---- time step ----

TEST(StressStep, RunsStablyUpToTheLimitWithBoundedEnergyError) {
  for (double fraction : {0.25, 0.5, 1.0}) {
    SCOPED_TRACE(fmt::format("dt = {} of the stable limit", fraction));
    ColumnOptions o;
    o.step_fraction = fraction;
    Column c = MakeColumn(o);
    Engine& e = c.engine;
    e.step();
    const Balance b(e);
    const std::vector<double> force = Settle(e, 0.5);
    // At rest: the base and the tube (by friction) carry the grains' weight; 1 % for the
    // residual motion.
    EXPECT_LT(e.kinetic_energy_J() / static_cast<double>(e.size()), kRestKe);
    double weight = 0;
    for (std::size_t i = 0; i < e.size(); ++i) weight += e.mass(i) * kG;
    EXPECT_NEAR(std::abs(force[c.base] + force[c.tube]), weight, 0.01 * weight);
    // The tallies evaluate each contact's power at mid-step velocities, so the balance closes to
    // first order in dt, on top of friction's non-potential Mindlin spring (dem/README.md: ~4 %
    // at small steps). Measured 3.8, 5.0, 7.2 % at 0.25, 0.5, 1 of the limit: bounded by
    // 3 % + 6 % x fraction. A blow-up or a missed contact breaks it by orders of magnitude.
    const double closure = b.closure(e);
    EXPECT_LT(closure, 0.03 + 0.06 * fraction);
    std::printf("step %.2f of the limit: energy closure %+.3f %%, t = %.3f s\n", fraction,
                100 * b.signed_closure(e), e.time_s());
  }
}

TEST(StressStep, AboveTheLimitIsRefusedAndForcedFarAboveTheWatchdogStopsIt) {
  ColumnOptions o;
  o.step_fraction = 1.5;
  Column refused = MakeColumn(o);
  try {
    refused.engine.step();
    FAIL() << "a step 1.5x the limit was not refused";
  } catch (const InputError& err) {
    const std::string msg = err.what();
    EXPECT_NE(msg.find("Rayleigh"), std::string::npos) << msg;
    EXPECT_NE(msg.find("use dt <="), std::string::npos) << msg;
  }
  EXPECT_EQ(refused.engine.step_count(), 0u);

  // Forced at 10x the limit (2 Rayleigh times): the first collisions overshoot into deep overlaps.
  o.step_fraction = 10;
  o.force_step = true;
  Column c = MakeColumn(o);
  std::string msg;
  try {
    c.engine.run(20000);
  } catch (const RunError& err) {
    msg = err.what();
  }
  ASSERT_FALSE(msg.empty()) << "the forced run did not trip the watchdog";
  EXPECT_LT(c.engine.step_count(), 20000u);
  // The grain named overlaps as much as the message says (with its partner or a wall).
  if (msg.find("overlap") != std::string::npos) {
    EXPECT_GT(FirstNumberAfter(msg, "overlap "), 0.25 * kR) << msg;
  }
  Column fresh = MakeColumn(o);
  CheckStoppedState(c.engine, msg, fresh.engine, "step");
}

// ---- overweight on a piston ----

TEST(StressOverweight, LargeLoadRunsInEquilibriumAndAHugeOneTripsTheWatchdog) {
  const Material m = SoftGlass();
  // 20 mN on the column (22x its weight of 0.92 mN, ~1 kPa on the 5 mm tube; the grains are
  // softened 100x): shared by the ~10 grains under the face, 2 mN each, a Hertz overlap of
  // 0.064 r; even 3x concentrated, 0.13 r < 0.25 r.
  const double load = 0.02;
  ASSERT_LT(HertzWallOverlap(m, load / 10) / kR, 0.07);
  {
    ColumnOptions o;
    o.piston_load_N = 0.0;
    o.step_fraction = 0.5;
    Column c = MakeColumn(o);
    Engine& e = c.engine;
    e.step();
    const Balance b(e);
    // The piston settles with the grains, then the load comes on over 50 ms (a sudden load would
    // overshoot to twice its static overlap, as on any spring).
    Settle(e, 0.5);
    for (int k = 1; k <= 50; ++k) {
      e.set_body_load(c.piston, -load * k / 50.0);
      e.run(static_cast<std::uint64_t>(1e-3 / e.dt_s()));
    }
    const std::vector<double> force = Settle(e, e.time_s() + 0.5);
    // Static equilibrium: the piston's contact force holds its weight and load; the base and the
    // tube (Janssen: by wall friction) together carry everything (1 %: residual motion).
    const double piston_weight = kPistonKg * kG + load;
    EXPECT_NEAR(std::abs(force.back()), piston_weight, 0.01 * piston_weight);
    double weight = piston_weight;
    for (std::size_t i = 0; i < e.size(); ++i) weight += e.mass(i) * kG;
    EXPECT_NEAR(std::abs(force[c.base] + force[c.tube]), weight, 0.01 * weight);
    EXPECT_LT(b.closure(e), 0.06);  // the 0.5-of-the-limit bound above
    std::printf("20 mN overweight: energy closure %+.3f %%, the base carries %.3f of the load\n",
                100 * b.signed_closure(e), std::abs(force[c.base]) / weight);
  }
  // 200 N: 20 N per grain would need a Hertz overlap of several radii: the watchdog must stop it.
  const double huge = 200;
  ASSERT_GT(HertzWallOverlap(m, huge / 30) / kR, 1.0);
  ColumnOptions o;
  o.piston_load_N = huge;
  Column c = MakeColumn(o);
  std::string msg;
  try {
    c.engine.run(50000);
  } catch (const RunError& err) {
    msg = err.what();
  }
  ASSERT_FALSE(msg.empty()) << "a 200 N overweight did not trip the watchdog";
  EXPECT_GT(FirstNumberAfter(msg, "overlap "), 0.25 * kR) << msg;
  Column fresh = MakeColumn(o);
  CheckStoppedState(c.engine, msg, fresh.engine, "overweight");
}

// ---- friction ----

TEST(StressFriction, ZeroAndTenSettleStablyWithTheirPhysics) {
  for (double mu : {0.0, 10.0}) {
    SCOPED_TRACE(fmt::format("mu = {}", mu));
    ColumnOptions o;
    o.material = SoftGlass(0.9, mu);
    Column c = MakeColumn(o);
    Engine& e = c.engine;
    e.step();
    const Balance b(e);
    Settle(e, 0.5);
    const Tallies& t = e.tallies();
    double spin = 0;
    for (const Vec3& w : e.angular_velocities()) spin = std::max(spin, Norm(w));
    if (mu == 0) {
      // No tangential force at all: nothing spins, nothing is dissipated tangentially, and only
      // the normal damping remains: the balance closes to first order in dt (measured 0.5 %).
      EXPECT_EQ(spin, 0.0);
      EXPECT_EQ(t.dissipated_sliding_J + t.wall_dissipated_sliding_J, 0.0);
      EXPECT_EQ(t.dissipated_tangential_J + t.wall_dissipated_tangential_J, 0.0);
      EXPECT_LT(b.closure(e), 0.02);
    } else {
      // mu = 10 almost never slides (measured 8 % of the dissipation by sliding, 65 % at mu =
      // 0.5). The incremental Mindlin spring is not a potential (dem/README.md): its stiffness
      // kt ~ sqrt(delta) grows under the stored displacement as the pile compresses, so 1/2 kt s^2
      // gains energy no force worked for. That error grows with how much the springs store before
      // sliding: measured +0.5 % (mu 0), +5 % (0.5), +9 % (1), +17 % (2), +22 % (5), +20 % (10),
      // the same at 1/8 of this step (+19 % at mu = 10): the model, not the integration, and
      // bounded. A blow-up would be orders of magnitude.
      EXPECT_GT(t.dissipated_tangential_J + t.wall_dissipated_tangential_J, 0.0);
      EXPECT_LT(b.closure(e), 0.25);
      EXPECT_GT(b.signed_closure(e), 0.0);
    }
    EXPECT_LT(e.kinetic_energy_J() / static_cast<double>(e.size()), kRestKe);
    std::printf("mu = %g: energy closure %+.3f %%, sliding share %.4f\n", mu,
                100 * b.signed_closure(e),
                (t.dissipated_sliding_J + t.wall_dissipated_sliding_J) / t.total_dissipated_J());
  }
}

TEST(StressFriction, TenRollsWithoutSlippingOnASteepIncline) {
  // On an incline at 60 deg (tan 60 = 1.73 < 3.5 mu): rolling without slip, a = 5/7 g sin(theta),
  // whatever the (high) friction. Velocity Verlet is exact for constant acceleration; the 1 %
  // covers the start-up while the contact's spring loads.
  const double theta = 60 * std::numbers::pi / 180;
  Material m = SoftGlass(0.5, 10.0);
  Settings s;
  s.gravity = {kG * std::sin(theta), 0, -kG * std::cos(theta)};
  s.skin_m = 0.2 * kR;
  s.dt_s = 0.5 * StableStep(m, kR, kRho, 1.0);
  Engine e(s);
  const int mat = e.add_material(m);
  e.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, mat);
  GrainSpec g;
  g.position = {0, 0, kR * 0.999};
  g.radius_m = kR;
  g.density_kg_m3 = kRho;
  e.add_grain(g);
  e.run(static_cast<std::uint64_t>(0.02 / s.dt_s));
  const double t0 = e.time_s(), v0 = e.velocities()[0].x;
  e.run(static_cast<std::uint64_t>(0.05 / s.dt_s));
  const double a = (e.velocities()[0].x - v0) / (e.time_s() - t0);
  EXPECT_NEAR(a, 5.0 / 7.0 * kG * std::sin(theta), 0.01 * kG);
  EXPECT_EQ(e.tallies().wall_dissipated_sliding_J, 0.0);
}

// ---- restitution ----

// Head-on impact of a grain on the base at 0.5 m/s without gravity: the measured restitution.
double MeasuredRestitution(double e_requested) {
  const Material m = SoftGlass(e_requested, 0.0);
  Settings s;
  s.gravity = {};
  s.skin_m = 0.2 * kR;
  s.dt_s = 0.05 * StableStep(m, kR, kRho, 1.0);
  Engine e(s);
  const int mat = e.add_material(m);
  e.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, mat);
  GrainSpec g;
  g.position = {0, 0, 1.05 * kR};
  g.velocity = {0, 0, -0.5};
  g.radius_m = kR;
  g.density_kg_m3 = kRho;
  e.add_grain(g);
  for (int k = 0; k < 200000 && !(e.positions()[0].z > 1.1 * kR && e.velocities()[0].z > 0); ++k)
    e.step();
  return e.velocities()[0].z / 0.5;
}

TEST(StressRestitution, NearZeroAndNearOneAreStableAndAsRequested) {
  // e = 0.999: the damping formula's deviation vanishes as e -> 1 (collision_test quantifies it at
  // 0.95 and 0.5); 0.2 % covers the step. e = 0.01: the damping ratio is 0.83, the explicit update
  // stays stable at this step, and the grain leaves slower than 0.1 of its impact speed (the
  // LIGGGHTS formula overshoots requested restitutions this low; what matters is that no energy
  // is created and the contact ends).
  EXPECT_NEAR(MeasuredRestitution(0.999), 0.999, 0.002);
  const double low = MeasuredRestitution(0.01);
  EXPECT_GE(low, 0.0);
  EXPECT_LT(low, 0.1);
  std::printf("measured restitution: %.5f for 0.999, %.5f for 0.01\n", MeasuredRestitution(0.999),
              low);
  for (double e_req : {0.01, 0.999}) {
    SCOPED_TRACE(fmt::format("e = {}", e_req));
    ColumnOptions o;
    o.material = SoftGlass(e_req, 0.5);
    Column c = MakeColumn(o);
    Engine& e = c.engine;
    e.step();
    const Balance b(e);
    Settle(e, 0.5);
    EXPECT_LT(e.kinetic_energy_J() / static_cast<double>(e.size()), kRestKe);
    // The 0.5-of-the-limit bound above, except that e = 0.01's damping (damping ratio 0.83)
    // makes the mid-step evaluation of its power less accurate: 7.1 % measured, 10 % allowed.
    EXPECT_LT(b.closure(e), e_req < 0.1 ? 0.10 : 0.06);
    std::printf("e = %g pile: energy closure %+.3f %%, settled at t = %.3f s\n", e_req,
                100 * b.signed_closure(e), e.time_s());
  }
}

// ---- overlapping initial grains ----

TEST(StressOverlap, InsertedOverlapsReleaseTheirHertzEnergyOrTripTheWatchdog) {
  // Isolated pairs inserted overlapping by 0.2 r (e = 1, no friction, no gravity) push apart; the
  // kinetic energy they leave with is the Hertz energy stored at insertion, 8/15 E* sqrt(R*)
  // delta^(5/2) per pair with R* = r/2 and E* = Y / (2 (1 - nu^2)). 0.5 %: the O(dt^2) energy
  // error of one collision at 0.1 of the limit.
  const Material m = SoftGlass(1.0, 0.0);
  Settings s;
  s.gravity = {};
  s.skin_m = 0.2 * kR;
  s.dt_s = 0.1 * StableStep(m, kR, kRho, 1.0);
  Engine e(s);
  e.add_material(m);
  const double delta = 0.2 * kR;
  const int pairs = 5;
  for (int k = 0; k < pairs; ++k) {
    GrainSpec g;
    g.radius_m = kR;
    g.density_kg_m3 = kRho;
    g.position = {k * 10 * kR, 0, 0};
    e.add_grain(g);
    g.position = {k * 10 * kR, 0, 2 * kR - delta};
    e.add_grain(g);
  }
  const double e_star = m.young_Pa / (2 * (1 - m.poisson * m.poisson));
  const double stored = pairs * 8.0 / 15.0 * e_star * std::sqrt(kR / 2) * std::pow(delta, 2.5);
  e.enable_tallies(true);
  e.step();
  EXPECT_NEAR(e.tallies().elastic_normal_J + e.kinetic_energy_J(), stored, 0.005 * stored);
  e.run(20000);
  EXPECT_EQ(e.contact_count(), 0u);
  EXPECT_NEAR(e.kinetic_energy_J(), stored, 0.005 * stored);

  // A cluster packed at 0.3 r overlaps (above the 0.25 r limit) is refused at the first step,
  // naming a grain of an overlapping pair.
  Engine dense(s);
  dense.add_material(m);
  for (int k = 0; k < 4; ++k) {
    GrainSpec g;
    g.radius_m = kR;
    g.density_kg_m3 = kRho;
    g.position = {k * (2 * kR - 0.3 * kR), 0, 0};
    dense.add_grain(g);
  }
  std::string msg;
  try {
    dense.run(10);
  } catch (const RunError& err) {
    msg = err.what();
  }
  ASSERT_FALSE(msg.empty()) << "0.3 r overlaps at insertion were not stopped";
  EXPECT_NE(msg.find("inserted overlapping"), std::string::npos) << msg;
  EXPECT_NEAR(FirstNumberAfter(msg, "overlap "), 0.3 * kR, 1e-4 * kR) << msg;
  EXPECT_EQ(dense.step_count(), 0u);
  Engine fresh(s);
  fresh.add_material(m);
  CheckStoppedState(dense, msg, fresh, "overlap");
}

TEST(StressOverlap, ACompressedClusterExplodesWithinItsEnergyBound) {
  // A pile inserted with every contact at 0.2 r overlap (e = 0.5, mu = 0.5, in the tube): it
  // expands; no grain can be faster than if it took all the stored elastic energy, and the
  // balance (elastic energy in, dissipation and kinetic energy out) closes.
  ColumnOptions o;
  o.material = SoftGlass(0.5, 0.5);
  o.step_fraction = 0.25;
  Column c = MakeColumn(o);
  Engine& e = c.engine;
  // Squeeze the lattice: re-insert the grains 0.8 d apart along z.
  Settings s = e.settings();
  Engine squeezed(s);
  const int mat = squeezed.add_material(o.material);
  CylinderWall tube;
  tube.radius = kTubeR;
  squeezed.add_wall(tube, mat);
  squeezed.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, mat);
  for (std::size_t i = 0; i < e.size(); ++i) {
    GrainSpec g;
    const Vec3 p = e.positions()[i];
    g.position = {p.x, p.y, kR + (p.z - 1.1 * kR) * (1.8 / 2.2)};
    g.radius_m = kR;
    g.density_kg_m3 = kRho;
    squeezed.add_grain(g);
  }
  squeezed.set_gravity({});
  squeezed.enable_tallies(true);
  squeezed.step();
  const double stored = squeezed.tallies().elastic_normal_J;
  ASSERT_GT(stored, 0);
  double v_max = 0;
  for (int k = 0; k < 40; ++k) {
    squeezed.run(250);
    for (const Vec3& v : squeezed.velocities()) v_max = std::max(v_max, Norm(v));
  }
  const double mass = squeezed.mass(0);
  EXPECT_LT(v_max, std::sqrt(2 * stored / mass));
  const Tallies& t = squeezed.tallies();
  const double out = squeezed.kinetic_energy_J() + t.elastic_normal_J + t.elastic_tangential_J +
                     t.total_dissipated_J();
  // Energy in = the stored elastic energy (no gravity, fixed walls); friction's spring bound.
  EXPECT_NEAR(out, stored, 0.08 * stored);
  std::printf("compressed cluster: stored %.3g J, out/in %.4f, v_max %.3g m/s (bound %.3g)\n",
              stored, out / stored, v_max, std::sqrt(2 * stored / mass));
}

}  // namespace
}  // namespace silotwin::dem

// ---- the twin: a watchdog stop keeps the state and says where ----

namespace silotwin::twin {
namespace {

TEST_F(SimulateTest, WatchdogStopSavesTheStateAndNamesIt) {
  // A 500 g overweight on an 8 mm column of grains softened 100x: the piston presses them into
  // the base by more than a quarter radius while it settles.
  SceneOptions o;
  o.silo_mm = 8.0;
  o.orifice_mm = 3.0;
  o.fill_mm = 5.0;
  o.piston = true;
  o.overweight_g = 500.0;
  const Scene scene = MakeScene(o, "heavy");
  std::string msg;
  try {
    Run(scene, "heavy.h5");
  } catch (const RunError& err) {
    msg = err.what();
  }
  ASSERT_FALSE(msg.empty()) << "a 500 g overweight on 8 mm of column did not trip the watchdog";
  EXPECT_NE(msg.find("DEM watchdog: overlap"), std::string::npos) << msg;
  const auto state_file = WatchdogFileFor(dir_ / "heavy.h5");
  EXPECT_NE(msg.find(state_file.string()), std::string::npos) << msg;
  // The state file holds the engine as it was: the grain named is there, where the message says.
  const auto f = h5::H5File::Open(state_file);
  const dem::EngineState st = ReadEngineState(f.root().open_group("engine"));
  const dem::Named n = dem::ParseWhere(msg);
  ASSERT_LT(n.index, st.x.size());
  EXPECT_EQ(st.id[n.index], n.id);
  EXPECT_NEAR(st.x[n.index].z, n.position.z, 1e-5 * std::abs(n.position.z) + 1e-9);
  EXPECT_NEAR(st.time_s, n.time_s, 1e-8);
  // It fired after the opening (the piston's settling drag is off then): the series so far is
  // kept, marked as stopped by the watchdog.
  EXPECT_NE(msg.find("the series so far in"), std::string::npos) << msg;
  const silotwin::Run series = Series("heavy.h5");
  EXPECT_EQ(series.info.at("status"), "watchdog");
  EXPECT_NE(series.info.at("stop_reason").find("DEM watchdog"), std::string::npos);
  EXPECT_GT(series.at("t_s").values.size(), 0u);
}

}  // namespace
}  // namespace silotwin::twin
