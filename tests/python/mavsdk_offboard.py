#!/usr/bin/env python3
"""MAVSDK flies a `quadform sim --autopilot px4` vehicle through offboard attitude control.

Run by tests/mavsdk_offboard.rs with the venv of `tests/python/setup_venv.sh mavsdk` (MAVSDK-Python
3.17.4, pinned in requirements-mavsdk.txt). The wheel's own mavsdk_server (MAVSDK C++) is started
here, listening with `udpin://127.0.0.1:PORT` where the vehicle sends its offboard traffic
(PX4 SITL: udpin://0.0.0.0:14540), its gRPC API on --grpc-port; MAVSDK-Python talks to it as
System(mavsdk_server_address=..., port=...). The server gets PR_SET_PDEATHSIG, so it dies with
this script however the script ends.

Steps, each with a timeout: connection; health (local and global position, home, armable);
arm; an initial attitude setpoint and offboard.start(); a climb with thrust above hover
(the px4 vehicle's hover throttle is 0.4) then an altitude hold, both as attitude + thrust
setpoints closed on MAVSDK's own telemetry; checks that telemetry says OFFBOARD, in air, and the
altitude reached; offboard.stop() (MAVSDK then asks for Hold); action.land(); landed and
disarmed. Prints measured figures and exits 0 after a `PASS:` line, 1 after `FAIL:`.
"""

import argparse
import asyncio
import ctypes
import math
import os
import signal
import subprocess
import sys
import time
import warnings
from importlib.metadata import version

warnings.filterwarnings("ignore", category=FutureWarning)  # mavsdk 3.17.4's note on its rename

import mavsdk  # noqa: E402
from mavsdk import System  # noqa: E402
from mavsdk.offboard import Attitude, OffboardError  # noqa: E402
from mavsdk.telemetry import FlightMode, LandedState  # noqa: E402

HOVER = 0.4  # the px4 vehicle's hover throttle at thrust-to-weight 2.5 (docs/autopilots.md)
G = 9.81
TARGET_ALT_M = 3.0
CLIMB_THRUST = 0.55  # above hover: 0.55 / 0.4 - 1 = 0.375 g up
SETPOINT_HZ = 20.0


class Fail(Exception):
    pass


def log(msg):
    print(f"[{time.monotonic() - T0:6.2f} s] {msg}", flush=True)


T0 = time.monotonic()


def die_with_parent():
    """In the child before exec: SIGKILL when the script (its parent) dies."""
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    PR_SET_PDEATHSIG = 1
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def start_server(url, grpc_port):
    exe = os.path.join(os.path.dirname(mavsdk.__file__), "bin", "mavsdk_server")
    if not os.access(exe, os.X_OK):
        raise Fail(f"the mavsdk wheel has no executable mavsdk_server at {exe}")
    args = [exe, "-p", str(grpc_port), url]
    log_path = os.environ.get("MAVSDK_SERVER_LOG", os.devnull)
    log(f"starting {' '.join(args)} (its log: {log_path})")
    logf = open(log_path, "wb")
    proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=logf, stderr=subprocess.STDOUT,
                            preexec_fn=die_with_parent)
    return proc


async def first(gen, pred, timeout, what):
    """The first item of an async generator that satisfies pred, within timeout seconds."""
    async def scan():
        async for item in gen:
            if pred(item):
                return item
    try:
        return await asyncio.wait_for(scan(), timeout)
    except asyncio.TimeoutError:
        raise Fail(f"timed out after {timeout} s waiting for {what}") from None


