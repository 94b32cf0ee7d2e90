#!/usr/bin/env python3
"""pymavlink interop test: a ground station and an offboard client fly one vehicle of `quadform sim`.

Run by tests/pymavlink_interop.rs with the venv of tests/python/setup_venv.sh. Talks MAVLink 2,
common dialect, as system 255 component 190 (a GCS), over two UDP ports it listens on:

  --gcs-port       where every vehicle sends its ground-station traffic (PX4 SITL: 14550)
  --offboard-port  where vehicle 1 sends its offboard/API traffic (PX4 SITL: 14540)

Replies go back to whoever sent to those ports (pymavlink `udpin:`). Steps: wait for the
HEARTBEATs of vehicles 1..N; fetch and check vehicle 1's parameters, set COM_OF_LOSS_T; stream
SET_ATTITUDE_TARGET at 50 Hz, switch to OFFBOARD and arm; check it climbs level; stop the stream
and check the offboard-loss failsafe, the landing and the disarm. Exits 0 after a `PASS:` line,
1 after a `FAIL:` line. Every wait has a timeout and the whole run is capped by --timeout.
"""

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 framing and messages

import argparse  # noqa: E402
import collections  # noqa: E402
import math  # noqa: E402
import select  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402

from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("common")
mav = mavutil.mavlink  # the common dialect: constants and enums

GCS_SYSID, GCS_COMPID = 255, 190
VEHICLE = 1  # the vehicle that flies; the others must stay untouched
AUTOPILOT_COMPID = 1
ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED  # 128
PX4_OFFBOARD = 0x00060000  # main mode 6 in bits 16-23, sub mode 0
PX4_MAIN_OFFBOARD = 6
CMD_DO_SET_MODE = mav.MAV_CMD_DO_SET_MODE  # 176
CMD_ARM_DISARM = mav.MAV_CMD_COMPONENT_ARM_DISARM  # 400
REAL32 = mav.MAV_PARAM_TYPE_REAL32
ON_GROUND = mav.MAV_LANDED_STATE_ON_GROUND  # 1
AIRBORNE = (mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_TAKEOFF, mav.MAV_LANDED_STATE_LANDING)
STREAM_HZ = 50.0
TYPE_MASK_IGNORE_BODY_RATES = 7


class Fail(Exception):
    """A check failed; the message is printed after `FAIL: `."""


def now():
    return time.monotonic()


def enum_name(enum, value):
    entry = mav.enums.get(enum, {}).get(value)
    return f"{entry.name}({value})" if entry is not None else str(value)


def hb_text(m):
    """A vehicle HEARTBEAT in words."""
    armed = "armed" if m.base_mode & ARMED else "disarmed"
    return (
        f"mode {mavutil.mode_string_v10(m)} custom_mode 0x{m.custom_mode:08x} base_mode 0x{m.base_mode:02x} "
        f"{armed} system_status {enum_name('MAV_STATE', m.system_status)}"
    )


def is_vehicle_hb(m, sysid=None):
    return (
        m.get_type() == "HEARTBEAT"
        and m.get_srcComponent() == AUTOPILOT_COMPID
        and m.type != mav.MAV_TYPE_GCS
        and (sysid is None or m.get_srcSystem() == sysid)
    )


def is_offboard(m):
    return m.custom_mode == PX4_OFFBOARD and mavutil.mode_string_v10(m) == "OFFBOARD"


class Link:
    """One listening UDP port (pymavlink `udpin:`); replies go to every address heard from."""

    def __init__(self, name, host, port):
        self.name = name
        self.port = port
        self.conn = mavutil.mavlink_connection(
            f"udpin:{host}:{port}", source_system=GCS_SYSID, source_component=GCS_COMPID, dialect="common"
        )
        # The stream and heartbeat threads send while the main thread receives: one lock per link.
        self.lock = threading.Lock()

    def fileno(self):
        return self.conn.port.fileno()

    def send(self, method, *args):
        with self.lock:
            getattr(self.conn.mav, method)(*args)

    def drain(self):
        out = []
        with self.lock:
            while True:
                m = self.conn.recv_msg()
                if m is None:
                    return out
                out.append(m)

    def close(self):
        with self.lock:
            self.conn.close()


