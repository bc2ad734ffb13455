#!/bin/bash
# Runs the LIGGGHTS anchor scene (bench/dem/liggghts/: 20 mm silo, 15,000 grains of 1 mm,
# mu = 0.5, rho = 2500, Y = 70 MPa, e = 0.95, dt = 2e-6 s) and writes what silotwin's tests compare with,
# without running LIGGGHTS themselves:
#   tests/twin/golden/liggghts_dis_D6.csv            unforced discharge through 6 mm, 0.3 s
#                                                    (t_s, n_in_silo, n_atoms_in_box every 250 steps)
#   data_samples/scenes/liggghts_packing_mu0.5.xyzr  the settled packing, "x y z r" in metres
# usage: bench/twin/liggghts_reference.sh [ANCHOR_DIR] [WORK_DIR]     (about 25 min on one core)
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
anchor=${1:-$repo/bench/dem/liggghts}
work=${2:-$repo/build-liggghts-reference}
mkdir -p "$work" && cd "$work"
cp "$anchor"/* . && chmod u+w ./*
cp "$repo/bench/twin/in.export_packing" .
mkdir -p meshes restart csv logs
python3 make_meshes.py 6
liggghts -in in.settle -var N 15000 -var mu 0.5 -var rho 2500 -var tag settle_mu0.5_rho2500 \
    -log logs/settle.log > logs/settle.out
liggghts -in in.discharge -var D 6 -var tag dis_D6 -var nseg 15 -log logs/dis_D6.log > /dev/null
liggghts -in in.export_packing -var rst settle_mu0.5_rho2500 -log logs/export.log > /dev/null
cp csv/dis_D6.csv "$repo/tests/twin/golden/liggghts_dis_D6.csv"
{
  echo "# LIGGGHTS 3.8 settled packing of the anchor scene (bench/dem/liggghts/in.settle: 15,000 grains,"
  echo "# d = 1 mm, rho = 2500, mu = 0.5, Ds = 20 mm, plug at z = 0), exported by bench/twin/liggghts_reference.sh"
  echo "# x y z r in metres"
  tail -n +10 csv/settle_mu0.5_rho2500.xyzr.dump | sed 's/ *$//'
} > "$repo/data_samples/scenes/liggghts_packing_mu0.5.xyzr"
grep -E "SETTLED|DISCHARGE END" logs/*.log | tail -2
