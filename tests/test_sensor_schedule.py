"""Telemetry does not drive the sensors (issue 9 section 4).

The sensors are sampled at their own rates in the process step; a ground station's
SET_MESSAGE_INTERVAL (HIGHRES_IMU at 1 Hz or at 200 Hz, HIL_SENSOR on) or REQUEST_MESSAGE
changes what is reported, never the noise stream the autopilot slot sees.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.dialect import new_codec
from ppg_sitl.sitl.process import SitlConfig, VehicleProcess
from ppg_sitl.sitl.sensing import SensorSchedule, gps_feed_steps, steps_per
from ppg_sitl.testing.fakesim import FAKE

GCS = new_codec(255, 190)


class Recorder:
    """A stub autopilot slot that records every sample it is given (and commands nothing)."""

    control_rate_hz = 50.0

    def __init__(self, process):
        self.imu, self.gps, self.t = [], [], []

    def update(self, t, imu, gps, inbox):
        self.t.append(t)
        self.imu.append(None if imu is None else (imu.time_usec, *imu.accel.tolist(), *imu.gyro.tolist(),
                                                  *imu.mag.tolist(), imu.abs_pressure_hPa,
                                                  imu.diff_pressure_hPa, imu.temperature_C))
        self.gps.append(None if gps is None else (gps.time_usec, gps.lat_deg, gps.lon_deg, gps.alt_msl_m,
                                                  *np.asarray(gps.vel_ned).tolist()))
        return None


def _from_gcs(msg):
    """``msg`` as the process receives it from a ground station (packed and parsed)."""
    return GCS.parse_buffer(msg.pack(GCS))[0]


def _set_interval(p, msgid, hz):
    p.handle(_from_gcs(M.MAVLink_command_long_message(p.sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msgid,
                                                      1e6 / hz if hz > 0 else -1, 0, 0, 0, 0, 0)))


def _request(p, msgid):
    p.handle(_from_gcs(M.MAVLink_command_long_message(p.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, msgid,
                                                      0, 0, 0, 0, 0, 0)))


def _fly(sim, imu_hz, *, hil_sensor=False, requests=(), seconds=2.0, seed=3, autopilot=True):
    rec = {}

    def factory(process):
        rec["ap"] = Recorder(process)
        return rec["ap"]

    sys.modules[__name__]._factory = factory
    cfg = SitlConfig(sim=sim, gcs=None, api=("127.0.0.1", 0), tlog=False, seed=seed, speedup=math.inf,
                     autopilot=f"{__name__}:_factory" if autopilot else None)
    p = VehicleProcess(cfg)
    sent = []
    p.send = lambda m, _s=p.send: (sent.append(m), _s(m))  # noqa: B023
    _set_interval(p, M.MAVLINK_MSG_ID_HIGHRES_IMU, imu_hz)
    if hil_sensor:
        _set_interval(p, M.MAVLINK_MSG_ID_HIL_SENSOR, 100.0)
    n = int(round(seconds / p.dt))
    for k in range(n):
        if k in requests:
            _request(p, M.MAVLINK_MSG_ID_HIGHRES_IMU)
        p.step()
    p.close()
    return rec.get("ap"), p, sent


@pytest.mark.parametrize("sim", ["model", FAKE])
def test_autopilot_samples_do_not_depend_on_telemetry_rates(sim):
    a, pa, sent_a = _fly(sim, 1.0)
    b, pb, sent_b = _fly(sim, 200.0, hil_sensor=True, requests=(5, 77, 301, 555))
    n_a = sum(m.get_type() == "HIGHRES_IMU" for m in sent_a)
    n_b = sum(m.get_type() == "HIGHRES_IMU" for m in sent_b)
    assert n_b > 50 * n_a > 0  # the telemetry did differ: ~2 vs ~400 HIGHRES_IMU
    assert len(a.imu) == len(b.imu) == int(round(2.0 * 50))
    assert a.imu == b.imu  # bit for bit
    assert a.gps == b.gps
    assert pa.sensing.imu_count == pb.sensing.imu_count
    assert pa.sensing.gps_count == pb.sensing.gps_count > 0
    # the slot saw a sample taken at the control time, new at every call
    for t, s in zip(a.t, a.imu):
        assert s is not None and abs(s[0] - t * 1e6) < 1.5  # (the stand-in truncates to the us)
    assert len({s[1:] for s in a.imu}) == len(a.imu)


@pytest.mark.parametrize("sim", ["model", FAKE])
def test_without_autopilot_the_reported_noise_does_not_depend_on_rates(sim):
    """GPS_RAW_INT (from the same random stream) is the same whatever HIGHRES_IMU's rate."""
    _, _, sent_a = _fly(sim, 1.0, autopilot=False)
    _, _, sent_b = _fly(sim, 200.0, requests=(3, 99), autopilot=False)
    gps_a = [(m.time_usec, m.lat, m.lon, m.alt, m.vel) for m in sent_a if m.get_type() == "GPS_RAW_INT"]
    gps_b = [(m.time_usec, m.lat, m.lon, m.alt, m.vel) for m in sent_b if m.get_type() == "GPS_RAW_INT"]
    assert len(gps_a) >= 5 and gps_a == gps_b


