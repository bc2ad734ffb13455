// The DEM engine's state (silotwin::dem::EngineState) in HDF5, for settled-packing checkpoints and
// resumable runs. Every field round-trips exactly (doubles as float64, integers as int64), so a
// restored engine continues bit-exactly.
#pragma once

#include "silotwin/core/hdf5.hpp"
#include "silotwin/dem/engine.hpp"

namespace silotwin::twin {

void WriteEngineState(const h5::Group& group, const dem::EngineState& state);
// InputError naming the group if a field is missing or inconsistent.
dem::EngineState ReadEngineState(const h5::Group& group);

}  // namespace silotwin::twin
