"""QGroundControl's connection sequence, spoken by pymavlink, and a pymavlink script flying a .plan.

QGC (PX4 firmware plugin, which is what it picks for a vehicle reporting PX4's
custom_mode layout) on connecting: AUTOPILOT_VERSION via MAV_CMD_REQUEST_MESSAGE;
the standard modes via AVAILABLE_MODES; the full parameter list
(PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for every index missed);
then mission upload and download with MISSION_REQUEST_INT only (it never
sends the float MISSION_REQUEST); mode changes with DO_SET_STANDARD_MODE.
The test drops every seventh PARAM_VALUE on purpose so that the re-requests by
index are exercised, flies to the mission's loiter in MISSION mode, then RTL,
and checks the loiter circles (the mission's and the RTL loiter at home).
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from pathlib import Path

import pytest

from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.modes import PX4_AUTO_RTL, PX4_MAIN_AUTO, px4_custom_mode
from ppg_sitl.testing.sitl_vehicle import free_udp_port
from tests.interop_helpers import (
    HOME,
    LOITER_R,
    Watcher,
    check_loiter_end,
    have_autopilot,
    loiter_verdict,
    radius_stats,
    short_mission,
    start_vehicle,
    stop_vehicle,
)

ROOT = Path(__file__).resolve().parent.parent
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not have_autopilot(), reason="no bundled autopilot yet")]


class QgcLike:
    """A ground station's link on the vehicle's GCS port, read synchronously (no thread)."""

    def __init__(self):
        from pymavlink import mavutil

        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=255,
                                               source_component=190, dialect="development")
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.mav = self.conn.mav
        self._hb = 0.0
        self._stop = threading.Event()
        threading.Thread(target=self._heartbeats, daemon=True).start()

    def _heartbeats(self):
        """QGC's 1 Hz GCS heartbeat, whatever the test is doing (else the GCS-loss failsafe)."""
        while not self._stop.wait(1.0):
            if self.conn.target_system:
                try:
                    self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                            M.MAV_STATE_ACTIVE)
                except OSError:
                    return

    def recv(self, types, timeout: float, cond=None):
        types = [types] if isinstance(types, str) else list(types)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=types, blocking=True, timeout=0.2)
            if m is not None and m.get_srcSystem() == 1 and (cond is None or cond(m)):
                return m
        return None

    def drain(self, max_s: float = 10.0) -> None:
        """Discard what queued while the test watched another link: raw datagrams, unparsed.
        (Parsing each one never caught up with the flood at --speedup max: every command spent
        all of ``max_s`` here, while the vehicle flew on for minutes of simulated time.)"""
        deadline = time.monotonic() + max_s
        while time.monotonic() < deadline:
            try:
                self.conn.port.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # (an ICMP error from an earlier send)
                break

    def param_set(self, name: str, value: float, timeout: float = 5.0, tries: int = 4):
        """PARAM_SET, resent until the vehicle's PARAM_VALUE of ``name`` says ``value``, as QGC's
        ParameterManager does; returns that PARAM_VALUE (None: never confirmed)."""
        self.drain()
        for _ in range(tries):
            self.mav.param_set_send(1, 1, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32)
            m = self.recv("PARAM_VALUE", timeout, cond=lambda m: m.param_id == name
                          and m.param_value == float(value))
            if m is not None:
                return m
        return None

    def cmd(self, command: int, *p: float, timeout: float = 5.0, tries: int = 4):
        """COMMAND_LONG, resent with an incremented confirmation until ACKed, as QGC does."""
        self.drain()
        pp = list(p) + [0.0] * (7 - len(p))
        for confirmation in range(tries):
            self.mav.command_long_send(1, 1, command, confirmation, *pp)
            ack = self.recv("COMMAND_ACK", timeout, cond=lambda m: m.command == command)
            if ack is not None:
                return ack
        return None

    #: QGC's ParameterManager: PARAM_REQUEST_LIST again after 5 s of nothing (4 retries), then
    #: the missing indices re-requested in batches of 10, each index at most 5 times, the wait
    #: restarted by every PARAM_VALUE that comes (here with wall-clock timeouts generous enough
    #: for a loaded machine: the vehicle at --speedup max floods this link with telemetry)
    LIST_RETRIES, READ_RETRIES, READ_BATCH, PARAM_WAIT_S = 4, 5, 10, 5.0

    def _collect(self, got: dict, pending, wait_s: float, drop=lambda i: False) -> int | None:
        """Store every PARAM_VALUE that comes while ``pending(param_count seen so far)`` holds,
        until none came for ``wait_s``; returns the last param_count seen."""
        total = None
        while pending(total):
            m = self.recv("PARAM_VALUE", wait_s)
            if m is None:
                break
            total = m.param_count
            if 0 <= m.param_index < total and not drop(m.param_index):
                got[m.param_index] = (m.param_id, m.param_value)
        return total

    def param_download(self, drop_every: int = 7) -> dict[str, float]:
        """PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for each index missing (here every
        ``drop_every``-th is ignored on purpose the first time it comes), as QGC's ParameterManager
        does."""
        got: dict[int, tuple[str, float]] = {}
        dropped: set[int] = set()
        total = None

        def drop(i: int) -> bool:  # "lost": the first copy of every drop_every-th index
            if i % drop_every == 3 and i not in got and i not in dropped:
                dropped.add(i)
                return True
            return False

        for _ in range(1 + self.LIST_RETRIES):
            self.mav.param_request_list_send(1, 1)
            total = self._collect(got, lambda n: n is None or len(got) < n, self.PARAM_WAIT_S,
                                  drop) or total
            if total:
                break
        assert total, "no PARAM_VALUE"
        assert dropped, "nothing was dropped: the re-request path was not exercised"
        tries: dict[int, int] = {}
        while missing := [i for i in range(total) if i not in got]:
            batch = missing[:self.READ_BATCH]
            for i in batch:
                tries[i] = tries.get(i, 0) + 1
                if tries[i] > self.READ_RETRIES:
                    break
                self.mav.param_request_read_send(1, 1, b"", i)
            else:
                self._collect(got, lambda n, b=batch: any(i not in got for i in b),
                              self.PARAM_WAIT_S)
                continue
            break
        assert len(got) == total, f"{total - len(got)} parameters never arrived (tries {tries})"
        return {name: value for name, value in got.values()}

    def upload_int_only(self, items) -> None:
        self.mav.mission_count_send(1, 1, len(items), 0)
        while True:
            m = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 10)
            assert m is not None, "upload stalled"
            assert m.get_type() != "MISSION_REQUEST", "the vehicle asked with the float MISSION_REQUEST"
            if m.get_type() == "MISSION_ACK":
                assert m.type == M.MAV_MISSION_ACCEPTED, m
                return
            it = items[m.seq]
            self.mav.mission_item_int_send(1, 1, it.seq, it.frame, it.command, 0, it.autocontinue,
                                           it.param1, it.param2, it.param3, it.param4,
                                           int(round(it.lat_deg * 1e7)), int(round(it.lon_deg * 1e7)),
                                           it.alt_m, 0)

    def download_int_only(self, n: int) -> list:
        self.mav.mission_request_list_send(1, 1, 0)
        cnt = self.recv("MISSION_COUNT", 10)
        assert cnt is not None and cnt.count == n, cnt
        out = []
        for i in range(n):
            self.mav.mission_request_int_send(1, 1, i, 0)
            m = self.recv("MISSION_ITEM_INT", 5, cond=lambda m, i=i: m.seq == i)
            assert m is not None, f"item {i} not sent"
            out.append(m)
        self.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, 0)
        return out

    def close(self):
        self._stop.set()
        time.sleep(0.1)
        self.conn.close()


