"""The formation error of a `quadform fly` flight, measured from its .tlog alone, with pymavlink.

Usage: tlog_formation.py FILE.tlog MISSION.toml [--json] [--rate-hz HZ] [--threshold-m M]

An independent check of what quadform reports in trajectory.csv and summary.json: nothing here
calls quadform. From the mission (Python's tomllib): the vehicles' ids and slots (`offset_m`, the
δ_i), `formation.leader`, and the leader trajectory's `kind`, `start_s` and `ramp_s`. From the .tlog
(pymavlink): every LOCAL_POSITION_NED by source system id, the vehicles' HEARTBEATs and
COMMAND_ACKs, and the commander's SET_ATTITUDE_TARGETs and COMMAND_LONGs.

Formation error (as docs/outputs.md and src/metrics.rs define it, re-implemented here): at one
instant, with ξ_i each vehicle's position and c = mean over all vehicles (leader included) of
ξ_j − δ_j, the largest ‖ξ_i − c − δ_i‖ over the followers. A non-finite position makes it NaN.

Time: the vehicles' own clock, `time_boot_ms` of LOCAL_POSITION_NED, on a grid (default 50 Hz)
from the start of form-up; at each grid instant every vehicle's position interpolated linearly
between its samples on either side (each vehicle's telemetry comes at its own phase, as PX4 SITL
instances' do), or its freshest sample where the next is over 100 ms later (an instant where some
vehicle's freshest sample is over 100 ms old is skipped and counted).

Start of form-up (t = 0): the commander starts its mission clock on the tick at which the last
vehicle's arming is confirmed (its COMMAND_ACK to MAV_CMD_COMPONENT_ARM_DISARM). In the .tlog that
is the first SET_ATTITUDE_TARGET recorded after every vehicle has both reported
MAV_MODE_FLAG_SAFETY_ARMED (128) in a HEARTBEAT and acknowledged the ARM command (when the log has
the ACKs): that tick's setpoints are the formation phase's first. t = 0 is the newest
LOCAL_POSITION_NED time_boot_ms received before that setpoint, i.e. the telemetry that first tick
flew on. The commander's phase clock is its own wall clock, so the two differ by the telemetry's
age at each tick (up to a telemetry period plus transport); `commander_clock_offset_ms` reports
that difference over every formation tick (vehicle time minus commander time since the first tick).

End: the first COMMAND_LONG MAV_CMD_NAV_LAND (21), which the commander sends when the formation
phase is over; the grid stops before the newest telemetry received by then.

Clocks: the embedded simulator (and PX4 SITL) gives every vehicle one clock. If the vehicles'
clocks disagree by more than 50 ms (judged by min(log time − time_boot_ms) per vehicle), each is
put on the grid from its own start-of-form-up sample instead, and `clock` says "per-vehicle".

Reported: the settling time (first t after which the error stays ≤ threshold, default 5 cm; null if
it never does), the p95 and max of the error while the leader flies its circle (t ≥ start_s +
ramp_s, up to landing; null for a fixed leader), the sample count. p95 is the linear-interpolation
percentile (numpy's default). Exit status 2, with a message on stderr, when the log or the mission
cannot be used (a vehicle missing, no arming, no NAV_LAND, a malformed file).
"""

import argparse
import bisect
import json
import math
import os
import sys

try:
    import tomllib
except ImportError:  # Python < 3.11
    print(f"tlog_formation: needs Python >= 3.11 for tomllib, this is {sys.version.split()[0]}", file=sys.stderr)
    sys.exit(2)

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED
CMD_ARM_DISARM = 400  # MAV_CMD_COMPONENT_ARM_DISARM
CMD_NAV_LAND = 21  # MAV_CMD_NAV_LAND
RESULT_ACCEPTED = 0  # MAV_RESULT_ACCEPTED
MAX_AGE_MS = 100  # a grid instant needs every vehicle's sample to be at most this old
SHARED_CLOCK_S = 0.05  # vehicles whose clock offsets agree this closely share one clock


