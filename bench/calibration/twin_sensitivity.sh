#!/usr/bin/env bash
# The real twin's sensitivity to friction and stiffness against its packing noise, before any fit:
# forced replays of a scene at friction x Young modulus points, overweights and fill seeds, two runs
# at a time (one thread each); prints the mean Q and bottom pressure over a column-height window.
#   bench/calibration/twin_sensitivity.sh BUILD_DIR WORK_DIR SCENE "OW..." "SEED..." "MU:Y ..."
#   [H_LOW_MM H_HIGH_MM]
# e.g. bench/calibration/twin_sensitivity.sh build /tmp/scan data_samples/scenes/calib_forced.toml \
#        "3.5 10.5" "1 2" "0.3:70e6 0.5:70e6 0.7:70e6 0.5:23.3e6 0.5:210e6"
set -euo pipefail
build="$1" work="$2" scene="$3" overweights="$4" seeds="$5" points="$6"
h_low="${7:-6}" h_high="${8:-14}"
silotwin="$build/bin/silotwin"
mkdir -p "$work"
cp "$(dirname "$scene")"/*experiment*.toml "$work/"
run_one() {  # mu Y ow seed
  local tag="mu$1_Y$2_ow$3_s$4" f="$work/mu$1_Y$2_ow$3_s$4"
  sed -e "s/^friction = .*/friction = $1/" -e "s/^young_modulus_Pa = .*/young_modulus_Pa = $2/" \
      -e "s/^overweight_g = .*/overweight_g = $3/" -e "s/^seed = .*/seed = $4/" "$scene" > "$f.toml"
  /usr/bin/time -f "%U" -o "$f.cpu" "$silotwin" --quiet simulate "$f.toml" -o "$f.h5" \
    --no-energy-balance \
    --csv "$f.csv" --packings "$work/packings" > "$f.log" 2>&1 || echo "$tag failed" >&2
}
jobs_running=0
for p in $points; do for ow in $overweights; do for seed in $seeds; do
  run_one "${p%%:*}" "${p##*:}" "$ow" "$seed" &
  jobs_running=$((jobs_running + 1))
  if [ "$jobs_running" -ge 2 ]; then wait -n; jobs_running=$((jobs_running - 1)); fi
done; done; done
wait
printf "%-8s %-9s %-6s %-4s %9s %11s %7s\n" friction Y_Pa ow_g seed Q_per_s P_bottom_Pa cpu_s
for p in $points; do for ow in $overweights; do for seed in $seeds; do
  f="$work/mu${p%%:*}_Y${p##*:}_ow${ow}_s${seed}"
  [ -f "$f.csv" ] || continue
  awk -F, -v lo="$h_low" -v hi="$h_high" -v mu="${p%%:*}" -v y="${p##*:}" -v ow="$ow" \
      -v seed="$seed" -v cpu="$(cat "$f.cpu" 2>/dev/null || echo nan)" '
    NR == 1 { for (i = 1; i <= NF; ++i) col[$i] = i; next }
    /^#/ { next }
    $col["h_mm"] >= lo && $col["h_mm"] <= hi { q += $col["Q_per_s"]; p += $col["P_bottom_Pa"]; n++ }
    END { printf "%-8s %-9s %-6s %-4s %9.1f %11.1f %7s\n", mu, y, ow, seed, q / n, p / n, cpu }' \
    "$f.csv"
done; done; done