class Stream(threading.Thread):
    """SET_ATTITUDE_TARGET at 50 Hz: level, body rates ignored, fixed collective thrust."""

    def __init__(self, link, thrust, t0):
        super().__init__(name="setpoint-stream", daemon=True)
        self.link, self.thrust, self.t0 = link, thrust, t0
        self.halt = threading.Event()
        self.first_sent = self.last_sent = None
        self.count = 0
        self.max_gap = 0.0

    def run(self):
        period = 1.0 / STREAM_HZ
        due = now()
        while not self.halt.is_set():
            boot_ms = int((now() - self.t0) * 1000) & 0xFFFFFFFF
            self.link.send(
                "set_attitude_target_send",
                boot_ms,
                VEHICLE,
                AUTOPILOT_COMPID,
                TYPE_MASK_IGNORE_BODY_RATES,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                self.thrust,
            )
            t = now()
            if self.last_sent is None:
                self.first_sent = t
            else:
                self.max_gap = max(self.max_gap, t - self.last_sent)
            self.last_sent = t
            self.count += 1
            due = max(due + period, t)
            self.halt.wait(due - t)

    def stop(self):
        self.halt.set()
        self.join(2.0)


class Session:
    def __init__(self, args):
        self.args = args
        self.t0 = now()
        self.deadline = self.t0 + args.timeout
        self.gcs = Link("gcs", args.host, args.gcs_port)
        self.off = Link("offboard", args.host, args.offboard_port)
        self.links = [self.gcs, self.off]
        self.pending = collections.deque()
        self.halt = threading.Event()
        self.threads = []
        # What every received message tells, whichever wait is running.
        self.counts = collections.Counter()  # (link name, sysid, type) -> count
        self.bad = 0
        self.bad_reasons = collections.Counter()
        self.foreign_on_offboard = set()
        self.other_armed = None  # (sysid, heartbeat text): a vehicle other than 1 armed
        self.lpn_hist = collections.deque()  # (t, LOCAL_POSITION_NED) of vehicle 1, last 3 s
        self.ess = None  # latest EXTENDED_SYS_STATE of vehicle 1
        self.seen_airborne = False  # vehicle 1 reported IN_AIR/TAKEOFF/LANDING since `watch_air`
        self.watch_air = False
        self.hb_log = []  # (t, link name, HEARTBEAT) of vehicle 1
        self.flight = None  # a Flight while the stream runs

    # ---- time and logging

    def elapsed(self):
        return now() - self.t0

    def log(self, text):
        print(f"[{self.elapsed():6.2f}] {text}", flush=True)

    # ---- receiving

    def poll(self, timeout):
        try:
            select.select(self.links, [], [], max(0.0, timeout))
        except InterruptedError:
            pass
        t = now()
        for link in self.links:
            for m in link.drain():
                if self.observe(t, link, m):
                    self.pending.append((t, link, m))

    def observe(self, t, link, m):
        """Bookkeeping on every message; False drops it (undecodable, or our own)."""
        typ = m.get_type()
        if typ == "BAD_DATA":
            self.bad += 1
            self.bad_reasons[str(getattr(m, "reason", "?"))] += 1
            return False
        sysid = m.get_srcSystem()
        if sysid == GCS_SYSID:
            return False
        self.counts[(link.name, sysid, typ)] += 1
        if link is self.off and sysid != VEHICLE:
            self.foreign_on_offboard.add(sysid)
        if is_vehicle_hb(m) and sysid != VEHICLE and m.base_mode & ARMED and self.other_armed is None:
            self.other_armed = (sysid, hb_text(m))
        if sysid == VEHICLE and is_vehicle_hb(m):
            self.hb_log.append((t, link.name, m))
        if sysid == VEHICLE and self.flight is not None:
            self.flight.observe(t, m)
        if sysid == VEHICLE and typ == "LOCAL_POSITION_NED":
            self.lpn_hist.append((t, m))
            while self.lpn_hist and self.lpn_hist[0][0] < t - 3.0:
                self.lpn_hist.popleft()
        if sysid == VEHICLE and typ == "EXTENDED_SYS_STATE":
            self.ess = m
            if self.watch_air and m.landed_state in AIRBORNE:
                self.seen_airborne = True
        return True

    def next(self, until):
        """The next message as (t, link, msg), or None once `until` has passed."""
        while not self.pending:
            t = now()
            if t >= self.deadline:
                raise Fail(f"overall time limit of {self.args.timeout:.0f} s reached" + self.diag())
            if t >= until:
                return None
            self.poll(min(until, self.deadline) - t)
        return self.pending.popleft()

    def wait(self, what, timeout, pred):
        """Messages until pred(t, link, msg) is truthy; returns (t, link, msg). `what` may be callable."""
        until = now() + timeout
        while True:
            item = self.next(until)
            if item is None:
                text = what() if callable(what) else what
                raise Fail(f"no {text} within {timeout:.1f} s" + self.diag())
            if pred(*item):
                return item

    def idle(self, duration, check=None):
        until = now() + duration
        while True:
            item = self.next(until)
            if item is None:
                return
            if check:
                check(*item)

    def diag(self):
        """What arrived so far, for failure messages."""
        parts = []
        for link in self.links:
            per_sys = collections.defaultdict(list)
            for (name, sysid, typ), n in sorted(self.counts.items()):
                if name == link.name:
                    per_sys[sysid].append(f"{typ}x{n}")
            body = "; ".join(f"sys {s}: {' '.join(v)}" for s, v in per_sys.items()) or "nothing"
            parts.append(f"{link.name} port {link.port}: {body}")
        text = " [received: " + " | ".join(parts)
        if self.bad:
            text += f" | {self.bad} undecodable frames: {dict(self.bad_reasons.most_common(3))}"
        return text + "]"

    # ---- sending

    def start_heartbeats(self):
        def loop():
            while not self.halt.is_set():
                for link in self.links:
                    link.send(
                        "heartbeat_send", mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
                    )
                self.halt.wait(1.0)

        th = threading.Thread(target=loop, name="gcs-heartbeat", daemon=True)
        th.start()
        self.threads.append(th)

    def command(self, cmd, name, params, attempts=4, timeout=0.5):
        """COMMAND_LONG to vehicle 1 over the offboard link, MAVSDK-style: 0.5 s per try, 3 retries."""
        for attempt in range(attempts):
            self.off.send("command_long_send", VEHICLE, AUTOPILOT_COMPID, cmd, attempt, *params)
            until = now() + timeout
            while True:
                item = self.next(until)
                if item is None:
                    break
                t, link, m = item
                if not (
                    link is self.off
                    and m.get_type() == "COMMAND_ACK"
                    and m.get_srcSystem() == VEHICLE
                    and m.command == cmd
                ):
                    continue
                if m.result == mav.MAV_RESULT_ACCEPTED:
                    return t, m
                if m.result == mav.MAV_RESULT_IN_PROGRESS:
                    until = now() + timeout
                    continue
                raise Fail(f"{name}: COMMAND_ACK {enum_name('MAV_RESULT', m.result)} (want MAV_RESULT_ACCEPTED)")
        raise Fail(
            f"{name}: no COMMAND_ACK from system {VEHICLE} on offboard port {self.off.port} "
            f"after {attempts} tries {timeout} s apart" + self.diag()
        )

    def close(self):
        self.halt.set()
        for th in self.threads:
            th.join(2.0)
        for link in self.links:
            link.close()


