#!/usr/bin/env python3
"""One docs/separation.md table row from a `quadform sweep` output folder.

Usage: scripts/sweep_row.py NAME DIR D
Columns: sweep; runs; closest approach over all runs (pair, time); runs below D; runs formed
to 5 cm; runs past a vehicle limit ({limit: vehicles}); peak tilt, deg; settling time p95 of
the formed runs, s; the worst-closest run's seed; unreachable runs; wall time.
"""
import csv
import json
import os
import sys
from collections import Counter

name, folder, d = sys.argv[1], sys.argv[2], float(sys.argv[3])
rows = list(csv.DictReader(open(os.path.join(folder, "sweep.csv"))))
summary = json.load(open(os.path.join(folder, "sweep-summary.json")))
closest = min(rows, key=lambda r: float(r["closest_m"]))
below = sum(float(r["closest_m"]) < d for r in rows)
formed = [float(r["settling_time_5cm_s"]) for r in rows if r["settling_time_5cm_s"]]
past = [r for r in rows if r["within_limits"] != "true"]
which = Counter(x.split(":")[1] for r in past for x in r["limits_exceeded"].split())
tilt = max(float(r["peak_tilt_deg"]) for r in rows)
formed.sort()
p95 = formed[max(0, -(-95 * len(formed) // 100) - 1)] if formed else float("nan")
print(
    f"| {name} | {len(rows)} | {float(closest['closest_m']):.3f} ({closest['closest_pair']} at "
    f"{float(closest['closest_t_s']):.2f} s) | {below} | {len(formed)}/{len(rows)} | {len(past)} "
    f"{dict(which)} | {tilt:.1f} | {p95:.2f} | {closest['seed']} | {summary.get('unreachable')} | "
    f"{summary.get('wall_time_s', 0):.0f} s |"
)
