// Conservation, neighbour lists, histories, removal, step check, watchdogs, checkpoints, bodies.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <numbers>
#include <random>
#include <set>
#include <utility>

#include <gtest/gtest.h>

#include "silotwin/core/error.hpp"
#include "silotwin/dem/engine.hpp"
#include "test_scenes.hpp"

namespace silotwin::dem {
namespace {

using testing::Glass;
using testing::Sphere;

using testing::kR, testing::kRho;

using testing::AddBox;
using testing::AddLatticeGrains;
using testing::CheckEnergyDrift;
using testing::LatticeInABox;

TEST(Energy, ElasticFrictionlessGasConservesEnergyShort) { CheckEnergyDrift(10000, 1e-3); }

// With dissipation, the tallies close the balance: d(KE + PE + E_el) = -(dissipated). A gas of
// grains collapses into a pile under 10 g. `friction` 0: normal damping only; 0.5: plus the
// tangential spring, its damping and Coulomb sliding. Returns (energy lost) / (energy tallied as
// dissipated).
double EnergyBalance(double friction, Tallies* out, TallyMode mode = TallyMode::kPower,
                     double dt_fraction = 0.025) {
  Settings s;
  s.skin_m = 0.2 * kR;
  const Material m = Glass(0.6, friction);
  s.dt_s = dt_fraction * RayleighTime(m, 0.8 * kR, kRho);
  s.expected_impact_speed_m_s = 3.0;
  Engine e(s);
  const int mat = e.add_material(m);
  const int n_side = 5;
  const double a = 2.4 * kR;
  AddBox(e, mat, n_side * a);
  AddLatticeGrains(e, n_side, a, 0.3, 3);
  e.set_gravity({0, 0, -100.0});
  e.enable_tallies(true, mode);
  e.step();
  e.reset_tallies();
  auto total = [&] {
    const double kinetic =
        mode == TallyMode::kExact ? e.verlet_kinetic_energy_J() : e.kinetic_energy_J();
    return kinetic + e.gravitational_potential_J() + e.tallies().elastic_normal_J +
           e.tallies().elastic_tangential_J;
  };
  const double e0 = total();
  e.run(static_cast<std::uint64_t>(30000 * 0.025 / dt_fraction));
  *out = e.tallies();
  EXPECT_GT(e.tallies().total_dissipated_J(), 0.5 * (e0 - total()));
  return (e0 - total()) / e.tallies().total_dissipated_J();
}

TEST(Energy, TalliesCloseTheEnergyBalance) {
  Tallies t;
  // The tallies evaluate each contact's power at the mid-step velocities the force sees, so the
  // balance closes to first order in dt (1.5 % at 0.1 T_Rayleigh for one bouncing grain, 0.3 % at
  // 0.02 T_Rayleigh); at 0.025 T_Rayleigh, 1 %.
  EXPECT_NEAR(EnergyBalance(0.0, &t), 1.0, 0.01);
  EXPECT_GT(t.dissipated_normal_J, 0);
  EXPECT_GT(t.wall_dissipated_normal_J, 0);
  EXPECT_EQ(t.dissipated_sliding_J, 0);
  // With friction the incremental Mindlin spring (stiffness kt ~ sqrt(delta) changing under a
  // stored displacement, re-projected as the contact rotates) is not a potential, as in LIGGGHTS:
  // 1/2 kt s^2 is the stored energy by definition, and the balance closes to a few per cent
  // (measured 3.9 %).
  const double with_friction = EnergyBalance(0.5, &t);
  EXPECT_NEAR(with_friction, 1.0, 0.05);
  EXPECT_GT(t.dissipated_sliding_J, 0);
  EXPECT_GT(t.dissipated_tangential_J, 0);
  std::printf("energy balance with friction: lost / tallied = %.4f\n", with_friction);
}

// The exact tally on the same collapse: what is lost equals what is tallied up to the trapezoid
// rule's error on the Hertz potential, O(dt^2) (measured 6e-5 at 0.025 T_R and 9.7e-4 at 0.1 T_R
// without friction, 3e-5 and 4.9e-4 with; the first-order tally: 1 % at 0.025 T_R). The bars:
// 2e-4 at 0.025 T_R, and the error growing as dt^2 (x16 for 4x dt, within a factor 2), which a
// first-order term (x4) would break.
TEST(Energy, ExactTalliesCloseTheBalanceInAClosedBox) {
  for (double friction : {0.0, 0.5}) {
    double error[2];
    const double fractions[2] = {0.025, 0.1};
    for (int k = 0; k < 2; ++k) {
      Tallies t;
      error[k] = std::abs(EnergyBalance(friction, &t, TallyMode::kExact, fractions[k]) - 1);
      std::printf(
          "exact tally, mu %.1f, dt %.3f T_R: |lost / tallied - 1| = %.2e (spring %+.2e, "
          "sliding %.2e of the dissipation)\n",
          friction, fractions[k], error[k],
          (t.dissipated_spring_J + t.wall_dissipated_spring_J) / t.total_dissipated_J(),
          (t.dissipated_sliding_J + t.wall_dissipated_sliding_J) / t.total_dissipated_J());
      if (friction == 0) {
        EXPECT_EQ(t.dissipated_sliding_J + t.dissipated_spring_J, 0);
      } else {
        EXPECT_GT(t.dissipated_sliding_J, 0);
        EXPECT_GT(t.dissipated_tangential_J, 0);
      }
    }
    EXPECT_LT(error[0], 2e-4) << "mu " << friction;
    EXPECT_GT(error[1] / error[0], 8) << "mu " << friction;
    EXPECT_LT(error[1] / error[0], 32) << "mu " << friction;
  }
}

using PairSet = std::set<std::pair<GrainId, GrainId>>;

PairSet Normalised(const std::vector<std::pair<GrainId, GrainId>>& pairs) {
  PairSet out;
  for (auto [a, b] : pairs) out.insert({std::min(a, b), std::max(a, b)});
  return out;
}

PairSet BruteForce(const Engine& e, double extra) {
  PairSet out;
  const auto x = e.positions();
  const auto r = e.radii();
  const auto id = e.ids();
  for (std::size_t i = 0; i < e.size(); ++i)
    for (std::size_t j = i + 1; j < e.size(); ++j) {
      const double cut = r[i] + r[j] + extra;
      if (Norm2(x[i] - x[j]) < cut * cut)
        out.insert({std::min(id[i], id[j]), std::max(id[i], id[j])});
    }
  return out;
}

TEST(NeighbourList, EqualsBruteForceBeforeAndAfterRebuilds) {
  Settings s;
  s.gravity = {0, 0, -9.81};
  s.skin_m = 0.3 * kR;
  const Material m = Glass(0.9, 0.5);
  const int n_side = 9;  // 729 grains, dense: lattice gap 0.1 R
  const double a = 2.1 * kR;
  Engine e = LatticeInABox(s, m, n_side, a, 0.3, 11);
  {
    // Before any motion: the first list, built at set-up.
    Settings still = s;
    still.gravity = {};
    Engine frozen = LatticeInABox(still, m, n_side, a, 0.0, 11);
    frozen.step();
    EXPECT_EQ(Normalised(frozen.listed_pair_ids()), BruteForce(frozen, s.skin_m));
    EXPECT_GT(frozen.listed_pairs(), 500u);
  }
  e.step();
  int checked_rebuilds = 0;
  std::uint64_t last = e.list_rebuilds();
  for (int k = 0; k < 3000; ++k) {
    e.step();
    if (e.list_rebuilds() != last) {
      last = e.list_rebuilds();
      ++checked_rebuilds;
      EXPECT_EQ(Normalised(e.listed_pair_ids()), BruteForce(e, s.skin_m)) << "step " << k;
    }
    if (k % 50 == 0) {
      // Between rebuilds, every touching pair must be listed.
      const PairSet listed = Normalised(e.listed_pair_ids());
      for (const auto& p : BruteForce(e, 0.0)) ASSERT_TRUE(listed.count(p)) << "step " << k;
    }
  }
  EXPECT_GE(checked_rebuilds, 5);
}

// skin_used() is the grains' largest displacement since the list was built over half the skin,
// and a step rebuilds exactly when its drift takes that to 1 (the discharge removes its fallen
// grains by it). Checked against positions kept by id at each rebuild, in a collapsing lattice.
TEST(NeighbourList, SkinUsedIsTheDisplacementThatTriggersTheNextRebuild) {
  Settings s;
  s.gravity = {0, 0, -9.81};
  s.skin_m = 0.3 * kR;
  Engine e = LatticeInABox(s, Glass(0.9, 0.5), 6, 2.1 * kR, 0.3, 11);
  const auto positions_by_id = [&] {
    std::map<GrainId, Vec3> p;
    for (std::size_t i = 0; i < e.size(); ++i) p[e.ids()[i]] = e.positions()[i];
    return p;
  };
  EXPECT_EQ(e.skin_used(), 1.0);  // no list yet: the first step builds it, before its drift
  std::map<GrainId, Vec3> at_rebuild = positions_by_id();
  e.step();
  std::uint64_t rebuilds = e.list_rebuilds();
  int rebuilt = 0, highest_before = 0;
  for (int k = 0; k < 3000; ++k) {
    const double before = e.skin_used();
    e.step();
    if (e.list_rebuilds() != rebuilds) {  // built after the drift: on the step's positions
      rebuilds = e.list_rebuilds(), ++rebuilt;
      at_rebuild = positions_by_id();
      EXPECT_EQ(e.skin_used(), 0.0) << "step " << k;
      highest_before += before > 0.9;  // the last step before the rebuild had used most of it
      continue;
    }
    double max_d = 0;
    for (std::size_t i = 0; i < e.size(); ++i)
      max_d = std::max(max_d, Norm(e.positions()[i] - at_rebuild.at(e.ids()[i])));
    EXPECT_NEAR(e.skin_used(), 2 * max_d / s.skin_m, 1e-9) << "step " << k;
    ASSERT_LT(e.skin_used(), 1.0) << "step " << k << ": past the skin without a rebuild";
  }
  EXPECT_GE(rebuilt, 5);
  EXPECT_GE(highest_before, rebuilt / 2);
  // Removing grains rebuilds the list: nothing of the skin is used after it.
  e.remove_grains_if([](const GrainView& g) { return g.id % 5 == 0; });
  EXPECT_EQ(e.skin_used(), 0.0);
}

// An oblique grain-grain collision; a far grain either races (forcing list rebuilds and re-sorts
// during the contact) or drifts slowly. The outcome depends on the tangential history, so it must
// be the same in both runs.
TEST(NeighbourList, TangentialHistorySurvivesRebuilds) {
  auto run = [](double far_speed, std::uint64_t* rebuilds_during_contact) {
    Settings s;
    s.gravity = {};
    s.skin_m = 0.1 * kR;
    s.dt_s = 2e-8;
    s.force_step = true;
    s.max_speed_m_s = 1e3;
    Engine e(s);
    e.add_material(Glass(0.9, 0.5));
    e.add_grain(Sphere({0, 0, 0}, {0.3, 0, 0}, kR, kRho));
    e.add_grain(Sphere({2.0 * kR * 1.001, 0.8 * kR, 0}, {-0.3, 0.05, 0}, kR, kRho));
    e.add_grain(Sphere({0.05, 0, 0}, {far_speed, 0, 0}, kR, kRho));
    std::uint64_t before = 0;
    bool touched = false;
    Vec3 spring_seen{};
    for (int k = 0; k < 100000; ++k) {
      e.step();
      const bool touching = e.contact_count() > 0;
      if (touching && !touched) before = e.list_rebuilds();
      if (touching) spring_seen = e.pair_shear(0, 1);
      if (touched && !touching) break;
      touched = touched || touching;
    }
    *rebuilds_during_contact = e.list_rebuilds() - before;
    EXPECT_GT(Norm(spring_seen), 0.0);
    for (std::size_t i = 0; i < e.size(); ++i)
      if (e.ids()[i] == 0) return std::pair(e.velocities()[i], e.angular_velocities()[i]);
    return std::pair(Vec3{}, Vec3{});
  };
  std::uint64_t fast_rebuilds = 0, slow_rebuilds = 0;
  const auto [v_fast, w_fast] = run(50.0, &fast_rebuilds);
  const auto [v_slow, w_slow] = run(0.0, &slow_rebuilds);
  EXPECT_GT(fast_rebuilds, 20u);
  EXPECT_LE(slow_rebuilds, 2u);
  // Same physics; only the summation order may differ after a re-sort (round-off, 1e-12).
  EXPECT_NEAR(v_fast.x, v_slow.x, 1e-12);
  EXPECT_NEAR(v_fast.y, v_slow.y, 1e-12);
  EXPECT_NEAR(w_fast.z, w_slow.z, 1e-9);
  EXPECT_GT(std::abs(w_fast.z), 1.0);  // the contact really was frictional
}

// Settle a small pile, then remove some grains: every surviving pair keeps its spring exactly.
TEST(Removal, KeepsEveryOtherGrainsHistory) {
  Settings s;
  s.skin_m = 0.2 * kR;
  const int n_side = 6;
  Engine e = LatticeInABox(s, Glass(0.5, 0.5), n_side, 2.2 * kR, 0.05, 5);
  e.set_gravity({0, 0, -200.0});  // 20 g: the lattice collapses into a pile within ~8 ms
  e.run(8000);
  std::map<std::pair<GrainId, GrainId>, Vec3> springs;
  for (auto [a_id, b_id] : e.listed_pair_ids()) springs[{a_id, b_id}] = e.pair_shear(a_id, b_id);
  std::size_t nonzero = 0;
  for (const auto& [k, sh] : springs) nonzero += Norm(sh) > 0;
  ASSERT_GT(nonzero, 50u);
  // Remove every grain whose id is divisible by 7 (spread through the pile).
  std::vector<GrainId> gone;
  const std::size_t removed =
      e.remove_grains_if([](const GrainView& g) { return g.id % 7 == 0; },
                         [&](const RemovedGrain& r) { gone.push_back(r.id); });
  EXPECT_EQ(removed, gone.size());
  EXPECT_EQ(e.size(), static_cast<std::size_t>(n_side * n_side * n_side) - removed);
  std::size_t compared = 0;
  for (const auto& [key, sh] : springs) {
    if (key.first % 7 == 0 || key.second % 7 == 0) continue;
    const Vec3 now = e.pair_shear(key.first, key.second);
    EXPECT_EQ(now, sh) << key.first << "-" << key.second;
    ++compared;
  }
  EXPECT_GT(compared, 100u);
  for (GrainId id : e.ids()) EXPECT_NE(id % 7, 0u);
  e.run(10);  // and it steps on
}

TEST(StepCheck, RefusesAStepAboveTheLimitUnlessForced) {
  const Material m = Glass(0.9);
  Settings s;
  s.skin_m = 0.1 * kR;
  s.dt_s = 0.5 * RayleighTime(m, kR, kRho);
  Engine e(s);
  e.add_material(m);
  e.add_grain(Sphere({0, 0, 0}, {}, kR, kRho));
  const StepCheck c = e.check_step();
  EXPECT_FALSE(c.accepted);
  EXPECT_NEAR(c.fraction_of_rayleigh, 0.5, 1e-12);
  try {
    e.step();
    FAIL() << "the step was not refused";
  } catch (const InputError& err) {
    const std::string msg = err.what();
    EXPECT_NE(msg.find("Rayleigh"), std::string::npos) << msg;
    EXPECT_NE(msg.find("use dt <="), std::string::npos) << msg;
  }
  EXPECT_EQ(e.step_count(), 0u);
  s.force_step = true;
  Engine forced(s);
  forced.add_material(m);
  forced.add_grain(Sphere({0, 0, 0}, {}, kR, kRho));
  forced.step();
  EXPECT_EQ(forced.step_count(), 1u);
  // The anchor's step (2e-6 s, 12.4 % of the Rayleigh time) passes.
  s.force_step = false;
  s.dt_s = 2e-6;
  Engine anchor(s);
  anchor.add_material(m);
  anchor.add_grain(Sphere({0, 0, 0}, {}, kR, kRho));
  EXPECT_TRUE(anchor.check_step().accepted) << anchor.check_step().message;
  EXPECT_NEAR(anchor.check_step().fraction_of_rayleigh, 0.124, 0.001);
}

TEST(Watchdog, StopsABlowUpNamingTheGrainAndKeepsTheState) {
  const Material m = Glass(0.9);
  Settings s;
  s.gravity = {};
  s.skin_m = 0.1 * kR;
  s.dt_s = 3 * RayleighTime(m, kR, kRho);  // far too large: the grains interpenetrate
  s.force_step = true;
  Engine e(s);
  e.add_material(m);
  // The 0.2 R gap plus 0.4 R of overlap close in the first step: 0.4 R > 0.25 R, the limit.
  const double v = 0.3 * kR / s.dt_s;
  e.add_grain(Sphere({0, 0, 0}, {v, 0, 0}, kR, kRho));
  e.add_grain(Sphere({2.2 * kR, 0, 0}, {-v, 0, 0}, kR, kRho));
  try {
    e.run(1000);
    FAIL() << "the watchdog did not fire";
  } catch (const RunError& err) {
    const std::string msg = err.what();
    EXPECT_NE(msg.find("overlap"), std::string::npos) << msg;
    EXPECT_NE(msg.find("grain id"), std::string::npos) << msg;
    EXPECT_NE(msg.find("t = "), std::string::npos) << msg;
  }
  EXPECT_LT(e.step_count(), 1000u);
  EXPECT_EQ(e.size(), 2u);
  const EngineState st = e.save_state();  // the caller can still save what it has
  EXPECT_EQ(st.x.size(), 2u);
}

TEST(Watchdog, StopsARunawayKineticEnergy) {
  const Material m = Glass(0.9);
  Settings s;
  s.gravity = {0, 0, -9.81};
  s.skin_m = 0.1 * kR;
  s.dt_s = 1e-6;
  s.max_kinetic_energy_J = 1e-8;
  s.watchdog_every = 10;
  Engine e(s);
  e.add_material(m);
  e.add_grain(Sphere({0, 0, 0}, {}, kR, kRho));  // free fall: KE = m g^2 t^2 / 2 grows past 1e-8 J
  EXPECT_THROW(e.run(100000), RunError);
  const double mass = e.mass(0);
  const double t = e.time_s();
  EXPECT_GT(0.5 * mass * 9.81 * 9.81 * t * t, 1e-8);
}

// Runs a small dissipative pile at a thread count, checkpointing at step 300.
struct ReplayResult {
  std::vector<Vec3> x_direct, x_resumed, x_again;
};

Engine PileScene(int threads) {
  Settings s;
  s.skin_m = 0.2 * kR;
  s.threads = threads;
  return LatticeInABox(s, Glass(0.7, 0.5), 8, 2.2 * kR, 0.2, 9);
}

TEST(Checkpoint, ResumesBitExactlyAndThreadsReproduce) {
  for (int threads : {1, 2}) {
    Engine a = PileScene(threads);
    a.run(300);
    const EngineState st = a.save_state();
    a.run(500);
    Engine b = PileScene(threads);
    b.restore_state(st);
    b.run(500);
    Engine c = PileScene(threads);
    c.run(800);
    ASSERT_EQ(a.size(), b.size());
    for (std::size_t i = 0; i < a.size(); ++i) {
      ASSERT_EQ(a.positions()[i], b.positions()[i])
          << "resumed, threads " << threads << " grain " << i;
      ASSERT_EQ(a.positions()[i], c.positions()[i])
          << "rerun, threads " << threads << " grain " << i;
      ASSERT_EQ(a.angular_velocities()[i], b.angular_velocities()[i]);
    }
  }
}

// A piston (1-DOF body) carrying a disk face falls freely, then rests on a grain that rests on the
// floor: in equilibrium the floor carries the grain's weight plus the piston's weight and load.
TEST(Body, FallsFreelyThenRestsOnTheGrains) {
  Settings s;
  s.skin_m = 0.1 * kR;
  s.dt_s = 1e-6;
  Engine e(s);
  const int mat = e.add_material(Glass(0.3, 0.5));
  const int floor = e.add_wall(PlaneWall{{0, 0, 0}, {0, 0, 1}}, mat);
  BodySpec spec;
  spec.mass_kg = 2e-6;
  spec.z_m = 3 * kR;
  spec.load_N = -1e-5;
  const int piston = e.add_body(spec);
  DiskWall face;
  face.z = 3 * kR;
  face.radius = 2 * kR;
  e.add_wall(face, mat, piston);
  e.add_grain(Sphere({0, 0, kR}, {}, kR, kRho));
  // Free fall until contact: z = z0 - a t^2 / 2 with a = g + |load|/M (exact for Verlet).
  const double a = 9.81 + 1e-5 / 2e-6;
  e.run(100);
  const double t = e.time_s();
  EXPECT_NEAR(e.body(piston).z_m, 3 * kR - 0.5 * a * t * t, 1e-15);
  e.run(200000);
  const double grain_weight = e.mass(0) * 9.81;
  const double piston_weight = 2e-6 * 9.81 + 1e-5;
  EXPECT_NEAR(e.wall_force(floor).z / -(grain_weight + piston_weight), 1.0, 1e-3);
  EXPECT_NEAR(e.body(piston).contact_force_N / piston_weight, 1.0, 1e-3);
  EXPECT_NEAR(e.body(piston).velocity_m_s, 0.0, 1e-6);
}

// A grain in the corner of a piston's face and the tube, pressed into the tube by a side force
// (gravity turned sideways, so that the piston's load is the only vertical force): its torques
// balance only with the face's friction equal to the tube's, and its vertical forces with the
// tube's friction equal to the face's push, so the face's friction T_p = N_p. Stuck contacts can
// give that only with mu_piston >= 1 (and mu_wall >= N_p / N_w); below, the grain rolls down the
// tube under the piston. Returns how far the piston went down.
double PistonDescentOverACornerGrain(double piston_friction, double wall_friction) {
  Settings s;
  s.gravity = {100, 0, 0};  // the grain's 1.3e-4 N into the tube
  s.skin_m = 0.1 * kR;
  const Material grain = Glass(0.5, 10.0);  // a pair's friction is the smaller of the two
  s.dt_s = StableStep(grain, kR, kRho, 0.5);
  Engine e(s);
  e.add_material(grain);
  const int tube_material = e.add_material(Glass(0.5, wall_friction));
  const int face_material = e.add_material(Glass(0.5, piston_friction));
  const double tube = 5 * kR;
  e.add_wall(CylinderWall{0, 0, tube}, tube_material);
  e.add_grain(Sphere({tube - kR, 0, 0}, {}, kR, kRho));
  BodySpec spec;
  spec.mass_kg = 1e-5;  // 8 grains
  spec.z_m = kR;
  spec.load_N = -1e-4;  // the tube carries it if mu_wall >= 1e-4 / (1e-4 + 1.3e-4) = 0.43
  const int piston = e.add_body(spec);
  DiskWall face;
  face.z = spec.z_m;
  face.radius = tube;
  e.add_wall(face, face_material, piston);
  e.run(20000);  // 32 ms
  std::printf("corner grain, mu_piston %g, mu_wall %g: the piston went down %.3g m\n",
              piston_friction, wall_friction, spec.z_m - e.body(piston).z_m);
  return spec.z_m - e.body(piston).z_m;
}

// The thresholds as the balance puts them, each bracketed within 5 %: mu_piston = 1, and
// mu_wall = N_p / N_w = 1e-4 / (1e-4 + 1.309e-4) = 0.433. Measured on 21 Dec: held at 1.02 and
// 0.45 (the piston 2e-6 and 4e-6 m down, elastic), slipping at 0.98 and 0.40 (2 mm in 32 ms).
TEST(Body, AGrainInTheCornerOfFaceAndTubeHoldsThePistonOnlyIfTheFaceFrictionIsOneOrMore) {
  EXPECT_LT(PistonDescentOverACornerGrain(1.5, 0.6), 0.02 * kR);   // held
  EXPECT_LT(PistonDescentOverACornerGrain(1.05, 0.6), 0.02 * kR);  // held
  EXPECT_GT(PistonDescentOverACornerGrain(0.95, 0.6), 2 * kR);     // rolls down the tube
  EXPECT_GT(PistonDescentOverACornerGrain(0.5, 1.5), 2 * kR);      // a tube of any friction
  EXPECT_LT(PistonDescentOverACornerGrain(1.5, 0.46), 0.02 * kR);  // held
  EXPECT_GT(PistonDescentOverACornerGrain(1.5, 0.41), 2 * kR);     // slides down the tube
}

}  // namespace
}  // namespace silotwin::dem
