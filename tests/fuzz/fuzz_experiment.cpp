// Fuzzes the experiment-file loader with arbitrary text.
#include <cstddef>
#include <cstdint>
#include <string>

#include "silotwin/core/error.hpp"
#include "silotwin/core/experiment.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const silotwin::Experiment e = silotwin::ParseExperiment(text, "fuzz.toml");
    // An accepted file must give finite derived quantities.
    if (!(e.number_density_per_m3() > 0) || !(e.beverloo_flow_per_s() >= 0) ||
        !(e.piston_pressure_Pa() > 0))
      __builtin_trap();
  } catch (const silotwin::InputError&) {
  }
  return 0;
}