class Unusable(Exception):
    """The log or the mission cannot be measured; the message says why."""


def load_mission(path):
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise Unusable(f"cannot read the mission {path}: {e}") from e
    try:
        vehicles = doc["vehicle"]
        ids = [int(v["id"]) for v in vehicles]
        offsets = {int(v["id"]): [float(x) for x in v.get("offset_m", [0.0, 0.0, 0.0])] for v in vehicles}
        leader = int(doc["formation"]["leader"])
        traj = doc["leader_trajectory"]
        kind = str(traj["kind"])
        start_s = float(traj.get("start_s", 0.0))
        ramp_s = float(traj.get("ramp_s", 0.0))
        name = str(doc["mission"]["name"])
    except (KeyError, TypeError, ValueError) as e:
        raise Unusable(f"{path}: not a quadform mission ({type(e).__name__}: {e})") from e
    if leader not in offsets:
        raise Unusable(f"{path}: the leader {leader} is not one of the vehicles {ids}")
    if any(len(o) != 3 for o in offsets.values()):
        raise Unusable(f"{path}: every offset_m needs three components")
    return {"name": name, "ids": sorted(ids), "offsets": offsets, "leader": leader, "kind": kind,
            "start_s": start_s, "ramp_s": ramp_s}


def read_tlog(path, ids):
    """One pass over the log, in record order: what the measurement needs."""
    wanted = set(ids)
    try:
        log = mavutil.mavlink_connection(path)
    except Exception as e:  # pymavlink raises many kinds on a file it cannot read
        raise Unusable(f"cannot open the log {path}: {type(e).__name__}: {e}") from e
    positions = {i: {} for i in ids}  # id -> {time_boot_ms: (x, y, z)} (duplicates collapse)
    newest = {}  # id -> newest time_boot_ms received so far
    clock = {}  # id -> min over its samples of (log time - time_boot_ms), s
    armed_hb = set()
    acked = set()
    saw_ack = False
    anchor = None  # (log time, {id: newest boot ms}) at the first formation setpoint
    ticks = []  # (log time, {id: newest boot ms}) at the first setpoint of every tick after the anchor
    land = None  # (log time, {id: newest boot ms}) at the first NAV_LAND
    last_target = None  # target of the last setpoint: the commander sends a tick's in id order
    types = ["LOCAL_POSITION_NED", "HEARTBEAT", "COMMAND_ACK", "COMMAND_LONG", "SET_ATTITUDE_TARGET"]
    try:
        while True:
            m = log.recv_match(type=types, blocking=False)
            if m is None:
                break
            typ = m.get_type()
            src = m.get_srcSystem()
            if typ == "LOCAL_POSITION_NED" and src in wanted and m.get_srcComponent() == 1:
                positions[src][m.time_boot_ms] = (m.x, m.y, m.z)
                newest[src] = max(newest.get(src, m.time_boot_ms), m.time_boot_ms)
                off = m._timestamp - m.time_boot_ms / 1000.0
                clock[src] = min(clock.get(src, off), off)
            elif typ == "HEARTBEAT" and src in wanted and m.get_srcComponent() == 1 and m.base_mode & ARMED:
                armed_hb.add(src)
            elif typ == "COMMAND_ACK" and src in wanted and m.command == CMD_ARM_DISARM:
                saw_ack = True
                if m.result == RESULT_ACCEPTED:
                    acked.add(src)
            elif typ == "COMMAND_LONG" and m.command == CMD_NAV_LAND and land is None and anchor is not None:
                land = (m._timestamp, dict(newest))
            elif typ == "SET_ATTITUDE_TARGET" and land is None:
                new_tick = last_target is None or m.target_system <= last_target
                last_target = m.target_system
                if anchor is None:
                    if armed_hb == wanted and (not saw_ack or acked == wanted):
                        anchor = (m._timestamp, dict(newest))
                        ticks.append(anchor)
                elif new_tick:
                    ticks.append((m._timestamp, dict(newest)))
    except Exception as e:
        raise Unusable(f"pymavlink could not read {path}: {type(e).__name__}: {e}") from e
    finally:
        log.close()
    missing = [i for i in ids if not positions[i]]
    if missing:
        raise Unusable(f"no LOCAL_POSITION_NED from vehicle(s) {missing} in {path}")
    if anchor is None:
        never = sorted(wanted - armed_hb)
        if never:
            raise Unusable(f"vehicle(s) {never} never reported armed (HEARTBEAT base_mode & 128) in {path}")
        if saw_ack and acked != wanted:
            raise Unusable(f"vehicle(s) {sorted(wanted - acked)} never accepted the ARM command in {path}")
        raise Unusable(f"no SET_ATTITUDE_TARGET after every vehicle armed in {path}")
    if any(i not in anchor[1] for i in ids):
        raise Unusable(f"no telemetry from vehicle(s) {[i for i in ids if i not in anchor[1]]} before form-up")
    if land is None:
        raise Unusable(f"no COMMAND_LONG MAV_CMD_NAV_LAND (21) after arming in {path}: the formation phase never ended")
    return positions, clock, anchor, ticks, land