def discover(s, n):
    """HEARTBEATs of systems 1..n (component 1) on the GCS port; PX4 quadrotors, disarmed."""
    first = {}

    def pred(t, link, m):
        if link is s.gcs and is_vehicle_hb(m):
            sysid = m.get_srcSystem()
            if not 1 <= sysid <= n:
                raise Fail(f"HEARTBEAT from unexpected system id {sysid} (want 1..{n}): {hb_text(m)}")
            first.setdefault(sysid, m)
        return len(first) == n

    s.wait(
        lambda: f"HEARTBEAT from every system 1..{n} on GCS port {s.gcs.port} (got {sorted(first)})",
        s.args.connect_timeout,
        pred,
    )
    for sysid, m in sorted(first.items()):
        if m.autopilot != mav.MAV_AUTOPILOT_PX4:
            raise Fail(f"system {sysid}: HEARTBEAT autopilot {enum_name('MAV_AUTOPILOT', m.autopilot)}, want PX4(12)")
        if m.type != mav.MAV_TYPE_QUADROTOR:
            raise Fail(f"system {sysid}: HEARTBEAT type {enum_name('MAV_TYPE', m.type)}, want QUADROTOR(2)")
        if not m.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            raise Fail(f"system {sysid}: HEARTBEAT base_mode lacks CUSTOM_MODE_ENABLED: {hb_text(m)}")
        if m.base_mode & ARMED:
            raise Fail(f"system {sysid}: armed at start: {hb_text(m)}")
        if is_offboard(m):
            raise Fail(f"system {sysid}: in OFFBOARD at start: {hb_text(m)}")
        s.log(f"system {sysid}: {hb_text(m)}")
    return first


