"""MAVSDK 4.1 flies a mission: MissionRaw upload, Action arm, MissionRaw start_mission, mission
progress to the end; the vehicle then holds the mission's loiter circle.

MAVSDK runs in a child Python process (this file run as a script) with an
asyncio timeout on every step and a hard timeout on the whole child, as in
test_client_mavsdk.py; it prints one JSON report.  A pymavlink watcher on the
vehicle's GCS port reads the truth and the mission events.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPORT = "MAVSDK-REPORT "


async def _client(port: int, raw_items: list[list], total_s: float) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync

    out: dict = {"steps": {}, "progress": []}

    async def step(name, coro, timeout=15.0):
        t0 = time.monotonic()
        try:
            val = await asyncio.wait_for(coro, timeout)
            res = {"ok": True, "value": repr(val)[:300]}
        except Exception as exc:  # noqa: BLE001 - the test judges
            res = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
        res["s"] = round(time.monotonic() - t0, 3)
        out["steps"][name] = res
        return res

    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        r = await step("add_connection", mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}"))
        if not r["ok"]:
            return out
        system = await mavsdk.first_autopilot(timeout_s=60.0)
        if system is None:
            out["steps"]["first_autopilot"] = {"ok": False, "error": "no autopilot in 60 s"}
            return out
        out["steps"]["first_autopilot"] = {"ok": True}
        mis = MissionRawAsync(system)
        items = [MissionItem(*it) for it in raw_items]
        if not (await step("upload", mis.upload_mission(items), 30))["ok"]:
            return out
        act = ActionAsync(system)
        await step("arm", act.arm(), 15)
        if not (await step("start_mission", mis.start_mission(), 15))["ok"]:
            return out

        async def progress_to_end():
            gen = mis.subscribe_mission_progress()
            try:
                async for p in gen:
                    out["progress"].append([p.current, p.total])
                    if p.total == len(items) and p.current >= len(items) - 1:
                        return [p.current, p.total]
            finally:
                await gen.aclose()

        await step("progress_end", progress_to_end(), total_s)
        return out
    finally:
        print(REPORT + json.dumps(out), flush=True)
        mavsdk.destroy()


def _child_main(argv: list[str]) -> int:
    port, items, total_s = int(argv[0]), json.loads(argv[1]), float(argv[2])
    asyncio.run(asyncio.wait_for(_client(port, items, total_s), total_s + 120))
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))


# ---------------------------------------------------------------------------- the test (parent)
import pytest  # noqa: E402

from tests.optional_deps import require_module  # noqa: E402

require_module("mavsdk", "mavsdk")

from ppg_sitl.testing.sitl_vehicle import free_udp_port  # noqa: E402
from tests.interop_helpers import (  # noqa: E402
    LOITER_R,
    Watcher,
    check_loiter_end,
    have_autopilot,
    loiter_verdict,
    short_mission,
    start_vehicle,
    stop_vehicle,
)

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not have_autopilot(), reason="no bundled autopilot yet")]
FLIGHT_WALL_S = 300.0  #: ~100 s simulated at 10x, with margin for a loaded machine


def test_mavsdk_missionraw_arm_start_progress_to_the_end(tmp_path):
    items = short_mission()
    # MAVSDK's MissionRaw wants exactly one item marked current: the first (CURRENT_INVALID else)
    raw = [[it.seq, it.frame, it.command, 1 if it.seq == 0 else 0, it.autocontinue, it.param1,
            it.param2, it.param3, it.param4, int(round(it.lat_deg * 1e7)), int(round(it.lon_deg * 1e7)),
            it.alt_m, 0] for it in items]
    w = Watcher(heartbeat=True)  # the GCS link stays up when the MAVSDK child has finished
    api = free_udp_port()
    veh = start_vehicle(tmp_path, w.port, api, "10")
    try:
        assert w.wait("HEARTBEAT", 120) is not None, "vehicle did not start"
        env = dict(os.environ, HOME=str(tmp_path))
        try:
            cp = subprocess.run([sys.executable, str(Path(__file__)), str(api), json.dumps(raw),
                                 str(FLIGHT_WALL_S)], capture_output=True, text=True,
                                timeout=FLIGHT_WALL_S + 180, env=env, cwd=tmp_path)
            stdout, stderr = cp.stdout, cp.stderr
        except subprocess.TimeoutExpired as exc:
            stdout = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
            stderr = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
        lines = [ln for ln in stdout.splitlines() if ln.startswith(REPORT)]
        assert lines, f"no report from the MAVSDK child:\n{stdout[-2000:]}\n{stderr[-2000:]}"
        rep = json.loads(lines[-1][len(REPORT):])
        for name in ("upload", "arm", "start_mission", "progress_end"):
            s = rep["steps"].get(name)
            assert s is not None and s["ok"], (name, s, rep["progress"][-5:], w.texts()[-10:])
        last = items[-1]
        out = check_loiter_end(w, last.seq, last.lat_deg, last.lon_deg, LOITER_R, timeout=300)
        print("loiter", out)
        loiter_verdict(out)
    finally:
        stop_vehicle(veh)
        w.close()
