"""The bundled autopilot flying the model in a ``ppg-sitl run`` subprocess, driven over MAVLink.

pymavlink as the ground station (ppg_sitl.testing.fixture): upload a box, arm, AUTO, the last
waypoint is reached; RTL loiters at home within 10 % of the radius; GUIDED reposition; the
battery failsafe and its action parameter; an item the autopilot cannot fly is refused at
upload.  Positions are checked against the truth (HIL_STATE_QUATERNION).

PPG_SITL_TEST_ARGS adds ``ppg-sitl run`` options (e.g. ``--autopilot MODULE:FACTORY`` to run
these against another autopilot).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import pytest

from ppg_sitl.sitl.mavlink.dialect import mavlink as M

pytest.importorskip("pymavlink")
from ppg_sitl.testing.fixture import sitl_vehicle  # noqa: E402

HOME = (47.397742, 8.545594, 488.0)
MISSIONS = Path(__file__).resolve().parent.parent / "missions"
EXTRA = tuple(os.environ.get("PPG_SITL_TEST_ARGS", "").split())
R_EARTH = 6378137.0

pytestmark = pytest.mark.slow


def ne_of(lat, lon):
    return (math.radians(lat - HOME[0]) * R_EARTH,
            math.radians(lon - HOME[1]) * R_EARTH * math.cos(math.radians(HOME[0])))


def latlon_of(n, e):
    return (HOME[0] + math.degrees(n / R_EARTH),
            HOME[1] + math.degrees(e / (R_EARTH * math.cos(math.radians(HOME[0])))))


def truth_ne(v, timeout=10.0):
    m = v.wait("HIL_STATE_QUATERNION", timeout)
    assert m is not None
    return ne_of(m.lat * 1e-7, m.lon * 1e-7)


def wait_text(v, needle, timeout):
    m = v.wait("STATUSTEXT", timeout, cond=lambda m: needle in m.text)
    return m.text if m is not None else None


def until_accepted(send, timeout=120.0):
    """Repeat a command until ACCEPTED (the estimator must converge, ~20 s of simulated time, before
    the vehicle has a position to go from); the last COMMAND_ACK."""
    deadline = time.monotonic() + timeout
    ack = None
    while time.monotonic() < deadline:
        ack = send()
        if ack is not None and ack.result == M.MAV_RESULT_ACCEPTED:
            return ack
        time.sleep(0.2)
    return ack


def current_mode(v, timeout=20.0):
    hb = v.wait("HEARTBEAT", timeout, cond=lambda m: m.type == M.MAV_TYPE_PARAFOIL)
    return hb.custom_mode if hb is not None else None


def px4(main, sub=0):
    return main << 16 | sub << 24


def circle_errors(v, centre, radius, sim_seconds, rate_hz=10.0):
    """|distance from centre - radius| of the truth over ``sim_seconds`` (HIL_STATE_QUATERNION)."""
    errs = []
    n = int(sim_seconds * rate_hz)
    deadline = time.monotonic() + 600.0
    while len(errs) < n and time.monotonic() < deadline:
        m = v.wait("HIL_STATE_QUATERNION", 10.0)
        assert m is not None
        p = ne_of(m.lat * 1e-7, m.lon * 1e-7)
        errs.append(abs(math.hypot(p[0] - centre[0], p[1] - centre[1]) - radius))
    return errs


def start(**kw):
    return sitl_vehicle(*EXTRA, speedup=math.inf, **kw)


def test_box_mission_in_auto_reaches_the_last_waypoint():
    with start() as v:
        assert current_mode(v) == px4(4, 3)  # starts in LOITER, armed
        hb = v.wait("HEARTBEAT", 5.0)
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert v.upload_mission(str(MISSIONS / "box.plan")) == M.MAV_MISSION_ACCEPTED
        assert v.arm().result == M.MAV_RESULT_ACCEPTED  # armed already: accepted
        ack = until_accepted(lambda: v.set_mode("AUTO"))
        assert ack.result == M.MAV_RESULT_ACCEPTED
        reached = []
        deadline = time.monotonic() + 600
        while 4 not in reached and time.monotonic() < deadline:
            m = v.wait("MISSION_ITEM_REACHED", 60.0)
            assert m is not None, f"reached so far {reached}"
            reached.append(m.seq)
        assert reached[:5] == [0, 1, 2, 3, 4]
        cur = v.wait("MISSION_CURRENT", 10.0)
        assert cur is not None and cur.seq == 4
        # the last item is a loiter (60 m) at home: held within 10 %
        errs = circle_errors(v, (0.0, 0.0), 60.0, 300.0)
        assert max(errs[1500:]) < 6.0, max(errs[1500:])


def test_rtl_loiters_at_home_within_ten_percent_of_the_radius():
    with start(params={"LOITER_RAD": 80}) as v:
        # out to a point 600 m north first (GUIDED), then home
        lat, lon = latlon_of(600.0, 0.0)
        ack = until_accepted(lambda: v.command_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat, lon, 150))
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert current_mode(v) == px4(6)
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            p = truth_ne(v)
            if math.hypot(p[0] - 600.0, p[1]) < 120.0:
                break
        assert math.hypot(p[0] - 600.0, p[1]) < 120.0
        assert v.command_long(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
        assert wait_text(v, "RTL: at home, loitering", 300.0)
        errs = circle_errors(v, (0.0, 0.0), 80.0, 300.0)
        assert max(errs[1500:]) < 8.0, max(errs[1500:])


def test_guided_reposition_circles_the_new_point():
    with start() as v:
        lat, lon = latlon_of(-300.0, 400.0)
        ack = until_accepted(lambda: v.command_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 70, math.nan, lat, lon, 140))
        assert ack.result == M.MAV_RESULT_ACCEPTED
        errs = circle_errors(v, (-300.0, 400.0), 70.0, 300.0)
        assert max(errs[1800:]) < 7.0, max(errs[1800:])
        gp = v.wait("GLOBAL_POSITION_INT", 5.0)
        assert gp.relative_alt == pytest.approx(140_000, abs=10_000)  # the estimate, mm above home


def test_battery_failsafe_action_and_unsupported_items():
    with start(params={"FS_BATT_ACTION": 2}) as v:
        # an item the autopilot cannot fly is refused at upload
        v.mav.mission_count_send(v.sysid, 1, 1, 0)
        assert v.wait("MISSION_REQUEST_INT", 5.0) is not None
        v.mav.mission_item_int_send(v.sysid, 1, 0, 3, M.MAV_CMD_NAV_VTOL_TAKEOFF, 0, 1, 0, 0, 0, 0,
                                    int(HOME[0] * 1e7), int(HOME[1] * 1e7), 100.0, 0)
        ack = v.wait("MISSION_ACK", 5.0)
        assert ack is not None and ack.type == M.MAV_MISSION_UNSUPPORTED
        assert v.command_long(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
        assert current_mode(v) == px4(4, 5)
        v.mav.param_set_send(v.sysid, 1, b"SIM_BATT_FAIL", 1.0, M.MAV_PARAM_TYPE_REAL32)
        assert wait_text(v, "Failsafe: battery failed; LOITER", 30.0)
        assert current_mode(v) == px4(4, 3)
        # disarm and arm again: the checks pass (GPS fix, estimator converged)
        assert v.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
        assert v.arm().result == M.MAV_RESULT_ACCEPTED


def test_modes_through_every_mechanism_and_gcs_loss_failsafe():
    with start(params={"FS_GCS_TIMEOUT": 2}) as v:
        assert v.upload_mission(str(MISSIONS / "box.plan")) == M.MAV_MISSION_ACCEPTED
        ack = v.command_long(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_MISSION)
        assert ack.result == M.MAV_RESULT_ACCEPTED and current_mode(v) == px4(4, 4)
        ack = v.command_long(M.MAV_CMD_DO_SET_MODE, 1, px4(4, 5))  # full custom_mode (MAVProxy)
        assert ack.result == M.MAV_RESULT_ACCEPTED and current_mode(v) == px4(4, 5)
        v.mav.set_mode_send(v.sysid, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4(4, 3))
        assert v.wait("HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == px4(4, 3)) is not None
        ack = v.command_long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        # the GCS falls silent (no heartbeats) for longer than FS_GCS_TIMEOUT, wall and sim
        texts = []
        deadline = time.monotonic() + 6.0
        while time.monotonic() < deadline:
            m = v.conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
            if m is not None:
                texts.append(m.text)
        assert any("Failsafe: GCS link lost; RTL" in t for t in texts), texts
        assert current_mode(v) == px4(4, 5)


def test_home_line_of_a_wpl_file_is_not_flown():
    """MAVProxy's `wp load` sends line 0 (home, absolute frame, current) as item 0: skipped."""
    with start() as v:
        assert v.upload_mission(str(MISSIONS / "figure-eight.waypoints")) == M.MAV_MISSION_ACCEPTED
        ack = until_accepted(lambda: v.command_long(M.MAV_CMD_MISSION_START, 0, 0))
        assert ack.result == M.MAV_RESULT_ACCEPTED and current_mode(v) == px4(4, 4)
        cur = v.wait("MISSION_CURRENT", 30.0, cond=lambda m: m.mission_state == M.MISSION_STATE_ACTIVE)
        assert cur is not None and cur.seq == 1
        m = v.wait("MISSION_ITEM_REACHED", 300.0)
        assert m is not None and m.seq == 1


