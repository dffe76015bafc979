"""Same seed, same inputs, same flight (campaigns of many ``fly`` runs on loaded machines).

``fly`` starts the vehicle with ``--start-paused``: its simulated clock stands at t = 0 while the
mission is uploaded, the vehicle armed and put in AUTO (each answered), then fly sets SIM_PAUSE
to 0.  Before this, at ``--speedup max`` the upload, arming and AUTO reached the vehicle at a
simulated time that depended on the machine's load, so two runs with one seed flew differently.

Here: two ``fly`` runs of a short mission with one seed, one of them beside a busy process, give
byte-identical report JSON apart from the wall-clock fields (``REPORT_WALL_FIELDS``); another seed
differs.  And a paused vehicle answers every protocol while its clock does not move, and
SIM_PAUSE_AT runs it to a simulated time exactly.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import pytest

from ppg_sitl.fly import fly
from ppg_sitl.fly.report import REPORT_WALL_FIELDS
from ppg_sitl.sitl.config import DEFAULT_HOME
from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.testing.fixture import sitl_vehicle

pytestmark = pytest.mark.slow

EARTH_R = 6378137.0


def _short_mission(path):
    """QGC WPL 110: home (line 0), then two waypoints 250 m north and 250 m north-east of it."""
    lat, lon, ground = DEFAULT_HOME[0], DEFAULT_HOME[1], DEFAULT_HOME[2]
    dlat = math.degrees(250.0 / EARTH_R)
    dlon = math.degrees(250.0 / (EARTH_R * math.cos(math.radians(lat))))
    rows = [(0, 1, 0, lat, lon, ground), (1, 0, 3, lat + dlat, lon, 150.0),
            (2, 0, 3, lat + dlat, lon + dlon, 150.0)]
    lines = ["QGC WPL 110"] + [f"{s}\t{cur}\t{fr}\t16\t0\t0\t0\t0\t{a:.7f}\t{b:.7f}\t{h:.2f}\t1"
                               for s, cur, fr, a, b, h in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _comparable(rep) -> str:
    d = rep.to_dict()
    for k in REPORT_WALL_FIELDS:
        d.pop(k)
    return json.dumps(d, sort_keys=True)


def test_same_seed_same_report_even_on_a_loaded_machine(tmp_path):
    mission = _short_mission(tmp_path / "short.waypoints")
    kw = dict(timeout_s=150.0, plots=False)
    t0 = time.monotonic()
    a = fly(mission, seed=5, report_dir=tmp_path / "a", **kw)
    t_a = time.monotonic() - t0
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        t0 = time.monotonic()
        b = fly(mission, seed=5, report_dir=tmp_path / "b", **kw)
        t_b = time.monotonic() - t0
    finally:
        busy.kill()
        busy.wait()
    c = fly(mission, seed=6, report_dir=tmp_path / "c", **kw)
    print(f"\nseed 5: {t_a:.1f} s wall, beside a busy loop {t_b:.1f} s; sim {a.sim_time_s:.2f} s, "
          f"reached {a.reached}, max cross-track {a.max_cross_track_m:.3f} m; "
          f"seed 6: sim {c.sim_time_s:.2f} s, max cross-track {c.max_cross_track_m:.3f} m")
    assert a.completed and b.completed and c.completed, (a.end_reason, b.end_reason, c.end_reason)
    assert a.auto_result == "MAV_RESULT_ACCEPTED" and a.arm_result == "MAV_RESULT_ACCEPTED"
    # the timeline starts at the release: AUTO at simulated t = 0
    assert a.series["t"][0] == 0.0 and a.reached[0][0] > 0.0
    ja, jb, jc = _comparable(a), _comparable(b), _comparable(c)
    assert ja == jb, "same seed, different report"
    assert ja != jc, "a different seed gave the same report"
    assert (tmp_path / "a" / "report.json").read_text() != ""


def _param_id(m) -> str:
    pid = m.param_id
    return (pid.decode(errors="replace") if isinstance(pid, bytes) else pid).rstrip("\0")


def test_a_paused_vehicle_answers_every_protocol_and_its_clock_stands(tmp_path):
    from ppg_sitl.fly.missionfile import load_mission

    with sitl_vehicle("--start-paused", speedup=math.inf, seed=1) as v:
        mav = v.mav

        def boot_ms(mid, name):
            ack = v.command_long(M.MAV_CMD_REQUEST_MESSAGE, mid)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, name
            m = v.wait(name, 5.0)
            assert m is not None, name
            return m.time_boot_ms

        assert boot_ms(M.MAVLINK_MSG_ID_SYSTEM_TIME, "SYSTEM_TIME") == 0
        assert boot_ms(M.MAVLINK_MSG_ID_ATTITUDE, "ATTITUDE") == 0
        # heartbeats on the wall clock
        t_end = time.monotonic() + 2.6
        beats = 0
        while time.monotonic() < t_end:
            if v.wait("HEARTBEAT", t_end - time.monotonic()) is not None:
                beats += 1
        assert beats >= 2
        # the whole parameter list
        mav.param_request_list_send(v.sysid, 1)
        seen: set[int] = set()
        count = None
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and (count is None or len(seen) < count):
            m = v.wait("PARAM_VALUE", 2.0)
            if m is None:
                break
            count = m.param_count
            seen.add(m.param_index)
        assert count is not None and len(seen) == count
        # mission upload and download
        items = load_mission(_short_mission(tmp_path / "m.waypoints")).items
        assert v.upload_mission(items) == M.MAV_MISSION_ACCEPTED
        mav.mission_request_list_send(v.sysid, 1, 0)
        cnt = v.wait("MISSION_COUNT", 5.0)
        assert cnt is not None and cnt.count == len(items)
        for seq in range(cnt.count):
            mav.mission_request_int_send(v.sysid, 1, seq, 0)
            it = v.wait("MISSION_ITEM_INT", 5.0, cond=lambda m, s=seq: m.seq == s)
            assert it is not None and it.x == int(round(items[seq].lat_deg * 1e7))
        mav.mission_ack_send(v.sysid, 1, M.MAV_MISSION_ACCEPTED, 0)
        # commands before the autopilot's first update: arming (it starts armed) and AUTO
        assert v.arm().result == M.MAV_RESULT_ACCEPTED
        assert v.set_mode("AUTO").result == M.MAV_RESULT_ACCEPTED
        hb = v.wait("HEARTBEAT", 3.0)
        assert hb is not None and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert boot_ms(M.MAVLINK_MSG_ID_SYSTEM_TIME, "SYSTEM_TIME") == 0  # still at t = 0
        assert boot_ms(M.MAVLINK_MSG_ID_ATTITUDE, "ATTITUDE") == 0

        def set_param(name, value):
            mav.param_set_send(v.sysid, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
            pv = v.wait("PARAM_VALUE", 60.0, cond=lambda m: _param_id(m) == name)
            assert pv is not None and pv.param_value == value, name

        # run to t = 2 s exactly: SIM_PAUSE_AT 2, SIM_PAUSE 0; the vehicle says SIM_PAUSE 1 there
        set_param("SIM_PAUSE_AT", 2.0)
        set_param("SIM_PAUSE", 0.0)
        held = v.wait("PARAM_VALUE", 120.0,
                      cond=lambda m: _param_id(m) == "SIM_PAUSE" and m.param_value == 1.0)
        assert held is not None
        assert boot_ms(M.MAVLINK_MSG_ID_SYSTEM_TIME, "SYSTEM_TIME") == 2000
        time.sleep(1.0)
        assert boot_ms(M.MAVLINK_MSG_ID_ATTITUDE, "ATTITUDE") == 2000
        # released: the clock runs on
        set_param("SIM_PAUSE", 0.0)
        m = v.wait("ATTITUDE", 60.0, cond=lambda m: m.time_boot_ms > 3000)
        assert m is not None
