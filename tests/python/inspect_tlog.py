"""Inspect a quadform fly .tlog with pymavlink: print one JSON object with what a reviewer checks.

Usage: inspect_tlog.py FILE.tlog
"""
import json
import math
import os
import sys

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402


def main():
    log = mavutil.mavlink_connection(sys.argv[1])
    gcs_heartbeats = 0
    setpoints = {}
    bad = []
    while True:
        m = log.recv_match(blocking=False)
        if m is None:
            break
        t = m.get_type()
        if t == "HEARTBEAT" and m.get_srcSystem() == 255 and m.type == mavutil.mavlink.MAV_TYPE_GCS:
            gcs_heartbeats += 1
        elif t == "SET_ATTITUDE_TARGET":
            norm = math.sqrt(sum(q * q for q in m.q))
            if abs(norm - 1.0) > 1e-3 or not (0.0 <= m.thrust <= 1.0) or m.target_component != 1:
                bad.append([m.target_system, list(m.q), m.thrust, m.target_component])
            setpoints.setdefault(m.target_system, []).append(m._timestamp)
    rates = {}
    for sysid, stamps in setpoints.items():
        span = stamps[-1] - stamps[0]
        rates[str(sysid)] = (len(stamps) - 1) / span if span > 0 else 0.0
    print(json.dumps({"gcs_heartbeats": gcs_heartbeats, "bad_setpoints": bad[:5], "bad_count": len(bad),
                      "targets": sorted(setpoints), "rates_hz": rates}))


if __name__ == "__main__":
    main()
