"""Protocol pieces in-process: params, inputs, streams, missions, endpoint/tlog, failure handling."""

from __future__ import annotations

import math
import os
import socket

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from ppg_sitl.sitl.mavlink.dialect import mavlink as M  # noqa: E402
from ppg_sitl.sitl.mavlink.dialect import new_codec  # noqa: E402
from ppg_sitl.sitl.mavlink.endpoint import TlogWriter, UdpEndpoint, parse_hostport  # noqa: E402
from ppg_sitl.sitl.mavlink.inputs import InputMixer  # noqa: E402
from ppg_sitl.sitl.mavlink.missions import MissionProtocol, MissionStore  # noqa: E402
from ppg_sitl.sitl.mavlink.param_protocol import ParamDef, ParamProtocol, ParamStore  # noqa: E402
from ppg_sitl.sitl.mavlink.streams import StreamScheduler, statustext_msgs  # noqa: E402

GCS = new_codec(255, 190)


def _msg(m):
    """Give a constructed message a header as if it had been received from the GCS."""
    buf = m.pack(GCS)
    return new_codec(1, 1).parse_buffer(buf)[0]


def test_param_store_refuses_and_keeps_old_value():
    seen = []
    st = ParamStore([ParamDef("A", 1.0, 0, 10, apply=seen.append), ParamDef("FLAG", 0, 0, 1, integer=True)])
    assert st.set("A", 2.5) == (True, "")
    assert seen == [2.5]
    for bad in (float("nan"), float("inf"), 11, -1):
        ok, _ = st.set("A", bad)
        assert not ok and st["A"] == 2.5
    assert not st.set("FLAG", 0.5)[0]
    assert not st.set("NOPE", 1)[0]
    with pytest.raises(ValueError):
        ParamDef("X" * 17, 0)


def test_param_protocol_list_read_set():
    sent = []
    st = ParamStore([ParamDef(f"P{i}", i, 0, 100) for i in range(30)])
    pp = ParamProtocol(st, sent.append)
    pp.handle(_msg(M.MAVLink_param_request_list_message(1, 1)))
    pp.handle(_msg(M.MAVLink_param_request_list_message(1, 1)))  # a repeat does not duplicate
    while pp.pending:
        pp.pump(7)
    assert [m.param_index for m in sent] == list(range(30))
    assert {m.param_count for m in sent} == {30}
    sent.clear()
    pp.handle(_msg(M.MAVLink_param_set_message(1, 1, b"P3", float("nan"), 9)))
    assert sent[-1].param_value == 3.0
    pp.handle(_msg(M.MAVLink_param_set_message(1, 1, b"P3", 42.0, 9)))
    assert sent[-1].param_value == 42.0 and sent[-1].param_index == 3
    pp.handle(_msg(M.MAVLink_param_request_read_message(1, 1, b"", 29)))
    assert sent[-1].param_id == "P29"
    pp.handle(_msg(M.MAVLink_param_set_message(1, 1, b"UNKNOWN", 1.0, 9)))
    assert sent[-1].get_type() == "PARAM_ERROR"


def test_rc_mapping_and_failsafe():
    events = []
    mx = InputMixer(event=lambda t, s: events.append(t))
    rc = M.MAVLink_rc_channels_override_message(1, 1, 2000, 1500, 1500, 1500, 0, 0, 0, 0)
    assert mx.rc_override(0.0, rc)
    c = mx.command(0.1)
    assert c.brake_right == pytest.approx(1.0) and c.brake_left == 0 and c.throttle == pytest.approx(0.5)
    rc = M.MAVLink_rc_channels_override_message(1, 1, 1500, 2000, 1000, 1500, 0, 0, 0, 0)
    mx.rc_override(0.2, rc)
    c = mx.command(0.3)
    assert c.brake_left == pytest.approx(1.0) and c.brake_right == pytest.approx(1.0) and c.throttle == 0
    assert not mx.rc_override(0.3, M.MAVLink_rc_channels_override_message(1, 1, 3000, 0, 0, 0, 0, 0, 0, 0))
    assert mx.rejected == 1
    c = mx.command(5.0)  # silence: failsafe
    assert (c.brake_left, c.brake_right, c.throttle) == (0, 0, 0)
    assert any("RC lost" in e for e in events)
    # joystick: roll left pulls the left brake, throttle 0..1000
    mx.manual_control(6.0, M.MAVLink_manual_control_message(1, 0, -500, 800, 0, 0))
    c = mx.command(6.0)
    assert c.brake_left == pytest.approx(0.5) and c.brake_right == 0 and c.throttle == pytest.approx(0.8)
    assert not mx.manual_control(6.0, M.MAVLink_manual_control_message(1, 0, 5000, 0, 0, 0))


