"""Real MAVSDK (the ``mavsdk`` 4.x Python binding) against the vehicle.

mavsdk 4 calls the MAVSDK C++ core in-process through ctypes (there is no
mavsdk_server any more; ``System()`` is gone: ``Mavsdk(Configuration)``,
``add_any_connection`` and ``first_autopilot`` replace it, and the asyncio
plugins are built on a ``System``).  The client runs in a child Python process
(this file run as a script), so that a hang or a crash in the native core
fails the test instead of blocking or killing pytest: every step has an
asyncio timeout, the child as a whole a hard one, and it is killed at
teardown.  It prints one JSON report that the tests below read.

The vehicle runs in real time, MAVSDK on its API port, a pymavlink client
(``SitlVehicle``) on its GCS port for cross-checks.
"""

from __future__ import annotations

import asyncio
import enum
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

HOME = (46.5, 7.5, 1500.0, 90.0)  #: lat, lon, ground MSL, heading given with --home
START_AGL = 150.0
MISSION = Path(__file__).resolve().parent.parent / "missions" / "home-box.waypoints"
REPORT = "MAVSDK-REPORT "
#: MAVSDK log lines (WARN/ERROR) allowed in a step.  A refused PARAM_SET is answered with
#: PARAM_ERROR (MAVSDK fails the set at once) and the old value in PARAM_VALUE (for QGC and
#: MAVProxy); when the next request follows within a millisecond, MAVSDK may take that
#: PARAM_VALUE as the answer to it, and then warns about the real answer.
_LATE_VALUE = ("Got unexpected response on work item",)
EXPECTED_LOG: dict[str, tuple[str, ...]] = {"param_get_after_refused": _LATE_VALUE,
                                            "param_get_unknown": _LATE_VALUE}


# ---------------------------------------------------------------------------- the client (child)
def _plain(v):
    """A MAVSDK result as JSON-able data (enums by name)."""
    if isinstance(v, enum.Enum):
        return v.name
    if isinstance(v, int | float | str | bool) or v is None:
        return v
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if hasattr(v, "__dict__"):
        return {k: _plain(x) for k, x in vars(v).items() if not k.startswith("_")}
    return str(v)


