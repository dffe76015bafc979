"""The vehicle as a real subprocess over real UDP, driven by a pymavlink client."""

from __future__ import annotations

import math
import os
import random
import re
import socket
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from ppg_sitl.sitl.mavlink.dialect import mavlink as M  # noqa: E402
from ppg_sitl.testing.sitl_vehicle import SitlVehicle  # noqa: E402


def _unwrap_deg(a):
    out = [a[0]]
    for x in a[1:]:
        d = (x - out[-1] + 180) % 360 - 180
        out.append(out[-1] + d)
    return out


def test_heartbeat_type_rate_and_identity():
    with SitlVehicle("--speedup", "1", sim="fake") as v:
        hb = v.wait_heartbeat()
        assert hb is not None, v.stop()
        assert hb.type == M.MAV_TYPE_PARAFOIL
        assert hb.autopilot == M.MAV_AUTOPILOT_GENERIC
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert hb.get_srcComponent() == 1 and hb.get_srcSystem() == 1
        assert hb.system_status == M.MAV_STATE_ACTIVE
        t0 = time.monotonic()
        n = len(v.collect(3.05, "HEARTBEAT"))
        assert 2 <= n <= 4, n
        assert time.monotonic() - t0 < 4


def test_telemetry_set_at_rates_and_interval_control():
    with SitlVehicle("--speedup", "10", sim="fake") as v:
        assert v.wait_heartbeat()
        v.mav.param_set_send(1, 1, b"SIM_WIND_SPD", float("nan"), 9)  # refused: a STATUSTEXT says why
        msgs = v.collect(2.0)  # ~20 s simulated
        by = {}
        for m in msgs:
            by.setdefault(m.get_type(), []).append(m)
        expected = ["HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "GLOBAL_POSITION_INT",
                    "GPS_RAW_INT", "VFR_HUD", "SYS_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION",
                    "SYSTEM_TIME", "BATTERY_STATUS", "SERVO_OUTPUT_RAW", "RC_CHANNELS",
                    "HIL_STATE_QUATERNION", "STATUSTEXT"]
        missing = [t for t in expected if t not in by]
        assert not missing, (missing, sorted(by))
        att = by["ATTITUDE"]
        span_s = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
        rate = (len(att) - 1) / span_s
        assert 8 <= rate <= 12, rate  # 10 Hz default, simulated time
        hb = by["HEARTBEAT"]
        assert 0.5 <= len(hb) / span_s <= 1.5
        g = by["GPS_RAW_INT"][-1]
        assert g.fix_type >= 3 and g.lat != 0 and g.satellites_visible > 0
        gp = by["GLOBAL_POSITION_INT"][-1]
        assert abs(gp.lat / 1e7 - 47.397742) < 0.05
        assert by["EXTENDED_SYS_STATE"][-1].landed_state == M.MAV_LANDED_STATE_IN_AIR
        imu = by["HIGHRES_IMU"][-1]
        assert imu.fields_updated == 0x1FFF and -12 < imu.zacc < -8
        ss = by["SYS_STATUS"][-1]
        assert ss.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_GPS
        assert ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
        # SET_MESSAGE_INTERVAL: ATTITUDE to 50 Hz, VFR_HUD off
        ack = v.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, 50)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        ack = v.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, -1)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        v.collect(0.3)
        msgs = v.collect(1.0, ["ATTITUDE", "VFR_HUD"])
        att = [m for m in msgs if m.get_type() == "ATTITUDE"]
        span_s = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
        assert 40 <= (len(att) - 1) / span_s <= 60
        assert not [m for m in msgs if m.get_type() == "VFR_HUD"]