def test_input_silence_needs_both_clocks():
    """Fast-forward keeps a source that is fresh on the wall clock; a real silence still fails safe."""
    mx = InputMixer()
    rc = M.MAVLink_rc_channels_override_message(1, 1, 2000, 1500, 1500, 1500, 0, 0, 0, 0)
    mx.wall = 100.0
    mx.rc_override(0.0, rc)
    mx.wall = 100.3  # 0.3 s of wall clock, 20 s simulated (--speedup ~70)
    assert mx.command(20.0).source == "rc"
    mx.wall = 101.5  # 1.5 s of wall clock too: lost
    assert mx.command(21.0).source == "trim"
    mx.wall = 200.0
    mx.rc_override(30.0, rc)
    mx.wall = 205.0  # slow motion: 5 s wall, 0.5 s simulated
    assert mx.command(30.5).source == "rc"
    hil = M.MAVLink_hil_actuator_controls_message(0, [0.5, 0.0, 0.2] + [0.0] * 13, 0, 0)
    mx.hil_actuator_controls(31.0, hil)
    mx.wall = 205.2
    assert mx.command(40.0).source == "hil"
    mx.wall = 206.0
    assert mx.command(40.0).source == "trim"  # HIL silent 0.8 s wall; RC 10 s simulated and 6 s wall


def test_servo_and_hil_mapping_reject_bad_values():
    mx = InputMixer()
    assert mx.servo_output_raw(0.0, M.MAVLink_servo_output_raw_message(0, 0, 1500, 2000, 1250, 0, 0, 0, 0, 0))
    c = mx.command(0.0)
    assert (c.brake_left, c.brake_right, c.throttle) == pytest.approx((0.5, 1.0, 0.25))
    assert not mx.servo_output_raw(0.0, M.MAVLink_servo_output_raw_message(0, 0, 100, 0, 0, 0, 0, 0, 0, 0))
    assert not mx.hil_actuator_controls(0.0, M.MAVLink_hil_actuator_controls_message(
        0, [float("nan")] + [0.0] * 15, 0, 0))
    assert not mx.hil_actuator_controls(0.0, M.MAVLink_hil_actuator_controls_message(0, [2.0] * 16, 0, 0))
    assert mx.rejected == 3
    assert mx.hil_actuator_controls(0.1, M.MAVLink_hil_actuator_controls_message(
        0, [0.2, -1.0, 0.9] + [0.0] * 13, 0, 0))
    c = mx.command(0.1)
    assert (c.brake_left, c.brake_right, c.throttle) == pytest.approx((0.2, 0.0, 0.9))
    mx.cfg.servo[0].reversed = True
    mx.servo_output_raw(0.2, M.MAVLink_servo_output_raw_message(0, 0, 1000, 1000, 1000, 0, 0, 0, 0, 0))
    assert mx.command(0.2).brake_left == pytest.approx(1.0)


def test_stream_scheduler_intervals_and_data_streams():
    s = StreamScheduler(min_interval_s=0.0025)
    t, n = 0.0, 0
    while t < 10.0:
        n += s.due(t).count(M.MAVLINK_MSG_ID_HEARTBEAT)
        t += 0.0025
    assert n == 10
    assert s.set_interval_us(M.MAVLINK_MSG_ID_ATTITUDE, 1e5 / 5, 10.0)
    assert s.interval_us(M.MAVLINK_MSG_ID_ATTITUDE) == 20000
    assert not s.set_interval_us(999999, 1000, 10.0)
    s.request_data_stream(M.MAV_DATA_STREAM_EXTRA2, 1, True, 10.0)  # below the floor: default kept
    assert s.interval_us(M.MAVLINK_MSG_ID_VFR_HUD) == 250000
    s.request_data_stream(M.MAV_DATA_STREAM_EXTRA2, 0, False, 10.0)
    assert s.interval_us(M.MAVLINK_MSG_ID_VFR_HUD) == -1
    assert len(statustext_msgs("x" * 120, 6, 3)) == 3


