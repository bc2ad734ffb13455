#!/usr/bin/env bash
# Regenerates the sample videos of data_samples/unforced/ from DEM runs (see README.md here).
# Usage (from the repository root, after scripts/setup): data_samples/make_samples.sh
set -euo pipefail
cd "$(dirname "$0")/.."
st=build/bin/silotwin
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
d=data_samples/unforced
for seed in 1 2; do
  sed "s/^seed = 1/seed = $seed/" $d/scene.toml > "$work/scene_seed$seed.toml"
  cp $d/experiment.toml "$work/experiment.toml"
  $st simulate "$work/scene_seed$seed.toml" -o "$work/dem_seed$seed.h5" --packings "$work/packings"
  $st render -e $d/experiment.toml -t "$work/dem_seed$seed.h5" --codec h264 \
    --noise 4 --flicker 0.03 --roll-deg 0.6 --streaks 2 --clinging-grains 4 \
    --lead-in-s 0.4 --tail-s 0.4 --seed "$seed" \
    -o $d/video_$seed.mp4 --truth $d/truth_$seed.csv
done
