#!/usr/bin/env python3
"""pymavlink on one network of a several-network `quadform sim`: an ordinary MAVLink network.

Run by tests/pymavlink_interop.rs with the venv of tests/python/setup_venv.sh. Listens, as a
ground station (system 255, component 190), on one network's ground-station port (--port) and
checks that:
  - HEARTBEATs arrive from exactly the system ids --expect names (that network's own ids, which
    start at 1 on every network), each from its vehicle's own ground-station port on that
    network (--from-base + system id - 1), and from nothing else;
  - a PARAM_REQUEST_READ sent to the highest of those ids is answered by it, on that port.
Exits 0 after a `PASS:` line, 1 after a `FAIL:` line; the whole run is capped by --timeout.
"""

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported

import argparse  # noqa: E402
import socket  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("common")
mav = mavutil.mavlink


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--expect", required=True, help="comma-separated system ids")
    ap.add_argument("--from-base", type=int, required=True)
    ap.add_argument("--listen-s", type=float, default=4.0)
    ap.add_argument("--timeout", type=float, default=60.0)
    a = ap.parse_args()
    expect = sorted(int(x) for x in a.expect.split(","))
    # A plain UDP socket and pymavlink's own parser: each datagram's sender is known exactly.
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", a.port))
    sock.settimeout(0.5)
    parser = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    start = time.monotonic()
    seen = {}  # system id -> set of sender ports
    first_all = None

    def receive():
        try:
            data, addr = sock.recvfrom(65536)
        except socket.timeout:
            return []
        return [(m, addr) for m in (parser.parse_buffer(data) or [])]

    while time.monotonic() - start < a.timeout:
        for m, addr in receive():
            if m.get_type() == "HEARTBEAT":
                seen.setdefault(m.get_srcSystem(), set()).add(addr[1])
        if first_all is None and all(i in seen for i in expect):
            first_all = time.monotonic()
        if first_all is not None and time.monotonic() - first_all >= a.listen_s:
            break
    print(f"heartbeats on port {a.port}: " + ", ".join(f"system {k} from {sorted(v)}" for k, v in sorted(seen.items())))
    if sorted(seen) != expect:
        print(f"FAIL: heard system ids {sorted(seen)}, expected exactly {expect}")
        return 1
    for sysid, ports in seen.items():
        if ports != {a.from_base + sysid - 1}:
            print(f"FAIL: system {sysid} sent from ports {sorted(ports)}, expected {a.from_base + sysid - 1}")
            return 1
    target = expect[-1]
    to = ("127.0.0.1", a.from_base + target - 1)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        sock.sendto(parser.param_request_read_encode(target, 1, b"COM_OF_LOSS_T", -1).pack(parser), to)
        for m, addr in receive():
            if m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == target and addr == to:
                print(f"PASS: system ids {expect} on port {a.port}; system {target} answered {m.param_id} = {m.param_value}")
                return 0
    print(f"FAIL: system {target} did not answer PARAM_REQUEST_READ")
    return 1


if __name__ == "__main__":
    sys.exit(main())
