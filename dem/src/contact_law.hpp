// The contact law, written once (private to the engine): Hertz normal force with restitution
// damping and the Mindlin tangential spring with history and Coulomb truncation, the core every
// scene uses, with rolling resistance and the tallies as compile-time slots whose empty versions
// compile to nothing. Every path (grain pairs and grain-wall contacts, with or without tallies or
// rolling) evaluates this one body, lane by lane inside the engine's SIMD loops (forces.cpp), so
// it is written branch-free (selects, no early returns).
//
// Formulas (docs/engine.md; LIGGGHTS 3.8 normal_model_hertz, tangential_model_history,
// rolling_model_cdt):
//   sqrtval = sqrt(R* delta),  kn = 4/3 E* sqrtval,  kt = 8 G* sqrtval,
//   gamma_n = -2 sqrt(5/6) beta sqrt(2 E* sqrtval m*),  gamma_t = -2 sqrt(5/6) beta sqrt(8 G* sqrtval m*),
//   F_n = kn delta - gamma_n v_n,
//   s <- (s + v_t dt) projected on the tangent plane;  F_t = -kt s - gamma_t v_t,
//   or, if kt |s| > mu |F_n|: s <- s mu |F_n| / (kt |s|) and F_t = -kt s (no damping while sliding).
//
// Tallies come in three variants. BalanceTally only sums the elastic energies: the engine takes
// the dissipation from the energy balance. PowerTally (first order in dt) multiplies each contact's
// dissipative power at the mid-step velocities by dt. ExactTally takes every contact force part's
// work over the step with the trapezoid rule on the contact's relative displacement, which is what
// velocity Verlet's kicks add up to exactly: for each grain
//   dE_kin - d(dt^2 |F|^2 / 8m) = 1/2 (F_n + F_{n+1}) . dx   (and the same for rotation),
// so with the previous step's force parts known per contact, each dissipative part's work is known
// exactly and the energy balance closes to rounding plus the trapezoid rule's O(dt^2) error on the
// Hertz potential (see Tallies in engine.hpp for the definitions). Of the previous force only the
// damping parts (and the rolling torque) are kept (ContactMemory); its geometry (normal, overlap,
// hence kt) follows from the positions one step back, x - dt v, and its spring part from the
// stored spring.
#pragma once

#include <algorithm>
#include <cmath>
#include <type_traits>

#include "silotwin/dem/engine.hpp"
#include "silotwin/dem/material.hpp"
#include "silotwin/dem/vec3.hpp"

