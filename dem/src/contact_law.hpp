// The contact law as composed slots (private to the engine). Hertz normal force with restitution
// damping and the Mindlin tangential spring with history and Coulomb truncation are the core every
// scene uses; rolling resistance and the tallies are template slots whose empty versions compile to
// nothing, so a scene that does not use them pays no branch per contact.
//
// Formulas (docs/engine.md; LIGGGHTS 3.8 normal_model_hertz, tangential_model_history,
// rolling_model_cdt):
//   sqrtval = sqrt(R* delta), kn = 4/3 E* sqrtval, kt = 8 G* sqrtval,
//   gamma_n = -2 sqrt(5/6) beta sqrt(2 E* sqrtval m*), gamma_t = -2 sqrt(5/6) beta sqrt(8 G*
//   sqrtval m*) Fn = kn delta - gamma_n vn;   s <- (s + vt dt) projected on the tangent plane; Ft =
//   -kt s - gamma_t vt, or, if kt |s| > mu |Fn|, Ft = -mu |Fn| s/|s| and s <- the truncated spring.
//
// Tallies come in two variants. PowerTally (first order in dt) multiplies each contact's
// dissipative power at the mid-step velocities by dt. ExactTally takes every contact force's work
// over the step with the trapezoid rule on the contact's relative displacement, which is what
// velocity Verlet's kicks add up to exactly: for each grain
//   dE_kin - d(dt^2 |F|^2 / 8m) = 1/2 (F_n + F_{n+1}) . dx   (and the same for rotation),
// so with the force parts of the previous step kept per contact (ContactMemory), each dissipative
// part's work is known exactly and the energy balance closes to rounding plus the trapezoid rule's
// O(dt^2) error on the Hertz potential (see Tallies in engine.hpp for the definitions).
#pragma once

#include <algorithm>
#include <cmath>

#include "silotwin/dem/engine.hpp"

