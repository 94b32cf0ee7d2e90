#!/usr/bin/env python3
"""MAVProxy, the ground station, against one vehicle of `quadform sim --autopilot px4|ardupilot`.

Run by tests/mavproxy_interop.rs with the venv of `tests/python/setup_venv.sh mavproxy` (MAVProxy
1.8.75, pinned in requirements-mavproxy.txt). MAVProxy runs as it does on a desk, on a pty that
pexpect types into and reads (`mavproxy.py --master=udpin:127.0.0.1:GCS_PORT`, where the
vehicle's ground-station link sends), with HOME and its working directory in --workdir and
PR_SET_PDEATHSIG, so it dies with this script however the script ends.

A second, independent witness: a pymavlink listener on --offboard-port (where the vehicle's
offboard link sends) that records every HEARTBEAT and GLOBAL_POSITION_INT and reads parameters
itself, so MAVProxy's figures are checked against the vehicle's own.

--stack px4: the parameter download (first HEARTBEAT to "Received N parameters", N the
vehicle's param_count) under --max-param-s; `param show COM_OBL_RC_ACT` is the vehicle's integer
(PX4's byte-wise INT32) before and after `param set COM_OBL_RC_ACT 4`; `param set
SYS_FAILURE_EN 1`, `param fetch`, `param show` give 1, and the vehicle holds 1.

--stack ardupilot: MAVProxy shows ArduCopter's mode names (STABILIZE at boot); `mode guided`,
`arm throttle`, `takeoff 3`; the vehicle climbs to 3 m and holds (the listener's
GLOBAL_POSITION_INT and MAVProxy's `status GLOBAL_POSITION_INT` agree); `mode land`; on the
ground and DISARMED, as ArduPilot SITL does.

Exits 0 after a `PASS:` line, 1 after a `FAIL:` line.
"""

import os

os.environ["MAVLINK20"] = "1"

import argparse  # noqa: E402
import ctypes  # noqa: E402
import re  # noqa: E402
import signal  # noqa: E402
import struct  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from importlib.metadata import version  # noqa: E402

import pexpect  # noqa: E402
from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("common")
mav = mavutil.mavlink

VEHICLE = 1
ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED
LISTENER_SYSID = 254  # not MAVProxy's 255: ArduPilot's GCS failsafe listens for SYSID_MYGCS = 255
COPTER_STABILIZE, COPTER_GUIDED, COPTER_LAND = 0, 4, 9
# MAVProxy's modules without those that import numpy or PIL (terrain, adsb), which the pinned,
# headless venv does not have.
MODULES = "log,signing,wp,rally,fence,ftp,param,relay,tuneopt,arm,mode,calibration,rc,auxopt,misc,cmdlong,battery,output,layout"

T0 = time.monotonic()


class Fail(Exception):
    pass


def log(msg):
    print(f"[{time.monotonic() - T0:6.2f} s] {msg}", flush=True)


def die_with_parent():
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