def test_params_list_set_echo_and_refusal():
    with SitlVehicle("--speedup", "5", sim="fake") as v:
        assert v.wait_heartbeat()
        v.mav.param_request_list_send(1, 1)
        seen = {}
        count = None
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            m = v.recv("PARAM_VALUE", 2.0)
            if m is None:
                break
            count = m.param_count
            assert m.param_type == M.MAV_PARAM_TYPE_REAL32
            seen[m.param_index] = m.param_id
            if len(seen) == count:
                break
        assert count and sorted(seen) == list(range(count))
        names = set(seen.values())
        for n in ("SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB", "SIM_ACC_RND", "SIM_GPS_DISABLE",
                  "SIM_ENGINE_FAIL", "SIM_BRK_L_STUCK", "SIM_BRK_R_BRK", "SIM_BATT_FAIL", "SERVO1_FUNCTION",
                  "RC_MAP_ROLL"):
            assert n in names
        assert all(len(n) <= 16 for n in names)
        # read by index
        v.mav.param_request_read_send(1, 1, b"", 3)
        m = v.recv("PARAM_VALUE", 3, cond=lambda m: m.param_index == 3)
        assert m is not None and m.param_id == seen[3]
        # set and echo
        m = v.set_param("SIM_WIND_SPD", 4.5)
        assert m.param_value == pytest.approx(4.5) and m.param_count == count
        assert v.get_param("SIM_WIND_SPD") == pytest.approx(4.5)
        # refused: NaN and out of range answer the old value
        m = v.set_param("SIM_WIND_SPD", float("nan"))
        assert m.param_value == pytest.approx(4.5)
        m = v.set_param("SIM_WIND_SPD", 1e6)
        assert m.param_value == pytest.approx(4.5)
        # the count never changes
        v.mav.param_request_read_send(1, 1, b"", 0)
        m = v.recv("PARAM_VALUE", 3, cond=lambda m: m.param_index == 0)
        assert m.param_count == count


def test_commands_acks_capabilities_home_and_targets():
    with SitlVehicle("--speedup", "5", "--home", "46.5,7.5,1500,90", sim="fake") as v:
        assert v.wait_heartbeat()
        ack = v.command_long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert ack.target_system == 255 and ack.target_component == 190
        av = v.recv("AUTOPILOT_VERSION", 3)
        for cap in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                    M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT, M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):
            assert av.capabilities & cap
        ack = v.command_long(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        ack = v.command_long(M.MAV_CMD_GET_HOME_POSITION)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        hp = v.recv("HOME_POSITION", 3)
        assert hp.latitude == 465000000 and hp.longitude == 75000000 and hp.altitude == 1500000
        # unknown command: UNSUPPORTED at once
        t0 = time.monotonic()
        ack = v.command_long(31999)
        assert ack.result == M.MAV_RESULT_UNSUPPORTED and time.monotonic() - t0 < 1.0
        ack = v.command_long(M.MAV_CMD_REQUEST_MESSAGE, 397)  # component metadata: not served
        assert ack.result == M.MAV_RESULT_UNSUPPORTED
        # broadcast target 0 is for the vehicle; COMMAND_INT too
        ack = v.command_long(31999, target=0)
        assert ack is not None
        v.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 0,
                               465100000, 75100000, 1400.0)
        ack = v.recv("COMMAND_ACK", 3, cond=lambda m: m.command == M.MAV_CMD_DO_SET_HOME)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        hp = v.recv("HOME_POSITION", 3, cond=lambda m: m.latitude == 465100000)
        assert hp is not None
        # another system's command is ignored
        v.mav.command_long_send(7, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        assert v.recv("COMMAND_ACK", 1.0) is None


@pytest.mark.parametrize("sim", ["fake", "model"])
def test_rc_override_right_brake_turns_right(sim):
    with SitlVehicle("--speedup", "10" if sim == "fake" else "max", sim=sim) as v:
        assert v.wait_heartbeat(30)
        v.set_interval(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 5)
        hdg = []

        def heading(m):
            w, x, y, z = m.attitude_quaternion
            return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))

        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:  # ~15 s simulated of right differential brake
            v.rc_override(2000, 1500, 1000, 1500)
            m = v.recv("HIL_STATE_QUATERNION", 0.2)
            if m:
                hdg.append(heading(m))
        rc = v.recv("RC_CHANNELS", 2)
        assert rc.chan1_raw == 2000
        so = v.recv("SERVO_OUTPUT_RAW", 2)
        assert so.servo2_raw > 1900 and so.servo1_raw <= 1010  # right brake pulled, left free
        h = _unwrap_deg(hdg)
        assert len(h) > 5
        assert h[-1] - h[0] > 20, h  # heading increases: a right turn


