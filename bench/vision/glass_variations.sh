#!/usr/bin/env bash
# Held-out variations of the real apparatus's look (`silotwin render --glass`), tracked by
# `silotwin track` and scored against the exact truth: one Markdown row each (bench/README.md).
#   bench/vision/glass_variations.sh [build/bin/silotwin] [scratch folder]
# ONLY=PATTERN (a shell glob on the names) runs some of them.
set -uo pipefail
cd "$(dirname "$0")/../.."
bin=${1:-build/bin/silotwin}
dir=${2:-/tmp/silotwin_glass_variations}
mkdir -p "$dir"
experiment() {  # $1 file, $2 [camera] keys besides fps: the reference apparatus, 150 mm fill
  sed -e 's/^fill_height_mm = .*/fill_height_mm = 150.0/' -e '/^mm_per_px\|^base_y_px/d' \
    data_samples/reference/experiment.toml > "$1"
  printf '%s\n' "$2" >> "$1"
}
keys640=$'mm_per_px = 0.45\nbase_y_px = 490.0'
keys1280=$'mm_per_px = 0.225\nbase_y_px = 980.0'
keys960=$'mm_per_px = 0.3\nbase_y_px = 735.0'
experiment "$dir/e640.toml" "$keys640"
experiment "$dir/e1280.toml" "$keys1280"
experiment "$dir/e960.toml" "$keys960"
experiment "$dir/eroll.toml" "$keys640"$'\nroll_deg = 1.5\nk1 = -0.03'
experiment "$dir/eblind.toml" ""
# name | experiment to render with | experiment to track with | output | render options
cases=(
  "glass_clean_640|e640|e640|mkv|--glass --ruler"
  "glass_h264_640|e640|e640|mp4|--glass --ruler --rod --noise 4 --codec h264"
  "glass_h264_1280|e1280|e1280|mp4|--glass --rod --noise 6 --codec h264 --size 1280x1024"
  "glass_png16_640|e640|e640|png16|--glass --ruler --noise 2 --codec png16"
  "glass_flicker_vignetting|e640|e640|mp4|--glass --ruler --noise 3 --codec h264 --flicker 0.05 --vignetting 0.3"
  "glass_motion_blur|e640|e640|mp4|--glass --ruler --noise 3 --codec h264 --exposure 0.8"
  "glass_defocus|e640|e640|mp4|--glass --ruler --noise 3 --codec h264 --blur 1.5"
  "glass_roll_distortion|eroll|eroll|mp4|--glass --ruler --noise 3 --codec h264"
  "glass_clamp|e640|e640|mp4|--glass --ruler --noise 3 --codec h264 --clamp"
  "glass_autoscale|e640|eblind|mp4|--glass --ruler --noise 3 --codec h264"
  "glass_rod_arm_in_view|e640|e640|mp4|--glass --rod --rod-arm-mm 120 --noise 3 --codec h264"
  # made after the tracker's second pass on issue 16 and never tuned on: another seed, size and
  # mix of effects
  "fresh_h264_960_seed7|e960|e960|mp4|--glass --ruler --rod --noise 5 --codec h264 --size 960x768 --flicker 0.03 --vignetting 0.2 --seed 7"
  "fresh_autoscale_1280_blur|e1280|eblind|mp4|--glass --rod --noise 4 --codec h264 --size 1280x1024 --exposure 0.5 --blur 1.0 --seed 11"
  # another clamp (lower, taller), seed and size: made after the static occluder's mask, and it
  # showed that the mask must be known while the video is read (the first pass was captured by
  # the clamp's edges); so it is no longer held out
  "clamp_960_seed5|e960|e960|mp4|--glass --ruler --rod --noise 4 --codec h264 --size 960x768 --clamp --clamp-z-mm 60 --clamp-height-mm 18 --seed 5"
  # made after the mask was counted while reading, each run once, 1280x1024 with flicker and
  # another seed: a thin clamp across the piston's path, and one over the bottom face in frame 0
  # (the faces are found in frame 0: this one exits 2, "no piston found", a known limit)
  "fresh_clamp_1280_seed9|e1280|e1280|mp4|--glass --rod --noise 5 --codec h264 --size 1280x1024 --flicker 0.03 --clamp --clamp-z-mm 110 --clamp-height-mm 8 --seed 9"
  "fresh_clamp_at_start_1280|e1280|e1280|mp4|--glass --rod --noise 5 --codec h264 --size 1280x1024 --flicker 0.03 --clamp --clamp-z-mm 150 --clamp-height-mm 8 --seed 9"
)
echo "| video | rms_px | max_px | bias_px | rms_h_mm | q_rel_rms | coverage | exit |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- |"
for c in "${cases[@]}"; do
  IFS='|' read -r name render_e track_e ext opts <<< "$c"
  [ -n "${ONLY:-}" ] && [[ "$name" != $ONLY ]] && continue
  out="$dir/$name.$ext"
  [ "$ext" = png16 ] && out="$dir/$name"
  # shellcheck disable=SC2086
  "$bin" -q render -e "$dir/$render_e.toml" --forced-rise 0.5 $opts -o "$out" \
    --truth "$dir/${name}_truth.csv" || continue
  "$bin" -q track "$out" -e "$dir/$track_e.toml" -o "$dir/$name.h5" --csv "$dir/$name.csv" \
    2> "$dir/$name.log"
  status=$?
  python3 bench/vision/score_run.py "$dir/${name}_truth.csv" "$dir/$name.csv" "$status"
done