def fetch_params(s):
    """All parameters of vehicle 1, MAVProxy-style; returns {name: (value, type)} and a note."""
    by_index = {}
    counts_seen = set()
    answered_by_others = collections.Counter()
    list_requests = 1
    rerequested = 0
    s.gcs.send("param_request_list_send", VEHICLE, AUTOPILOT_COMPID)
    start = last_rx = now()
    count = None
    while count is None or len(by_index) < count:
        if now() - start > s.args.param_timeout:
            got = f"{len(by_index)} of {count}" if count is not None else "no PARAM_VALUE"
            raise Fail(
                f"parameters of system {VEHICLE}: {got} after {s.args.param_timeout:.0f} s "
                f"({list_requests} PARAM_REQUEST_LIST, {rerequested} PARAM_REQUEST_READ)" + s.diag()
            )
        item = s.next(now() + 0.05)
        if item is not None:
            t, link, m = item
            if link is s.gcs and m.get_type() == "PARAM_VALUE":
                if m.get_srcSystem() != VEHICLE:
                    answered_by_others[m.get_srcSystem()] += 1
                elif m.get_srcComponent() == AUTOPILOT_COMPID:
                    counts_seen.add(m.param_count)
                    count = m.param_count
                    if not 0 <= m.param_index < m.param_count:
                        raise Fail(
                            f"PARAM_VALUE {m.param_id!r} has param_index {m.param_index} "
                            f"outside 0..{m.param_count - 1}"
                        )
                    by_index[m.param_index] = (m.param_id, m.param_value, m.param_type)
                    last_rx = t
        quiet = now() - last_rx
        if count is None:
            if quiet > 1.0 and list_requests < 3:
                s.gcs.send("param_request_list_send", VEHICLE, AUTOPILOT_COMPID)
                list_requests += 1
                last_rx = now()
        elif quiet > 0.5 and len(by_index) < count:
            missing = [i for i in range(count) if i not in by_index][:20]
            for i in missing:
                s.gcs.send("param_request_read_send", VEHICLE, AUTOPILOT_COMPID, b"", i)
            rerequested += len(missing)
            last_rx = now()
    if answered_by_others:
        raise Fail(f"PARAM_VALUE from other systems to a PARAM_REQUEST_LIST for system {VEHICLE}: "
                   f"{dict(answered_by_others)}")
    if len(counts_seen) != 1:
        raise Fail(f"param_count changed during the download: {sorted(counts_seen)}")
    if count == 0:
        raise Fail("param_count is 0")
    names = collections.Counter(name for name, _, _ in by_index.values())
    dupes = [n for n, k in names.items() if k > 1]
    if dupes:
        raise Fail(f"parameter names at more than one index: {dupes}")
    params = {name: (value, ptype) for name, value, ptype in by_index.values()}
    note = f"{count} params in {now() - start:.2f} s ({rerequested} re-requested by index)"
    return params, note


