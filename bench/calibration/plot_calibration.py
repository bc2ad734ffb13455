#!/usr/bin/python3
"""Calibration cost against parameter error (issue 8's study, calibration part).

  build-X/bin/calibration_bench --benchmark_out=calibration_bench.json --benchmark_out_format=json
  bench/calibration/plot_calibration.py calibration_bench.json [TWIN_POINT] -o calibration_study.png

TWIN_POINT (optional) is "replays,abs_error,std_error" of the real-twin synthetic-truth run
(bench/calibration/twin_truth.sh). Left: replays against the replay noise; right: the friction's
rms error and mean reported error against the replays, the twin point beside the toy's."""
import argparse
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

parser = argparse.ArgumentParser()
parser.add_argument("bench_json")
parser.add_argument("twin_point", nargs="?")
parser.add_argument("-o", "--output", default="calibration_study.png")
args = parser.parse_args()

rows = []
with open(args.bench_json) as f:
    for b in json.load(f)["benchmarks"]:
        noise = int(b["name"].split("/")[1])
        rows.append((noise, b["replays"], b["friction_rms_error"], b["friction_std_error"],
                     b["friction_pull_rms"]))
rows.sort()
noise = [r[0] for r in rows]
fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
left.plot(noise, [r[1] for r in rows], "o-")
left.set_xlabel("replay noise: relative sd of a Q sample (%)")
left.set_ylabel("replays per calibration (toy, 2 runs)")
left.set_xscale("log")
left.grid(True, alpha=0.3)
right.plot([r[1] for r in rows], [r[2] for r in rows], "o", label="toy: rms |friction - truth|")
right.plot([r[1] for r in rows], [r[3] for r in rows], "s", mfc="none",
           label="toy: mean reported sigma")
for r in rows:
    right.annotate(f"{r[0]} % noise, pull rms {r[4]:.2f}", (r[1], r[2]), fontsize=7,
                   textcoords="offset points", xytext=(4, 4))
if args.twin_point:
    replays, err, sigma = (float(x) for x in args.twin_point.split(","))
    right.plot([replays], [err], "r*", markersize=12, label="real twin: |friction - truth|")
    right.plot([replays], [sigma], "rx", markersize=10, label="real twin: reported sigma")
right.set_xlabel("replays per calibration")
right.set_ylabel("friction error")
right.set_yscale("log")
right.grid(True, alpha=0.3)
right.legend(fontsize=8)
fig.tight_layout()
fig.savefig(args.output, dpi=110)
print(f"wrote {args.output}")