async def _client(port: int, mission_items: list[list[float]]) -> dict:
    from mavsdk import LogLevel, log_subscribe
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.info import InfoAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    out: dict = {"steps": {}, "log": []}
    phase = ["start"]

    def on_log(level, message, file, line):
        if level >= LogLevel.WARN:
            out["log"].append([phase[0], level.name, message])
        return True  # stdout carries the report only

    log_subscribe(on_log)

    async def step(name, coro, timeout=10.0):
        phase[0] = name
        t0 = time.monotonic()
        try:
            val = await asyncio.wait_for(coro, timeout)
            res = {"ok": True, "value": _plain(val)}
        except Exception as exc:  # noqa: BLE001 - recorded for the test to judge
            res = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        res["s"] = round(time.monotonic() - t0, 3)
        out["steps"][name] = res
        return res

    async def first(gen, cond=lambda x: True):
        try:
            async for x in gen:
                if cond(x):
                    return x
        finally:
            await gen.aclose()

    def finite(*xs):
        return all(isinstance(x, float | int) and math.isfinite(x) for x in xs)

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    mavsdk = Mavsdk(cfg)
    try:
        out["version"] = await mavsdk.version()
        r = await step("add_connection", mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}"))
        if not r["ok"]:
            return out
        phase[0] = "first_autopilot"
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        if system is None:
            out["steps"]["first_autopilot"] = {"ok": False, "error": "no autopilot in 30 s"}
            return out
        out["steps"]["first_autopilot"] = {"ok": True}
        await step("is_connected", system.is_connected())
        await step("system_id", system.get_system_id())
        await step("autopilot_type", system.autopilot_type())
        await step("vehicle_type", system.vehicle_type())

        tel = TelemetryAsync(system)
        await step("position", first(tel.subscribe_position(),
                                     lambda p: finite(p.latitude_deg, p.relative_altitude_m)))
        await step("home", first(tel.subscribe_home(), lambda h: finite(h.latitude_deg)))
        await step("attitude_euler", first(tel.subscribe_attitude_euler(), lambda a: finite(a.yaw_deg)))
        await step("heading", first(tel.subscribe_heading(), lambda h: finite(h.heading_deg)))
        await step("battery", first(tel.subscribe_battery(), lambda b: finite(b.voltage_v)))
        await step("gps_info", first(tel.subscribe_gps_info(), lambda g: g.fix_type >= 3))
        await step("health", first(tel.subscribe_health(),
                                   lambda h: h.is_global_position_ok and h.is_home_position_ok), 15)
        await step("health_now", tel.health())
        await step("landed_state", first(tel.subscribe_landed_state(), lambda s: s.name != "UNKNOWN"))
        await step("in_air", first(tel.subscribe_in_air()))
        await step("flight_mode", first(tel.subscribe_flight_mode()))
        await step("armed", first(tel.subscribe_armed()))
        await step("set_rate_position", tel.set_rate_position(5.0))

        par = ParamAsync(system)
        await step("param_get", par.get_param_float("SIM_WIND_SPD"))
        await step("param_set", par.set_param_float("SIM_WIND_SPD", 3.5))
        await step("param_get_after_set", par.get_param_float("SIM_WIND_SPD"))
        await step("param_set_refused", par.set_param_float("SIM_WIND_SPD", 1.0e6))
        await step("param_get_after_refused", par.get_param_float("SIM_WIND_SPD"))
        await step("param_get_unknown", par.get_param_float("NO_SUCH_PARAM"))
        await step("param_all", par.get_all_params(), 30)

        info = InfoAsync(system)
        await step("info_version", info.get_version())
        await step("info_identification", info.get_identification())
        await step("info_product", info.get_product())

        mis = MissionRawAsync(system)
        await step("mission_clear", mis.clear_mission())
        await step("mission_download_empty", mis.download_mission())
        # the example mission as a MAVSDK user loads it: its QGC WPL 110 importer
        r = await step("mission_import_wpl", mis.import_mission_planner_mission(str(MISSION)))
        if r["ok"]:
            phase[0] = "mission_import_wpl"
            items = [MissionItem(**it) for it in r["value"]["mission_items"]]
        else:  # the same items from the file
            items = [MissionItem(int(w[0]), int(w[2]), int(w[3]), int(w[1]), int(w[11]), w[4], w[5], w[6],
                                 w[7], int(round(w[8] * 1e7)), int(round(w[9] * 1e7)), w[10], 0)
                     for w in mission_items]
        await step("mission_upload", mis.upload_mission(items), 20)
        await step("mission_download", mis.download_mission(), 20)
        await step("mission_progress", first(mis.subscribe_mission_progress(),
                                             lambda p: p.total == len(items)))
        await step("still_connected", system.is_connected())
        return out
    finally:
        phase[0] = "end"
        print(REPORT + json.dumps(out), flush=True)  # before the teardown, which could hang
        mavsdk.destroy()


def _read_wpl(path: Path) -> list[list[float]]:
    lines = path.read_text().splitlines()
    return [[float(x) for x in ln.split("\t")] for ln in lines[1:] if ln.strip()]


def _child_main(argv: list[str]) -> int:
    port = int(argv[0])
    asyncio.run(asyncio.wait_for(_client(port, _read_wpl(MISSION)), 120))
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))


# ---------------------------------------------------------------------------- the tests (parent)
import pytest  # noqa: E402

from tests.optional_deps import require_module  # noqa: E402

require_module("mavsdk", "mavsdk")  # a skip locally, a failure under CI

from ppg_sitl.testing.sitl_vehicle import SitlVehicle, free_udp_port  # noqa: E402

pytestmark = pytest.mark.slow  # the vehicle and a MAVSDK child process