class Latest:
    """The newest value of each telemetry stream, kept by background tasks."""

    def __init__(self, drone):
        self.drone = drone
        self.mode = None
        self.in_air = None
        self.landed = None
        self.armed = None
        self.pv = None  # PositionVelocityNed
        self.rel_alt_pos = None  # Position (relative_altitude_m)
        self.modes_seen = []
        self.tasks = []

    async def _follow(self, gen, attr, on=None):
        async for v in gen:
            setattr(self, attr, v)
            if on:
                on(v)

    def start(self):
        t = self.drone.telemetry

        def mode_seen(m):
            if not self.modes_seen or self.modes_seen[-1] != m:
                self.modes_seen.append(m)
                log(f"flight mode {m}")

        self.tasks = [
            asyncio.ensure_future(self._follow(t.flight_mode(), "mode", mode_seen)),
            asyncio.ensure_future(self._follow(t.in_air(), "in_air")),
            asyncio.ensure_future(self._follow(t.landed_state(), "landed")),
            asyncio.ensure_future(self._follow(t.armed(), "armed")),
            asyncio.ensure_future(self._follow(t.position_velocity_ned(), "pv")),
            asyncio.ensure_future(self._follow(t.position(), "rel_alt_pos")),
        ]

    async def ready(self, timeout):
        """Until every stream has given a value."""
        deadline = time.monotonic() + timeout
        names = ("mode", "in_air", "landed", "armed", "pv", "rel_alt_pos")
        while any(getattr(self, n) is None for n in names):
            if time.monotonic() > deadline:
                missing = [n for n in names if getattr(self, n) is None]
                raise Fail(f"no telemetry for {', '.join(missing)} within {timeout} s")
            await asyncio.sleep(0.05)

    def alt(self):
        return None if self.pv is None else -self.pv.position.down_m

    def climb(self):
        return None if self.pv is None else -self.pv.velocity.down_m_s

    def stop(self):
        for task in self.tasks:
            task.cancel()


def altitude_thrust(alt, climb, target):
    """Thrust for an altitude hold: a PD law on MAVSDK's altitude, through the hover throttle."""
    accel = 2.0 * (target - alt) - 2.5 * climb  # m/s² up
    return min(0.8, max(0.1, HOVER * (1.0 + accel / G)))


async def run(args):
    url = f"udpin://127.0.0.1:{args.port}"
    server = start_server(url, args.grpc_port)
    try:
        drone = System(mavsdk_server_address="127.0.0.1", port=args.grpc_port)
        await asyncio.wait_for(drone.connect(), 20)
        await fly(drone)
    finally:
        server.terminate()
        try:
            server.wait(timeout=3)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()


