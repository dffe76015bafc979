"""Shared by the interop tests (real MAVProxy, MAVSDK, a QGC-like pymavlink client).

A short mission near the default home (two waypoints, then a loiter) and a
pymavlink *watcher* on a second port of the vehicle that records the truth
(HIL_STATE_QUATERNION) and the mission events, to check that each client's
flight ends where the mission says: the last item reached and the loiter
radius held within 10 %.
"""

from __future__ import annotations

import collections
import itertools
import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from ppg_sitl.fly.missionfile import Item  # noqa: E402
from ppg_sitl.sitl.mavlink.dialect import mavlink as M  # noqa: E402
from ppg_sitl.testing.sitl_vehicle import free_udp_port  # noqa: E402

HOME = (47.397742, 8.545594, 488.0)  #: the vehicle's default home
EARTH_R = 6378137.0
LOITER_R = 60.0
ALT_REL = 150.0
SETTLE_S = 25.0  #: simulated seconds on the circle before its radius is judged
CIRCLE_S = 2 * math.pi * LOITER_R / 8.0  #: one circle at ~8 m/s


def have_autopilot() -> bool:
    try:
        import autopilot
    except ImportError:
        return False
    return callable(getattr(autopilot, "create_autopilot", None))


def offset(n: float, e: float) -> tuple[float, float]:
    return (HOME[0] + math.degrees(n / EARTH_R),
            HOME[1] + math.degrees(e / (EARTH_R * math.cos(math.radians(HOME[0])))))


def short_mission(home_item: bool = False) -> list[Item]:
    """WP 300 m north, WP 300 m north-east, LOITER_UNLIM (radius 60 m) 300 m east (relative alt)."""
    pts = [(300.0, 0.0), (300.0, 300.0)]
    items = []
    if home_item:  # MAVProxy's WPL convention: line 0 is home, absolute frame, current
        items.append(Item(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, current=1,
                          lat_deg=HOME[0], lon_deg=HOME[1], alt_m=HOME[2]))
    for n, e in pts:
        lat, lon = offset(n, e)
        items.append(Item(len(items), M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT,
                          lat_deg=lat, lon_deg=lon, alt_m=ALT_REL))
    lat, lon = offset(0.0, 300.0)
    items.append(Item(len(items), M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_LOITER_UNLIM,
                      param3=LOITER_R, lat_deg=lat, lon_deg=lon, alt_m=ALT_REL))
    return items


def start_vehicle(work: Path, gcs_port: int, api_port: int, speedup: str = "10", *extra: str):
    log = open(work / "vehicle.log", "w")  # noqa: SIM115 - closed by stop_vehicle
    proc = subprocess.Popen(
        [sys.executable, "-m", "ppg_sitl.cli", "run", "--gcs-port", str(gcs_port), "--api-port",
         str(api_port), "--log-dir", str(work), "--speedup", speedup, "--seed", "1", *extra],
        stdout=log, stderr=subprocess.STDOUT, cwd=work, start_new_session=True)
    proc._log = log  # noqa: SLF001
    return proc


def stop_vehicle(proc) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    proc._log.close()  # noqa: SLF001