CHILD_TIMEOUT_S = 150


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    work = tmp_path_factory.mktemp("mavsdk")
    port = free_udp_port()
    home = ",".join(f"{x:g}" for x in HOME)
    with SitlVehicle("--api-port", str(port), "--home", home, "--start-agl", f"{START_AGL:g}",
                     "--speedup", "1", "--seed", "1", log_dir=str(work)) as v:
        assert v.wait_heartbeat(300), v.stop()  # (a timeout: a cold numba cache, a loaded machine)
        env = dict(os.environ, HOME=str(work))  # nothing written to the user's ~
        t0 = time.monotonic()
        try:
            cp = subprocess.run([sys.executable, __file__, str(port)], capture_output=True, text=True,
                                timeout=CHILD_TIMEOUT_S, env=env, cwd=work)
            stdout, stderr, rc = cp.stdout, cp.stderr, cp.returncode
        except subprocess.TimeoutExpired as exc:  # run() has killed the child
            stdout = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
            stderr = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
            rc = "timeout"
        wall = time.monotonic() - t0
        while v.conn.recv_match(blocking=False) is not None:
            pass  # the GCS link's backlog (a full socket buffer drops the answers to come)
        lines = [ln for ln in stdout.splitlines() if ln.startswith(REPORT)]
        report = json.loads(lines[-1][len(REPORT):]) if lines else None
        print(f"MAVSDK child: rc {rc}, {wall:.1f} s wall (timeout {CHILD_TIMEOUT_S} s)")
        yield {"report": report, "rc": rc, "stdout": stdout, "stderr": stderr, "wall": wall,
               "vehicle": v, "work": work}


def _step(session, name):
    rep = session["report"]
    assert rep is not None, f"no report from the MAVSDK child (rc {session['rc']}):\n" \
                            f"{session['stdout'][-3000:]}\n{session['stderr'][-3000:]}"
    s = rep["steps"].get(name)
    assert s is not None, f"step {name} never ran; steps: {sorted(rep['steps'])}"
    return s


def _tlog_param_sets(session, name, value, timeout=30.0):
    """PARAM_SETs of ``name`` to ``value`` the vehicle received, from its tlog (flushed twice a
    wall second: read again until a later message, the PARAM_VALUE after it, is there)."""
    from pymavlink import mavutil

    deadline = time.monotonic() + timeout
    while True:
        n, after = 0, False
        for path in Path(session["work"]).glob("*.tlog"):
            log = mavutil.mavlink_connection(str(path), dialect="common")
            while (m := log.recv_match(type=["PARAM_SET", "PARAM_VALUE"])) is not None:
                if m.get_type() == "PARAM_SET" and m.param_id == name and m.param_value == value:
                    n += 1
                elif n and m.get_type() == "PARAM_VALUE" and m.param_id == name:
                    after = True
            log.close()
        if after or time.monotonic() > deadline:
            return n
        time.sleep(0.5)


def _ok(session, name):
    s = _step(session, name)
    assert s["ok"], f"{name}: {s.get('error')}"
    return s["value"]


def test_connects_as_an_autopilot(session):
    assert _ok(session, "is_connected") is True
    assert _ok(session, "system_id") == 1
    assert _ok(session, "still_connected") is True
    assert _ok(session, "autopilot_type") == "GENERIC"  # MAV_AUTOPILOT_GENERIC
    assert _ok(session, "vehicle_type") == "GENERIC"  # MAVSDK's class for MAV_TYPE_PARAFOIL


def test_position_and_home_near_the_given_home(session):
    p = _ok(session, "position")
    assert abs(p["latitude_deg"] - HOME[0]) < 0.01 and abs(p["longitude_deg"] - HOME[1]) < 0.01, p
    assert 100.0 < p["relative_altitude_m"] <= START_AGL + 5.0, p
    assert p["absolute_altitude_m"] == pytest.approx(HOME[2] + p["relative_altitude_m"], abs=1.0)
    h = _ok(session, "home")
    assert h["latitude_deg"] == pytest.approx(HOME[0], abs=1e-6)
    assert h["longitude_deg"] == pytest.approx(HOME[1], abs=1e-6)
    assert h["absolute_altitude_m"] == pytest.approx(HOME[2], abs=0.01)


def test_attitude_and_heading_follow_the_home_heading(session):
    a = _ok(session, "attitude_euler")
    assert abs(a["roll_deg"]) < 10 and abs(a["pitch_deg"]) < 20, a
    assert abs((a["yaw_deg"] - HOME[3] + 180) % 360 - 180) < 10, a  # trimmed glide on the home heading
    h = _ok(session, "heading")
    assert abs((h["heading_deg"] - HOME[3] + 180) % 360 - 180) < 10, h