def test_qgc_connection_sequence_then_mission_and_rtl(tmp_path):
    gcs = QgcLike()
    api = Watcher()
    # The clock is held while the GCS connects (``--start-paused``; the HEARTBEAT still comes once a
    # wall second) and released before arming: QGC connects to a vehicle in real time, seconds of
    # flight.  Here, at --speedup max on a loaded machine, the sequence once took ~1000 simulated
    # seconds of loitering, so the battery failsafe (20 %, 1195 s) sent the vehicle home in the
    # middle of the circle being judged.
    veh = start_vehicle(tmp_path, gcs.port, api.port, "max", "--start-paused")
    try:
        assert gcs.recv("HEARTBEAT", 300) is not None, "vehicle did not start"  # (cold numba)
        # AUTOPILOT_VERSION via REQUEST_MESSAGE
        ack = gcs.cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        av = gcs.recv("AUTOPILOT_VERSION", 5)
        assert av is not None and av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        # AVAILABLE_MODES: all of them (param2 0)
        ack = gcs.cmd(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        modes = {}
        while (m := gcs.recv("AVAILABLE_MODES", 3)) is not None:
            modes[m.mode_index] = m
            if len(modes) == m.number_modes:
                break
        std = {m.standard_mode for m in modes.values()}
        assert {M.MAV_STANDARD_MODE_MISSION, M.MAV_STANDARD_MODE_SAFE_RECOVERY} <= std, std
        # the full parameter download, re-requesting by index what was missed
        params = gcs.param_download()
        assert {"SIM_WIND_SPD", "LOITER_RAD", "WP_RADIUS", "CRUISE_SPD"} <= set(params)
        loiter_rad = params["LOITER_RAD"]
        # mission upload answering MISSION_REQUEST_INT only, then download with it only
        items = short_mission()
        gcs.upload_int_only(items)
        got = gcs.download_int_only(len(items))
        for it, g in zip(items, got):
            assert (g.seq, g.command, g.frame) == (it.seq, it.command, it.frame)
            assert g.x == round(it.lat_deg * 1e7) and g.y == round(it.lon_deg * 1e7)
        # the clock released (the vehicle's PARAM_VALUE SIM_PAUSE 0), then arm, MISSION, fly to the loiter
        assert gcs.param_set("SIM_PAUSE", 0.0) is not None, "the clock was not released"
        ack = gcs.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        ack = gcs.cmd(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_MISSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        last = items[-1]
        out = check_loiter_end(api, last.seq, last.lat_deg, last.lon_deg, LOITER_R)
        print("mission loiter", out)
        # RTL (SAFE_RECOVERY): home, then the loiter at home (LOITER_RAD)
        s_cmd = api.sim_s
        ack = gcs.cmd(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_SAFE_RECOVERY)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        # the RTL's start in simulated time from the vehicle's own HEARTBEAT: at --speedup max the
        # watcher's latest time may lag the vehicle by minutes of simulation on a loaded machine
        # (the RTL circle was once judged before the RTL began: the mission loiter 300 m away)
        rtl_mode = px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_RTL)
        got = api.wait("HEARTBEAT", 120, cond=lambda m: m.custom_mode == rtl_mode, since=s_cmd)
        assert got is not None, "the vehicle never reported RTL"
        s_rtl = got[0]
        circle = 2 * math.pi * loiter_rad / 8.0  # ~300 m to home, settle, then one turn
        assert api.wait_sim(s_rtl + 120.0 + circle, 600)
        st = api.states(s_rtl + 120.0, s_rtl + 120.0 + circle)
        mean, lo, hi = radius_stats(st, HOME[0], HOME[1])
        rtl = {"rtl": True, "mean": mean, "min": lo, "max": hi, "radius": loiter_rad,
               "held": abs(lo - loiter_rad) <= 0.1 * loiter_rad and abs(hi - loiter_rad) <= 0.1 * loiter_rad}
        loiter_verdict(out, rtl)
    finally:
        stop_vehicle(veh)
        gcs.close()
        api.close()


# ---------------------------------------------------------------- a pymavlink script flies a .plan
def fly_plan_with_pymavlink(plan_path: Path, port: int, timeout: float = 600.0) -> dict:
    """What a user's pymavlink script does: read the .plan (QGC JSON), upload it, arm, AUTO, wait for
    the last item.  Plain pymavlink, nothing from ppg_sitl."""
    from pymavlink import mavutil

    doc = json.loads(plan_path.read_text())
    items = doc["mission"]["items"]
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)  # the vehicle runs at max speed
    try:
        assert conn.wait_heartbeat(timeout=120) is not None
        conn.mav.mission_count_send(1, 1, len(items), 0)
        while True:
            m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                                blocking=True, timeout=10)
            assert m is not None, "upload stalled"
            if m.get_type() == "MISSION_ACK":
                assert m.type == 0, m
                break
            it = items[m.seq]
            p = [math.nan if v is None else float(v) for v in it["params"]]
            conn.mav.mission_item_int_send(1, 1, m.seq, it["frame"], it["command"], 0,
                                           1 if it.get("autoContinue", True) else 0, p[0], p[1], p[2], p[3],
                                           int(round((p[4] if math.isfinite(p[4]) else 0) * 1e7)),
                                           int(round((p[5] if math.isfinite(p[5]) else 0) * 1e7)),
                                           p[6] if math.isfinite(p[6]) else 0.0, 0)
        conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                   4, 4, 0, 0, 0, 0)  # PX4 layout: AUTO / MISSION
        last = len(items) - 1
        reached = []
        deadline = time.monotonic() + timeout
        hb = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= hb:  # a GCS heartbeat once a second (the link-loss failsafe)
                hb = time.monotonic() + 1.0
                conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
            m = conn.recv_match(type=["MISSION_ITEM_REACHED", "HEARTBEAT"], blocking=True, timeout=0.5)
            if m is not None and m.get_type() == "MISSION_ITEM_REACHED":
                reached.append(m.seq)
                if m.seq == last:
                    break
        return {"reached": reached, "last": last}
    finally:
        conn.close()


def test_pymavlink_script_flies_a_plan_file(tmp_path):
    plan = ROOT / "missions" / "box.plan"
    api = Watcher()
    gcs = free_udp_port()
    veh = start_vehicle(tmp_path, gcs, api.port, "max")
    try:
        out = fly_plan_with_pymavlink(plan, gcs)
        assert out["reached"] and out["reached"][-1] == out["last"], out
        doc = json.loads(plan.read_text())
        it = doc["mission"]["items"][-1]
        assert it["command"] == M.MAV_CMD_NAV_LOITER_UNLIM
        loiter_verdict(check_loiter_end(api, out["last"], it["params"][4], it["params"][5],
                                        it["params"][2]))
    finally:
        stop_vehicle(veh)
        api.close()
