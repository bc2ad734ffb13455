#!/usr/bin/python3
"""The tracker part of the run-time-against-error study (issue 8), from vision_track_benchmark's
vision_study.csv: Q error against the derivative's half window (adaptive shown at 0), one line per
video and tracker refinement, and piston_y_px error against tracking speed.

    /usr/bin/python3 bench/vision/plot_study.py /tmp/silotwin_bench/vision_study.csv \
        bench/vision/study.png
"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

rows = list(csv.DictReader(open(sys.argv[1])))
out = sys.argv[2] if len(sys.argv) > 2 else "study.png"
fig, (ax_q, ax_px) = plt.subplots(1, 2, figsize=(11, 4.2))
videos = sorted({(r["size"], r["noise"]) for r in rows}, key=lambda v: (v[0], float(v[1])))
colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
for i, (size, noise) in enumerate(videos):
    for passes, style in (("0", ":"), ("2", "--"), ("5", "-")):
        sel = [r for r in rows if r["size"] == size and r["noise"] == noise
               and r["refine_passes"] == passes]
        sel.sort(key=lambda r: int(r["half_window"]))
        if not sel:
            continue
        ax_q.plot([int(r["half_window"]) for r in sel], [100 * float(r["Q_rel_rms"]) for r in sel],
                  style, marker="o", color=colours[i % len(colours)],
                  label=f"{size}, noise {noise}, {passes} refinements" if passes == "5" else None)
        r = sel[0]
        ax_px.scatter(float(r["fps"]), float(r["px_rms"]), color=colours[i % len(colours)],
                      marker={"0": "v", "2": "s", "5": "o"}[passes])
ax_q.set_xlabel("derivative half window (frames; 0 = adaptive)")
ax_q.set_ylabel("Q RMS error over steady flow (%)")
ax_q.set_yscale("log")
ax_q.grid(True, which="both", alpha=0.3)
ax_q.legend(fontsize=7)
ax_q.set_title("Q(t) error: solid 5, dashed 2, dotted 0 refinements", fontsize=9)
ax_px.set_xlabel("tracking speed (frames/s, decode included)")
ax_px.set_ylabel("piston_y_px RMS error (px)")
ax_px.set_yscale("log")
ax_px.grid(True, which="both", alpha=0.3)
ax_px.set_title("position error vs speed: v 0, s 2, o 5 refinements", fontsize=9)
fig.tight_layout()
fig.savefig(out, dpi=110)
print(out)
