// Fuzzes the `x y z r` packing importer (the text other DEM codes export).
#include <unistd.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include "silotwin/core/error.hpp"
#include "silotwin/dem/packing.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path kFile = std::filesystem::temp_directory_path() /
                                             ("fuzz_packing_" + std::to_string(getpid()) + ".xyzr");
  {
    std::ofstream out(kFile, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  try {
    for (const auto& s : silotwin::dem::ReadPacking(kFile))
      if (!(s.radius_m > 0) || !std::isfinite(s.position.x) || !std::isfinite(s.position.y) ||
          !std::isfinite(s.position.z))
        __builtin_trap();  // an accepted sphere must be finite with a positive radius
  } catch (const silotwin::InputError&) {
  }
  return 0;
}