def test_telemetry_reports_the_estimate_and_hil_state_the_truth():
    from ppg_sitl.sitl.process import SitlConfig, VehicleProcess

    p = VehicleProcess(SitlConfig(gcs=None, api=("127.0.0.1", 0), tlog=False, speedup=math.inf))
    try:
        ap = p.autopilot
        while p.t < 60.0 and ap.nav is None:
            p.step()
        nav = ap.nav
        assert nav is not None, "the estimate did not converge in 60 s"
        tel = p.telemetry
        gp = tel.encode(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
        assert gp.lat == round(nav.lat_deg * 1e7) and gp.alt == round(nav.alt_msl_m * 1000)
        att = tel.encode(M.MAVLINK_MSG_ID_ATTITUDE)
        assert att.yaw == pytest.approx(nav.yaw, abs=1e-6)
        hud = tel.encode(M.MAVLINK_MSG_ID_VFR_HUD)
        assert hud.airspeed == pytest.approx(nav.airspeed_m_s, rel=1e-6)
        wc = tel.encode(M.MAVLINK_MSG_ID_WIND_COV)
        assert wc.wind_x == pytest.approx(float(nav.wind_ned_m_s[0]), abs=1e-6)
        hil = tel.encode(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)
        tr = p.truth()
        assert hil.vx == round(float(tr.vel_ned[0]) * 100)  # the truth, not the estimate
    finally:
        p.close()


def test_run_start_line_says_where_to_connect():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "ppg_sitl.cli", "run", "--gcs-port", "0", "--api-port", "0",
                          "--no-tlog", "--speedup", "max", "--duration", "0.5", "--disarmed", "--instance", "2"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    line = next(s for s in out.stdout.splitlines() if s.startswith("ppg-sitl: "))
    assert "system id 3" in line and "GCS none" in line and "API none" in line
    assert "mode LOITER" in line and "disarmed" in line and "bundled autopilot" in line