namespace silotwin::dem::law {

// The pair constants the law reads (ContactConstants without the moduli).
struct Coefficients {
  double kn = 0, kt = 0, gn = 0, gt = 0, friction = 0, rolling_friction = 0;
};
inline Coefficients CoefficientsOf(const ContactConstants& c) {
  return {c.kn_coef, c.kt_coef, c.gn_coef, c.gt_coef, c.friction, c.rolling_friction};
}

// One contact as the law sees it, filled alike by a grain pair and a grain-wall contact (a wall
// has infinite radius and mass, its own velocity and no spin).
struct Contact {
  Vec3 n;        // unit normal, from the partner to grain i
  double delta;  // overlap; <= 0: the contact ended this step (only the exact tally visits it)
  double reff, meff;
  Vec3 vr;     // v_i - v_partner (centres), at the mid-step velocities
  Vec3 w_sum;  // r_i w_i + r_j w_j (for a wall: r_i w_i)
  Vec3 w_rel;  // w_i - w_j (rolling resistance only)
};

// Everything the law computed for a contact: the force and torques for the kicks, and the parts
// the tallies book.
struct Parts {
  Vec3 force;    // on grain i (the partner gets -force)
  Vec3 lever;    // n x F_t: the tangential torque is -r_i lever on i and -r_j lever on j
  Vec3 rolling;  // CDT torque m: -m on i, +m on j
  Vec3 spring;   // the new spring, as stored
  double vn;     // normal relative velocity
  Vec3 vtr;      // relative velocity of the contact points
  double kn, kt, gamman, gammat;
  double fn_elastic, fn_damping;  // normal force parts along n
  Vec3 ft_spring, ft_damping;     // tangential parts (spring or Coulomb; damping)
  double ft_limit;                // mu |F_n|
  double slip;                    // spring length Coulomb sliding took off (0 while sticking)
  bool touching, sliding;
};

// ---- rolling slot ----
struct NoRolling {
  static constexpr bool kOn = false;
  static Vec3 Torque(const Coefficients&, double, double, const Vec3&, const Vec3&) { return {}; }
};

// Constant directional torque (LIGGGHTS rolling_model_cdt): |M_r| = mu_r kn delta R*, opposing the
// relative rotation, without its component along the normal (torsion).
struct CdtRolling {
  static constexpr bool kOn = true;
  static Vec3 Torque(const Coefficients& c, double fn_elastic, double reff, const Vec3& n,
                     const Vec3& w_rel) {
    const double len = Norm(w_rel);
    const double scale = len > 0 ? c.rolling_friction * fn_elastic * reff / len : 0.0;
    Vec3 m = w_rel * scale;
    m -= Dot(m, n) * n;
    return m;
  }
};

// The spring as stored: rounded to the storage precision, so that the force, the stored energy
// and the next step all use the same value.
template <class Real>
Vec3 Stored(const Vec3& s) {
  if constexpr (std::is_same_v<Real, double>) {
    return s;
  } else {
    return {static_cast<double>(static_cast<Real>(s.x)),
            static_cast<double>(static_cast<Real>(s.y)),
            static_cast<double>(static_cast<Real>(s.z))};
  }
}

// The law. `spring`: the contact's spring from the last step (zero for a new contact);
// dt_history: the step the spring advances by (0 for a set-up pass, which only evaluates forces).
template <class Rolling, class Real>
inline Parts Evaluate(const Coefficients& c, const Contact& k, const Vec3& spring,
                      double dt_history) {
  Parts p;
  p.touching = k.delta > 0;
  const double delta = p.touching ? k.delta : 0.0;  // an ended contact: every force part is zero
  const Vec3& n = k.n;
  p.vn = Dot(k.vr, n);
  p.vtr = k.vr - p.vn * n + Cross(n, k.w_sum);
  const double sqrtval = std::sqrt(k.reff * delta);
  p.kn = c.kn * sqrtval;
  p.kt = c.kt * sqrtval;
  const double damping_root = std::sqrt(sqrtval * k.meff);
  p.gamman = c.gn * damping_root;
  p.gammat = c.gt * damping_root;
  p.fn_elastic = p.kn * delta;
  p.fn_damping = -p.gamman * p.vn;
  const double fn = p.fn_elastic + p.fn_damping;

  Vec3 s = spring + p.vtr * dt_history;
  s -= Dot(s, n) * n;
  const double s2 = Norm2(s);
  p.ft_limit = c.friction * std::abs(fn);
  p.sliding = p.kt * p.kt * s2 > p.ft_limit * p.ft_limit;
  // Coulomb: the spring slips back to the limit; a select, not a branch.
  const double s_len = std::sqrt(s2);
  const double ratio = p.sliding ? p.ft_limit / (p.kt * s_len) : 1.0;
  p.slip = s_len * (1.0 - ratio);
  p.spring = Stored<Real>(s * (p.touching ? ratio : 0.0));
  p.ft_spring = p.spring * (-p.kt);
  p.ft_damping = p.vtr * (p.sliding ? 0.0 : -p.gammat);
  const Vec3 ft = p.ft_spring + p.ft_damping;
  p.force = fn * n + ft;
  p.lever = Cross(n, ft);
  p.rolling = Rolling::Torque(c, p.fn_elastic, k.reff, n, k.w_rel);
  return p;
}

// ---- tally slot ----
// What one contact adds to the tallies in a step (summed by the engine's SIMD reductions).
struct LaneTally {
  double normal = 0, tangential = 0, sliding = 0, spring = 0, rolling = 0;  // dissipated
  double elastic_normal = 0, elastic_tangential = 0;                        // stored now
};

struct NoTally {
  static constexpr bool kOn = false;
  static constexpr bool kExact = false;
  static constexpr bool kMovingWallWork = false;
};

// The energy balance's part at the contacts: the elastic energies (the dissipation is what the
// balance leaves, booked by the engine per step).
struct BalanceTally {
  static constexpr bool kOn = true;
  static constexpr bool kExact = false;
  static constexpr bool kMovingWallWork = false;  // the bodies' kinetic energy is in the balance
  static LaneTally Of(const Parts& p, const Contact& k, double) {
    LaneTally t;
    t.elastic_normal = 0.4 * p.fn_elastic * (p.touching ? k.delta : 0.0);
    t.elastic_tangential = 0.5 * p.kt * Norm2(p.spring);
    return t;
  }
};

// First order: each contact's dissipative power at the mid-step velocities, times dt.
struct PowerTally {
  static constexpr bool kOn = true;
  static constexpr bool kExact = false;
  static constexpr bool kMovingWallWork = true;
  static LaneTally Of(const Parts& p, const Contact& k, double dt) {
    LaneTally t;
    t.normal = p.gamman * p.vn * p.vn * dt;
    t.tangential = p.sliding ? 0.0 : p.gammat * Norm2(p.vtr) * dt;
    t.sliding = p.ft_limit * p.slip;
    t.rolling = Dot(p.rolling, k.w_rel) * dt;
    t.elastic_normal = 0.4 * p.fn_elastic * (p.touching ? k.delta : 0.0);
    t.elastic_tangential = 0.5 * p.kt * Norm2(p.spring);
    return t;
  }
};

// A contact's previous step as the exact tally needs it: its normal and tangential stiffness then
// (from the positions one step back), the spring it stored, and the kept damping parts.
struct Before {
  Vec3 n;
  double kt = 0;
  Vec3 spring;
  double fn_damping = 0;
  Vec3 ft_damping, rolling;
};

// Exact: the trapezoid work of each force part over the step just taken. The relative
// displacement of the contact over the step is dt vr (centres, vr at the mid-step velocities the
// drift used) plus, at the contact point, dt (n x w_sum) (rotations, lever arms r_i and r_j). A
// force part F acting on i with normal n does the work dt [F_n . vr + F_t . (n x w_sum)] on the
// pair; each step's work is the mean of the previous and the new force's, each with its own
// normal. The tangential force's work that the spring does not store is Coulomb sliding on a
// slipping step and the spring's non-potential work on a sticking one.
struct ExactTally {
  static constexpr bool kOn = true;
  static constexpr bool kExact = true;
  static constexpr bool kMovingWallWork = false;  // a contact's work takes both sides' motion
  static LaneTally Of(const Parts& p, const Contact& k, const Before& b, double dt) {
    const double h = 0.5 * dt;
    const double vn_before = Dot(k.vr, b.n);
    const Vec3 vtr_before = k.vr + Cross(b.n, k.w_sum);  // tangential forces: only their plane's
    const Vec3 ft_spring_before = b.spring * (-b.kt);    // part counts
    const double energy_before = 0.5 * b.kt * Norm2(b.spring);
    LaneTally t;
    t.elastic_normal = 0.4 * p.fn_elastic * (p.touching ? k.delta : 0.0);
    t.elastic_tangential = 0.5 * p.kt * Norm2(p.spring);
    t.normal = -h * (p.fn_damping * p.vn + b.fn_damping * vn_before);
    t.tangential = -h * (Dot(p.ft_damping, p.vtr) + Dot(b.ft_damping, vtr_before));
    const double unstored = -h * (Dot(p.ft_spring, p.vtr) + Dot(ft_spring_before, vtr_before)) -
                            (t.elastic_tangential - energy_before);
    t.sliding = p.sliding ? unstored : 0.0;
    t.spring = p.sliding ? 0.0 : unstored;
    t.rolling = h * Dot(p.rolling + b.rolling, k.w_rel);
    return t;
  }
};

}  // namespace silotwin::dem::law
