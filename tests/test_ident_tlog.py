"""A tlog recorded by ``ppg-sitl run`` with SIM_WIND_SPD/SIM_WIND_DIR is diagnosed as that wind, and
the IMU turn-on biases the run drew (its truth CSV) as the imu_bias beside it."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from ppg_sitl.ident.diagnose import diagnose
from ppg_sitl.ident.logs import LogError
from ppg_sitl.ident.tlog import read_tlog
from ppg_sitl.model.model import Model

SPEED, FROM_DEG = 4.0, 60.0


@pytest.fixture(scope="module")
def tlog(tmp_path_factory):
    d = tmp_path_factory.mktemp("windrun")
    cmd = [sys.executable, "-m", "ppg_sitl.cli", "run", "--speedup", "max", "--duration", "90",
           "--param", f"SIM_WIND_SPD={SPEED}", "--param", f"SIM_WIND_DIR={FROM_DEG}", "--seed", "2",
           "--gcs-port", "0", "--api-port", "0", "--log-dir", str(d), "--truth-log"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return next(d.glob("*.tlog"))


@pytest.fixture(scope="module")
def wind_diagnosis(tlog):
    model = Model.load()
    return diagnose(model, read_tlog(tlog, model.vehicle))


def test_tlog_reads_the_documented_channels(tlog):
    model = Model.load()
    log = read_tlog(tlog, model.vehicle)
    assert log.throttle and log.brake_rate == model.vehicle.brakes.rate_per_s
    assert {"gyro_x", "acc_z", "roll", "yaw", "vn", "ve", "vd", "airspeed", "north_m"} <= set(log.present())
    assert log.t[-1] > 80.0


def test_tlog_with_sim_wind_is_diagnosed_as_that_wind(wind_diagnosis):
    d = wind_diagnosis
    assert d.cause == "wind", [(c.name, c.score) for c in d.candidates]
    wn, we = d.parameters["wind_n_m_s"]["value"], d.parameters["wind_e_m_s"]["value"]
    speed = math.hypot(wn, we)
    from_deg = math.degrees(math.atan2(-we, -wn)) % 360.0  # the air moves away from FROM_DEG
    assert speed == pytest.approx(SPEED, abs=0.1 * SPEED)
    assert abs((from_deg - FROM_DEG + 180.0) % 360.0 - 180.0) < 8.0
    # the stated uncertainty covers the truth (coloured residuals: block sandwich, per-channel
    # autocorrelation; over seeds see benchmarks/bench_diagnose.py --tlogs)
    truth = {"wind_n_m_s": -SPEED * math.cos(math.radians(FROM_DEG)),
             "wind_e_m_s": -SPEED * math.sin(math.radians(FROM_DEG))}
    for p, v in truth.items():
        est = d.parameters[p]
        assert abs(est["value"] - v) <= 4.0 * est["sigma"], (p, est, v)


def test_tlog_imu_bias_is_the_turn_on_bias_the_run_drew(tlog, wind_diagnosis):
    # `run` draws the IMU's turn-on biases from its seed (1 mrad/s, 0.05 m/s^2, 1 sigma; seed 2:
    # gyro -2.4, 1.8, 1.1 mrad/s); the truth CSV logs them under the imu_bias parameter names.
    # The servo reports at 4 Hz resolve no input lag: none is named beside the wind.  The bias is
    # named when nothing the log cannot resolve explains more (a line_twist fit through the 4 Hz
    # inputs' loss at the relative-yaw mode may); either way its fit on top of the wind is checked
    import csv

    from ppg_sitl.sitl.logs import IMU_BIAS_COLUMNS

    with open(next(tlog.parent.glob("*-truth.csv"))) as f:
        first = next(csv.DictReader(f))
    drawn = {c: float(first[c]) for c in IMU_BIAS_COLUMNS}
    d = wind_diagnosis
    assert "actuator_lag" not in d.causes, (d.causes, d.notes)
    if "imu_bias" in d.causes:
        fit = d.parameters
    else:
        fit = next(c["parameters"] for c in d.stage2[0] if c["name"] == "wind+imu_bias")
    for p, v in drawn.items():
        est = fit[p]
        assert abs(est["value"] - v) <= 3.0 * est["sigma"], (p, est, v)


def test_tlog_first_row_carries_only_the_imu(tlog):
    # the first reports of `ppg-sitl run` precede its first step: still-air velocity beside a
    # wind set at start (one such sample pulled the fitted wind ~0.1 m/s towards zero)
    log = read_tlog(tlog, Model.load().vehicle)
    assert all(not math.isfinite(log.channels[c][0]) for c in ("vn", "ve", "vd", "roll", "north_m"))
    assert math.isfinite(log.channels["gyro_x"][0])


def test_tlog_without_imu_is_refused(tmp_path):
    p = tmp_path / "empty.tlog"
    p.write_bytes(b"")
    with pytest.raises(LogError, match="no HIGHRES_IMU, SCALED_IMU or RAW_IMU"):
        read_tlog(p)


def test_messages_at_an_imu_instant_are_placed_on_its_row(tlog):
    # `ppg-sitl run` reports ATTITUDE and GLOBAL_POSITION_INT (time_boot_ms) at the instants of
    # its HIGHRES_IMU (time_usec) rows; ms * 1e-3 lay an ulp above us * 1e-6 on ~45 % of them,
    # which put those reports one row late (the next one overwritten: 0.1 s jumps in position)
    import numpy as np

    log = read_tlog(tlog, Model.load().vehicle)
    for c in ("roll", "vn", "north_m"):
        assert np.isfinite(log.channels[c][1:]).mean() > 0.99, c
    # a misplaced row is a 0.1 s jump in position (~1 m at the airspeed): 45 % of the second
    # differences were; the navigation filter's own corrections are rare
    d2 = np.abs(np.diff(log.channels["north_m"][1:], 2))
    assert np.percentile(d2, 95) < 0.1
