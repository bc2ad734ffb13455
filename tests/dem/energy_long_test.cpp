// The energy-drift run: e = 1, no friction, 343 grains in a closed box, 1e5 steps at the
// default step (label long; the 1e4-step version runs in silotwin_dem_tests).
#include <gtest/gtest.h>

#include "test_scenes.hpp"

namespace silotwin::dem {
namespace {

TEST(EnergyLong, ElasticFrictionlessGasConservesEnergyOver1e5Steps) {
  testing::CheckEnergyDrift(100000, 5e-3);
}

}  // namespace
}  // namespace silotwin::dem
