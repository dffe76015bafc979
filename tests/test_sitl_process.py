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

pytestmark = pytest.mark.slow  # vehicle subprocesses over UDP

#: Wall-clock waits in this module are timeouts only, generous enough for a cold numba cache and a
#: loaded machine; what a test asserts is counted in messages or read from the vehicle's own
#: (simulated) timestamps, never measured on the wall clock.
WAIT_S = 60.0


def _boot_s(m):
    """The vehicle's simulated time stamped on ``m`` (s), or None if the message carries none."""
    t = getattr(m, "time_boot_ms", None)
    if t is not None:
        return t / 1000.0
    if m.get_type() == "HIL_STATE_QUATERNION":
        return m.time_usec / 1e6
    return None


def _collect_sim(v, sim_s, types, timeout=WAIT_S):
    """Messages of ``types`` (plus ATTITUDE, for the clock) until the vehicle's clock has advanced
    ``sim_s`` simulated seconds past the first stamped one, or ``timeout`` wall seconds went by.
    Returns (messages in arrival order, simulated span seen)."""
    types = list({*types, "ATTITUDE"})
    out, t0, span = [], None, 0.0
    deadline = time.monotonic() + timeout
    while span < sim_s and time.monotonic() < deadline:
        m = v.conn.recv_match(type=types, blocking=True, timeout=0.2)
        if m is None or m.get_srcSystem() != v.sysid:
            continue
        out.append(m)
        t = _boot_s(m)
        if t is not None:
            t0 = t if t0 is None else t0
            span = t - t0
    return out, span


def _median_interval(msgs):
    """The median interval (simulated s) between consecutive stamps of ``msgs``."""
    t = sorted(_boot_s(m) for m in msgs)
    d = sorted(b - a for a, b in zip(t, t[1:]))
    assert d, msgs
    return d[len(d) // 2]


def _answer_latency_sim(v, send, ack_cond):
    """Send a request with ``send()``; return (the COMMAND_ACK satisfying ack_cond, simulated
    seconds between the vehicle's latest stamp before sending and its first stamp after the ACK).

    The queue is drained first, so the stamp before is the vehicle's clock when the request
    left; a stamp after the ACK was sent after the answer.  Client-side delays (a loaded
    machine) do not count: only the vehicle's clock does."""
    t_before = None
    while (m := v.conn.recv_match(blocking=False)) is not None:
        t_before = _boot_s(m) if _boot_s(m) is not None else t_before
    if t_before is None:
        t_before = _boot_s(v.recv("ATTITUDE", WAIT_S))
    send()
    ack = v.recv("COMMAND_ACK", WAIT_S, cond=ack_cond)
    after = v.recv("ATTITUDE", WAIT_S)
    return ack, _boot_s(after) - t_before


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
        # 1 Hz in simulated time: the heartbeats between two ATTITUDE stamps >= 3 s apart
        msgs, span = _collect_sim(v, 3.0, ["HEARTBEAT"])
        assert span >= 3.0, span  # the clock ran (within a generous wall-clock timeout)
        stamped = [i for i, m in enumerate(msgs) if _boot_s(m) is not None]
        n = sum(m.get_type() == "HEARTBEAT" for m in msgs[stamped[0]:stamped[-1]])
        assert span - 1 <= n <= span + 1, (n, span)


def test_telemetry_set_at_rates_and_interval_control():
    with SitlVehicle("--speedup", "10", sim="fake") as v:
        assert v.wait_heartbeat()
        expected = ["HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "GLOBAL_POSITION_INT",
                    "GPS_RAW_INT", "VFR_HUD", "SYS_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION",
                    "SYSTEM_TIME", "BATTERY_STATUS", "SERVO_OUTPUT_RAW", "RC_CHANNELS",
                    "HIL_STATE_QUATERNION"]
        msgs, span_s = _collect_sim(v, 20.0, expected)  # 20 s simulated (~2 s wall at x10)
        assert span_s >= 20.0, span_s
        by = {}
        for m in msgs:
            by.setdefault(m.get_type(), []).append(m)
        missing = [t for t in expected if t not in by]
        assert not missing, (missing, sorted(by))
        # rates in simulated time, from the stamps: the median interval, which a datagram the
        # client's socket dropped on a loaded machine does not change (a count would)
        assert 8 <= 1.0 / _median_interval(by["ATTITUDE"]) <= 12  # 10 Hz default
        att = by["ATTITUDE"]
        stamped = [i for i, m in enumerate(msgs) if m.get_type() == "ATTITUDE"]
        n_hb = sum(m.get_type() == "HEARTBEAT" for m in msgs[stamped[0]:stamped[-1]])
        span_att = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
        assert n_hb <= span_att + 1 and n_hb >= 0.5 * span_att, (n_hb, span_att)  # 1 Hz
        # a refused PARAM_SET: a STATUSTEXT says why
        v.mav.param_set_send(1, 1, b"SIM_WIND_SPD", float("nan"), 9)
        assert v.recv("STATUSTEXT", WAIT_S, cond=lambda m: "SIM_WIND_SPD" in m.text) is not None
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
        msgs, _ = _collect_sim(v, 10.0, ["ATTITUDE", "VFR_HUD"])
        att = [m for m in msgs if m.get_type() == "ATTITUDE"]
        assert 40 <= 1.0 / _median_interval(att) <= 60
        assert not [m for m in msgs if m.get_type() == "VFR_HUD"]


def test_params_list_set_echo_and_refusal():
    with SitlVehicle("--speedup", "5", sim="fake") as v:
        assert v.wait_heartbeat()
        v.mav.param_request_list_send(1, 1)
        seen = {}
        count = None
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            m = v.recv("PARAM_VALUE", 10.0)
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
        # unknown command: UNSUPPORTED at once, i.e. within a few steps of the vehicle's clock
        # (0.5 s simulated: two ATTITUDE periods of stamp uncertainty plus the step that answers)
        ack, dt_sim = _answer_latency_sim(v, lambda: v.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0),
                                          lambda m: m.command == 31999)
        assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED
        assert dt_sim <= 0.5, dt_sim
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