class Listener(threading.Thread):
    """pymavlink on the vehicle's offboard link: the vehicle's own HEARTBEATs, positions, params."""

    def __init__(self, port):
        super().__init__(name="listener", daemon=True)
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=LISTENER_SYSID, source_component=190, dialect="common"
        )
        self.lock = threading.RLock()  # wait()'s predicates call the locking getters
        self.halt = threading.Event()
        self.hb = None
        self.pos = None  # GLOBAL_POSITION_INT
        self.params = {}  # name -> PARAM_VALUE
        self.param_count = None
        self.max_rel_alt_m = float("-inf")

    def run(self):
        while not self.halt.is_set():
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None or m.get_srcSystem() != VEHICLE or m.get_srcComponent() != 1:
                continue
            t = m.get_type()
            with self.lock:
                if t == "HEARTBEAT":
                    self.hb = m
                elif t == "GLOBAL_POSITION_INT":
                    self.pos = m
                    self.max_rel_alt_m = max(self.max_rel_alt_m, m.relative_alt / 1000.0)
                elif t == "PARAM_VALUE":
                    self.params[m.param_id] = m
                    self.param_count = m.param_count

    def wait(self, what, pred, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                v = pred(self)
            if v:
                return v
            time.sleep(0.02)
        raise Fail(f"listener: timed out after {timeout} s waiting for {what}")

    def read_param(self, name, timeout=3.0):
        """The vehicle's PARAM_VALUE for name, asked for now (PARAM_REQUEST_READ by name)."""
        with self.lock:
            self.params.pop(name, None)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.conn.mav.param_request_read_send(VEHICLE, 1, name.encode(), -1)
            try:
                return self.wait(f"PARAM_VALUE {name}", lambda s: s.params.get(name), 0.5)
            except Fail:
                pass
        raise Fail(f"listener: no PARAM_VALUE for {name} within {timeout} s")

    def rel_alt_m(self):
        with self.lock:
            return None if self.pos is None else self.pos.relative_alt / 1000.0

    def armed(self):
        with self.lock:
            return None if self.hb is None else bool(self.hb.base_mode & ARMED)

    def stop(self):
        self.halt.set()
        self.join(timeout=2)
        self.conn.close()


def bytewise_int(p):
    """An INT32 PARAM_VALUE as PX4 encodes it: the integer's bytes in the float's place."""
    return struct.unpack("<i", struct.pack("<f", p.param_value))[0]


class Proxy:
    """MAVProxy on a pty: send commands, wait for its lines (timestamps of each match)."""

    def __init__(self, args):
        exe = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
        argv = [
            f"--master=udpin:127.0.0.1:{args.gcs_port}",
            "--source-system=255",
            f"--default-modules={MODULES}",
            f"--state-basedir={args.workdir}",
        ]
        env = {
            "HOME": args.workdir,
            "PATH": os.path.dirname(sys.executable) + ":/usr/bin:/bin",
            "TERM": "dumb",
            "MAVLINK20": "1",
            "PYTHONUNBUFFERED": "1",
            "PYTHONDONTWRITEBYTECODE": "1",
        }
        log(f"spawn mavproxy.py {' '.join(argv)}")
        self.t_spawn = time.monotonic()
        self.child = pexpect.spawn(
            sys.executable,
            [exe] + argv,
            cwd=args.workdir,
            env=env,
            encoding="utf-8",
            codec_errors="replace",
            timeout=10,
            dimensions=(50, 250),
            preexec_fn=die_with_parent,
        )
        self.transcript = open(os.path.join(args.workdir, "mavproxy-transcript.txt"), "w")
        self.child.logfile_read = self.transcript

    def expect(self, pattern, timeout, what):
        try:
            self.child.expect(pattern, timeout=timeout)
        except pexpect.TIMEOUT:
            raise Fail(f"MAVProxy: no {what} ({pattern!r}) within {timeout} s; last output: {self.tail()!r}") from None
        except pexpect.EOF:
            raise Fail(f"MAVProxy exited while waiting for {what}; last output: {self.tail()!r}") from None
        return self.child.match, time.monotonic()

    def transcript_text(self):
        self.transcript.flush()
        with open(self.transcript.name) as f:
            return f.read()

    def tail(self):
        before = self.child.before or ""
        return before[-600:]

    def send(self, line):
        """Type a command and read past its echo, so that later matches are MAVProxy's answer."""
        log(f"MAVProxy> {line}")
        self.child.sendline(line)
        self.expect(re.escape(line) + r"\r?\n", 5, f"the echo of '{line}'")

    def close(self):
        try:
            if self.child.isalive():
                self.child.sendeof()  # end of input: MAVProxy's way out ('exit' needs requireexit)
                self.child.expect(pexpect.EOF, timeout=3)
        except (pexpect.TIMEOUT, pexpect.EOF, OSError):
            pass
        finally:
            self.child.close(force=True)
            self.transcript.close()


def connect(proxy, listener, max_param_s):
    """MAVProxy's connect and parameter download; the seconds from first HEARTBEAT to done."""
    _, t_detect = proxy.expect(r"Detected vehicle 1:1 on link", 15, "vehicle detection")
    m, t_params = proxy.expect(r"Received (\d+) parameters( \(ftp\))?", 15, "parameter download")
    n = int(m.group(1))
    via_ftp = m.group(2) is not None
    download_s = t_params - t_detect
    log(f"Received {n} parameters{' (ftp)' if via_ftp else ''}: {download_s:.2f} s after the first HEARTBEAT, "
        f"{t_params - proxy.t_spawn:.2f} s after spawn")
    listener.read_param("SYS_FAILURE_EN" if listener.stack == "px4" else "FS_GCS_ENABLE")
    if n != listener.param_count:
        raise Fail(f"MAVProxy received {n} parameters; the vehicle's param_count is {listener.param_count}")
    if download_s > max_param_s:
        raise Fail(f"parameter download took {download_s:.2f} s, more than {max_param_s} s")
    return n, download_s, t_params - proxy.t_spawn


def prompt_and_modes(proxy):
    """`mode`: the mode in MAVProxy's prompt (printed before the answer) and its list of modes."""
    proxy.send("mode")
    m, _ = proxy.expect(r"(\w+)> Available modes: ([^\r\n]+)\r?\n", 5, "the prompt and the mode list")
    return m.group(1), [x.strip() for x in m.group(2).split(",")]


def show(proxy, name):
    proxy.send(f"param show {name}")
    m, _ = proxy.expect(rf"{name}[ \t]+(-?\d+(?:\.\d+)?)[ \t]*\r?\n", 5, f"param show {name}")
    return m.group(1)


def run_px4(args, proxy, listener):
    n, download_s, spawn_s = connect(proxy, listener, args.max_param_s)
    prompt, modes = prompt_and_modes(proxy)
    log(f"prompt {prompt}>, modes {', '.join(modes)}")
    if prompt != "POSCTL" or "OFFBOARD" not in modes:
        raise Fail(f"MAVProxy's prompt says {prompt}, modes {modes}: PX4's POSCTL (boot mode) and OFFBOARD expected")

    shown = show(proxy, "COM_OBL_RC_ACT")
    vehicle = bytewise_int(listener.read_param("COM_OBL_RC_ACT"))
    log(f"param show COM_OBL_RC_ACT: {shown}; the vehicle's (byte-wise INT32): {vehicle}")
    if shown != str(vehicle) or vehicle != 0:
        raise Fail(f"COM_OBL_RC_ACT: MAVProxy shows {shown}, the vehicle holds {vehicle} (PX4's default 0)")

    proxy.send("param set COM_OBL_RC_ACT 4")
    time.sleep(0.5)
    shown4 = show(proxy, "COM_OBL_RC_ACT")
    p = listener.read_param("COM_OBL_RC_ACT")
    vehicle4 = bytewise_int(p)
    log(f"after param set COM_OBL_RC_ACT 4: shown {shown4}, vehicle {vehicle4} (param_type {p.param_type}, "
        f"param_value as sent {p.param_value!r})")
    if shown4 != "4" or vehicle4 != 4 or p.param_type != mav.MAV_PARAM_TYPE_INT32:
        raise Fail(f"COM_OBL_RC_ACT after set 4: MAVProxy shows {shown4}, the vehicle holds {vehicle4}, "
                   f"type {p.param_type}")

    before = bytewise_int(listener.read_param("SYS_FAILURE_EN"))
    proxy.send("param set SYS_FAILURE_EN 1")
    time.sleep(0.5)
    proxy.send("param fetch SYS_FAILURE_EN")
    m, _ = proxy.expect(r"SYS_FAILURE_EN = (\S+)\r?\n", 5, "the fetched SYS_FAILURE_EN")
    fetched = m.group(1)
    shown_fe = show(proxy, "SYS_FAILURE_EN")
    vehicle_fe = bytewise_int(listener.read_param("SYS_FAILURE_EN"))
    log(f"SYS_FAILURE_EN: {before} before; after param set 1: fetched {fetched}, shown {shown_fe}, vehicle {vehicle_fe}")
    if before != 0 or fetched != "1" or shown_fe != "1" or vehicle_fe != 1:
        raise Fail(f"SYS_FAILURE_EN: before {before}, fetched {fetched}, shown {shown_fe}, vehicle {vehicle_fe}")
    return (f"px4: {n} parameters in {download_s:.2f} s from the first HEARTBEAT ({spawn_s:.2f} s from spawn, "
            f"PARAM_REQUEST_LIST after the FTP NAK); COM_OBL_RC_ACT {shown} then {shown4}; SYS_FAILURE_EN {fetched}")


def run_ardupilot(args, proxy, listener):
    n, download_s, spawn_s = connect(proxy, listener, args.max_param_s)
    hb = listener.wait("a HEARTBEAT", lambda s: s.hb, 3)
    if hb.autopilot != mav.MAV_AUTOPILOT_ARDUPILOTMEGA or hb.custom_mode != COPTER_STABILIZE:
        raise Fail(f"boot HEARTBEAT: autopilot {hb.autopilot}, custom_mode {hb.custom_mode}; ArduCopter STABILIZE expected")
    prompt, modes = prompt_and_modes(proxy)
    log(f"prompt {prompt}>, modes {', '.join(modes)}")
    if prompt != "STABILIZE":
        raise Fail(f"MAVProxy's prompt says {prompt}, not ArduCopter's boot mode STABILIZE")
    for want in ("STABILIZE", "GUIDED", "LOITER", "RTL", "LAND", "POSHOLD", "BRAKE"):
        if want not in modes:
            raise Fail(f"MAVProxy's mode list has no {want}: {modes}")

    proxy.send("mode guided")
    proxy.expect(r"Mode GUIDED", 5, "Mode GUIDED")
    listener.wait("custom_mode GUIDED (4)", lambda s: s.hb and s.hb.custom_mode == COPTER_GUIDED, 3)
    proxy.send("arm throttle")
    proxy.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 5, "the arm ACK")
    proxy.expect(r"\bARMED", 5, "ARMED")
    listener.wait("armed", lambda s: s.armed(), 3)
    proxy.send("takeoff 3")
    proxy.expect(r"NAV_TAKEOFF: ACCEPTED", 5, "the takeoff ACK")
    t_takeoff = time.monotonic()
    listener.wait("2.9 m above home", lambda s: s.rel_alt_m() is not None and s.rel_alt_m() >= 2.9, 15)
    climb_s = time.monotonic() - t_takeoff
    time.sleep(2.0)
    held = listener.rel_alt_m()
    peak = listener.max_rel_alt_m
    proxy.send("status GLOBAL_POSITION_INT")
    m, _ = proxy.expect(r"GLOBAL_POSITION_INT \{[^}]*relative_alt : (-?\d+),", 5, "status GLOBAL_POSITION_INT")
    shown_alt = int(m.group(1)) / 1000.0
    hb = listener.wait("a HEARTBEAT", lambda s: s.hb, 1)
    log(f"takeoff 3: 2.9 m after {climb_s:.2f} s, peak {peak:.2f} m, {held:.2f} m 2 s later; MAVProxy's "
        f"relative_alt {shown_alt:.2f} m; mode {hb.custom_mode}")
    if abs(held - 3.0) > 0.3 or peak > 3.5 or abs(shown_alt - held) > 0.3:
        raise Fail(f"takeoff 3: held {held:.2f} m (peak {peak:.2f}), MAVProxy shows {shown_alt:.2f} m")
    if hb.custom_mode != COPTER_GUIDED or not hb.base_mode & ARMED:
        raise Fail(f"after the takeoff: custom_mode {hb.custom_mode}, base_mode 0x{hb.base_mode:02x}; GUIDED, armed expected")

    proxy.send("mode land")
    proxy.expect(r"Mode LAND", 5, "Mode LAND")
    t_land = time.monotonic()
    listener.wait("custom_mode LAND (9)", lambda s: s.hb and s.hb.custom_mode == COPTER_LAND, 3)
    proxy.expect(r"DISARMED", 25, "DISARMED")
    landed_s = time.monotonic() - t_land
    listener.wait("disarmed", lambda s: s.armed() is False, 3)
    ground = listener.rel_alt_m()
    log(f"mode land: DISARMED after {landed_s:.2f} s at {ground:.2f} m")
    if abs(ground) > 0.2:
        raise Fail(f"disarmed at {ground:.2f} m above home")
    # ArduPilot reports the fence healthy while it has not failed, present or not; MAVProxy says
    # "fence breach" when SYS_STATUS clears that bit (PX4 never sets it: there MAVProxy says it too).
    said = proxy.transcript_text()
    if "fence breach" in said:
        raise Fail("MAVProxy said 'fence breach': SYS_STATUS health lacks MAV_SYS_STATUS_GEOFENCE")
    for text in ("Arming checks disabled",):
        if text in said:
            log(f"MAVProxy said '{text}' (known difference: the vehicle has no ARMING_CHECK parameter)")
    return (f"ardupilot: {n} parameters in {download_s:.2f} s ({spawn_s:.2f} s from spawn); STABILIZE at boot; "
            f"takeoff 3: 2.9 m in {climb_s:.2f} s, held {held:.2f} m (MAVProxy {shown_alt:.2f} m, peak {peak:.2f}); "
            f"mode land: DISARMED {landed_s:.2f} s later at {ground:.2f} m")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--stack", choices=("px4", "ardupilot"), required=True)
    p.add_argument("--gcs-port", type=int, required=True, help="where the vehicle sends its ground-station traffic")
    p.add_argument("--offboard-port", type=int, required=True, help="where the vehicle sends its offboard traffic")
    p.add_argument("--workdir", required=True, help="MAVProxy's HOME and working directory (its logs)")
    p.add_argument("--max-param-s", type=float, default=3.0)
    p.add_argument("--timeout", type=float, default=80.0)
    args = p.parse_args()
    os.makedirs(args.workdir, exist_ok=True)

    def on_alarm(signum, frame):
        raise Fail(f"the whole run took longer than {args.timeout} s")

    signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(int(args.timeout))
    listener = Listener(args.offboard_port)
    listener.stack = args.stack
    listener.start()
    proxy = None
    try:
        proxy = Proxy(args)
        summary = (run_px4 if args.stack == "px4" else run_ardupilot)(args, proxy, listener)
        failed = [line for line in proxy.transcript_text().splitlines() if "Failed to load module" in line]
        if failed:
            raise Fail(f"MAVProxy could not load a module of {MODULES}: {failed}")
        print(f"PASS: MAVProxy {version('MAVProxy')}, {summary}", flush=True)
    except Fail as e:
        print(f"FAIL: {e}", flush=True)
        sys.exit(1)
    finally:
        signal.alarm(0)
        if proxy is not None:
            proxy.close()
        listener.stop()


if __name__ == "__main__":
    main()
