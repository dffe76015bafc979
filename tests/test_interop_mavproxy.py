"""Real MAVProxy flies a mission: ``wp load`` of a WPL file (home at line 0), ``arm throttle``,
``mode auto``; the vehicle flies to the last item and holds its loiter circle.

MAVProxy is on the vehicle's GCS port, a pymavlink watcher on its API port reads
the truth (HIL_STATE_QUATERNION) and the mission events.  The vehicle runs at
10x real time with the bundled autopilot.
"""

from __future__ import annotations

import pytest

from tests.optional_deps import require_module  # noqa: E402

require_module("MAVProxy", "MAVProxy")

from ppg_sitl.fly.missionfile import write_wpl  # noqa: E402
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
from tests.test_client_mavproxy import MavproxyProc  # noqa: E402

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not have_autopilot(), reason="no bundled autopilot yet")]


def test_mavproxy_wp_load_arm_auto_flies_to_the_loiter(tmp_path):
    items = short_mission(home_item=True)
    wpl = write_wpl(items, tmp_path / "short.waypoints")
    gcs = free_udp_port()
    w = Watcher()
    veh = start_vehicle(tmp_path, gcs, w.port, "10")
    mp = None
    try:
        assert w.wait("HEARTBEAT", 120) is not None, "vehicle did not start"
        mp = MavproxyProc(f"udpin:127.0.0.1:{gcs}", tmp_path)
        assert mp.mode_map.returncode == 0, mp.mode_map.stderr
        assert mp.wait(r"online system 1\b", 60), mp.text()
        # MAVProxy sends every line of the file, home (line 0) included, as item 0
        n = len(items)
        mark = mp.send(f"wp load {wpl}")
        assert mp.wait(rf"Loaded {n} waypoints from", 10, mark), mp.text(mark)
        assert mp.wait(rf"Sent all {n} waypoints", 20, mark), mp.text(mark)
        assert mp.wait(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 20, mark), mp.text(mark)
        mark = mp.send("arm throttle")
        assert mp.wait(r"ARMED|Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 30, mark), mp.text(mark)
        mark = mp.send("mode auto")
        assert mp.wait(r"AUTO>|Mode AUTO|Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 30, mark), mp.text(mark)
        last = items[-1]
        out = check_loiter_end(w, last.seq, last.lat_deg, last.lon_deg, LOITER_R)
        print("loiter", out)
        # every waypoint was reached on the way (line 0 is home, not flown)
        for it in items[1:]:
            assert w.wait("MISSION_ITEM_REACHED", 1, cond=lambda m, s=it.seq: m.seq == s), it.seq
        loiter_verdict(out)
    finally:
        if mp is not None:
            mp.stop()
        stop_vehicle(veh)
        w.close()