def set_param(s, name, value):
    """PARAM_SET REAL32 and its echoed PARAM_VALUE, then a PARAM_REQUEST_READ by name."""

    def is_it(t, link, m):
        return (
            link is s.gcs
            and m.get_type() == "PARAM_VALUE"
            and m.get_srcSystem() == VEHICLE
            and m.param_id == name
        )

    s.idle(0.2)  # let answers to the download's last re-requests go by
    echo = None
    for _ in range(3):
        s.gcs.send("param_set_send", VEHICLE, AUTOPILOT_COMPID, name.encode(), value, REAL32)
        try:
            _, _, echo = s.wait(f"PARAM_VALUE echo of PARAM_SET {name}", 1.0, is_it)
            break
        except Fail:
            continue
    if echo is None:
        raise Fail(f"PARAM_SET {name}: no PARAM_VALUE echo after 3 tries 1 s apart" + s.diag())
    if echo.param_type != REAL32 or abs(echo.param_value - value) > 1e-6:
        raise Fail(
            f"PARAM_SET {name} = {value}: echo says {echo.param_value} type "
            f"{enum_name('MAV_PARAM_TYPE', echo.param_type)}"
        )
    s.gcs.send("param_request_read_send", VEHICLE, AUTOPILOT_COMPID, name.encode(), -1)
    _, _, back = s.wait(f"PARAM_VALUE for PARAM_REQUEST_READ {name}", 1.0, is_it)
    if abs(back.param_value - value) > 1e-6:
        raise Fail(f"{name} reads back as {back.param_value} after PARAM_SET {value}")


def run(args):
    s = Session(args)
    try:
        return fly(s, args)
    finally:
        s.close()


