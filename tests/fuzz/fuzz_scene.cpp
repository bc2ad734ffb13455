// Fuzzes the scene-file loader with arbitrary text. The scene names its experiment file, which is
// read from the data_samples folder beside it (SILOTWIN_SOURCE_DIR), so both loaders are exercised.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "silotwin/core/error.hpp"
#include "silotwin/twin/scene.hpp"
#include "silotwin/twin/simulate.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const auto scene = silotwin::twin::ParseScene(
        text, "fuzz_scene.toml", std::string(SILOTWIN_SOURCE_DIR) + "/data_samples/scenes");
    if (!(silotwin::twin::SceneTimeStep(scene) > 0) ||
        !std::isfinite(scene.young_modulus_used_Pa()))
      __builtin_trap();  // an accepted scene must give a usable step and stiffness
  } catch (const silotwin::InputError&) {
  }
  return 0;
}