class Watcher:
    """A pymavlink client on one of the vehicle's ports, drained by a thread; keeps the truth
    and the mission events with the vehicle's simulated time."""

    def __init__(self, port: int | None = None, sysid: int = 1, source_system: int = 254,
                 heartbeat: bool = False):
        self.port = port or free_udp_port()
        self.sysid = sysid
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=source_system,
                                               source_component=191, dialect="development")
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)  # --speedup max
        self.msgs: collections.deque = collections.deque(maxlen=200000)
        self.sim_s = -math.inf
        self.appended = 0  #: messages ever appended to msgs
        self._cond = threading.Condition()
        self._stop = False
        threading.Thread(target=self._read, daemon=True).start()
        if heartbeat:  # a GCS's 1 Hz heartbeat (after the client under test has gone: no failsafe)
            threading.Thread(target=self._heartbeats, daemon=True).start()

    def _heartbeats(self):
        while not self._stop:
            time.sleep(1.0)
            if self.conn.target_system:
                try:
                    self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                 M.MAV_STATE_ACTIVE)
                except OSError:
                    return

    def _read(self):
        keep = {"HIL_STATE_QUATERNION", "MISSION_ITEM_REACHED", "MISSION_CURRENT", "HEARTBEAT",
                "STATUSTEXT", "COMMAND_ACK", "HOME_POSITION"}
        while not self._stop:
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.2)
            except OSError:
                return
            if m is None or m.get_srcSystem() != self.sysid:
                continue
            typ = m.get_type()
            if typ not in keep:
                continue
            with self._cond:
                if typ == "HIL_STATE_QUATERNION":
                    self.sim_s = m.time_usec * 1e-6
                self.msgs.append((self.sim_s, m))
                self.appended += 1
                self._cond.notify_all()  # (only for what is kept: a waiter wakes less often)

    def wait(self, typ: str, timeout: float, cond=None, since: float = -math.inf):
        """The first ``typ`` at simulated time >= ``since`` satisfying ``cond`` (wall timeout)."""
        deadline = time.monotonic() + timeout
        seen = 0  # entries looked at already: each wake-up scans only the new ones (a full scan
        # per wake-up, under the lock, starved the reader at --speedup max on a loaded machine)
        with self._cond:
            while True:
                dropped = self.appended - len(self.msgs)  # (maxlen dropped the oldest)
                for s, m in itertools.islice(self.msgs, max(0, seen - dropped), None):
                    if s >= since and m.get_type() == typ and (cond is None or cond(m)):
                        return s, m
                seen = self.appended
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.2))

    def wait_sim(self, until_s: float, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.sim_s < until_s:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.2))
        return True

    def states(self, s0: float, s1: float = math.inf) -> list:
        with self._cond:
            return [m for s, m in self.msgs if s0 <= s <= s1 and m.get_type() == "HIL_STATE_QUATERNION"]

    def texts(self) -> list[str]:
        with self._cond:
            return [m.text for _, m in self.msgs if m.get_type() == "STATUSTEXT"]

    def close(self):
        self._stop = True
        time.sleep(0.3)
        self.conn.close()


def radius_stats(states, lat: float, lon: float) -> tuple[float, float, float]:
    """(mean, min, max) horizontal distance of the states from (lat, lon), m."""
    kn = math.radians(1.0) * EARTH_R
    ke = kn * math.cos(math.radians(lat))
    r = [math.hypot((m.lat * 1e-7 - lat) * kn, (m.lon * 1e-7 - lon) * ke) for m in states]
    return sum(r) / len(r), min(r), max(r)


def check_loiter_end(w: Watcher, last_seq: int, lat: float, lon: float, radius: float,
                     timeout: float = 600.0) -> dict:
    """The last item reached, then the circle flown within 10 % of ``radius`` for one turn after
    SETTLE_S; returns the figures (asserts)."""
    got = w.wait("MISSION_ITEM_REACHED", timeout, cond=lambda m: m.seq == last_seq)
    assert got is not None, f"item {last_seq} never reached; texts: {w.texts()[-10:]}"
    s_reached = got[0]
    s0, s1 = s_reached + SETTLE_S, s_reached + SETTLE_S + CIRCLE_S
    assert w.wait_sim(s1 + 1.0, timeout), "the vehicle's clock stopped"
    st = w.states(s0, s1)
    assert len(st) > 10
    mean, lo, hi = radius_stats(st, lat, lon)
    out = {"reached_s": s_reached, "mean": mean, "min": lo, "max": hi, "radius": radius,
           "held": abs(lo - radius) <= 0.1 * radius and abs(hi - radius) <= 0.1 * radius}
    return out


def loiter_verdict(*outs: dict) -> None:
    """Every circle held within 10 % of its radius at every point (issue 8), judged after all
    circles so that the figures of each are in the message."""
    for o in outs:  # the figures in the captured output (pytest -rA shows them)
        print(f"loiter r={o['radius']:.0f} m: mean {o['mean']:.1f}, min {o['min']:.1f}, max {o['max']:.1f} m")
    missed = [o for o in outs if not o["held"]]
    assert not missed, f"loiter radius not held within 10 %: {missed}"