def fly(s, args):
    s.start_heartbeats()
    s.log(f"listening: GCS udp {args.host}:{args.gcs_port}, offboard udp {args.host}:{args.offboard_port}")

    # 1. Every vehicle's heartbeat on the GCS port.
    discover(s, args.vehicles)
    s.log(f"{args.vehicles} vehicles: PX4 quadrotors, disarmed")

    # 2. Parameters of vehicle 1.
    params, param_note = fetch_params(s)
    s.log(param_note)
    if "MPC_THR_HOVER" not in params:
        raise Fail("no parameter MPC_THR_HOVER")
    hover, hover_type = params["MPC_THR_HOVER"]
    if hover_type != REAL32 or not 0.0 < hover < 1.0 or not math.isfinite(hover):
        raise Fail(f"MPC_THR_HOVER = {hover} type {enum_name('MAV_PARAM_TYPE', hover_type)}: want REAL32 in (0, 1)")
    loss_t = args.loss_timeout
    set_param(s, "COM_OF_LOSS_T", loss_t)
    s.log(f"MPC_THR_HOVER = {hover:.3f}; COM_OF_LOSS_T set to {loss_t}")

    # 3. Offboard link: vehicle 1 must have sent there first, so replies have an address.
    s.wait(
        f"HEARTBEAT from system {VEHICLE} on offboard port {args.offboard_port}",
        5.0,
        lambda t, link, m: link is s.off and is_vehicle_hb(m, VEHICLE),
    )
    thrust = min(1.0, hover * 1.3)
    stream = Stream(s.off, thrust, s.t0)
    stream.start()
    s.log(f"streaming SET_ATTITUDE_TARGET at {STREAM_HZ:.0f} Hz: level, thrust {thrust:.3f}")
    try:
        climb, climb_time, max_tilt, t_mode, t_arm = climb_phase(s, args, stream)
    finally:
        stream.stop()
    t_stop = stream.last_sent
    s.log(f"stream stopped after {stream.count} setpoints (longest gap {stream.max_gap * 1000:.0f} ms)")

    # 4. Offboard loss: failsafe within COM_OF_LOSS_T + 0.5 s, not before COM_OF_LOSS_T.
    first_non_offboard = []

    def failsafe(t, link, m):
        if not is_vehicle_hb(m, VEHICLE):
            return False
        if not m.base_mode & ARMED:
            raise Fail(f"disarmed in the air {t - t_stop:.2f} s after the stream stopped: {hb_text(m)}")
        if not is_offboard(m) and not first_non_offboard:
            first_non_offboard.append((t, hb_text(m)))
        return m.system_status == mav.MAV_STATE_CRITICAL and not is_offboard(m)

    limit = loss_t + 0.5
    try:
        t_fs, _, fs_hb = s.wait("HEARTBEAT with MAV_STATE_CRITICAL and a mode other than OFFBOARD", limit + 2.5, failsafe)
    except Fail as e:
        if first_non_offboard:
            t, text = first_non_offboard[0]
            raise Fail(f"{e}; left OFFBOARD {t - t_stop:.2f} s after the stream stopped but: {text}") from None
        raise
    delay = t_fs - t_stop
    fs_mode = mavutil.mode_string_v10(fs_hb)
    if delay > limit:
        raise Fail(f"failsafe {delay:.2f} s after the last setpoint, want <= COM_OF_LOSS_T + 0.5 = {limit:.2f} s")
    if delay < loss_t - 0.1:
        raise Fail(f"failsafe {delay:.2f} s after the last setpoint, before COM_OF_LOSS_T = {loss_t} s")
    s.log(f"failsafe after {delay:.2f} s: {hb_text(fs_hb)}")

    # 5. Landing (EXTENDED_SYS_STATE ON_GROUND after IN_AIR) and disarm (heartbeat), in either order
    # within a second, inside --land-timeout.
    land_deadline = now() + args.land_timeout
    t_land = t_disarm = None
    while t_land is None or t_disarm is None:
        until = land_deadline if t_disarm is None else min(land_deadline, t_disarm + 1.0)
        item = s.next(until)
        if item is None:
            if t_land is None and t_disarm is None:
                what = "EXTENDED_SYS_STATE landed_state ON_GROUND nor a disarmed HEARTBEAT"
            elif t_land is None:
                what = "EXTENDED_SYS_STATE landed_state ON_GROUND within 1 s of the disarm"
            else:
                what = "HEARTBEAT showing disarmed after landing"
            raise Fail(
                f"no {what} {args.land_timeout:.0f} s after the failsafe (last landed_state: "
                f"{describe_ess(s.ess)}, z {last_z(s)})" + s.diag()
            )
        t, link, m = item
        if t_disarm is None and is_vehicle_hb(m, VEHICLE) and not m.base_mode & ARMED:
            t_disarm = t
            s.log(f"disarmed: {hb_text(m)}")
        if (
            t_land is None
            and m.get_srcSystem() == VEHICLE
            and m.get_type() == "EXTENDED_SYS_STATE"
            and m.landed_state == ON_GROUND
        ):
            if not s.seen_airborne:
                raise Fail(
                    "EXTENDED_SYS_STATE landed_state never left ON_GROUND during the flight "
                    f"(climbed {climb:.2f} m); want IN_AIR while flying"
                )
            t_land = t
            s.log(f"landed {t_land - t_fs:.2f} s after the failsafe")
    window = [m.vz for t, m in s.lpn_hist if t_land - 1.0 <= t <= t_land]
    land_vz = max(window) if window else None

    # 6. Nothing leaked to the other vehicles or links.
    if s.other_armed:
        raise Fail(f"system {s.other_armed[0]} armed although only system {VEHICLE} was commanded: {s.other_armed[1]}")
    if s.foreign_on_offboard:
        raise Fail(f"systems {sorted(s.foreign_on_offboard)} sent to vehicle {VEHICLE}'s offboard port")
    if s.bad:
        s.log(f"warning: {s.bad} undecodable frames: {dict(s.bad_reasons.most_common(3))}")

    vz = f"{land_vz:.2f} m/s" if land_vz is not None else "n/a"
    print(
        f"PASS: {args.vehicles} vehicles; {param_note}; MPC_THR_HOVER {hover:.3f}, thrust {thrust:.3f}; "
        f"OFFBOARD {t_mode:.2f} s and armed {t_arm:.2f} s after the stream began; climb {climb:.2f} m "
        f"in {climb_time:.2f} s; max tilt {max_tilt:.2f} deg; failsafe delay {delay:.2f} s "
        f"(COM_OF_LOSS_T {loss_t}) into {fs_mode}; landed {t_land - t_fs:.2f} s later, landing vz {vz}; "
        f"disarmed {t_disarm - t_land:.2f} s after landing; total {s.elapsed():.1f} s",
        flush=True,
    )
    return 0


