"""The same --seed gives the same flight: truth CSV and the IMU in the tlog, in lock-step."""

from __future__ import annotations

import subprocess
import sys

from pymavlink import mavutil


def _run(tmp, seed: int):
    d = tmp / f"seed{seed}-{len(list(tmp.iterdir()))}"
    d.mkdir()
    cmd = [sys.executable, "-m", "ppg_sitl.cli", "run", "--no-autopilot", "--speedup", "max", "--duration", "12",
           "--truth-log", "--param", "SIM_WIND_TURB=1.5", "--param", "SIM_WIND_SPD=4", "--seed", str(seed),
           "--gcs-port", "0", "--api-port", "0", "--log-dir", str(d)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    truth = next(d.glob("*-truth.csv")).read_text()
    log = mavutil.mavlink_connection(str(next(d.glob("*.tlog"))), dialect="development")
    imu = []
    while (m := log.recv_match(type=["HIGHRES_IMU", "GPS_RAW_INT"])) is not None:
        imu.append(tuple(m.to_dict().items()))
    return truth, imu


def test_same_seed_same_flight_other_seed_another(tmp_path):
    a_truth, a_imu = _run(tmp_path, 3)
    b_truth, b_imu = _run(tmp_path, 3)
    c_truth, c_imu = _run(tmp_path, 4)
    assert len(a_truth.splitlines()) > 4000 and len(a_imu) > 150
    assert a_truth == b_truth and a_imu == b_imu
    assert a_truth != c_truth and a_imu != c_imu  # turbulence and sensor noise follow the seed
