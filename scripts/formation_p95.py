#!/usr/bin/env python3
"""Formation error percentiles and peak tilt over time windows of a trajectory.csv.

    scripts/formation_p95.py DIR_OR_CSV [--window NAME:T0:T1 ...] [--vehicle-errors]

The formation error at a sample is the largest follower's ||xi_i - c - delta_i||, c the mean of
xi_j - delta_j over every vehicle (src/metrics.rs); the offsets and the leader come from the
summary.json beside trajectory.csv. Windows are [T0, T1) in the file's time, s; T1 may be
"end". Default windows: the hover 4-8 s and 6-8 s (the leader holds the circle's first point
until 8 s in mission/paper-udp.toml), the circle from 10 s to the end. The p95 is the nearest
rank (numpy's "inverted_cdf"). The centroid-to-leader distance ||c - xi_L|| (the consensus
centre's bias, src/metrics.rs) is given for each window too. Peak tilt is over every vehicle and
the whole file, degrees, from the attitude quaternion.
"""
import csv
import json
import math
import os
import sys


def load(path):
    csv_path = os.path.join(path, "trajectory.csv") if os.path.isdir(path) else path
    summary_path = os.path.join(os.path.dirname(csv_path), "summary.json")
    with open(summary_path) as f:
        summary = json.load(f)
    offsets = {int(k): v for k, v in summary["offsets"].items()}
    leader = int(summary["leader"])
    samples = {}
    with open(csv_path) as f:
        for row in csv.DictReader(f):
            t = round(float(row["t"]), 6)
            samples.setdefault(t, {})[int(row["id"])] = row
    return samples, offsets, leader


def error_at(rows, offsets, leader):
    ids = sorted(rows)
    if len(ids) != len(offsets):
        return None, {}, None
    centre = [0.0, 0.0, 0.0]
    for i in ids:
        for a, k in enumerate("xyz"):
            centre[a] += float(rows[i][k]) - offsets[i][a]
    centre = [c / len(ids) for c in centre]
    per = {}
    for i in ids:
        if i == leader:
            continue
        per[i] = math.sqrt(sum((float(rows[i][k]) - centre[a] - offsets[i][a]) ** 2 for a, k in enumerate("xyz")))
    lead = math.sqrt(sum((centre[a] - float(rows[leader][k]) + offsets[leader][a]) ** 2 for a, k in enumerate("xyz")))
    return max(per.values()), per, lead


def tilt_deg(row):
    qx, qy = float(row["qx"]), float(row["qy"])
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy)))))


def nearest_rank(values, p):
    v = sorted(values)
    if not v:
        return float("nan")
    return v[max(0, math.ceil(p * len(v)) - 1)]


def main(argv):
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    path, windows, per_vehicle = argv[0], [], False
    rest = argv[1:]
    while rest:
        a = rest.pop(0)
        if a == "--window":
            name, t0, t1 = rest.pop(0).split(":")
            windows.append((name, float(t0), math.inf if t1 == "end" else float(t1)))
        elif a == "--vehicle-errors":
            per_vehicle = True
        else:
            print(f"unknown argument {a}", file=sys.stderr)
            return 2
    if not windows:
        windows = [("hover 4-8 s", 4.0, 8.0), ("hover 6-8 s", 6.0, 8.0), ("circle 10 s-end", 10.0, math.inf)]
    samples, offsets, leader = load(path)
    series = []
    for t in sorted(samples):
        e, per, lead = error_at(samples[t], offsets, leader)
        if e is not None:
            series.append((t, e, per, lead))
    for name, t0, t1 in windows:
        vals = [e for t, e, _, _ in series if t0 <= t < t1]
        lead = [c for t, _, _, c in series if t0 <= t < t1]
        print(
            f"{name}: p95 {100 * nearest_rank(vals, 0.95):.2f} cm, max {100 * max(vals, default=float('nan')):.2f} cm"
            f" ({len(vals)} samples); centroid to leader p95 {100 * nearest_rank(lead, 0.95):.2f} cm"
        )
    tilt = max(tilt_deg(r) for rows in samples.values() for r in rows.values())
    print(f"peak tilt: {tilt:.1f} deg")
    if per_vehicle:
        for t, e, per, _ in series:
            if windows[0][1] <= t < windows[0][2]:
                print(f"{t:.3f} " + " ".join(f"{i}:{100 * v:.2f}" for i, v in sorted(per.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
