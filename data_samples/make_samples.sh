#!/usr/bin/env bash
# Regenerates the sample videos of data_samples/unforced/ and data_samples/forced/ from DEM runs
# (see README.md here): each experiment's scene run with fill seeds 1 and 2, each run's h(t)
# rendered to an H.264 video with imperfections, and its exact truth written beside it.
# Usage (from the repository root, after scripts/setup): data_samples/make_samples.sh [unforced|forced]
set -euo pipefail
cd "$(dirname "$0")/.."
st=build/bin/silotwin
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for sample in "${@:-unforced forced}"; do
  for s in $sample; do
    d=data_samples/$s
    cp $d/experiment.toml "$work/experiment.toml"
    for seed in 1 2; do
      sed "s/^seed = 1/seed = $seed/" $d/scene.toml > "$work/${s}_seed$seed.toml"
      $st simulate "$work/${s}_seed$seed.toml" -o "$work/${s}_seed$seed.h5" --packings "$work/packings"
      # Imperfections: noise, flicker, a slight roll, reflection streaks, and on the unforced
      # (20 mm) tube grains clinging to the glass; the forced video also shows the overweight on
      # the piston (drawn from the experiment file's overweight_g). No clinging grains on the
      # 12 mm tube: there they cover the piston's edges and the tracker loses it (see README.md).
      clinging=4
      [ "$s" = forced ] && clinging=0
      $st render -e $d/experiment.toml -t "$work/${s}_seed$seed.h5" --codec h264 \
        --noise 4 --flicker 0.03 --roll-deg 0.6 --streaks 2 --clinging-grains $clinging \
        --lead-in-s 0.4 --tail-s 0.4 --seed "$seed" \
        -o $d/video_$seed.mp4 --truth $d/truth_$seed.csv
    done
  done
done
