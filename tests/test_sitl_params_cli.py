"""The parameter table from the command line, --param at start, and a sensor bias set in flight."""

from __future__ import annotations

import subprocess
import sys

from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.testing.sitl_vehicle import SitlVehicle


def _cli(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "ppg_sitl.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_params_command_lists_the_table():
    r = _cli("params", "--markdown", "--no-autopilot")
    assert r.returncode == 0, r.stderr
    rows = [line for line in r.stdout.splitlines() if line.startswith("| `")]
    names = [row.split("`")[1] for row in rows]
    assert len(names) == len(set(names)) > 80
    assert all(len(n) <= 16 for n in names)
    for n in ("SIM_WIND_SPD", "SIM_ENGINE_FAIL", "SIM_GYR_BIAS_Z", "FS_GCS_TIMEOUT", "RC_MAP_ROLL",
              "SERVO1_FUNCTION", "MAV_TYPE"):
        assert n in names


def test_bad_start_parameter_is_a_one_line_error():
    r = _cli("run", "--no-autopilot", "--gcs-port", "0", "--api-port", "0", "--no-tlog", "--duration", "1",
             "--param", "SIM_WIND_SPD=99")
    assert r.returncode == 2 and "SIM_WIND_SPD" in r.stderr and "out of range" in r.stderr
    assert "Traceback" not in r.stderr
    r = _cli("run", "--param", "SIM_WIND_SPD")
    assert r.returncode == 2 and "NAME=NUMBER" in r.stderr


def test_gyro_bias_set_in_flight_shows_in_highres_imu():
    with SitlVehicle("--speedup", "2", "--param", "SIM_GYR_RND=0", "--param", "SIM_GYR_BIAS_Z=0") as v:
        assert v.wait_heartbeat() is not None
        v.set_interval(M.MAVLINK_MSG_ID_HIGHRES_IMU, 20)
        v.set_interval(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 20)

        def zgyro_error(n=20):
            errs = []
            truth = None
            while len(errs) < n:
                m = v.recv(["HIGHRES_IMU", "HIL_STATE_QUATERNION"], 3)
                assert m is not None
                if m.get_type() == "HIL_STATE_QUATERNION":
                    truth = m.yawspeed
                elif truth is not None:
                    errs.append(m.zgyro - truth)
            return sum(errs) / len(errs)

        assert abs(zgyro_error()) < 0.01
        assert v.set_param("SIM_GYR_BIAS_Z", 0.2).param_value > 0.199
        v.collect(0.3)
        assert abs(zgyro_error() - 0.2) < 0.01


def test_hil_sensor_and_gps_for_an_external_autopilot():
    with SitlVehicle("--speedup", "2", "--home", "46.5,7.5,500,0") as v:
        assert v.wait_heartbeat() is not None
        assert v.recv("HIL_SENSOR", 1.5) is None  # off by default
        assert v.set_interval(M.MAVLINK_MSG_ID_HIL_SENSOR, 50).result == M.MAV_RESULT_ACCEPTED
        assert v.set_interval(M.MAVLINK_MSG_ID_HIL_GPS, 5).result == M.MAV_RESULT_ACCEPTED
        s = v.recv("HIL_SENSOR", 3)
        assert s is not None and -11 < s.zacc < -8 and s.fields_updated == 0x1FFF and s.abs_pressure > 900
        g = v.recv("HIL_GPS", 3, cond=lambda m: m.fix_type >= 3)
        assert g is not None and abs(g.lat / 1e7 - 46.5) < 0.01 and abs(g.lon / 1e7 - 7.5) < 0.01
        assert 600_000 < g.alt < 700_000 and g.vel > 300  # ~650 m MSL, gliding at several m/s
