"""``ppg-sitl fly``: mission files, the plumbing (ports, cleanup, reentrancy, report), and flights
with the bundled autopilot (skipped until it plugs into the slot)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from ppg_sitl.fly import MissionFileError, fly, load_mission
from ppg_sitl.fly.missionfile import parse_plan, parse_wpl, parse_yaml
from ppg_sitl.sitl.mavlink.dialect import mavlink as M

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"
FAKE = ["--sim", "ppg_sitl.testing.fakesim:create_sim"]
REPORT_KEYS = ("completed", "waypoints_reached", "waypoints_total", "sim_time_s", "wall_time_s",
               "max_cross_track_m", "rms_cross_track_m", "max_altitude_error_m", "energy_Wh")


def have_autopilot() -> bool:
    try:
        import autopilot
    except ImportError:
        return False
    return callable(getattr(autopilot, "create_autopilot", None))


needs_autopilot = pytest.mark.skipif(not have_autopilot(), reason="the bundled autopilot has no "
                                     "create_autopilot() yet")


# ------------------------------------------------------------------ mission files
def test_every_bundled_mission_loads():
    files = sorted(p for p in MISSIONS.iterdir() if p.suffix in (".plan", ".waypoints", ".yaml"))
    assert len(files) >= 5
    for p in files:
        m = load_mission(p)
        assert m.items or m.scenario, p
        for it in m.nav_items():
            if it.has_position:
                assert -90 <= it.lat_deg <= 90 and -180 <= it.lon_deg <= 180


def test_wpl_home_line_and_plan_doJumpId():
    m = load_mission(MISSIONS / "figure-eight.waypoints")
    assert m.wpl_home_item and m.home is not None and m.items[0].frame == M.MAV_FRAME_GLOBAL
    assert m.nav_items()[0].seq == 1  # line 0 (home) is not a waypoint to reach
    plan = {"fileType": "Plan", "mission": {"items": [
        {"type": "SimpleItem", "command": 16, "frame": 3, "doJumpId": 7,
         "params": [0, 0, 0, 0, 47.0, 8.0, 100]},
        {"type": "SimpleItem", "command": 16, "frame": 3, "doJumpId": 8,
         "params": [0, 0, 0, 0, 47.001, 8.0, 100]},
        {"type": "SimpleItem", "command": 177, "frame": 2, "doJumpId": 9,
         "params": [7, 2, 0, 0, None, None, None]}]}}
    m = parse_plan(json.dumps(plan), "x.plan")
    assert m.items[2].param1 == 0.0  # doJumpId 7 is sequence 0
    assert math.isnan(m.items[2].lat_deg)


@pytest.mark.parametrize("text, where", [
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.0\t8.0\t100\t1\n1\t0\t3\t16\t0\t0\t0\t0\t95.0\t8.0\t100\t1\n",
     ("x.waypoints:3", "latitude")),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.0\t8.0\t100\t1\n1\t0\t3\t16\t0\t0\t0\t0\t47.0\tabc\t100\t1\n",
     ("x.waypoints:3", "longitude")),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.0\t8.0\t100\n", ("x.waypoints:2", "12 fields")),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.0\t8.0\t100\t1\n2\t0\t3\t16\t0\t0\t0\t0\t47\t8\t1\t1\n",
     ("x.waypoints:3", "index")),
    ("QGC WPL 100\n", ("x.waypoints:1", "header")),
])
def test_wpl_errors_name_line_and_field(text, where):
    with pytest.raises(MissionFileError) as e:
        parse_wpl(text, "x.waypoints")
    for w in where:
        assert w in str(e.value)


def test_plan_and_yaml_errors_name_the_field():
    bad = {"fileType": "Plan", "mission": {"items": [
        {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, 0, 47.0, 8.0, 100]},
        {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, 0, 47.0, None, 100]}]}}
    with pytest.raises(MissionFileError, match=r"mission.items\[1\].*params\[5\]"):
        parse_plan(json.dumps(bad), "x.plan")
    with pytest.raises(MissionFileError, match=r"x.plan:3"):
        parse_plan('{"fileType": "Plan",\n "mission": {\n "items": [,]}}', "x.plan")
    bad["mission"]["items"][1] = {"type": "ComplexItem", "complexItemType": "survey"}
    with pytest.raises(MissionFileError, match=r"items\[1\].*'type'"):
        parse_plan(json.dumps(bad), "x.plan")
    with pytest.raises(MissionFileError, match="scenario.*unknown"):
        parse_yaml("scenario: {kind: step, speed: 3}\n", "x.yaml")
    with pytest.raises(MissionFileError, match=r"x.yaml:[23]: not valid YAML"):
        parse_yaml("name: a\nwind: [1, 2\n", "x.yaml")
    with pytest.raises(MissionFileError, match="wind.*gust"):
        parse_yaml("scenario: {kind: step}\nwind: {gust: 3}\n", "x.yaml")


def test_paper_scenario_file():
    m = load_mission(MISSIONS / "paper_fig9.yaml")
    sc = m.scenario
    assert sc["forward_speed_m_s"] == 8.0 and sc["heading_change_deg"] == 90.0
    assert sc["alt_change_m"] == 0.0 and m.disarmed_start


def test_malformed_file_is_not_uploaded(tmp_path):
    p = tmp_path / "bad.waypoints"
    p.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.0\t8.0\t100\t1\n1\t0\t3\t16\t0\t0\t0\t0\t47\t8\n")
    r = subprocess.run([sys.executable, "-m", "ppg_sitl.cli", "fly", str(p), "--report", str(tmp_path / "r")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "bad.waypoints:3" in r.stderr
    assert not (tmp_path / "r").exists()  # no vehicle was started


# ------------------------------------------------------------------ plumbing (no autopilot)
def test_fly_plumbing_report_and_cleanup(tmp_path):
    """Without the autopilot nothing flies the mission: the upload is accepted, the report is
    written with every key, the flight is not complete and the vehicle process is gone."""
    rep = fly(MISSIONS / "box.plan", autopilot=False, timeout_s=20, report_dir=tmp_path,
              extra_args=FAKE)
    d = json.loads((tmp_path / "report.json").read_text())
    for k in REPORT_KEYS:
        assert k in d
    assert d["completed"] is False and rep.exit_code == 1
    assert d["waypoints_total"] == 5 and d["waypoints_reached"] == 0
    assert d["sim_time_s"] >= 20.0
    assert (tmp_path / "track.png").stat().st_size > 1000
    assert (tmp_path / "timeseries.png").stat().st_size > 1000
    assert (tmp_path / "vehicle.log").exists()
    assert not _vehicles_with(str(tmp_path))


def _vehicles_with(marker: str) -> list[int]:
    """PIDs of running processes whose command line mentions ``marker``."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if marker in cmd and "ppg_sitl.cli run" in cmd:
            out.append(int(d.name))
    return out


