#!/usr/bin/env python3
"""score_run.py TRUTH.csv MEASURED.csv [EXIT_STATUS] -- one Markdown row of the tracker's accuracy
against `silotwin render`'s exact truth: piston row RMS / max / bias (px), h RMS (mm), Q relative
RMS over the steady flow (frames with Q > 0 more than 0.4 s from its start and end), coverage
(frames with a finite piston row). The same metrics as the independent cases' scorer."""
import csv
import math
import sys


def rows(path):
    with open(path, newline='') as f:
        return list(csv.DictReader(f))


def main(truth_csv, measured_csv, status='0'):
    truth = {int(float(r['frame'])): r for r in rows(truth_csv)}
    try:
        measured = {int(float(r['frame'])): r for r in rows(measured_csv)}
    except OSError:
        measured = {}
    flowing = [float(r['t_s']) for r in truth.values() if float(r['Q_per_s']) > 0]
    t0, t1 = (min(flowing) + 0.4, max(flowing) - 0.4) if flowing else (0, -1)
    ey, eh, eq = [], [], []
    for k, t in truth.items():
        m = measured.get(k)
        if m is None or not math.isfinite(float(m['piston_y_px'])):
            continue
        ey.append(float(m['piston_y_px']) - float(t['piston_y_px']))
        eh.append(float(m['h_mm']) - float(t['h_mm']))
        q, qt = float(m['Q_per_s']), float(t['Q_per_s'])
        if t0 <= float(t['t_s']) <= t1 and qt > 0 and math.isfinite(q):
            eq.append((q - qt) / qt)
    rms = lambda e: math.sqrt(sum(x * x for x in e) / len(e)) if e else float('nan')
    name = measured_csv.rsplit('/', 1)[-1].replace('.csv', '')
    print(f'| {name} | {rms(ey):.4f} | {max(map(abs, ey)) if ey else float("nan"):.4f} | '
          f'{sum(ey) / len(ey) if ey else float("nan"):+.4f} | {rms(eh):.4f} | {rms(eq):.4f} | '
          f'{len(ey) / len(truth):.3f} | {status} |')


if __name__ == '__main__':
    main(*sys.argv[1:])
