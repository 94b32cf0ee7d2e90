#!/usr/bin/env python3
"""The followers' offset from the leader, as a group and each alone, in in_process_trace's CSVs.

usage: python3 scripts/lossy_common_mode.py MISSION.toml TRACE.csv...

Each CSV is one flight written by `QF_TRACE_DIR=DIR cargo test --release --test lossy_sequence
in_process_trace -- --ignored --nocapture` (tests/lossy_sequence.rs): per control tick the
commander time, the mission time, the stage, then per vehicle (mission order) its true position
and velocity, the commander's predicted position and velocity, whether the separation filter
changed its command and whether a new setpoint reached it since the last tick, then the leader's
reference position. On the circle (formation stage, mission time >= 10 s), each follower's
offset from where its slot puts it relative to the leader's *true* position,
e_i = p_i - p_leader - offset_i, in the horizontal plane; the group's offset is the mean of the
e_i (what every follower shares), the individual one each e_i minus that mean. A pair's distance
is the slot spacing less what both take, so these are what eats a leader-follower pair's room.
Prints per file: the group's p50, p95 and max, and the individual p95 and max (cm).
"""
import csv
import math
import sys
import tomllib


def main() -> int:
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    with open(sys.argv[1], "rb") as f:
        mission = tomllib.load(f)
    vehicles = mission["vehicle"]
    leader_id = mission["formation"]["leader"]
    leader = next(k for k, v in enumerate(vehicles) if v["id"] == leader_id)
    offsets = [v["offset_m"] for v in vehicles]
    followers = [k for k in range(len(vehicles)) if k != leader]
    per = 14  # fields per vehicle in a row
    for path in sys.argv[2:]:
        group, alone = [], []
        with open(path) as f:
            for row in csv.reader(f):
                if row[2] != "formation" or float(row[1]) < 10.0:
                    continue
                pos = [[float(x) for x in row[3 + per * k : 6 + per * k]] for k in range(len(vehicles))]
                e = [[pos[k][i] - pos[leader][i] - offsets[k][i] for i in range(2)] for k in followers]
                mean = [sum(x[i] for x in e) / len(e) for i in range(2)]
                group.append(math.hypot(*mean))
                alone.append(max(math.hypot(x[0] - mean[0], x[1] - mean[1]) for x in e))
        if not group:
            print(f"{path}: no circle samples")
            continue
        group.sort()
        alone.sort()
        q = lambda v, p: v[round(p * (len(v) - 1))]
        print(
            f"{path}: group p50 {100 * q(group, 0.5):.1f} p95 {100 * q(group, 0.95):.1f} max {100 * group[-1]:.1f} cm;"
            f" individual p95 {100 * q(alone, 0.95):.1f} max {100 * alone[-1]:.1f} cm"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