def max_nan(values):
    """Largest value; NaN if any is NaN (a diverged vehicle must not look formed)."""
    worst = 0.0
    for v in values:
        if math.isnan(v) or math.isnan(worst):
            worst = math.nan
        else:
            worst = max(worst, v)
    return worst


def formation_error(positions, offsets, leader):
    """max over followers of ‖ξ_i − c − δ_i‖, c the mean of ξ_j − δ_j over all vehicles."""
    n = len(positions)
    c = [sum(positions[i][k] - offsets[i][k] for i in positions) / n for k in range(3)]
    return max_nan(
        math.sqrt(sum((positions[i][k] - c[k] - offsets[i][k]) ** 2 for k in range(3)))
        for i in positions
        if i != leader
    )


def percentile(values, q):
    """Linear interpolation between closest ranks (numpy's default), q in [0, 100]."""
    s = sorted(values)
    if not s:
        return None
    h = (len(s) - 1) * q / 100.0
    lo = math.floor(h)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (h - lo) * (s[hi] - s[lo])


def measure(tlog, mission, rate_hz=50.0, threshold_m=0.05):
    ids = mission["ids"]
    positions, clock, anchor, ticks, land = read_tlog(tlog, ids)
    spread = max(clock.values()) - min(clock.values())
    shared = spread <= SHARED_CLOCK_S
    # t = 0 on each vehicle's clock, and the end (exclusive), in ms.
    if shared:
        t0 = {i: max(anchor[1][i] for i in ids) for i in ids}
    else:
        t0 = {i: anchor[1][i] for i in ids}
    end_ms = min(land[1][i] - t0[i] for i in ids)
    period_ms = 1000.0 / rate_hz
    stamps = {i: sorted(positions[i]) for i in ids}
    times, errors = [], []
    skipped = 0
    k = 0
    while k * period_ms < end_ms:
        at = {}
        for i in ids:
            want = t0[i] + k * period_ms
            j = bisect.bisect_right(stamps[i], want + 1e-6) - 1
            if j < 0 or want - stamps[i][j] > MAX_AGE_MS:
                break
            a = stamps[i][j]
            at[i] = positions[i][a]
            # Between two samples: linear interpolation (the vehicles' telemetry comes at their
            # own phases, so the freshest sample of each is of a different instant).
            if j + 1 < len(stamps[i]) and want > a and stamps[i][j + 1] - a <= MAX_AGE_MS:
                b = stamps[i][j + 1]
                w = (want - a) / (b - a)
                pa, pb = positions[i][a], positions[i][b]
                at[i] = tuple(pa[c] + w * (pb[c] - pa[c]) for c in range(3))
        if len(at) == len(ids):
            times.append(k * period_ms / 1000.0)
            errors.append(formation_error(at, mission["offsets"], mission["leader"]))
        else:
            skipped += 1
        k += 1
    if not errors:
        raise Unusable(f"no instant between form-up and landing with every vehicle's position in {tlog}")

    last_above = max((n for n, e in enumerate(errors) if math.isnan(e) or e > threshold_m), default=None)
    if last_above is None:
        settling = 0.0
    elif last_above + 1 < len(errors):
        settling = times[last_above + 1]
    else:
        settling = None

    circle = None
    if mission["kind"] == "circle":
        from_s = mission["start_s"] + mission["ramp_s"]
        on = [e for t, e in zip(times, errors) if t >= from_s - 1e-9]
        if on:
            nan = any(math.isnan(e) for e in on)
            circle = {"from_s": from_s, "samples": len(on),
                      "p95_m": math.nan if nan else percentile(on, 95.0), "max_m": max_nan(on)}

    # Vehicle time minus commander time at every formation tick (how far t here is from the
    # commander's phase clock): both count from the first formation tick.
    ref = ids[0]
    offs = [((seen.get(ref, 0) - t0[ref]) / 1000.0 - (ts - anchor[0])) * 1000.0 for ts, seen in ticks]
    return {
        "tlog": tlog,
        "mission": mission["name"],
        "vehicles": ids,
        "leader": mission["leader"],
        "rate_hz": rate_hz,
        "threshold_m": threshold_m,
        "clock": "shared" if shared else "per-vehicle",
        "clock_spread_ms": spread * 1000.0,
        "formup_start_vehicle_time_ms": {str(i): t0[i] for i in ids},
        "formation_s": end_ms / 1000.0,
        "formation_ticks": len(ticks),
        "commander_clock_offset_ms": {"mean": sum(offs) / len(offs), "min": min(offs), "max": max(offs)},
        "samples": len(errors),
        "skipped": skipped,
        "settling_time_s": settling,
        "error_end_m": errors[-1],
        "max_error_m": max_nan(errors),
        "circle": circle,
        "t_s": times,
        "error_m": errors,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("tlog", help="the flight's .tlog (quadform fly --log)")
    p.add_argument("mission", help="the mission file it flew (TOML)")
    p.add_argument("--json", action="store_true", help="print one JSON object (with the series t_s, error_m)")
    p.add_argument("--rate-hz", type=float, default=50.0, help="grid rate on the vehicle clock, default 50")
    p.add_argument("--threshold-m", type=float, default=0.05, help="settling threshold, default 0.05 m")
    args = p.parse_args(argv)
    if not (args.rate_hz > 0 and math.isfinite(args.rate_hz)) or not args.threshold_m > 0:
        p.error("--rate-hz and --threshold-m must be positive")
    try:
        r = measure(args.tlog, load_mission(args.mission), args.rate_hz, args.threshold_m)
    except Unusable as e:
        print(f"tlog_formation: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(r))
        return 0

    def cm(v):
        return "n/a" if v is None else f"{v * 100:.2f} cm"

    settle = "never" if r["settling_time_s"] is None else f"{r['settling_time_s']:.2f} s"
    off = r["commander_clock_offset_ms"]
    print(f"{r['mission']}: {len(r['vehicles'])} vehicles, leader {r['leader']}, {r['clock']} clock; "
          f"{r['samples']} samples at {r['rate_hz']:g} Hz over {r['formation_s']:.2f} s of formation "
          f"({r['skipped']} skipped)")
    print(f"settled to {cm(r['threshold_m'])} {settle} after form-up start; error at the end {cm(r['error_end_m'])}")
    c = r["circle"]
    if c is not None:
        print(f"on the circle (t >= {c['from_s']:g} s, {c['samples']} samples): p95 {cm(c['p95_m'])}, "
              f"max {cm(c['max_m'])}")
    print(f"vehicle clock - commander clock over {r['formation_ticks']} ticks: mean {off['mean']:.1f} ms, "
          f"min {off['min']:.1f} ms, max {off['max']:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
