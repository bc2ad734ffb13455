// The exact dissipation tally (TallyMode::kExact) closes the energy balance of a dense, frictional
// granular flow: a small silo with a loaded piston, settled behind a plug and then discharged. The
// energy-balance tally (TallyMode::kBalance, what `silotwin simulate` uses) agrees with it on that
// silo and on the LIGGGHTS anchor scene.
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "silotwin/dem/engine.hpp"
#include "silotwin/dem/packing.hpp"
#include "support/sanitizers.hpp"
#include "test_scenes.hpp"

namespace silotwin::dem {
namespace {

using testing::Glass;
using testing::Sphere;

using testing::kR, testing::kRho;
constexpr double kRemoveBelow = -5e-3;

struct Silo {
  Engine engine;
  int plug = -1, piston = -1;
};

// ~250 grains (radii 0.9-1 kR) on a jittered lattice in a tube of radius 4.2 mm above a base with a
// 5 mm orifice closed by a plug; a 5 g piston loaded with 0.05 N rides on top.
Silo MakeSilo(double friction, double dt_fraction, double rolling_friction = 0, int threads = 1,
              TallyMode mode = TallyMode::kExact) {
  Settings s;
  s.threads = threads;
  if (rolling_friction > 0) s.rolling = RollingModel::kCdt;
  s.skin_m = 0.2 * kR;
  Material m = Glass(0.5, friction);
  m.rolling_friction = rolling_friction;
  s.dt_s = dt_fraction * RayleighTime(m, 0.9 * kR, kRho);
  Silo silo{Engine(s)};
  Engine& e = silo.engine;
  const int mat = e.add_material(m);
  const double tube = 4.2e-3;
  CylinderWall cylinder;
  cylinder.radius = tube;
  e.add_wall(cylinder, mat);
  PlateWithHoleWall base;
  base.hole_radius = 2.5e-3;
  e.add_wall(base, mat);
  DiskWall plug;
  plug.radius = 2.6e-3;
  silo.plug = e.add_wall(plug, mat);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  const double a = 2.15 * kR;
  double top = 0;
  for (int iz = 0; iz < 8; ++iz)
    for (int iy = -4; iy <= 4; ++iy)
      for (int ix = -4; ix <= 4; ++ix) {
        const double x = ix * a, y = iy * a, z = (iz + 0.6) * a;
        if (std::hypot(x, y) > tube - 1.1 * kR) continue;
        const double jitter = 0.05 * kR;
        e.add_grain(Sphere({x + jitter * u(rng), y + jitter * u(rng), z},
                           {0.05 * u(rng), 0.05 * u(rng), 0.05 * u(rng)},
                           kR * (0.95 + 0.05 * u(rng)), kRho));
        top = z + kR;
      }
  BodySpec piston;
  piston.mass_kg = 0.005;
  piston.load_N = -0.05;
  piston.z_m = top + 0.2 * kR;
  silo.piston = e.add_body(piston);
  DiskWall face;
  face.z = piston.z_m;
  face.radius = tube - 0.1e-3;
  e.add_wall(face, mat, silo.piston);
  e.enable_tallies(true, mode);
  return silo;
}

double MechanicalEnergy(const Engine& e) {
  return e.verlet_kinetic_energy_J() + e.gravitational_potential_J() +
         e.tallies().elastic_normal_J + e.tallies().elastic_tangential_J;
}

struct Closure {
  double error;  // |d(mechanical) - work_load + dissipated + removed| / dissipated
  Tallies tallies;
};

// Runs `steps` steps (removing the grains that fell 5 mm below the base every 100) from a primed
// state and returns the balance's relative error.
Closure RunBalance(Engine& e, int steps) {
  e.reset_tallies();
  const double e0 = MechanicalEnergy(e);
  double removed = 0;
  for (int k = 0; k < steps; ++k) {
    e.step();
    if ((k + 1) % 100 == 0) {
      const double before = MechanicalEnergy(e);
      e.remove_grains_if([](const GrainView& g) { return g.position.z < kRemoveBelow; });
      removed += before - MechanicalEnergy(e);
    }
  }
  const Tallies& t = e.tallies();
  const double residual =
      MechanicalEnergy(e) - e0 - t.work_load_J + t.total_dissipated_J() + removed;
  return {std::abs(residual) / t.total_dissipated_J(), t};
}

void Print(const char* phase, double dt_fraction, const Closure& c, const Engine& e) {
  const Tallies& t = c.tallies;
  const double d = t.total_dissipated_J();
  std::printf(
      "%s at %.2f T_R (%zu grains): closure %.2e of %.3e J dissipated; normal %.3f tangential %.3f "
      "sliding %.3f rolling %.3f spring %+.4f (grain-wall share %.3f)\n",
      phase, dt_fraction, e.size(), c.error, d,
      (t.dissipated_normal_J + t.wall_dissipated_normal_J) / d,
      (t.dissipated_tangential_J + t.wall_dissipated_tangential_J) / d,
      (t.dissipated_sliding_J + t.wall_dissipated_sliding_J) / d,
      (t.dissipated_rolling_J + t.wall_dissipated_rolling_J) / d,
      (t.dissipated_spring_J + t.wall_dissipated_spring_J) / d,
      (t.wall_dissipated_normal_J + t.wall_dissipated_tangential_J + t.wall_dissipated_sliding_J +
       t.wall_dissipated_spring_J) /
          d);
}

// The balance's only unclosed term is the trapezoid rule's error on the Hertz potential, O(dt^2)
// per contact and bounded (measured: closure 6e-5 at 0.025 T_R and 1e-3 at 0.1 T_R in the
// collapsing gas of engine_test, 16x per 4x in dt). Here the flow is dense and slow, so the
// overlaps change little per step: the bar is 1e-3 at 0.1 T_R (the first-order tally misses by
// ~1.5 % there). A force part missed or counted twice, a kick that does not use the forces the
// memory holds, or a history lost across a rebuild or a removal shows at the 1e-2 level or more.
TEST(ExactDissipation, ClosesTheBalanceOfASettlingAndDischargingSilo) {
  const double dt_fraction = 0.1;
  Silo silo = MakeSilo(0.5, dt_fraction);
  Engine& e = silo.engine;
  e.step();  // primes the contact memories
  const Closure settle = RunBalance(e, 20000);
  Print("settling", dt_fraction, settle, e);
  EXPECT_LT(settle.error, 1e-3);
  EXPECT_GT(settle.tallies.dissipated_sliding_J, 0);
  EXPECT_GT(settle.tallies.wall_dissipated_sliding_J, 0);
  EXPECT_GT(settle.tallies.dissipated_normal_J, 0);
  EXPECT_GT(settle.tallies.dissipated_tangential_J, 0);

  const std::size_t before = e.size();
  e.set_wall_enabled(silo.plug, false);
  e.step();
  // the plug's contacts vanish: an external change, not part of the balance
  const Closure discharge = RunBalance(e, 20000);
  Print("discharge", dt_fraction, discharge, e);
  EXPECT_LT(discharge.error, 1e-3);
  EXPECT_LT(e.size(), before - 10) << "the silo should discharge";
  EXPECT_GT(discharge.tallies.work_load_J, 0) << "the loaded piston descends with the column";
  // The spring's non-potential work is a small part of the dissipation (the model's, not the
  // tally's: it does not shrink with dt).
  EXPECT_LT(std::abs(discharge.tallies.dissipated_spring_J),
            0.05 * discharge.tallies.total_dissipated_J());
}

// With CDT rolling resistance its torque's work is tallied too, and the balance still closes; on
// two threads (each owns the pairs of its rows, their memories and its grains' wall contacts).
TEST(ExactDissipation, ClosesWithRollingResistanceOnTwoThreads) {
  Silo silo = MakeSilo(0.5, 0.1, 0.1, 2);
  Engine& e = silo.engine;
  e.step();
  const Closure settle = RunBalance(e, 2000);
  Print("settling with CDT rolling", 0.1, settle, e);
  EXPECT_LT(settle.error, 1e-3);
  const Tallies& t = settle.tallies;
  EXPECT_GT(t.dissipated_rolling_J + t.wall_dissipated_rolling_J, 0.01 * t.total_dissipated_J());
  EXPECT_GT(t.dissipated_rolling_J, 0);
  EXPECT_GT(t.wall_dissipated_rolling_J, 0);
}

// The first-order tally on the same flow, for comparison (printed; its error is O(dt)).
TEST(ExactDissipation, FirstOrderTallyMissesByPercents) {
  const double dt_fraction = 0.1;
  Silo silo = MakeSilo(0.5, dt_fraction);
  Engine& e = silo.engine;
  e.enable_tallies(true, TallyMode::kPower);
  e.step();
  e.reset_tallies();
  auto mech = [&] {
    return e.kinetic_energy_J() + e.gravitational_potential_J() + e.tallies().elastic_normal_J +
           e.tallies().elastic_tangential_J;
  };
  const double e0 = mech();
  e.run(15000);
  const Tallies& t = e.tallies();
  const double error =
      std::abs(mech() - e0 - t.work_load_J + t.total_dissipated_J()) / t.total_dissipated_J();
  std::printf("first-order tally, settling at %.2f T_R: closure %.2e\n", dt_fraction, error);
  EXPECT_GT(error, 3e-3);
}

// ---- the energy-balance tally against the exact one ----

// Dissipation over `steps` steps from now (grains 5 mm below the base removed every 100 steps),
// the last step evaluated.
double Dissipation(Engine& e, int steps) {
  e.reset_tallies();
  for (int k = 0; k < steps; ++k) {
    if (k + 1 == steps) e.request_balance();
    e.step();
    if ((k + 1) % 100 == 0)
      e.remove_grains_if([](const GrainView& g) { return g.position.z < kRemoveBelow; });
  }
  return e.tallies().total_dissipated_J();
}

// The balance tally's own books: its dissipation is the work put in less the change of the
// velocity-Verlet kinetic and the elastic energy, with what removed grains carry out taken off.
void ExpectBalanceBooks(Engine& e, int steps) {
  e.reset_tallies();
  auto energy = [&] {
    return e.verlet_kinetic_energy_J() + e.tallies().elastic_normal_J +
           e.tallies().elastic_tangential_J;
  };
  const double e0 = energy();
  double removed = 0;
  for (int k = 0; k < steps; ++k) {
    if (k + 1 == steps) e.request_balance();  // evaluated every few steps: the last one is
    e.step();
    if ((k + 1) % 100 == 0) {
      const double before = energy();
      e.remove_grains_if([](const GrainView& g) { return g.position.z < kRemoveBelow; });
      removed += before - energy();
    }
  }
  const Tallies& t = e.tallies();
  const double books = t.work_gravity_J + t.work_load_J - (energy() - e0) - removed;
  EXPECT_NEAR(t.dissipated_balance_J, books, 1e-9 * std::abs(books));
  EXPECT_EQ(t.dissipated_normal_J + t.dissipated_sliding_J, 0) << "no split by mechanism";
}

// Two runs of the forced silo on the same motion, `reference` and `other`, settled 5,000 steps and
// discharged 6,000 steps after the plug is pulled; each phase's dissipations must agree within
// the bar the comparisons below defend (1e-3).
void ExpectSameDissipation(Silo& reference, Silo& other, const char* names) {
  const double settle_ref = Dissipation(reference.engine, 5000);
  const double settle_other = Dissipation(other.engine, 5000);
  for (Silo* s : {&reference, &other}) s->engine.set_wall_enabled(s->plug, false), s->engine.step();
  const double discharge_ref = Dissipation(reference.engine, 6000);
  const double discharge_other = Dissipation(other.engine, 6000);
  std::printf("forced silo (%s): settling %.9e vs %.9e J, discharge %.9e vs %.9e J\n", names,
              settle_ref, settle_other, discharge_ref, discharge_other);
  EXPECT_GT(settle_ref, 0);
  EXPECT_NEAR(settle_other, settle_ref, 1e-3 * settle_ref);
  EXPECT_NEAR(discharge_other, discharge_ref, 1e-3 * discharge_ref);
}

// The forced silo (piston, 5 g and 0.05 N) settling and starting to discharge: the two tallies on
// the same motion agree within the exact tally's closure, ~1e-4 (bar: the 0.1 %). The two
// runs differ by rounding only (each variant of the law is compiled on its own), which a chaotic
// flow amplifies: over the first 6,000 steps after the opening they still agree to ~5e-4; later
// the two realisations part. The balance tally's own books then hold through the removals.
TEST(BalanceDissipation, AgreesWithTheExactTallyOnAForcedSilo) {
  Silo exact = MakeSilo(0.5, 0.1, 0, 1, TallyMode::kExact);
  Silo balance = MakeSilo(0.5, 0.1, 0, 1, TallyMode::kBalance);
  for (Silo* s : {&exact, &balance}) s->engine.step();
  ExpectSameDissipation(exact, balance, "exact vs balance");
  ExpectBalanceBooks(balance.engine, 10000);
  EXPECT_LT(balance.engine.size(), 280u) << "the silo should discharge (grains removed)";
}

// The LIGGGHTS anchor scene (its settled packing of 15,000 grains, data_samples/scenes, in the
// 20 mm silo with the 6 mm orifice open, dt = 2e-6 s): the first 2,000 steps of the discharge.
TEST(BalanceDissipation, AgreesWithTheExactTallyOnTheAnchorScene) {
  SILOTWIN_SKIP_UNDER_SANITIZERS("BalanceDissipation.AgreesWithTheExactTallyOnAForcedSilo");
  const auto spheres = ReadPacking(std::string(SILOTWIN_SOURCE_DIR) +
                                   "/data_samples/scenes/liggghts_packing_mu0.5.xyzr");
  auto make = [&](TallyMode mode) {
    Settings s;
    s.dt_s = 2e-6;
    s.skin_m = 0.3e-3;
    auto e = std::make_unique<Engine>(s);
    const int mat = e->add_material(Glass(0.95, 0.5));
    CylinderWall tube;
    tube.radius = 0.010;
    e->add_wall(tube, mat);
    PlateWithHoleWall base;
    base.hole_radius = 0.003;
    e->add_wall(base, mat);
    for (const auto& p : spheres) e->add_grain(Sphere(p.position, {}, p.radius_m, kRho));
    e->enable_tallies(true, mode);
    e->step();
    return e;
  };
  auto exact = make(TallyMode::kExact), balance = make(TallyMode::kBalance);
  ASSERT_EQ(balance->size(), 15000u);
  const double d_exact = Dissipation(*exact, 2000), d_balance = Dissipation(*balance, 2000);
  std::printf("anchor scene, 2,000 steps: %.6e J (exact) vs %.6e J (balance)\n", d_exact,
              d_balance);
  EXPECT_GT(d_exact, 0);
  EXPECT_NEAR(d_balance, d_exact, 1e-3 * d_exact);
}

// The balance evaluated every 7 steps (and on request) instead of every step, as `silotwin
// simulate` runs it (every 10): the steps between run the law without the tally, and the next
// evaluation books their work. The dissipation telescopes, so at an evaluated step it follows the
// per-step balance's within the two runs' rounding differences (the kernels are compiled apart,
// as against the exact tally: bar 1e-3), and the books close as tightly through removals between
// evaluations (on two threads, the kinetic energy summed per chunk).
TEST(BalanceDissipation, EvaluatedEveryFewStepsKeepsTheSameBooks) {
  Silo every = MakeSilo(0.5, 0.1, 0, 1, TallyMode::kBalance);
  Silo sparse = MakeSilo(0.5, 0.1, 0, 1, TallyMode::kBalance);
  sparse.engine.set_balance_interval(7);
  for (Silo* s : {&every, &sparse}) s->engine.step();  // the set-up pass records the balance
  int current = 0;
  for (int k = 0; k < 70; ++k) {
    sparse.engine.step();
    every.engine.step();
    current += sparse.engine.tallies_current() ? 1 : 0;
    EXPECT_EQ(sparse.engine.tallies_current(), sparse.engine.step_count() % 7 == 0) << k;
  }
  EXPECT_EQ(current, 10);
  sparse.engine.request_balance();
  sparse.engine.step();
  every.engine.step();
  EXPECT_TRUE(sparse.engine.tallies_current()) << "on request";
  ExpectSameDissipation(every, sparse, "balance every step vs every 7");
  ExpectBalanceBooks(sparse.engine, 10000);

  Silo threaded = MakeSilo(0.5, 0.1, 0, 2, TallyMode::kBalance);
  threaded.engine.set_balance_interval(7);
  threaded.engine.step();
  Dissipation(threaded.engine, 5000);
  threaded.engine.set_wall_enabled(threaded.plug, false);
  threaded.engine.step();
  Dissipation(threaded.engine, 6000);  // its last step evaluated: the books start there
  ExpectBalanceBooks(threaded.engine, 10000);
  EXPECT_LT(threaded.engine.size(), 280u) << "the silo should discharge (grains removed)";
}

}  // namespace
}  // namespace silotwin::dem
