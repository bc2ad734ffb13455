#!/usr/bin/env bash
# Synthetic truth on the real twin, end to end through the CLI: the twin "measures" the forced
# scene data_samples/scenes/calib_forced.toml at its truth (friction 0.5, Y = 70 MPa) from another
# packing (fill seed 2), then `silotwin calibrate` fits friction and stiffness from friction 0.3
# and a 3x stiffness with replays from the scene's own packing (seed 1), 2 replays at a time.
#   bench/calibration/twin_truth.sh [BUILD_DIR] [WORK_DIR]
# Prints the calibration's summary; the timings are in WORK_DIR/time.txt (wall and CPU seconds).
set -euo pipefail
here="$(cd "$(dirname "$0")/../.." && pwd)"
build="${1:-$here/build}"
work="${2:-$(mktemp -d /tmp/silotwin_twin_truth.XXXXXX)}"
silotwin="$build/bin/silotwin"
mkdir -p "$work"
cp "$here/data_samples/scenes/small_experiment.toml" "$work/"
sed 's/^seed = 1$/seed = 2/' "$here/data_samples/scenes/calib_forced.toml" > "$work/truth.toml"
grep -q '^seed = 2$' "$work/truth.toml"
"$silotwin" --quiet simulate "$work/truth.toml" -o "$work/measured.h5"
/usr/bin/time -f "calibrate: %e s wall, %U s user, %S s system" -o "$work/time.txt" \
  "$silotwin" calibrate --measured "$work/measured.h5" \
  --scene "$here/data_samples/scenes/calib_forced.toml" --fit friction,young \
  --bounds friction=0.1:1.0,young=7e6:1e9 --start friction=0.3,young=2.1e8 --jobs 2 \
  -o "$work/CALIB.h5"
cat "$work/time.txt"
echo "work folder: $work"