def test_external_autopilot_servo_outputs_fly_and_failsafe():
    with SitlVehicle("--speedup", "10", sim="fake") as v:
        assert v.wait_heartbeat()
        ext = mavutil.mavlink_connection(f"udpout:127.0.0.1:{v.port}", source_system=1, source_component=2)
        del ext  # (the external autopilot speaks on the vehicle's own link below)
        hdg = []
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            # left brake full, right free, throttle 60%: a left turn with power
            v.mav.srcSystem, v.mav.srcComponent = 2, 1
            v.mav.servo_output_raw_send(0, 0, 2000, 1000, 1600, 0, 0, 0, 0, 0)
            v.mav.srcSystem, v.mav.srcComponent = 255, 190
            m = v.recv("VFR_HUD", 0.2)
            if m:
                hdg.append(m.heading)
        h = _unwrap_deg(hdg)
        assert h[-1] - h[0] < -20, h
        hud = v.recv("VFR_HUD", 2)
        assert hud.throttle == 60
        # HIL_ACTUATOR_CONTROLS: throttle index 2
        for _ in range(5):
            v.mav.hil_actuator_controls_send(0, [0.0, 0.0, 1.0] + [0.0] * 13, 0, 0)
            time.sleep(0.05)
        hud = v.recv("VFR_HUD", 2, cond=lambda m: m.throttle == 100)
        assert hud is not None
        # bad values are rejected, never crash
        v.mav.hil_actuator_controls_send(0, [float("nan")] * 16, 0, 0)
        v.mav.servo_output_raw_send(0, 0, 9000, 1000, 1600, 0, 0, 0, 0, 0)
        # outputs stop: failsafe (trim) with a STATUSTEXT
        st = v.recv("STATUSTEXT", 5, cond=lambda m: "failsafe" in m.text)
        assert st is not None
        hud = v.recv("VFR_HUD", 2, cond=lambda m: m.throttle == 0)
        assert hud is not None and v.alive()