def test_mission_upload_download_and_clear():
    sent = []
    store = MissionStore()
    mp = MissionProtocol(store, sent.append, 1)
    mp.handle(0.0, _msg(M.MAVLink_mission_count_message(1, 1, 2, 0)))
    assert sent[-1].get_type() == "MISSION_REQUEST_INT" and sent[-1].seq == 0
    for seq in range(2):
        mp.handle(0.0, _msg(M.MAVLink_mission_item_int_message(
            1, 1, seq, 6, 16, 0, 1, 0, 10, 0, 0, 473977420 + seq, 85455940, 100.0, 0)))
    assert sent[-1].get_type() == "MISSION_ACK" and sent[-1].type == M.MAV_MISSION_ACCEPTED
    assert sent[-1].target_system == 255 and sent[-1].target_component == 190
    assert [i.x for i in store.items()] == [473977420, 473977421]
    mp.handle(0.0, _msg(M.MAVLink_mission_request_list_message(1, 1, 0)))
    assert sent[-1].count == 2
    mp.handle(0.0, _msg(M.MAVLink_mission_request_int_message(1, 1, 1, 0)))
    assert sent[-1].get_type() == "MISSION_ITEM_INT" and sent[-1].x == 473977421
    # an upload that times out leaves the old mission
    mp.handle(1.0, _msg(M.MAVLink_mission_count_message(1, 1, 3, 0)))
    for k in range(10):
        mp.poll(1.0 + 0.6 * (k + 1))
    assert sent[-1].get_type() == "MISSION_ACK" and sent[-1].type != M.MAV_MISSION_ACCEPTED
    assert len(store.items()) == 2
    mp.handle(9.0, _msg(M.MAVLink_mission_clear_all_message(1, 1, 0)))
    assert store.items() == []


def test_endpoint_survives_garbage_and_tlog_reads_back(tmp_path):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    ep = UdpEndpoint(rx.getsockname())
    codec = new_codec(1, 1)
    hb = M.MAVLink_heartbeat_message(28, 0, 1, 0, 4, 3).pack(codec)
    ep.send(hb)
    data, addr = rx.recvfrom(1000)
    assert data == hb
    for junk in (b"\xfd\x09", b"\x00" * 50, bytes(range(256)), hb[:-3], b"\xfd" + b"\xff" * 30, hb):
        rx.sendto(junk, addr)
    import time

    time.sleep(0.05)
    msgs = ep.receive(100)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert ep.bad_packets >= 4
    # no listener: never an error
    ep2 = UdpEndpoint(("127.0.0.1", 9))
    for _ in range(5):
        ep2.send(hb)
        ep2.receive(10)
    assert ep2.send_errors == 0
    path = tmp_path / "x.tlog"
    tl = TlogWriter(path)
    tl.write(1_700_000_000_000_000, hb)
    tl.write(1_700_000_000_100_000, M.MAVLink_setup_signing_message(1, 1, [7] * 32, 0).pack(codec))
    tl.write(1_700_000_000_200_000, hb)
    tl.close()
    log = mavutil.mavlink_connection(str(path))
    got = []
    while (m := log.recv_match()) is not None:
        got.append((m.get_type(), round(m._timestamp, 1)))
    assert got == [("HEARTBEAT", 1700000000.0), ("HEARTBEAT", 1700000000.2)]
    assert parse_hostport("10.0.0.2:14551") == ("10.0.0.2", 14551)
    assert parse_hostport("udp:14560") == ("127.0.0.1", 14560)
    rx.close()
    ep.close()
    ep2.close()


def test_simulation_failure_stops_vehicle_without_nan():
    from ppg_sitl.sitl.process import SitlConfig, VehicleProcess

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.2)
    cfg = SitlConfig(sim="ppg_sitl.testing.fakesim:create_sim", gcs=rx.getsockname(), api=("127.0.0.1", 0), tlog=False, autopilot=None,
                     speedup=math.inf, duration_s=3.0)
    p = VehicleProcess(cfg)
    for _ in range(400):
        p.step()
    p.sim.status, p.sim.status_text = "failed", "alpha out of range"
    p.sim.pos[:] = float("nan")
    p.run()
    parser = new_codec()
    texts, types = [], set()
    while True:
        try:
            data = rx.recv(4096)
        except TimeoutError:
            break
        for m in parser.parse_buffer(data) or []:
            types.add(m.get_type())
            if m.get_type() == "STATUSTEXT":
                texts.append(m.text)
            for f in m.get_fieldnames():
                v = getattr(m, f)
                if isinstance(v, float):
                    assert math.isfinite(v), (m.get_type(), f)
    joined = "".join(texts)
    assert "alpha out of range" in joined and "stopped" in joined
    assert "HEARTBEAT" in types
    rx.close()
