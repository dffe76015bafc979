"""Mission upload and download over UDP against the vehicle in lock-step (--speedup max), and the
tlog a killed vehicle leaves behind.

The item timeouts belong to the link: a client that takes its time between
items (as a GCS on a slow radio does) must not see its upload cancelled
because hundreds of simulated seconds went by.
"""

from __future__ import annotations

import time

import pytest

from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.missions import MissionProtocol
from ppg_sitl.testing.sitl_vehicle import SitlVehicle

WAIT_S = 60.0  # wall-clock waits are timeouts only (a loaded machine, a cold numba cache)
pytestmark = pytest.mark.slow  # vehicle subprocesses over UDP


def _items(n):
    lat0, lon0 = 473977420, 85455940
    return [(i, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 20.0, 0, 0,
             lat0 + 1000 * i, lon0 + 1500 * i, 100.0 + i) for i in range(n)]


def test_slow_upload_in_lockstep_then_download_and_clear():
    with SitlVehicle("--speedup", "max", "--start-agl", "3000") as v:
        assert v.wait_heartbeat() is not None
        # a slow client cannot drain 100x telemetry: keep only the heartbeat
        v.mav.request_data_stream_send(v.sysid, 1, M.MAV_DATA_STREAM_ALL, 0, 0)
        v.set_interval(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 0)  # off
        v.collect(0.5)
        items = _items(4)
        v.mav.mission_count_send(v.sysid, 1, len(items), 0)
        got = []
        deadline = time.monotonic() + WAIT_S
        ack = None
        while ack is None and time.monotonic() < deadline:
            m = v.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], 5)
            assert m is not None
            if m.get_type() == "MISSION_ACK":
                ack = m
                break
            time.sleep(0.3)  # a slow client: minutes of simulated time pass between items
            # the vehicle re-requested meanwhile (every ITEM_TIMEOUT_S of wall time): answer the
            # latest request only, as a GCS does with duplicates
            while (r := v.conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=False)):
                if r.get_type() == "MISSION_ACK":
                    ack = r
                    break
                m = r
            if ack is not None:
                break
            v.mav.mission_item_int_send(v.sysid, 1, *items[m.seq], 0)
            got.append(m.seq)
        assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED, (ack, got)
        assert sorted(set(got)) == [0, 1, 2, 3]
        # download: count, then each item as MISSION_ITEM_INT with the same content
        v.mav.mission_request_list_send(v.sysid, 1, 0)
        cnt = v.recv("MISSION_COUNT", 5)
        assert cnt.count == 4
        for i in range(4):
            v.mav.mission_request_int_send(v.sysid, 1, i, 0)
            m = v.recv("MISSION_ITEM_INT", 5, cond=lambda m, i=i: m.seq == i)
            assert m is not None and (m.x, m.y, m.command) == (items[i][9], items[i][10], M.MAV_CMD_NAV_WAYPOINT)
            assert abs(m.z - items[i][11]) < 1e-4
        v.mav.mission_ack_send(v.sysid, 1, M.MAV_MISSION_ACCEPTED, 0)
        # a client that goes away mid-upload: the vehicle re-requests, then cancels; the mission stays.
        # Counted, not timed: the re-requests until the cancel (timeouts of the link's wall clock,
        # so a stalled process sends fewer of them, never more)
        v.mav.mission_count_send(v.sysid, 1, 2, 0)
        reqs = []
        while (m := v.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], WAIT_S)) is not None:
            reqs.append(m)
            if m.get_type() == "MISSION_ACK":
                break
        seqs = [m.seq for m in reqs if m.get_type() == "MISSION_REQUEST_INT"]
        acks = [m.type for m in reqs if m.get_type() == "MISSION_ACK"]
        most = MissionProtocol.PROTOCOL_TIMEOUT_S / MissionProtocol.ITEM_TIMEOUT_S + 1
        assert seqs and set(seqs) == {0} and 3 <= len(seqs) <= most, (len(seqs), most)
        assert acks == [M.MAV_MISSION_OPERATION_CANCELLED]
        assert v.collect(0.5, ["MISSION_REQUEST_INT", "MISSION_ACK"]) == []  # and then silence
        v.mav.mission_request_list_send(v.sysid, 1, 0)
        assert v.recv("MISSION_COUNT", 5).count == 4
        v.mav.mission_clear_all_send(v.sysid, 1, 0)
        assert v.recv("MISSION_ACK", 5).type == M.MAV_MISSION_ACCEPTED
        v.mav.mission_request_list_send(v.sysid, 1, 0)
        assert v.recv("MISSION_COUNT", 5).count == 0
        assert v.alive()


def test_killed_vehicle_loses_at_most_a_second_of_tlog(tmp_path):
    import signal

    from pymavlink import mavutil

    with SitlVehicle("--speedup", "1", log_dir=str(tmp_path)) as v:
        assert v.wait_heartbeat() is not None
        seen = []
        deadline = time.monotonic() + WAIT_S
        while (not seen or seen[-1] - seen[0] < 3000) and time.monotonic() < deadline:  # 3 s simulated
            if (m := v.recv("ATTITUDE", 1.0)) is not None:
                seen.append(m.time_boot_ms)
        seen += [m.time_boot_ms for m in iter(lambda: v.conn.recv_match(type="ATTITUDE", blocking=False), None)]
        v.proc.send_signal(signal.SIGKILL)  # no clean shutdown, no final flush
        v.proc.wait(WAIT_S)
    log = mavutil.mavlink_connection(str(next(tmp_path.glob("*.tlog"))), dialect="development")
    logged = []
    n = 0
    while (m := log.recv_match()) is not None:
        n += 1
        if m.get_type() == "ATTITUDE":
            logged.append(m.time_boot_ms)
    assert n > 50 and seen and logged
    # what the vehicle had sent before it was killed, in its own clock: the tlog holds all but the
    # last second of it (flushed twice a wall second; at x1 a second is a second, 0.5 s for a step
    # that ran late).  Measured in the messages' simulated stamps, not against the wall clock.
    assert max(seen) - max(logged) <= 1500, (max(seen), max(logged))
    assert set(logged) >= {t for t in seen if t <= max(logged)}  # nothing lost before that
