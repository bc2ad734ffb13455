#!/usr/bin/env bash
# Synthetic truth on the real twin, end to end through the CLI: the twin "measures" the forced
# scene data_samples/scenes/calib_forced.toml at its truth (friction 0.5 for grains and walls alike,
# Y = 70 MPa) at two overweights (3.5 g and 7 g), three repeats each from other packings (fill
# seeds 11, 12 and 13), then `silotwin calibrate` fits friction and stiffness from friction 0.3 and
# a 3x stiffness, replaying each load (against its repeats' mean) from the scene's fill seed 1, 2
# replays at a time. The same calibration as tests/calibration/twin_truth_long_test.cpp (which
# asserts the issue's criteria).
#   bench/calibration/twin_truth.sh [BUILD_DIR] [WORK_DIR]
# SEEDS="11 12 13 14 15" measures five repeats per load instead (the measurement's part of the
# error falls as the square root of the repeats; the replays per point stay two).
# Prints the calibration's summary; the timings are in WORK_DIR/time.txt (wall and CPU seconds).
set -euo pipefail
here="$(cd "$(dirname "$0")/../.." && pwd)"
build="${1:-$here/build}"
work="${2:-$(mktemp -d /tmp/silotwin_twin_truth.XXXXXX)}"
silotwin="$build/bin/silotwin"
mkdir -p "$work"
cp "$here/data_samples/scenes/forced_experiment.toml" "$work/"
measured=()
for ow in 3.5 7; do
  for seed in ${SEEDS:-11 12 13}; do
    sed -e "s/^seed = 1$/seed = $seed/" -e "s/^overweight_g = .*/overweight_g = $ow/" \
      "$here/data_samples/scenes/calib_forced.toml" > "$work/truth_ow${ow}_s$seed.toml"
    grep -q "^seed = $seed$" "$work/truth_ow${ow}_s$seed.toml"
    "$silotwin" --quiet simulate "$work/truth_ow${ow}_s$seed.toml" \
      -o "$work/measured_ow${ow}_s$seed.h5" --packings "$work/packings" --no-energy-balance \
      > /dev/null
    measured+=("$work/measured_ow${ow}_s$seed.h5")
  done
done
/usr/bin/time -f "calibrate: %e s wall, %U s user, %S s system" -o "$work/time.txt" \
  "$silotwin" calibrate --measured "${measured[@]}" \
  --scene "$here/data_samples/scenes/calib_forced.toml" --fit friction,young \
  --bounds friction=0.1:1.0,young=50e6:7e8 --start friction=0.3,young=2.1e8 --jobs 2 \
  -o "$work/CALIB.h5"
cat "$work/time.txt"
echo "work folder: $work"