def test_battery(session):
    b = _ok(session, "battery")
    assert b["voltage_v"] > 10.0 and 0.0 < b["remaining_percent"] <= 100.0, b


def test_health_gps_and_states(session):
    h = _ok(session, "health")
    assert h["is_global_position_ok"] and h["is_home_position_ok"], h
    assert h["is_gyrometer_calibration_ok"] and h["is_accelerometer_calibration_ok"], h
    assert _ok(session, "gps_info")["num_satellites"] > 0
    assert _ok(session, "landed_state") == "IN_AIR"  # the vehicle starts in a glide
    assert _ok(session, "in_air") is True
    assert _ok(session, "armed") is False
    assert _ok(session, "flight_mode") == "MANUAL"  # the vehicle without an autopilot
    _ok(session, "set_rate_position")  # SET_MESSAGE_INTERVAL accepted


def test_param_get_set_and_refusal(session):
    assert _ok(session, "param_get") == 0.0
    _ok(session, "param_set")
    assert _ok(session, "param_get_after_set") == pytest.approx(3.5)
    s = _step(session, "param_set_refused")
    # out of range: PARAM_ERROR tells MAVSDK at once, so it sends no retry: the vehicle's tlog
    # holds that PARAM_SET once (counted, not timed); the old value stays
    assert not s["ok"] and "VALUE_OUT_OF_RANGE" in s["error"], s
    assert _tlog_param_sets(session, "SIM_WIND_SPD", 1.0e6) == 1
    assert _ok(session, "param_get_after_refused") == pytest.approx(3.5)
    s = _step(session, "param_get_unknown")
    assert not s["ok"] and "DOES_NOT_EXIST" in s["error"], s
    allp = _ok(session, "param_all")
    names = {p["name"] for p in allp["float_params"]}
    assert not allp["int_params"]  # every parameter is REAL32
    assert {"SIM_WIND_SPD", "SIM_WIND_DIR", "MAV_TYPE", "RC_MAP_ROLL"} <= names
    # the set reached the vehicle: the pymavlink client on the GCS link reads it
    assert session["vehicle"].get_param("SIM_WIND_SPD") == pytest.approx(3.5)


def test_mission_upload_download_round_trip(session):
    want = _read_wpl(MISSION)
    _ok(session, "mission_clear")
    assert _ok(session, "mission_download_empty") == []
    assert len(_ok(session, "mission_import_wpl")["mission_items"]) == len(want)  # item 0 is real
    _ok(session, "mission_upload")  # (MAVSDK refuses without MISSION_INT in the capabilities)
    got = _ok(session, "mission_download")
    assert len(got) == len(want)
    for w, g in zip(want, got):
        assert (g["seq"], g["current"], g["frame"], g["command"], g["autocontinue"]) == \
            (int(w[0]), int(w[1]), int(w[2]), int(w[3]), int(w[11])), (w, g)
        assert [g["param1"], g["param2"], g["param3"], g["param4"]] == pytest.approx(w[4:8]), (w, g)
        assert g["x"] == int(round(w[8] * 1e7)) and g["y"] == int(round(w[9] * 1e7)), (w, g)
        assert g["z"] == pytest.approx(w[10]) and g["mission_type"] == 0, (w, g)
    assert _ok(session, "mission_progress")["total"] == len(want)
    # the vehicle holds it (asked over the GCS link)
    v = session["vehicle"]
    v.mav.mission_request_list_send(1, 1)
    mc = v.recv("MISSION_COUNT", 5)
    assert mc is not None and mc.count == len(want)


def test_info_version_and_identification(session):
    ver = _ok(session, "info_version")
    assert (ver["flight_sw_major"], ver["flight_sw_minor"]) == (0, 1), ver
    ident = _ok(session, "info_identification")
    assert int(ident["legacy_uid"]) != 0, ident


def test_no_warnings_and_clean_exit(session):
    rep = session["report"]
    assert rep is not None, session["stderr"][-3000:]
    unexpected = [e for e in rep["log"]
                  if not any(s in e[2] for s in EXPECTED_LOG.get(e[0], ()))]
    assert not unexpected, unexpected
    assert session["rc"] == 0, (session["rc"], session["stderr"][-3000:])  # (within CHILD_TIMEOUT_S)
