// The contact law as composed slots (private to the engine). Hertz normal force with restitution
// damping and the Mindlin tangential spring with history and Coulomb truncation are the core every
// scene uses; rolling resistance and the tallies are template slots whose empty versions compile to
// nothing, so a scene that does not use them pays no branch per contact.
//
// Formulas (DESIGN.md; LIGGGHTS 3.8 normal_model_hertz, tangential_model_history,
// rolling_model_cdt):
//   sqrtval = sqrt(R* delta), kn = 4/3 E* sqrtval, kt = 8 G* sqrtval,
//   gamma_n = -2 sqrt(5/6) beta sqrt(2 E* sqrtval m*), gamma_t = -2 sqrt(5/6) beta sqrt(8 G*
//   sqrtval m*) Fn = kn delta - gamma_n vn;   s <- (s + vt dt) projected on the tangent plane; Ft =
//   -kt s - gamma_t vt, or, if kt |s| > mu |Fn|, Ft = -mu |Fn| s/|s| and s <- the truncated spring.
#pragma once

#include <algorithm>
#include <cmath>

#include "silotwin/dem/engine.hpp"

namespace silotwin::dem::law {

// Accumulators of one thread for the tallies; combined in thread order (reproducible).
struct TallySums {
  double normal = 0, tangential = 0, sliding = 0, rolling = 0;                      // grain-grain
  double wall_normal = 0, wall_tangential = 0, wall_sliding = 0, wall_rolling = 0;  // grain-wall
  double elastic_normal = 0, elastic_tangential = 0;
  double work_moving_walls = 0;
  double stress[9] = {};
};

struct NoTally {
  static constexpr bool kOn = false;
  void dissipate_normal(double) {}
  void dissipate_tangential(double) {}
  void dissipate_sliding(double) {}
  void dissipate_rolling(double) {}
  void elastic(double, double) {}
};

// Adds the contact's energies to the grain-grain or the grain-wall accumulators.
template <bool kWall>
struct EnergyTally {
  static constexpr bool kOn = true;
  TallySums* sums;
  double dt;
  void dissipate_normal(double power) { (kWall ? sums->wall_normal : sums->normal) += power * dt; }
  void dissipate_tangential(double power) {
    (kWall ? sums->wall_tangential : sums->tangential) += power * dt;
  }
  void dissipate_sliding(double energy) { (kWall ? sums->wall_sliding : sums->sliding) += energy; }
  void dissipate_rolling(double power) {
    (kWall ? sums->wall_rolling : sums->rolling) += power * dt;
  }
  void elastic(double normal, double tangential) {
    sums->elastic_normal += normal;
    sums->elastic_tangential += tangential;
  }
};

struct NoRolling {
  template <class Tally>
  static void Apply(const ContactConstants&, double, double, const Vec3&, const Vec3&, Vec3&, Vec3&,
                    Tally&) {}
};

// Constant directional torque (LIGGGHTS rolling_model_cdt): |M_r| = mu_r kn delta R*, opposing the
// relative rotation, without its component along the normal (torsion).
struct CdtRolling {
  template <class Tally>
  static void Apply(const ContactConstants& c, double fn_elastic, double reff, const Vec3& en,
                    const Vec3& w_rel, Vec3& torque_i, Vec3& torque_j, Tally& tally) {
    const double len = Norm(w_rel);
    if (len > 0) {
      Vec3 m = w_rel * (c.rolling_friction * fn_elastic * reff / len);
      m -= Dot(m, en) * en;
      torque_i -= m;
      torque_j += m;
      tally.dissipate_rolling(Dot(m, w_rel));
    }
  }
};

// What a contact needs to know, filled alike by a grain pair and a grain-wall contact.
struct ContactKinematics {
  Vec3 en;        // unit normal, from the partner to grain i
  double deltan;  // overlap > 0
  double reff, meff;
  Vec3 vr;              // v_i - v_partner (centres)
  Vec3 w_sum;           // r_i w_i + r_j w_j (partner's r w for walls: 0)
  Vec3 w_rel;           // w_i - w_j (rolling)
  double arm_i, arm_j;  // lever arms for the tangential torque
};

struct ContactOutput {
  Vec3 force;  // on grain i (the partner gets -force)
  Vec3 torque_i, torque_j;
};

template <class Rolling, class Tally>
inline ContactOutput Interact(const ContactConstants& c, const ContactKinematics& k, Vec3& shear,
                              double dt_history, Tally& tally) {
  const Vec3& en = k.en;
  const double vn = Dot(k.vr, en);
  const Vec3 vt = k.vr - vn * en;
  const Vec3 vtr = vt + Cross(en, k.w_sum);  // relative velocity of the contact points
  const double sqrtval = std::sqrt(k.reff * k.deltan);
  const double kn = c.kn_coef * sqrtval;
  const double kt = c.kt_coef * sqrtval;
  const double damping_root = std::sqrt(sqrtval * k.meff);
  const double gamman = c.gn_coef * damping_root;
  const double gammat = c.gt_coef * damping_root;
  const double fn_elastic = kn * k.deltan;
  const double fn = fn_elastic - gamman * vn;

  Vec3 s = shear + vtr * dt_history;
  s -= Dot(s, en) * en;
  const double s2 = Norm2(s);
  const double ft_limit = c.friction * std::abs(fn);
  Vec3 ft;
  if (kt * kt * s2 > ft_limit * ft_limit) {  // Coulomb: the spring slips back to the limit
    const double s_len = std::sqrt(s2);
    const double ratio = ft_limit / (kt * s_len);
    ft = s * (-kt * ratio);
    if constexpr (Tally::kOn) tally.dissipate_sliding(ft_limit * s_len * (1.0 - ratio));
    s *= ratio;
  } else {
    ft = s * (-kt) - gammat * vtr;
    if constexpr (Tally::kOn) tally.dissipate_tangential(gammat * Norm2(vtr));
  }
  shear = s;
  if constexpr (Tally::kOn) {
    tally.dissipate_normal(gamman * vn * vn);
    tally.elastic(0.4 * kn * k.deltan * k.deltan, 0.5 * kt * Norm2(s));
  }
  ContactOutput out;
  out.force = fn * en + ft;
  const Vec3 tor = Cross(en, ft);
  out.torque_i = tor * (-k.arm_i);
  out.torque_j = tor * (-k.arm_j);
  Rolling::Apply(c, fn_elastic, k.reff, en, k.w_rel, out.torque_i, out.torque_j, tally);
  return out;
}

}  // namespace silotwin::dem::law