def test_two_flights_at_once(tmp_path):
    """fly is reentrant: two flights in one process at the same time, each on its own ports."""
    reps = {}

    def go(k):
        reps[k] = fly(MISSIONS / "box.plan", autopilot=False, timeout_s=10, seed=k,
                      report_dir=tmp_path / str(k), extra_args=FAKE)

    th = [threading.Thread(target=go, args=(k,)) for k in (1, 2)]
    for t in th:
        t.start()
    for t in th:
        t.join(120)
    assert set(reps) == {1, 2}
    for k in (1, 2):
        assert reps[k].sim_time_s >= 10.0
        assert reps[k].link["received"] > 100
        assert json.loads((tmp_path / str(k) / "report.json").read_text())["seed"] == k


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_vehicle_killed_when_the_caller_is_interrupted(tmp_path):
    script = textwrap.dedent(f"""
        import sys
        from ppg_sitl.fly import fly
        try:
            fly({str(MISSIONS / 'box.plan')!r}, autopilot=False, timeout_s=1e5, speedup=1.0,
                report_dir={str(tmp_path)!r}, extra_args={FAKE!r})
        except KeyboardInterrupt:
            print("interrupted", flush=True)
            sys.exit(3)
    """)
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not _vehicles_with(str(tmp_path)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _vehicles_with(str(tmp_path)), "the vehicle never started"
        time.sleep(1.0)
        child.send_signal(signal.SIGINT)
        out, _ = child.communicate(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == 3 and "interrupted" in out
    deadline = time.monotonic() + 10
    while _vehicles_with(str(tmp_path)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _vehicles_with(str(tmp_path))


def test_fixture_context_manager_starts_and_stops():
    from ppg_sitl.testing.fixture import sitl_vehicle

    with sitl_vehicle(*FAKE, autopilot=False, speedup=5) as v:
        assert v.alive()
        assert v.upload_mission(MISSIONS / "box.plan") == M.MAV_MISSION_ACCEPTED
        pid = v.proc.pid
    assert v.proc.poll() is not None
    assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text()


# ------------------------------------------------------------------ flights (the autopilot)
@needs_autopilot
@pytest.mark.slow
@pytest.mark.parametrize("name", ["box.plan", "figure-eight.waypoints"])
def test_mission_flown_to_completion(name, tmp_path):
    rep = fly(MISSIONS / name, report_dir=tmp_path)
    assert rep.completed, rep.end_reason
    assert rep.waypoints_reached == rep.waypoints_total
    assert rep.max_cross_track_m < 50.0
    assert rep.energy_Wh > 0.0


@needs_autopilot
@pytest.mark.slow
def test_paper_fig9_targets(tmp_path):
    rep = fly(MISSIONS / "paper_fig9.yaml", report_dir=tmp_path)
    assert rep.completed, rep.end_reason
    assert rep.altitude_undershoot_m <= 2.4
    assert abs(rep.thrust_error_pct) <= 5.0
    assert rep.heading_error_after_30s_deg <= 2.0
    assert rep.speed_error_after_30s_m_s <= 0.2


# the plugin's fixtures (registered by the pytest11 entry point once the package is installed with
# it; imported here so that the test runs in any install)
from ppg_sitl.testing.fixture import ppg_vehicle_factory  # noqa: E402, F401


def test_pytest_fixture_factory_stops_its_vehicles(ppg_vehicle_factory):  # noqa: F811
    v = ppg_vehicle_factory(*FAKE, autopilot=False, speedup=5)
    assert v.alive() and v.wait("HEARTBEAT", 10) is not None
    assert v.set_mode("MANUAL").result == M.MAV_RESULT_ACCEPTED


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_vehicle_stops_when_the_caller_is_killed(tmp_path):
    """SIGKILL leaves no finally or atexit to run: the vehicle's parent-death signal stops it."""
    script = textwrap.dedent(f"""
        from ppg_sitl.fly import fly
        fly({str(MISSIONS / 'box.plan')!r}, autopilot=False, timeout_s=1e5, speedup=1.0,
            report_dir={str(tmp_path)!r}, extra_args={FAKE!r})
    """)
    child = subprocess.Popen([sys.executable, "-c", script])
    try:
        deadline = time.monotonic() + 60
        while not _vehicles_with(str(tmp_path)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _vehicles_with(str(tmp_path)), "the vehicle never started"
        child.kill()
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
    deadline = time.monotonic() + 15
    while _vehicles_with(str(tmp_path)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _vehicles_with(str(tmp_path))


# ------------------------------------------------------------------ report metrics (synthetic)
def _synthetic_flight(offset_m: float, loiter_r: float):
    """A recorder fed a straight flight 0 -> item 0 -> item 1 at ``offset_m`` to the right of the
    track, then a circle of radius ``loiter_r`` about item 2 (LOITER_UNLIM, 60 m)."""
    from ppg_sitl.fly.missionfile import Item, Mission
    from ppg_sitl.fly.record import Recorder
    from ppg_sitl.fly.report import EARTH_R, build_report

    lat0, lon0 = 47.0, 8.0
    kn = math.radians(1.0) * EARTH_R
    ke = kn * math.cos(math.radians(lat0))

    def ll(n, e):
        return lat0 + n / kn, lon0 + e / ke

    pts = [(400.0, 0.0), (400.0, 400.0), (0.0, 400.0)]
    items = [Item(i, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, lat_deg=ll(*p)[0], lon_deg=ll(*p)[1],
                  alt_m=500.0) for i, p in enumerate(pts[:2])]
    items.append(Item(2, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_LOITER_UNLIM, param3=60.0,
                      lat_deg=ll(*pts[2])[0], lon_deg=ll(*pts[2])[1], alt_m=500.0))
    m = Mission(name="synthetic", items=items, home=(lat0, lon0, 400.0))
    rec = Recorder(m)
    rec.auto_t = 0.0
    rec.home = (lat0, lon0, 400.0)
    rows, t = [], 0.0

    def add(n, e):
        nonlocal t
        rows.append((t, *ll(n, e), 500.0, 0, 0, 0, 0, 0, 0, 8.0))
        t += 1.0

    for k in range(41):  # north along e = +offset (right of a northbound track is east)
        add(10.0 * k, offset_m)
    rec.reached.append((t - 0.5, 0))
    rec.current.append((t - 0.2, 0))  # stale: sent just before the switch
    for k in range(1, 41):  # east along n = 400 - offset (right of an eastbound track is south)
        add(400.0 - offset_m, 10.0 * k)
    rec.reached.append((t - 0.5, 1))
    for k in range(1, 41):  # south to the circle
        add(400.0 - 10.0 * k * (400.0 - loiter_r) / 400.0, 400.0)
    rec.reached.append((t - 0.5, 2))
    for k in range(200):
        a = 2 * math.pi * k / 50.0
        add(loiter_r * math.cos(a), 400.0 + loiter_r * math.sin(a))
    rec.states = rows
    rec.completed = True
    return build_report(m, rec)


def test_report_cross_track_and_loiter_on_a_known_track():
    rep = _synthetic_flight(offset_m=3.0, loiter_r=60.0)
    # leg 0 starts where AUTO began (0, +3 m): its line is not the offset one; leg 1 is flown
    # 3 m to its right; leg 2 straight down its line until two loiter radii from the centre
    assert [leg["from"] for leg in rep.legs] == [None, 0, 1]
    assert rep.legs[1]["max_cross_track_m"] == pytest.approx(3.0, rel=1e-6)
    assert rep.legs[2]["max_cross_track_m"] == pytest.approx(0.0, abs=1e-6)
    assert rep.max_cross_track_m == pytest.approx(3.0, rel=1e-3)
    assert 0.0 < rep.rms_cross_track_m < 3.0
    assert rep.max_altitude_error_m == pytest.approx(0.0, abs=1e-6)
    (lo,) = rep.loiter
    assert lo["radius_mean_m"] == pytest.approx(60.0, rel=1e-3)
    assert lo["radius_error_max_pct"] < 0.5
    rep = _synthetic_flight(offset_m=3.0, loiter_r=70.0)
    assert rep.loiter[0]["radius_error_max_pct"] == pytest.approx(100 * 10.0 / 60.0, rel=1e-2)


@needs_autopilot
@pytest.mark.slow
def test_readme_fixture_example(tmp_path):
    """The example of docs/fly.md (and the README) as a user's test file, run by pytest."""
    (tmp_path / "test_user.py").write_text(textwrap.dedent(f"""
        from ppg_sitl.testing.fixture import ppg_vehicle, ppg_vehicle_factory  # noqa: F401

        def test_box_reaches_its_loiter(ppg_vehicle):
            v = ppg_vehicle
            assert v.upload_mission({str(MISSIONS / 'box.plan')!r}) == 0
            assert v.arm().result == 0 and v.set_mode("AUTO").result == 0
            m = v.wait("MISSION_ITEM_REACHED", timeout=600, cond=lambda m: m.seq == 4)
            assert m is not None
    """))
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir",
                        str(tmp_path), str(tmp_path / "test_user.py")], capture_output=True, text=True,
                       timeout=900, cwd=tmp_path)
    assert r.returncode == 0 and "1 passed" in r.stdout, r.stdout[-3000:]


def test_fast_decode_equals_pymavlink():
    from ppg_sitl.fly.gcs import FAST, fast_decode
    from ppg_sitl.sitl.mavlink.dialect import new_codec

    enc, dec = new_codec(1, 1), new_codec(2, 2)
    msgs = [M.MAVLink_hil_state_quaternion_message(123456789, [0.5, -0.5, 0.5, 0.5], 0.1, -0.2, 0.0,
                                                    473977420, 85455940, 638000, 100, -50, 0, 950, 0,
                                                    0, 0, 0),  # zero tail: truncated payload
            M.MAVLink_hil_state_quaternion_message(1, [1.0, 0, 0, 0], 0, 0, 0, -1, -2, -3, -4, -5, -6,
                                                    7, 8, -9, -10, -11),
            M.MAVLink_servo_output_raw_message(4000000, 0, 1000, 1500, 2000, *([0] * 13))]
    for msg in msgs:
        buf = bytes(msg.pack(enc))
        ref = dec.decode(bytearray(buf))
        got = fast_decode(FAST[ref.get_msgId()], buf[10:10 + buf[1]])
        assert got.get_type() == ref.get_type()
        for k in ref.ordered_fieldnames:
            a, b = getattr(ref, k), getattr(got, k)
            assert (list(a) if isinstance(a, list | tuple) else a) == (list(b) if isinstance(b, list | tuple) else b), k
