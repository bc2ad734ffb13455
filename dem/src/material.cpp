#include "silotwin/dem/material.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include <fmt/format.h>

#include "silotwin/core/error.hpp"

namespace silotwin::dem {

void ValidateMaterial(const Material& m, const char* what) {
  auto fail = [&](const char* key, double value, const char* rule) {
    throw InputError(fmt::format("{}: {} = {}: {}", what, key, value, rule));
  };
  if (!std::isfinite(m.young_Pa) || m.young_Pa <= 0) fail("young_Pa", m.young_Pa, "must be > 0");
  if (!std::isfinite(m.poisson) || m.poisson <= -1.0 || m.poisson >= 0.5)
    fail("poisson", m.poisson, "must lie in (-1, 0.5)");
  if (!std::isfinite(m.restitution) || m.restitution <= 0 || m.restitution > 1)
    fail("restitution", m.restitution, "must lie in (0, 1]");
  if (!std::isfinite(m.friction) || m.friction < 0) fail("friction", m.friction, "must be >= 0");
  if (!std::isfinite(m.rolling_friction) || m.rolling_friction < 0)
    fail("rolling_friction", m.rolling_friction, "must be >= 0");
}

double DampingBeta(double restitution) {
  const double log_e = std::log(restitution);
  return log_e / std::sqrt(log_e * log_e + std::numbers::pi * std::numbers::pi);
}

ContactConstants MixMaterials(const Material& a, const Material& b, double restitution,
                              double friction, double rolling_friction) {
  ContactConstants c;
  c.e_star =
      1.0 / ((1 - a.poisson * a.poisson) / a.young_Pa + (1 - b.poisson * b.poisson) / b.young_Pa);
  c.g_star = 1.0 / (2 * (2 - a.poisson) * (1 + a.poisson) / a.young_Pa +
                    2 * (2 - b.poisson) * (1 + b.poisson) / b.young_Pa);
  c.restitution = restitution;
  c.friction = friction;
  c.rolling_friction = rolling_friction;
  const double beta = DampingBeta(restitution);
  const double sqrt_five_sixths = std::sqrt(5.0 / 6.0);
  c.kn_coef = 4.0 / 3.0 * c.e_star;
  c.kt_coef = 8.0 * c.g_star;
  c.gn_coef = -2.0 * sqrt_five_sixths * beta * std::sqrt(2.0 * c.e_star);
  c.gt_coef = -2.0 * sqrt_five_sixths * beta * std::sqrt(8.0 * c.g_star);
  return c;
}

ContactConstants MixMaterials(const Material& a, const Material& b) {
  return MixMaterials(a, b, std::min(a.restitution, b.restitution),
                      std::min(a.friction, b.friction),
                      std::min(a.rolling_friction, b.rolling_friction));
}

}  // namespace silotwin::dem