namespace silotwin::dem::law {

// Accumulators of one thread for the tallies; combined in thread order (reproducible).
struct TallySums {
  double normal = 0, tangential = 0, sliding = 0, rolling = 0, spring = 0;  // grain-grain
  double wall_normal = 0, wall_tangential = 0, wall_sliding = 0, wall_rolling = 0,
         wall_spring = 0;  // grain-wall
  double elastic_normal = 0, elastic_tangential = 0, wall_elastic_tangential = 0;
  double work_moving_walls = 0;
  double stress[9] = {};
};

// What the exact tally keeps of a contact's force from one step to the next (zero: no contact).
// Force on grain i (the first of the pair); the partner gets the opposite; the torques follow from
// the normal and the lever arms.
struct ContactMemory {
  Vec3 normal;                            // unit normal of the previous step (zero: no contact)
  double fn_elastic = 0, fn_damping = 0;  // normal force parts along `normal`
  Vec3 ft_spring, ft_damping;             // tangential parts (spring or Coulomb; damping)
  Vec3 rolling_torque;                    // CDT torque m (torque on i is -m)
  double spring_energy = 0;               // 1/2 kt |s|^2
  bool active() const { return Norm2(normal) > 0; }
};

struct NoTally {
  static constexpr bool kOn = false;
  static constexpr bool kExact = false;
  void dissipate_normal(double) {}
  void dissipate_tangential(double) {}
  void dissipate_sliding(double) {}
  void dissipate_rolling(double) {}
  void elastic(double, double) {}
};

// First-order tally: adds the contact's dissipative power times dt to the grain-grain or the
// grain-wall accumulators.
template <bool kWall>
struct EnergyTally {
  static constexpr bool kOn = true;
  static constexpr bool kExact = false;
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

// Exact tally: the trapezoid work of each force part over the step just taken. The relative
// displacement of the contact over the step is dt vr (centres, vr at the mid-step velocities the
// drift used) plus, at the contact point, dt (n x w_sum) (rotations, lever arms r_i and r_j). A
// force part F acting on i with normal n does the work dt [F_n . vr + F_t . (n x w_sum)] on the
// pair, where F_t is its tangential part; each step's work is the mean of the previous and the new
// force's, each with its own normal. `accumulate` is false on a set-up pass (forces of a state,
// no step taken): the pass only records the forces.
template <bool kWall>
struct ExactTally {
  static constexpr bool kOn = true;
  static constexpr bool kExact = true;
  TallySums* sums;
  double dt;
  bool accumulate = true;
  void dissipate_normal(double) {}
  void dissipate_tangential(double) {}
  void dissipate_rolling(double) {}
  void dissipate_sliding(double) {}
  void elastic(double normal, double tangential) {
    sums->elastic_normal += normal;
    (kWall ? sums->wall_elastic_tangential : sums->elastic_tangential) += tangential;
  }
  // The step's work of the remembered forces `old` and of the new ones `now` (zero for a contact
  // that ended), then `old` <- `now`. vtr: relative velocity of the contact points along the new
  // normal; vn: normal relative velocity along it; sliding: the new state is at the Coulomb limit.
  // The tangential force's work that the spring does not store is Coulomb sliding on a slipping
  // step and the spring's non-potential work on a sticking one.
  void step_work(ContactMemory& old, const ContactMemory& now, const Vec3& vr, const Vec3& w_sum,
                 const Vec3& w_rel, const Vec3& vtr, double vn, bool sliding) {
    if (accumulate) {
      const double h = 0.5 * dt;
      double damping_n = now.fn_damping * vn, damping_t = Dot(now.ft_damping, vtr);
      double spring = Dot(now.ft_spring, vtr), rolling = Dot(now.rolling_torque, w_rel);
      if (old.active()) {
        const double vn_old = Dot(vr, old.normal);
        const Vec3 vtr_old = vr + Cross(old.normal, w_sum);  // tangential forces: only their
        damping_n += old.fn_damping * vn_old;                // plane's part counts
        damping_t += Dot(old.ft_damping, vtr_old);
        spring += Dot(old.ft_spring, vtr_old);
        rolling += Dot(old.rolling_torque, w_rel);
      }
      (kWall ? sums->wall_normal : sums->normal) -= h * damping_n;
      (kWall ? sums->wall_tangential : sums->tangential) -= h * damping_t;
      const double unstored = -h * spring - (now.spring_energy - old.spring_energy);
      if (sliding)
        (kWall ? sums->wall_sliding : sums->sliding) += unstored;
      else
        (kWall ? sums->wall_spring : sums->spring) += unstored;
      (kWall ? sums->wall_rolling : sums->rolling) += h * rolling;
    }
    old = now;
  }
};

struct NoRolling {
  template <class Tally>
  static Vec3 Apply(const ContactConstants&, double, double, const Vec3&, const Vec3&, Vec3&, Vec3&,
                    Tally&) {
    return {};
  }
};

// Constant directional torque (LIGGGHTS rolling_model_cdt): |M_r| = mu_r kn delta R*, opposing the
// relative rotation, without its component along the normal (torsion).
struct CdtRolling {
  template <class Tally>
  // Returns the torque m (on i: -m, on j: +m).
  static Vec3 Apply(const ContactConstants& c, double fn_elastic, double reff, const Vec3& en,
                    const Vec3& w_rel, Vec3& torque_i, Vec3& torque_j, Tally& tally) {
    const double len = Norm(w_rel);
    if (len > 0) {
      Vec3 m = w_rel * (c.rolling_friction * fn_elastic * reff / len);
      m -= Dot(m, en) * en;
      torque_i -= m;
      torque_j += m;
      tally.dissipate_rolling(Dot(m, w_rel));
      return m;
    }
    return {};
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

// `memory`: the contact's remembered forces (exact tally only; may be null otherwise).
template <class Rolling, class Tally>
inline ContactOutput Interact(const ContactConstants& c, const ContactKinematics& k, Vec3& shear,
                              double dt_history, Tally& tally, ContactMemory* memory = nullptr) {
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
  Vec3 ft_spring, ft_damping;
  const bool sliding = kt * kt * s2 > ft_limit * ft_limit;
  if (sliding) {  // Coulomb: the spring slips back to the limit
    const double s_len = std::sqrt(s2);
    const double ratio = ft_limit / (kt * s_len);
    ft_spring = s * (-kt * ratio);
    if constexpr (Tally::kOn) tally.dissipate_sliding(ft_limit * s_len * (1.0 - ratio));
    s *= ratio;
  } else {
    ft_spring = s * (-kt);
    ft_damping = -gammat * vtr;
    if constexpr (Tally::kOn) tally.dissipate_tangential(gammat * Norm2(vtr));
  }
  shear = s;
  [[maybe_unused]] double spring_energy = 0;
  if constexpr (Tally::kOn) {
    spring_energy = 0.5 * kt * Norm2(s);
    tally.dissipate_normal(gamman * vn * vn);
    tally.elastic(0.4 * kn * k.deltan * k.deltan, spring_energy);
  }
  const Vec3 ft = ft_spring + ft_damping;
  ContactOutput out;
  out.force = fn * en + ft;
  const Vec3 tor = Cross(en, ft);
  out.torque_i = tor * (-k.arm_i);
  out.torque_j = tor * (-k.arm_j);
  [[maybe_unused]] const Vec3 rolling_torque =
      Rolling::Apply(c, fn_elastic, k.reff, en, k.w_rel, out.torque_i, out.torque_j, tally);
  if constexpr (Tally::kExact) {
    ContactMemory now;
    now.normal = en;
    now.fn_elastic = fn_elastic;
    now.fn_damping = -gamman * vn;
    now.ft_spring = ft_spring;
    now.ft_damping = ft_damping;
    now.rolling_torque = rolling_torque;
    now.spring_energy = spring_energy;
    tally.step_work(*memory, now, k.vr, k.w_sum, k.w_rel, vtr, vn, sliding);
  }
  return out;
}

// A contact that ended this step (no overlap now): the exact tally still owes the work of its
// previous force over the step.
template <class Tally>
inline void EndContact(const ContactKinematics& k, Tally& tally, ContactMemory* memory) {
  if constexpr (Tally::kExact) {
    if (memory->active())
      tally.step_work(*memory, ContactMemory{}, k.vr, k.w_sum, k.w_rel, {}, 0, false);
  }
}

}  // namespace silotwin::dem::law