def describe_ess(m):
    return enum_name("MAV_LANDED_STATE", m.landed_state) if m is not None else "none received"


def last_z(s):
    return f"{s.lpn_hist[-1][1].z:.2f} m" if s.lpn_hist else "unknown"


class Flight:
    """Vehicle 1 while the stream runs, fed by Session.observe so no wait can skip a message."""

    def __init__(self, max_tilt_deg):
        self.limit = math.radians(max_tilt_deg)
        self.z0 = None  # ground: the last LOCAL_POSITION_NED z before ARM
        self.zmin = None
        self.tilt = 0.0
        self.attitudes = 0
        self.violation = None  # first ATTITUDE over the tilt limit, as text
        self.check_mode = False  # once armed OFFBOARD was confirmed
        self.left_mode = None  # first HEARTBEAT not armed OFFBOARD after that, as text
        self.t_arm = None

    def observe(self, t, m):
        typ = m.get_type()
        if typ == "ATTITUDE":
            tilt = max(abs(m.roll), abs(m.pitch))
            self.attitudes += 1
            if not math.isfinite(tilt) or tilt >= self.limit:
                tilt = math.inf if not math.isfinite(tilt) else tilt
                if self.violation is None:
                    after = f"{t - self.t_arm:.2f} s after ARM" if self.t_arm is not None else "before the ARM ACK"
                    self.violation = (
                        f"tilt {math.degrees(tilt):.2f} deg (roll {math.degrees(m.roll):.2f}, pitch "
                        f"{math.degrees(m.pitch):.2f}) {after}; want < {math.degrees(self.limit):.1f} deg"
                    )
            self.tilt = max(self.tilt, tilt)
        elif typ == "LOCAL_POSITION_NED":
            if self.z0 is None:
                self.z0 = m.z
            self.zmin = m.z if self.zmin is None else min(self.zmin, m.z)
        elif self.check_mode and is_vehicle_hb(m) and self.left_mode is None:
            if not (m.base_mode & ARMED and is_offboard(m)):
                self.left_mode = hb_text(m)

    def climb(self):
        return 0.0 if self.zmin is None else self.z0 - self.zmin


