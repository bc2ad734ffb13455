// The twin's random numbers: splitmix64, so that a fill's seed gives the same grains on every
// platform and standard library (std::uniform_real_distribution is not specified bit for bit).
#pragma once

#include <cstdint>

namespace silotwin::twin {

// The next number of the sequence `state`, in [0, 1).
inline double Uniform(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  z ^= z >> 31;
  return static_cast<double>(z >> 11) * 0x1.0p-53;
}

}  // namespace silotwin::twin