@pytest.mark.parametrize("sim", ["fake", "model"])
def test_touchdown_reported_and_landed_state(sim):
    with SitlVehicle("--speedup", "max", "--start-agl", "12", sim=sim) as v:
        st = v.recv("STATUSTEXT", 30, cond=lambda m: m.text.startswith("Touchdown"))
        assert st is not None
        assert "vertical" in st.text and "horizontal" in st.text
        es = v.recv("EXTENDED_SYS_STATE", 10, cond=lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
        assert es is not None
        hb = v.recv("HEARTBEAT", 10, cond=lambda m: m.system_status == M.MAV_STATE_STANDBY)
        assert hb is not None


@pytest.mark.parametrize("sim", ["fake", "model"])
def test_failures_injected_by_parameter(tmp_path, sim):
    with SitlVehicle("--speedup", "10" if sim == "fake" else "max", "--truth-log", sim=sim,
                     log_dir=tmp_path) as v:
        assert v.wait_heartbeat()
        assert v.recv("GPS_RAW_INT", 3, cond=lambda m: m.fix_type >= 3)
        assert v.set_param("SIM_GPS_DISABLE", 1).param_value == 1
        g = v.recv("GPS_RAW_INT", 3, cond=lambda m: m.fix_type == 0)
        assert g is not None and g.lat == 0
        ss = v.recv("SYS_STATUS", 3, cond=lambda m: not m.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS)
        assert ss is not None
        v.set_param("SIM_GPS_DISABLE", 0)
        assert v.recv("GPS_RAW_INT", 3, cond=lambda m: m.fix_type >= 3)
        # engine failure: full throttle gives no thrust
        assert v.set_param("SIM_ENGINE_FAIL", 1).param_value == 1
        ss = v.recv("SYS_STATUS", 3,
                    cond=lambda m: not m.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_PROPULSION)
        assert ss is not None
        for _ in range(10):
            v.rc_override(1500, 1500, 2000, 1500)
            time.sleep(0.05)
        v.stop()
    rows = (tmp_path / next(p.name for p in tmp_path.iterdir() if p.name.endswith("truth.csv"))).read_text()
    lines = rows.splitlines()
    hdr = lines[0].split(",")
    thrust = [float(r.split(",")[hdr.index("thrust_N")]) for r in lines[-100:]]
    assert max(thrust) == 0.0


def test_tlog_read_back_by_pymavlink(tmp_path):
    with SitlVehicle("--speedup", "10", sim="fake", log_dir=tmp_path) as v:
        assert v.wait_heartbeat()
        v.set_param("SIM_WIND_DIR", 90)
        v.collect(1.0)
    logs = list(tmp_path.glob("*.tlog"))
    assert len(logs) == 1
    mlog = mavutil.mavlink_connection(str(logs[0]), dialect="common")
    types = {}
    last_ts = 0
    while True:
        m = mlog.recv_match()
        if m is None:
            break
        types[m.get_type()] = types.get(m.get_type(), 0) + 1
        assert m._timestamp >= last_ts - 1e-3
        last_ts = m._timestamp
    assert types.get("HEARTBEAT", 0) >= 5
    assert "PARAM_SET" in types and "PARAM_VALUE" in types  # traffic in and out
    assert abs(last_ts - time.time()) < 3600


@pytest.mark.parametrize("sim", ["fake", "model"])
def test_bad_traffic_survived_on_schedule(sim):
    with SitlVehicle("--speedup", "1", "--start-agl", "1000", sim=sim) as v:
        assert v.wait_heartbeat()
        rnd = random.Random(1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # find the vehicle's address from a packet it sent
        v.recv("HEARTBEAT", 3)
        addr = v.vehicle_address
        other = mavutil.mavlink.MAVLink(None, srcSystem=9, srcComponent=1)
        good = M.MAVLink_command_long_message(42, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0).pack(other)
        pset = M.MAVLink_param_set_message(1, 1, b"SIM_WIND_SPD", float("nan"), 9).pack(other)
        t_sys0 = v.recv("SYSTEM_TIME", 3)
        w0 = time.monotonic()
        sent = 0
        while time.monotonic() - w0 < 3.0:
            for _ in range(200):
                r = rnd.random()
                if r < 0.4:
                    data = bytes(rnd.getrandbits(8) for _ in range(rnd.randint(1, 300)))
                elif r < 0.6:
                    data = good[: rnd.randint(1, len(good) - 1)]  # truncated
                elif r < 0.8:
                    data = good  # for another system
                else:
                    data = bytes([0xFD]) + bytes(rnd.getrandbits(8) for _ in range(40))
                sock.sendto(data, addr)
                sent += 1
            sock.sendto(pset, addr)
            time.sleep(0.001)
        assert sent > 20000
        while v.conn.recv_match(blocking=False) is not None:
            pass  # drain what queued during the flood
        t_sys1 = v.recv("SYSTEM_TIME", 3)
        w1 = time.monotonic()
        sim_dt = (t_sys1.time_boot_ms - t_sys0.time_boot_ms) / 1000.0
        assert abs(sim_dt - (w1 - w0)) < 1.5, (sim_dt, w1 - w0)
        assert v.alive()
        assert v.get_param("SIM_WIND_SPD") == 0.0
        sock.close()
        out = v.stop()
    m = re.search(r"after (\d+) steps .* deadline misses (\d+) .*received (\d+), bad (\d+), other-system (\d+)", out)
    assert m, out[-1500:]
    steps, misses, received, bad, other = (int(g) for g in m.groups())
    assert bad > 1000 and other > 1000, m.group(0)  # the garbage was read and counted, not ignored
    assert misses <= 0.01 * steps, m.group(0)  # and the clock kept its schedule
