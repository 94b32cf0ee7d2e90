#!/usr/bin/env python3
"""pymavlink as the independent signing peer of a `quadform sim --signing-key` vehicle.

Run by tests/pymavlink_interop.rs (`pymavlink_checks_the_signatures_of_a_signing_vehicle`) with
the venv of tests/python/setup_venv.sh. Listens (pymavlink `udpin:`) on --offboard-port, where
vehicle 1 sends its offboard traffic, as system 255 component 190, with pymavlink's own MAVLink 2
signing (`setup_signing`) and the key given as 64 hex digits. Checks, in order:

  (c) with signing required and no unsigned message allowed, pymavlink accepts the vehicle's
      telemetry: every message is signed (`_signed`) and no signature is bad;
  (a) a pymavlink-signed COMMAND_LONG (REQUEST_MESSAGE AUTOPILOT_VERSION) is answered with a
      signed COMMAND_ACK ACCEPTED and the message;
  (d) the same signed frame sent again, byte for byte, is not answered (a replay);
  (b) unsigned COMMAND_LONGs (ARM, REQUEST_MESSAGE) from pymavlink are not answered; a signed
      one after them still is;
  (c) pymavlink with another key accepts nothing the vehicle sends.

Prints one `PASS: …` line with the figures and exits 0, or a `FAIL: …` line and exits 1.
"""

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 framing and messages

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402

from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("common")
mav = mavutil.mavlink

VEHICLE = 1
CMD_REQUEST_MESSAGE = mav.MAV_CMD_REQUEST_MESSAGE  # 512
CMD_ARM = mav.MAV_CMD_COMPONENT_ARM_DISARM  # 400
AUTOPILOT_VERSION = mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION  # 148


class Fail(Exception):
    """A check failed; the message is printed after `FAIL: `."""


def refuse_unsigned(_mav, _msg_id):
    return False


def receive(conn, seconds, pick=None):
    """Messages accepted (not BAD_DATA) from the vehicle within `seconds`; stops early at the
    first one `pick` returns true for."""
    out = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        m = conn.recv_match(blocking=True, timeout=0.05)
        if m is None or m.get_type() == "BAD_DATA" or m.get_srcSystem() != VEHICLE:
            continue
        out.append(m)
        if pick is not None and pick(m):
            break
    return out


def acks(msgs, command):
    return [m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == command]


def request_version(conn):
    """A REQUEST_MESSAGE(AUTOPILOT_VERSION) frame packed (and signed, if signing) by pymavlink."""
    msg = conn.mav.command_long_encode(VEHICLE, 1, CMD_REQUEST_MESSAGE, 0, AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    buf = msg.pack(conn.mav)
    conn.mav.seq = (conn.mav.seq + 1) % 256
    return buf


def run(args):
    key = bytes.fromhex(args.key_hex)
    wrong = bytes((b ^ 0x5A) for b in key)
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{args.offboard_port}", source_system=255, source_component=190, dialect="common"
    )
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=refuse_unsigned)
    figures = {}

    # (c) The vehicle's telemetry, with signatures required.
    msgs = receive(conn, 2.0)
    hbs = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    if not hbs:
        raise Fail(f"no HEARTBEAT accepted in 2 s with signing required (signing counters: {counters(conn)})")
    unsigned = [m.get_type() for m in msgs if not m._signed]
    if unsigned:
        raise Fail(f"{len(unsigned)} accepted messages not signed: {unsigned[:5]}")
    if conn.mav.signing.badsig_count or conn.mav.signing.reject_count:
        raise Fail(f"bad or rejected signatures on the vehicle's telemetry: {counters(conn)}")
    figures["telemetry_accepted_signed"] = len(msgs)
    figures["good_signatures"] = conn.mav.signing.goodsig_count

    # (a) A signed command is answered, signed.
    buf = request_version(conn)
    conn.write(buf)
    got = receive(conn, 2.0, lambda m: m.get_type() == "AUTOPILOT_VERSION")
    a = acks(got, CMD_REQUEST_MESSAGE)
    if not a or a[0].result != mav.MAV_RESULT_ACCEPTED or not a[0]._signed:
        raise Fail(f"no signed COMMAND_ACK ACCEPTED for a signed REQUEST_MESSAGE: {[str(m) for m in a]}")
    if not any(m.get_type() == "AUTOPILOT_VERSION" and m._signed for m in got):
        raise Fail("the requested AUTOPILOT_VERSION did not come, signed")

    # (d) The same bytes again: a replay.
    conn.write(buf)
    got = receive(conn, 1.0)
    if acks(got, CMD_REQUEST_MESSAGE):
        raise Fail("a byte-for-byte replay of a signed COMMAND_LONG was answered")

    # (b) Unsigned commands are ignored; signed ones still work after them.
    conn.mav.signing.sign_outgoing = False
    conn.mav.command_long_send(VEHICLE, 1, CMD_ARM, 0, 1, 0, 0, 0, 0, 0, 0)
    conn.write(request_version(conn))
    got = receive(conn, 1.0)
    if acks(got, CMD_ARM) or acks(got, CMD_REQUEST_MESSAGE):
        raise Fail("an unsigned COMMAND_LONG from pymavlink was answered")
    if any(m.get_type() == "HEARTBEAT" and m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED for m in got):
        raise Fail("the vehicle armed on an unsigned command")
    conn.mav.signing.sign_outgoing = True
    conn.write(request_version(conn))
    got = receive(conn, 2.0, lambda m: m.get_type() == "COMMAND_ACK")
    if not acks(got, CMD_REQUEST_MESSAGE):
        raise Fail("a signed COMMAND_LONG after the unsigned ones was not answered")

    # (c) With another key, pymavlink accepts nothing from the vehicle.
    bad_before = conn.mav.signing.badsig_count
    conn.setup_signing(wrong, sign_outgoing=False, allow_unsigned_callback=refuse_unsigned)
    got = receive(conn, 1.5)
    if got:
        raise Fail(f"pymavlink with another key accepted {len(got)} messages: {[m.get_type() for m in got[:5]]}")
    figures["wrong_key_bad_signatures"] = conn.mav.signing.badsig_count - bad_before
    if figures["wrong_key_bad_signatures"] == 0:
        raise Fail("pymavlink with another key saw no signed frames at all")
    figures["wrong_key_accepted"] = 0
    print("PASS: " + json.dumps(figures, sort_keys=True), flush=True)
    return 0


def counters(conn):
    s = conn.mav.signing
    return (
        f"sig {s.sig_count} good {s.goodsig_count} bad {s.badsig_count} "
        f"unsigned {s.unsigned_count} rejected {s.reject_count}"
    )


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--offboard-port", type=int, required=True, help="UDP port vehicle 1 sends offboard traffic to")
    p.add_argument("--key-hex", required=True, help="the signing key, 64 hex digits")
    args = p.parse_args(argv)
    try:
        return run(args)
    except Fail as e:
        print(f"FAIL: {e}", flush=True)
        return 1
    except Exception as e:  # a bug here or a message pymavlink could not handle
        traceback.print_exc()
        print(f"FAIL: internal error: {type(e).__name__}: {e}", flush=True)
        return 1


if __name__ == "__main__":
    sys.exit(main())