TURN_SIM_S = 15.0  # simulated seconds of full one-sided brake in which the heading must turn > 20 deg


@pytest.mark.parametrize("sim", ["fake", "model"])
def test_rc_override_right_brake_turns_right(sim):
    with SitlVehicle("--speedup", "10" if sim == "fake" else "max", sim=sim) as v:
        assert v.wait_heartbeat(30)
        v.set_interval(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 5)
        hdg = []

        def heading(m):
            w, x, y, z = m.attitude_quaternion
            return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))

        deadline = time.monotonic() + WAIT_S
        t0 = None
        while time.monotonic() < deadline:  # 15 s simulated of right differential brake
            v.rc_override(2000, 1500, 1000, 1500)
            m = v.recv("HIL_STATE_QUATERNION", 0.2)
            if m:
                t0 = _boot_s(m) if t0 is None else t0
                if _boot_s(m) - t0 > TURN_SIM_S:
                    break
                hdg.append(heading(m))
        rc = v.recv("RC_CHANNELS", 2)
        assert rc.chan1_raw == 2000
        so = v.recv("SERVO_OUTPUT_RAW", 2)
        assert so.servo2_raw > 1900 and so.servo1_raw <= 1010  # right brake pulled, left free
        h = _unwrap_deg(hdg)
        assert len(h) > 5
        assert h[-1] - h[0] > 20, h  # heading increases within 15 s simulated: a right turn


