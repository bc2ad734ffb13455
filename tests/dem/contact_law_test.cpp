// Every compiled variant of the contact law (rolling resistance or not, tallies off / first-order /
// exact, springs in single or double precision, one material or two, one thread or two) against
// a reference written here from docs/engine.md, one contact at a time: on a dense, compressed,
// spinning packing in a box whose lid is a moving body, the forces and torques of one step, and
// the elastic energies and stress sum the tallies report, agree with the reference's to rounding
// (a wrong sign, lever arm, clamp, mixing rule or wall velocity changes them at order one). The
// tallies observe the law without changing it: the motion with any tally is bit-identical to the
// motion without.
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <numbers>
#include <random>
#include <string>
#include <variant>
#include <vector>

#include <gtest/gtest.h>

#include "silotwin/dem/engine.hpp"
#include "test_scenes.hpp"

namespace silotwin::dem {
namespace {

using testing::Glass;

using testing::kR, testing::kRho;

struct LawVariant {
  RollingModel rolling = RollingModel::kNone;
  int tallies = 0;  // 0 off, 1 first-order, 2 exact, 3 balance (W_D from the energy balance)
  SpringPrecision springs = SpringPrecision::kFloat;
  bool two_materials = false;
  int threads = 1;
};

std::string Name(const LawVariant& v) {
  static const char* kTally[] = {"off", "power", "exact", "balance"};
  return std::string("rolling ") + (v.rolling == RollingModel::kCdt ? "cdt" : "none") +
         " tallies " + kTally[v.tallies] + " springs " +
         (v.springs == SpringPrecision::kFloat ? "float" : "double") + " materials " +
         (v.two_materials ? "2" : "1") + " threads " + std::to_string(v.threads);
}

// ---- the reference law (docs/engine.md), one contact ----
struct RefContact {
  Vec3 force;  // on grain i
  Vec3 torque_i, torque_j;
  Vec3 spring;  // new
  double elastic_normal = 0, elastic_tangential = 0;
};

RefContact ReferenceLaw(const ContactConstants& c, const Vec3& n, double delta, double reff,
                        double meff, const Vec3& vr, const Vec3& wi, const Vec3& wj, double ri,
                        double rj, const Vec3& spring, double dt) {
  RefContact out;
  const double vn = Dot(vr, n);
  const Vec3 vt = vr - vn * n;
  const Vec3 vc = vt + Cross(n, ri * wi + rj * wj);  // contact points' relative velocity
  const double sqrt_rd = std::sqrt(reff * delta);
  const double kn = 4.0 / 3.0 * c.e_star * sqrt_rd;
  const double kt = 8.0 * c.g_star * sqrt_rd;
  const double beta = DampingBeta(c.restitution);
  const double gamma_n =
      -2.0 * std::sqrt(5.0 / 6.0) * beta * std::sqrt(2.0 * c.e_star * sqrt_rd * meff);
  const double gamma_t = -2.0 * std::sqrt(5.0 / 6.0) * beta * std::sqrt(kt * meff);
  const double fn = kn * delta - gamma_n * vn;
  Vec3 s = spring + dt * vc;
  s = s - Dot(s, n) * n;
  Vec3 ft = -kt * s - gamma_t * vc;
  const double limit = c.friction * std::abs(fn);
  if (kt * Norm(s) > limit) {  // Coulomb: the spring alone at the limit, no damping
    s = s * (limit / (kt * Norm(s)));
    ft = -kt * s;
  }
  out.spring = s;
  out.force = fn * n + ft;
  out.torque_i = -ri * Cross(n, ft);
  out.torque_j = -rj * Cross(n, ft);
  if (c.rolling_friction > 0) {  // CDT: |M| = mu_r kn delta R*, against w_i - w_j, no torsion
    const Vec3 w_rel = wi - wj;
    if (Norm(w_rel) > 0) {
      Vec3 m = (c.rolling_friction * kn * delta * reff / Norm(w_rel)) * w_rel;
      m = m - Dot(m, n) * n;
      out.torque_i -= m;
      out.torque_j += m;
    }
  }
  out.elastic_normal = 0.4 * kn * delta * delta;
  out.elastic_tangential = 0.5 * kt * Norm2(s);
  return out;
}

// ---- the scene ----
constexpr double kBox = 8 * 1.75 * kR;
constexpr double kLidMass = 0.01, kLidLoad = -0.2;

struct Scene {
  std::unique_ptr<Engine> engine;
  std::vector<Material> materials;
  std::vector<WallGeometry> walls;
  std::vector<int> wall_body;
};

Scene Make(const LawVariant& v) {
  Settings s;
  s.skin_m = 0.3 * kR;
  s.threads = v.threads;
  s.rolling = v.rolling;
  s.springs = v.springs;
  Material m = Glass(0.7, 0.4);
  m.rolling_friction = v.rolling == RollingModel::kCdt ? 0.2 : 0.0;
  s.dt_s = 0.1 * RayleighTime(m, 0.8 * kR, kRho);
  s.expected_impact_speed_m_s = 2.0;
  s.max_overlap_fraction = 0.5;
  Scene scene;
  scene.engine = std::make_unique<Engine>(s);
  Engine& e = *scene.engine;
  scene.materials.push_back(m);
  e.add_material(m);
  if (v.two_materials) {
    Material other = Glass(0.5, 0.8);
    other.young_Pa = 40e6;
    other.rolling_friction = m.rolling_friction > 0 ? 0.1 : 0.0;
    scene.materials.push_back(other);
    e.add_material(other);
  }
  // Five planes and a lid: a disk face on a loaded body, pressing down.
  const std::vector<PlaneWall> planes = {{{0, 0, 0}, {0, 0, 1}},
                                         {{0, 0, 0}, {1, 0, 0}},
                                         {{kBox, 0, 0}, {-1, 0, 0}},
                                         {{0, 0, 0}, {0, 1, 0}},
                                         {{0, kBox, 0}, {0, -1, 0}}};
  for (const PlaneWall& p : planes) {
    scene.walls.push_back(p);
    scene.wall_body.push_back(-1);
    e.add_wall(p, 0);
  }
  BodySpec lid;
  lid.mass_kg = kLidMass;
  lid.load_N = kLidLoad;
  lid.z_m = kBox;
  lid.velocity_m_s = -0.05;
  const int body = e.add_body(lid);
  DiskWall face;
  face.z = kBox;
  face.center_x = face.center_y = 0.5 * kBox;
  face.radius = kBox;
  scene.walls.push_back(face);
  scene.wall_body.push_back(body);
  e.add_wall(face, 0, body);
  testing::AddLatticeGrains(e, 8, 1.75 * kR, 0.5, 5);  // radii 0.8-1 R: most neighbours overlap
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  for (std::size_t i = 0; i < e.size(); ++i)
    e.set_velocity(i, e.velocities()[i], {2000 * u(rng), 2000 * u(rng), 2000 * u(rng)});
  if (v.tallies > 0) {
    constexpr TallyMode kMode[] = {TallyMode::kPower, TallyMode::kPower, TallyMode::kExact,
                                   TallyMode::kBalance};
    e.enable_tallies(true, kMode[v.tallies]);
    StressRegion all;
    all.z_max = 0.6 * kBox;  // a slab: grains inside and outside it
    e.set_stress_region(all);
  }
  return scene;
}

// The second material goes to every third grain (by id), set up through the engine's own state.
void AssignMaterials(Engine& e) {
  EngineState st = e.save_state();
  for (std::size_t i = 0; i < st.material.size(); ++i) st.material[i] = st.id[i] % 3 == 0 ? 1 : 0;
  e.restore_state(st);
}

ContactConstants Pair(const Scene& scene, int a, int b) {
  return MixMaterials(scene.materials[static_cast<std::size_t>(a)],
                      scene.materials[static_cast<std::size_t>(b)]);
}

struct Reference {
  std::vector<Vec3> force, torque;
  double elastic_normal = 0, elastic_tangential = 0;
  std::array<double, 9> stress{};
};

// One step of velocity Verlet by hand from state `st`, the forces at its end from the reference
// law, over the pairs and wall contacts the state's lists hold.
Reference ReferenceStep(const Scene& scene, const EngineState& st, const Settings& s,
                        const StressRegion& region) {
  const double dt = s.dt_s, h = 0.5 * dt;
  const std::size_t n = st.x.size();
  std::vector<Vec3> x(n), v(n), w(n);
  for (std::size_t i = 0; i < n; ++i) {
    v[i] = st.v[i] + h * (st.f[i] * st.inv_mass[i] + s.gravity);
    x[i] = st.x[i] + dt * v[i];
    w[i] = st.w[i] + (h * st.inv_inertia[i]) * st.torque[i];
  }
  const BodyState& lid = st.bodies[0];
  const double lid_v =
      lid.velocity_m_s + h * (lid.contact_force_N + kLidLoad + kLidMass * s.gravity.z) / kLidMass;
  const double lid_dz = lid.z_m + dt * lid_v - kBox;
  auto in_region = [&](const Vec3& p) { return p.z >= region.z_min && p.z <= region.z_max; };
  Reference ref;
  ref.force.assign(n, {});
  ref.torque.assign(n, {});
  auto book = [&](const RefContact& c, const Vec3& normal, double arm) {
    ref.elastic_normal += c.elastic_normal;
    ref.elastic_tangential += c.elastic_tangential;
    const double* e = &normal.x;
    const double* f = &c.force.x;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b)
        ref.stress[static_cast<std::size_t>(3 * a + b)] += arm * e[a] * f[b];
  };
  for (std::size_t i = 0; i < n; ++i)
    for (std::uint32_t k = st.row_start[i]; k < st.row_start[i + 1]; ++k) {
      const std::uint32_t j = st.neighbour[k];
      const Vec3 d = x[i] - x[j];
      const double delta = st.radius[i] + st.radius[j] - Norm(d);
      if (delta <= 0) continue;
      const double ri = st.radius[i], rj = st.radius[j];
      const RefContact c =
          ReferenceLaw(Pair(scene, st.material[i], st.material[j]), d * (1 / Norm(d)), delta,
                       ri * rj / (ri + rj), 1 / (st.inv_mass[i] + st.inv_mass[j]), v[i] - v[j],
                       w[i], w[j], ri, rj, st.shear[k], dt);
      ref.force[i] += c.force, ref.force[j] -= c.force;
      ref.torque[i] += c.torque_i, ref.torque[j] += c.torque_j;
      book(c, d * (1 / Norm(d)),
           (in_region(x[i]) ? ri - 0.5 * delta : 0) + (in_region(x[j]) ? rj - 0.5 * delta : 0));
    }
  for (std::size_t wi = 0; wi < scene.walls.size(); ++wi) {
    const bool moving = scene.wall_body[wi] >= 0;
    const double dz = moving ? lid_dz : 0.0;
    const Vec3 vw{0, 0, moving ? lid_v : 0.0};
    for (std::size_t k = 0; k < st.wall_grain[wi].size(); ++k) {
      const std::uint32_t i = st.wall_grain[wi][k];
      const WallDistance wd =
          std::visit([&](const auto& g) { return Distance(g, x[i], dz); }, scene.walls[wi]);
      const double delta = st.radius[i] - wd.distance;
      if (delta <= 0) continue;
      const RefContact c = ReferenceLaw(Pair(scene, 0, st.material[i]), wd.normal, delta,
                                        st.radius[i], 1 / st.inv_mass[i], v[i] - vw, w[i], {},
                                        st.radius[i], 0, st.wall_shear[wi][k], dt);
      ref.force[i] += c.force;
      ref.torque[i] += c.torque_i;
      book(c, wd.normal, in_region(x[i]) ? wd.distance : 0);
    }
  }
  return ref;
}

TEST(ContactLaw, EveryVariantMatchesTheReference) {
  std::map<std::string, std::vector<Vec3>> motion;  // positions after the run, per variant
  for (RollingModel rolling : {RollingModel::kNone, RollingModel::kCdt})
    for (int tallies : {0, 1, 2, 3})
      for (SpringPrecision springs : {SpringPrecision::kFloat, SpringPrecision::kDouble})
        for (bool two : {false, true})
          for (int threads : {1, 2}) {
            const LawVariant variant{rolling, tallies, springs, two, threads};
            Scene scene = Make(variant);
            Engine& e = *scene.engine;
            if (two) AssignMaterials(e);
            StressRegion region;
            region.z_max = 0.6 * kBox;
            for (int k = 0; k < 20; ++k) e.step();
            const EngineState before = e.save_state();
            const Reference ref = ReferenceStep(scene, before, e.settings(), region);
            e.step();
            const EngineState after = e.save_state();
            ASSERT_EQ(after.id, before.id) << "no rebuild in the checked step";
            double f_max = 0, t_max = 0, df = 0, dt = 0;
            for (std::size_t i = 0; i < e.size(); ++i) {
              f_max = std::max(f_max, Norm(ref.force[i]));
              t_max = std::max(t_max, Norm(ref.torque[i]));
              df = std::max(df, Norm(after.f[i] - ref.force[i]));
              dt = std::max(dt, Norm(after.torque[i] - ref.torque[i]));
            }
            // Single-precision springs: the force uses the spring rounded to float (6e-8).
            const double tol = springs == SpringPrecision::kFloat ? 1e-6 : 1e-10;
            EXPECT_LT(df, tol * f_max) << Name(variant);
            EXPECT_LT(dt, tol * t_max) << Name(variant);
            EXPECT_GT(e.contact_count(), e.size()) << "the packing should be compressed";
            if (tallies > 0) {
              const Tallies& t = e.tallies();
              EXPECT_NEAR(t.elastic_normal_J, ref.elastic_normal, 1e-10 * ref.elastic_normal)
                  << Name(variant);
              EXPECT_NEAR(t.elastic_tangential_J, ref.elastic_tangential,
                          10 * tol * ref.elastic_tangential)
                  << Name(variant);
              double s_max = 0, ds = 0;
              for (std::size_t a = 0; a < 9; ++a) {
                s_max = std::max(s_max, std::abs(ref.stress[a]));
                ds = std::max(ds, std::abs(t.stress_sum[a] - ref.stress[a]));
              }
              EXPECT_LT(ds, tol * s_max) << Name(variant);
              if (tallies != 3) {  // the balance books no mechanism: W_D is its remainder
                EXPECT_GT(t.dissipated_sliding_J, 0) << "some contacts should slide";
                EXPECT_GT(t.dissipated_tangential_J, 0) << "some should stick";
                if (rolling == RollingModel::kCdt) {
                  EXPECT_GT(t.dissipated_rolling_J, 0);
                }
              }
            }
            std::printf("%s: |df| / f_max = %.1e, |dT| / T_max = %.1e\n", Name(variant).c_str(),
                        df / f_max, dt / t_max);
            // Tallies only observe: the same motion with any of them (to rounding: each variant
            // is compiled on its own, and the compiler may fuse multiply-adds differently).
            LawVariant untallied = variant;
            untallied.tallies = 0;
            auto [it, fresh] = motion.emplace(Name(untallied), after.x);
            if (!fresh) {
              double dx = 0;
              for (std::size_t i = 0; i < after.x.size(); ++i)
                dx = std::max(dx, Norm(after.x[i] - it->second[i]));
              EXPECT_LT(dx, 1e-15) << Name(variant);  // metres, in a 7 mm box
            }
          }
}

}  // namespace
}  // namespace silotwin::dem