def test_highres_imu_reports_the_latest_sample():
    """At 200 Hz on the IMU's own ticks, each HIGHRES_IMU is that tick's sample; no sample repeats."""
    _, p, sent = _fly(FAKE, 200.0, seconds=0.5)
    msgs = [m for m in sent if m.get_type() == "HIGHRES_IMU"]
    assert len(msgs) >= 90
    stamps = [m.time_usec for m in msgs]
    assert stamps == sorted(stamps)
    assert all(abs(b - a - 5000) <= 1 for a, b in zip(stamps[1:], stamps[2:]))  # 200 Hz (the stand-in truncates)
    assert len({(m.xacc, m.yacc, m.zacc) for m in msgs}) == len(msgs)


def test_schedule_grid():
    dt = 1.0 / 400
    assert steps_per(200.0, dt) == 2
    assert steps_per(1000.0, dt) == 1
    assert gps_feed_steps(5.0, dt) == 20  # 80 steps a fix, fed every 20 (20 Hz)
    assert gps_feed_steps(7.0, dt) in (1, 2, 3, 4, 19)

    class S:
        def __init__(self):
            self.n_imu = self.n_draw = 0

        def draw_imu_noise(self):
            self.n_draw += 1
            return np.zeros(12)

        def imu(self, truth, noise=None):
            self.n_imu += 1
            return truth

        def gps(self, truth):
            return None

    s = S()
    sch = SensorSchedule(s, dt, 200.0, 5.0)
    for k in range(40):
        sch.tick(k, lambda k=k: k, lambda k: k % 8 == 0)
    assert s.n_draw == 20 and s.n_imu == 5  # drawn at every tick, computed when wanted
    assert sch.latest_imu(lambda: "now") == "now"  # the last tick (k=38) was not wanted: now
    assert s.n_imu == 6 and sch.latest_imu(lambda: "later") == "now"


class _FileRecorder(Recorder):
    """Recorder that writes what it saw to $PPG_SITL_TEST_RECORD when the process closes."""

    def __init__(self, process):
        super().__init__(process)
        import atexit

        atexit.register(self._dump)

    def _dump(self):
        import json
        import os

        with open(os.environ["PPG_SITL_TEST_RECORD"], "w") as f:
            json.dump({"imu": self.imu, "gps": self.gps}, f)


def recording_autopilot(process):
    """``--autopilot tests.test_sensor_schedule:recording_autopilot``."""
    return _FileRecorder(process)


def _run_subprocess(tmp_path, name, imu_hz):
    import json
    import os
    import subprocess
    import time

    from pymavlink import mavutil

    from ppg_sitl.testing.sitl_vehicle import free_udp_port

    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    rec = tmp_path / f"{name}.json"
    env = dict(os.environ, PPG_SITL_TEST_RECORD=str(rec))
    proc = subprocess.Popen([sys.executable, "-m", "ppg_sitl.cli", "run", "--gcs-port", str(port), "--api-port",
                             "0", "--no-tlog", "--sim", FAKE, "--seed", "9", "--duration", "6",
                             "--autopilot", "tests.test_sensor_schedule:recording_autopilot"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=60)
        assert hb is not None
        deadline = time.monotonic() + 10
        acked = None
        while acked is None and time.monotonic() < deadline:  # the GCS asks for its rate
            conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_HIGHRES_IMU,
                                       1e6 / imu_hz, 0, 0, 0, 0, 0)
            acked = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
        assert acked is not None and acked.result == M.MAV_RESULT_ACCEPTED
        n = 0
        while time.monotonic() < deadline and n < 3:
            n += conn.recv_match(type="HIGHRES_IMU", blocking=True, timeout=1.0) is not None
        assert n == 3
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        conn.close()
    assert proc.returncode == 0, out
    return json.loads(rec.read_text())


@pytest.mark.slow
def test_subprocess_autopilot_samples_do_not_depend_on_the_gcs(tmp_path):
    """End to end: ``ppg-sitl run --autopilot MODULE:FACTORY`` with a GCS asking HIGHRES_IMU at
    1 Hz, then at 200 Hz: the slot's samples are the same."""
    a = _run_subprocess(tmp_path, "slow", 1.0)
    b = _run_subprocess(tmp_path, "fast", 200.0)
    assert len(a["imu"]) == len(b["imu"]) == 300
    assert a == b


def test_both_simulations_satisfy_the_process_contract():
    """The model's Simulation and the stand-in have what the process uses (sitl/contracts.py)."""
    from ppg_sitl.config.vehicle import load_vehicle
    from ppg_sitl.sim.simulation import Simulation
    from ppg_sitl.sitl.contracts import AutopilotSlot, Sensors, SimulatedVehicle
    from ppg_sitl.testing.fakesim import FakeSimulation

    v = load_vehicle("default")
    for sim in (Simulation(v), FakeSimulation(v)):
        assert isinstance(sim, SimulatedVehicle), type(sim)
        assert isinstance(sim.sensors, Sensors), type(sim.sensors)
        for name in ("command", "left", "right", "motor", "battery"):
            assert hasattr(sim.actuators, name), name
        for name in ("speed_m_s", "from_deg", "vertical_m_s", "turbulence_sigma_m_s", "add_gust"):
            assert hasattr(sim.wind, name), name
    assert isinstance(Recorder(None), AutopilotSlot)
