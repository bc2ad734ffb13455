// Materials and the per-pair constants of the Hertz–Mindlin contact law (docs/engine.md, LIGGGHTS
// `model hertz tangential history`).
//
// A Material is what a user states (Young modulus, Poisson ratio, restitution, friction, rolling
// friction). The law works on a pair of materials: ContactConstants holds everything that depends
// only on the pair, folded so that a contact evaluates only what depends on its overlap:
//   kn = 4/3 E* sqrt(R* delta),  kt = 8 G* sqrt(R* delta),
//   gamma_n = -2 sqrt(5/6) beta sqrt(2 E* sqrt(R* delta) m*),  gamma_t the same with 8 G*,
//   beta = ln e / sqrt(ln^2 e + pi^2).
// Mixing: E* = 1/((1-nu1^2)/Y1 + (1-nu2^2)/Y2), G* = 1/(2(2-nu1)(1+nu1)/Y1 + 2(2-nu2)(1+nu2)/Y2);
// restitution, friction and rolling friction of two different materials default to the smaller of
// the two (the weaker surface governs), unless set explicitly for the pair with SetPair().
#pragma once

#include <cstddef>
#include <vector>

namespace silotwin::dem {

struct Material {
  double young_Pa = 70e6;
  double poisson = 0.25;
  double restitution = 0.95;      // 0 < e <= 1
  double friction = 0.5;          // Coulomb mu >= 0
  double rolling_friction = 0.0;  // CDT rolling resistance coefficient (used only by the CDT law)
};

// Validates a material; throws InputError naming `what` and the rule broken.
void ValidateMaterial(const Material& m, const char* what);

struct ContactConstants {
  double e_star = 0.0;  // effective Young modulus E*, Pa
  double g_star = 0.0;  // effective shear modulus G*, Pa
  double restitution = 1.0;
  double friction = 0.0;
  double rolling_friction = 0.0;
  double kn_coef = 0.0;  // 4/3 E*
  double kt_coef = 0.0;  // 8 G*
  double gn_coef = 0.0;  // -2 sqrt(5/6) beta sqrt(2 E*): gamma_n = gn_coef sqrt(sqrt(R* delta) m*)
  double gt_coef = 0.0;  // -2 sqrt(5/6) beta sqrt(8 G*)
};

ContactConstants MixMaterials(const Material& a, const Material& b);
// The same, with the pair's restitution, friction and rolling friction given explicitly.
ContactConstants MixMaterials(const Material& a, const Material& b, double restitution,
                              double friction, double rolling_friction);

// beta(e) = ln e / sqrt(ln^2 e + pi^2)  (0 for e = 1).
double DampingBeta(double restitution);

}  // namespace silotwin::dem