async def fly(drone):
    t_connect = time.monotonic()
    await first(drone.core.connection_state(), lambda s: s.is_connected, 15, "connection")
    log("connected")
    health = await first(
        drone.telemetry.health(),
        lambda h: h.is_local_position_ok and h.is_global_position_ok and h.is_home_position_ok and h.is_armable,
        20,
        "health: local and global position, home, armable",
    )
    t_healthy = time.monotonic()
    log(f"healthy after {t_healthy - t_connect:.2f} s: {health}")

    info = await drone.info.get_version()
    log(f"autopilot version: {info.flight_sw_major}.{info.flight_sw_minor}.{info.flight_sw_patch}")
    ident = await drone.info.get_identification()
    log(f"identification: {ident}")

    t = Latest(drone)
    t.start()
    await t.ready(5.0)
    if t.mode != FlightMode.POSCTL:
        raise Fail(f"boot flight mode {t.mode}, expected POSCTL (PX4's Position)")
    if t.landed != LandedState.ON_GROUND or t.in_air:
        raise Fail(f"before arming: landed_state {t.landed}, in_air {t.in_air}; expected ON_GROUND")
    alt0 = t.alt()
    log(f"on the ground: altitude {alt0:.3f} m (local NED)")

    await drone.action.arm()
    await first(drone.telemetry.armed(), lambda a: a, 5, "armed")
    log("armed")

    level = lambda thrust: Attitude(0.0, 0.0, 0.0, thrust)  # noqa: E731
    await drone.offboard.set_attitude(level(HOVER * 0.5))
    try:
        await drone.offboard.start()
    except OffboardError as e:
        raise Fail(f"offboard.start(): {e._result.result} {e._result.result_str}") from None
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5, "flight mode OFFBOARD")
    t_offboard = time.monotonic()
    log("OFFBOARD")

    period = 1.0 / SETPOINT_HZ
    # Climb: thrust above hover until 1 m below the target, then the altitude hold.
    climb_start = time.monotonic()
    peak = -math.inf
    while t.alt() - alt0 < TARGET_ALT_M - 1.0:
        if time.monotonic() - climb_start > 10:
            raise Fail(f"climb: altitude {t.alt() - alt0:.2f} m after 10 s at thrust {CLIMB_THRUST}")
        await drone.offboard.set_attitude(level(CLIMB_THRUST))
        await asyncio.sleep(period)
    climb_s = time.monotonic() - climb_start
    log(f"climbed {t.alt() - alt0:.2f} m in {climb_s:.2f} s at thrust {CLIMB_THRUST}, climbing {t.climb():.2f} m/s")

    hold_start = time.monotonic()
    in_air_seen = in_offboard = 0
    samples = []
    while time.monotonic() - hold_start < 6.0:
        alt = t.alt() - alt0
        peak = max(peak, alt)
        thrust = altitude_thrust(alt, t.climb(), TARGET_ALT_M)
        await drone.offboard.set_attitude(level(thrust))
        if time.monotonic() - hold_start > 3.0:
            samples.append((alt, thrust))
            in_air_seen += bool(t.in_air and t.landed == LandedState.IN_AIR)
            in_offboard += t.mode == FlightMode.OFFBOARD
        await asyncio.sleep(period)
    alts = [a for a, _ in samples]
    mean_alt = sum(alts) / len(alts)
    mean_thrust = sum(th for _, th in samples) / len(samples)
    rel_alt = t.rel_alt_pos.relative_altitude_m
    log(
        f"hold 3-6 s: altitude {min(alts):.2f}..{max(alts):.2f} m (mean {mean_alt:.2f}), peak {peak:.2f} m, "
        f"mean thrust {mean_thrust:.3f}, relative_altitude_m {rel_alt:.2f}, "
        f"in air {in_air_seen}/{len(samples)}, OFFBOARD {in_offboard}/{len(samples)}"
    )
    if abs(mean_alt - TARGET_ALT_M) > 0.3 or max(abs(a - TARGET_ALT_M) for a in alts) > 0.5:
        raise Fail(f"altitude hold: {min(alts):.2f}..{max(alts):.2f} m, target {TARGET_ALT_M} m")
    if in_air_seen != len(samples) or in_offboard != len(samples):
        raise Fail(f"telemetry during the hold: in air {in_air_seen}/{len(samples)}, "
                   f"OFFBOARD {in_offboard}/{len(samples)} samples")
    if abs(rel_alt - mean_alt) > 0.5:
        raise Fail(f"position().relative_altitude_m {rel_alt:.2f} m disagrees with the local altitude {mean_alt:.2f} m")
    if abs(mean_thrust - HOVER) > 0.05:
        raise Fail(f"the hold needed thrust {mean_thrust:.3f}, not the hover throttle {HOVER}")

    await drone.offboard.stop()
    mode = await first(drone.telemetry.flight_mode(), lambda m: m != FlightMode.OFFBOARD, 5, "leaving OFFBOARD")
    log(f"offboard stopped: flight mode {mode}")
    if mode != FlightMode.HOLD:
        raise Fail(f"after offboard.stop() the flight mode is {mode}; MAVSDK asks for HOLD")

    t_land = time.monotonic()
    await drone.action.land()
    await first(drone.telemetry.flight_mode(), lambda m: m == FlightMode.LAND, 5, "flight mode LAND")
    await first(drone.telemetry.landed_state(), lambda s: s == LandedState.ON_GROUND, 20, "landed_state ON_GROUND")
    t_landed = time.monotonic()
    await first(drone.telemetry.armed(), lambda a: not a, 10, "disarmed")
    t_disarmed = time.monotonic()
    ground_alt = t.alt() - alt0
    log(f"landed {t_landed - t_land:.2f} s after action.land() at {ground_alt:.2f} m, "
        f"disarmed {t_disarmed - t_landed:.2f} s later")
    if abs(ground_alt) > 0.2:
        raise Fail(f"landed at {ground_alt:.2f} m, not on the ground it took off from")
    t.stop()
    print(
        f"PASS: mavsdk {version('mavsdk')}: healthy "
        f"{t_healthy - t_connect:.2f} s after connecting; OFFBOARD {t_offboard - t_healthy:.2f} s later; "
        f"climbed to {TARGET_ALT_M - 1:.0f} m in {climb_s:.2f} s at thrust {CLIMB_THRUST}; held "
        f"{mean_alt:.2f} m (target {TARGET_ALT_M}, {min(alts):.2f}..{max(alts):.2f}) at mean thrust {mean_thrust:.3f}; "
        f"HOLD after offboard.stop(); landed in {t_landed - t_land:.2f} s; disarmed {t_disarmed - t_landed:.2f} s later",
        flush=True,
    )


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--port", type=int, required=True, help="where the vehicle sends its offboard traffic")
    p.add_argument("--grpc-port", type=int, required=True, help="mavsdk_server's gRPC port")
    p.add_argument("--timeout", type=float, default=80.0)
    args = p.parse_args()
    try:
        asyncio.run(asyncio.wait_for(run(args), args.timeout))
    except Fail as e:
        print(f"FAIL: {e}", flush=True)
        sys.exit(1)
    except asyncio.TimeoutError:
        print(f"FAIL: the whole run took longer than {args.timeout} s", flush=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