def climb_phase(s, args, stream):
    """>= 1 s of stream, OFFBOARD, arm, then >= --min-climb of climb while level; returns figures."""

    # The vehicle must not take the setpoints before OFFBOARD: it stays disarmed and out of OFFBOARD.
    def untouched(t, link, m):
        if is_vehicle_hb(m, VEHICLE) and (m.base_mode & ARMED or is_offboard(m)):
            raise Fail(f"system {VEHICLE} changed by itself while the stream warmed up: {hb_text(m)}")

    s.idle(args.stream_lead, untouched)
    t_mode, _ = s.command(CMD_DO_SET_MODE, "DO_SET_MODE OFFBOARD", (1, PX4_MAIN_OFFBOARD, 0, 0, 0, 0, 0))
    s.log("DO_SET_MODE OFFBOARD accepted")
    flight = Flight(args.max_tilt)
    flight.z0 = s.lpn_hist[-1][1].z if s.lpn_hist else None
    s.flight = flight
    s.watch_air = True
    t_arm, _ = s.command(CMD_ARM_DISARM, "ARM", (1, 0, 0, 0, 0, 0, 0))
    flight.t_arm = t_arm
    s.log("ARM accepted")

    # The HEARTBEAT that follows the ACK on the offboard link (same socket pair, so in order) shows
    # armed OFFBOARD; on the GCS link one does within 1.6 s (heartbeats are 1 Hz).
    want = f"armed OFFBOARD (custom_mode 0x{PX4_OFFBOARD:08x})"
    _, _, m = s.wait(
        "HEARTBEAT on the offboard link after the ARM ACK", 1.6, lambda t, link, m: link is s.off and is_vehicle_hb(m)
    )
    if not (m.base_mode & ARMED and is_offboard(m)):
        raise Fail(f"first HEARTBEAT after the ARM ACK on the offboard link is not {want}: {hb_text(m)}")
    gcs_hbs = [(t, m) for t, name, m in s.hb_log if name == "gcs" and t >= t_arm]
    if not any(m.base_mode & ARMED and is_offboard(m) for _, m in gcs_hbs):
        last = []

        def gcs_ok(t, link, m):
            if link is s.gcs and is_vehicle_hb(m, VEHICLE):
                last[:] = [hb_text(m)]
                return m.base_mode & ARMED and is_offboard(m)
            return False

        s.wait(
            lambda: f"HEARTBEAT {want} on the GCS link after ARM (last: {last[0] if last else 'none'})",
            max(0.0, t_arm + 1.6 - now()),
            gcs_ok,
        )
    flight.check_mode = True
    s.log(f"armed in OFFBOARD: {hb_text(m)}")

    # Climb while level; Flight has seen every ATTITUDE and LOCAL_POSITION_NED since the ARM.
    def climbing(t, link, m):
        if flight.violation:
            raise Fail(flight.violation)
        if flight.left_mode:
            raise Fail(f"left armed OFFBOARD while the stream was running: {flight.left_mode}")
        if flight.climb() >= args.min_climb:
            if flight.attitudes == 0:
                raise Fail(f"no ATTITUDE from system {VEHICLE} during the climb" + s.diag())
            return True
        return False

    def climb_text():
        if flight.zmin is None:
            return f"LOCAL_POSITION_NED from system {VEHICLE} after ARM"
        return f"climb of {args.min_climb} m (got {flight.climb():.2f} m: z {flight.z0:.2f} -> {flight.zmin:.2f})"

    t_up, _, _ = s.wait(climb_text, max(0.0, t_arm + args.climb_timeout - now()), climbing)
    s.flight = None
    climb, tilt = flight.climb(), math.degrees(flight.tilt)
    s.log(f"climbed {climb:.2f} m in {t_up - t_arm:.2f} s, max tilt {tilt:.2f} deg")
    return climb, t_up - t_arm, tilt, t_mode - stream.first_sent, t_arm - stream.first_sent


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--vehicles", type=int, default=1, help="number of vehicles (system ids 1..N), default 1")
    p.add_argument("--gcs-port", type=int, required=True, help="UDP port the vehicles send GCS traffic to")
    p.add_argument("--offboard-port", type=int, required=True, help="UDP port vehicle 1 sends offboard traffic to")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on, default 127.0.0.1")
    p.add_argument("--timeout", type=float, default=60.0, help="limit for the whole run in s, default 60")
    p.add_argument("--connect-timeout", type=float, default=15.0, help="wait for all heartbeats in s, default 15")
    p.add_argument("--param-timeout", type=float, default=15.0, help="parameter download limit in s, default 15")
    p.add_argument("--loss-timeout", type=float, default=1.0, help="value set for COM_OF_LOSS_T in s, default 1.0")
    p.add_argument("--stream-lead", type=float, default=1.2, help="setpoint stream before OFFBOARD in s, default 1.2")
    p.add_argument("--min-climb", type=float, default=0.5, help="climb required in m, default 0.5")
    p.add_argument("--climb-timeout", type=float, default=5.0, help="time allowed for the climb in s, default 5")
    p.add_argument("--max-tilt", type=float, default=3.0, help="tilt limit while climbing in deg, default 3")
    p.add_argument("--land-timeout", type=float, default=30.0, help="landing and disarm limit in s, default 30")
    args = p.parse_args(argv)
    if not 1 <= args.vehicles <= 254:
        p.error("--vehicles must be in 1..254")
    try:
        return run(args)
    except Fail as e:
        print(f"FAIL: {e}", flush=True)
        return 1
    except KeyboardInterrupt:
        print("FAIL: interrupted", flush=True)
        return 1
    except Exception as e:  # a bug here or a message pymavlink could not handle
        traceback.print_exc()
        print(f"FAIL: internal error: {type(e).__name__}: {e}", flush=True)
        return 1


if __name__ == "__main__":
    sys.exit(main())