def test_external_autopilot_servo_outputs_fly_and_failsafe():
    with SitlVehicle("--speedup", "10", sim="fake") as v:
        assert v.wait_heartbeat()
        ext = mavutil.mavlink_connection(f"udpout:127.0.0.1:{v.port}", source_system=1, source_component=2)
        del ext  # (the external autopilot speaks on the vehicle's own link below)
        hdg = []
        deadline = time.monotonic() + WAIT_S
        t0 = None
        while time.monotonic() < deadline:  # 15 s simulated
            # left brake full, right free, throttle 60%: a left turn with power
            v.mav.srcSystem, v.mav.srcComponent = 2, 1
            v.mav.servo_output_raw_send(0, 0, 2000, 1000, 1600, 0, 0, 0, 0, 0)
            v.mav.srcSystem, v.mav.srcComponent = 255, 190
            m = v.recv("ATTITUDE", 0.2)
            if m:
                t0 = _boot_s(m) if t0 is None else t0
                if _boot_s(m) - t0 > TURN_SIM_S:
                    break
                hdg.append(math.degrees(m.yaw))
        h = _unwrap_deg(hdg)
        assert len(h) > 5
        assert h[-1] - h[0] < -20, h  # within 15 s simulated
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
    """A flood of garbage, truncated packets, other systems' commands and refused PARAM_SETs.

    Asserted in the vehicle's own clock and in counts, not against the wall clock: the clock
    ran (simulated time advanced through the flood and every ATTITUDE due at 10 Hz simulated was
    sent), the garbage was read and counted, the refused PARAM_SETs were answered, and afterwards
    every request is answered one for one.  The wall-clock figures (deadline misses, the lateness)
    are printed for the record only: they depend on the machine and its load (benchmarks/ measure
    them)."""
    with SitlVehicle("--speedup", "1", "--start-agl", "1000", sim=sim) as v:
        assert v.wait_heartbeat()
        rnd = random.Random(1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # find the vehicle's address from a packet it sent
        v.recv("HEARTBEAT", WAIT_S)
        addr = v.vehicle_address
        other = mavutil.mavlink.MAVLink(None, srcSystem=9, srcComponent=1)
        good = M.MAVLink_command_long_message(42, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0).pack(other)
        pset = M.MAVLink_param_set_message(1, 1, b"SIM_WIND_SPD", float("nan"), 9).pack(other)
        v.drain()
        t_sys0 = v.recv("SYSTEM_TIME", WAIT_S)
        att, answers = [], 0
        w0 = time.monotonic()
        sent = psets = 0
        while time.monotonic() - w0 < 3.0:  # the flood's length (not a threshold)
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
            psets += 1
            while (m := v.conn.recv_match(blocking=False)) is not None:  # read what the vehicle sends
                if m.get_type() == "ATTITUDE":
                    att.append(m.time_boot_ms / 1000.0)
                elif m.get_type() == "PARAM_VALUE" and m.param_id == "SIM_WIND_SPD":
                    answers += 1
                    assert m.param_value == 0.0  # refused: the old value
            time.sleep(0.001)
        wall_s = time.monotonic() - w0
        assert sent > 20000
        t_sys1 = v.recv("SYSTEM_TIME", WAIT_S)
        sim_dt = (t_sys1.time_boot_ms - t_sys0.time_boot_ms) / 1000.0
        assert sim_dt > 0.0, sim_dt  # the clock kept running through the flood
        assert len(att) >= 2, att
        span = att[-1] - att[0]
        assert span > 0.0 and all(b > a for a, b in zip(att, att[1:]))  # in order, none repeated
        n_due = span * 10.0 + 1  # ATTITUDE at its 10 Hz default, in simulated time
        assert len(att) >= n_due - 2, (len(att), span)  # every one due was sent (and read)
        assert answers >= 1, (answers, psets)
        # after the flood, once the vehicle has read its backlog (a datagram sent into a socket
        # buffer the flood filled is dropped by the kernel: that is UDP, not the vehicle), every
        # request is answered, one for one, without retries
        _collect_sim(v, 1.0, [])
        v.drain()
        for k in range(20):
            ack = v.command_long(31999, float(k), timeout=WAIT_S)
            assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED, k
        assert v.get_param("SIM_WIND_SPD", timeout=WAIT_S) == 0.0
        assert v.alive()
        sock.close()
        out = v.stop()
    m = re.search(r"stopped at t=([0-9.]+) s after (\d+) steps in ([0-9.]+) s wall; deadline misses (\d+) "
                  r"\(worst ([0-9.]+) ms\).*received (\d+), bad (\d+), other-system (\d+)", out)
    assert m, out[-1500:]
    t_end, steps, wall_run = float(m.group(1)), int(m.group(2)), float(m.group(3))
    misses, worst_ms = int(m.group(4)), float(m.group(5))
    received, bad, other_n = (int(g) for g in m.groups()[5:])
    assert steps > 0 and t_end >= sim_dt  # the step counter and the clock agree on having run
    assert bad > 1000 and other_n > 1000, m.group(0)  # the garbage was read and counted, not ignored
    print(f"bad traffic [{sim}]: {sent} datagrams + {psets} PARAM_SETs in {wall_s:.2f} s wall, "
          f"{answers} answered during the flood; simulated {sim_dt:.2f} s; run {t_end:.2f} s simulated "
          f"in {wall_run:.2f} s wall, {steps} steps, deadline misses {misses} ({100.0 * misses / steps:.2f} %, "
          f"worst {worst_ms:.1f} ms); received {received}, bad {bad}, other-system {other_n}")
