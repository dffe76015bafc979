"""The bundled autopilot's navigation filter (autopilot/estimator.py) against the truth.

Targets of issue 8 (calm air, and 4 m/s of wind with moderate turbulence, default sensor
noise): attitude error <= 1 deg RMS, horizontal position error <= the GPS's stated accuracy
(eph, RMS), wind error <= 0.5 m/s (RMS, after 60 s).  The flight turns both ways so that the
wind is observable.  The position error is bounded by the GPS's own (Gauss-Markov, 60 s)
error, which no filter removes: RMS eph in expectation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.estimator import Estimator
from autopilot.nav import NavState
from autopilot.params import estimator_defaults, param_defs
from ppg_sitl.sim.sensors import GpsSample, ImuSample
from tests.autopilot_scenarios import MODERATE_SIGMA_W, fly_estimator


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.mark.slow
@pytest.mark.parametrize("wind,turb,seed", [(0.0, 0.0, 1), (4.0, MODERATE_SIGMA_W, 2)])
def test_estimator_meets_targets(wind, turb, seed):
    rows, est = fly_estimator(wind, turb, seed=seed, duration_s=100.0)
    late = rows[:, 0] >= 60.0
    att_rms = _rms(rows[:, 1][rows[:, 0] >= 10.0])
    pos_rms = _rms(rows[late, 2])
    wind_rms = _rms(rows[late, 3])
    eph = float(rows[-1, 5])
    assert att_rms <= 1.0, f"attitude error {att_rms:.3f} deg RMS"
    assert pos_rms <= eph, f"horizontal position error {pos_rms:.2f} m RMS > eph {eph}"
    assert wind_rms <= 0.5, f"wind error {wind_rms:.3f} m/s RMS after 60 s"
    assert est.nav.converged
    assert est.gps_rejected <= 0.01 * est.gps_used


def _imu(t, accel=(0.0, 0.0, -9.80665), gyro=(0.0, 0.0, 0.0), mag=None, q_pa=50.0):
    if mag is None:
        inc = math.radians(50.0)
        mag = (0.48 * math.cos(inc), 0.0, 0.48 * math.sin(inc))
    return ImuSample(int(round(t * 1e6)), np.array(accel, float), np.array(gyro, float), np.array(mag, float),
                     1000.0, q_pa / 100.0, 100.0, 15.0)


def _gps(t, vel=(9.0, 0.0, 1.0)):
    return GpsSample(int(round(t * 1e6)), 35.0, 139.0, 100.0, np.array(vel, float), math.hypot(*vel[:2]), 0.0,
                     3, 12, 1.2, 2.0)


def test_not_initialised_without_a_fix():
    est = Estimator()
    nav = est.update(0.0, _imu(0.0), None)
    assert isinstance(nav, NavState)
    assert not nav.converged and not est.initialised
    nav = est.update(0.02, _imu(0.02), _gps(0.02))
    assert est.initialised
    assert nav.lat_deg == pytest.approx(35.0, abs=1e-4) and nav.alt_msl_m == pytest.approx(100.0, abs=2.0)
    assert not nav.converged  # converged needs 10 s


def test_repeated_fix_is_used_once_and_level_attitude_from_the_accelerometer():
    est = Estimator()
    g = _gps(0.0)
    est.update(0.0, _imu(0.0), g)
    for k in range(1, 200):
        t = 0.02 * k
        # the process hands the last fix on until a new one arrives
        est.update(t, _imu(t), g if k < 10 else _gps(0.2 * (k // 10)))
    assert est.gps_used + est.gps_rejected == 5 * (200 // 10 - 1)
    nav = est.nav
    assert abs(nav.roll) < math.radians(1.0) and abs(nav.pitch) < math.radians(1.0)
    assert abs(nav.yaw) < math.radians(2.0)  # the magnetometer points north


def test_reset_and_params():
    est = Estimator({"EK_WIND_NSE": 0.8, "NOT_OURS": 1.0})
    assert est.params["EK_WIND_NSE"] == 0.8 and "NOT_OURS" not in est.params
    est.update(0.0, _imu(0.0), _gps(0.0))
    assert est.initialised
    est.reset()
    assert not est.initialised and not est.nav.converged
    names = [d.name for d in param_defs()]
    assert len(names) == len(set(names)) and all(len(n) <= 16 for n in names)
    assert set(estimator_defaults()) <= set(names)


def _finite_nav(nav) -> bool:
    vals = []
    for v in vars(nav).values():
        vals.extend(np.ravel(v).tolist() if isinstance(v, np.ndarray) else [v])
    return all(math.isfinite(float(v)) for v in vals)


def test_a_fix_older_than_the_history_is_skipped_not_nan():
    # the stand-in sim hands a fresh fix every step: the first ones after the start ask for the
    # state EK_GPS_DELAY back, before any history exists (was 0/0 -> NaN speeds for ever)
    est = Estimator()
    est.update(0.0, _imu(0.0), _gps(0.0))
    for k in range(1, 40):
        t = 0.02 * k
        nav = est.update(t, _imu(t), _gps(t))
        assert _finite_nav(nav), k
    assert est.gps_used > 0


def test_history_with_a_shared_time_stamp_interpolates_finitely():
    est = Estimator()
    est.update(0.0, _imu(0.0), _gps(0.0))
    for k in range(1, 20):
        est.update(0.02 * k, _imu(0.02 * k), None)
    h = est._hist
    newest = (est._hk - 1) % h.shape[0]
    h[(newest - 1) % h.shape[0], 0] = h[(newest - 2) % h.shape[0], 0]  # two entries share a stamp
    past = est._delayed(float(h[(newest - 2) % h.shape[0], 0]))
    assert past is not None and np.all(np.isfinite(past))


@pytest.mark.parametrize("field", ["accel", "gyro", "mag", "pressure_alt_m", "diff_pressure_hPa"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_bad_imu_samples_are_rejected_and_counted(field, bad):
    est = Estimator()
    est.update(0.0, _imu(0.0), _gps(0.0))
    g = None
    for k in range(1, 400):
        t = 0.02 * k
        imu = _imu(t)
        if 100 <= k < 110:  # ten bad samples
            if field in ("accel", "gyro", "mag"):
                v = getattr(imu, field).copy()
                v[1] = bad
                imu = ImuSample(**{**vars(imu), field: v})
            else:
                imu = ImuSample(**{**vars(imu), field: bad})
        if k % 10 == 0:
            g = _gps(t)
        nav = est.update(t, imu, g)
        assert _finite_nav(nav), (field, k)
    if field in ("accel", "gyro"):
        assert est.imu_bad == 10
    assert np.all(np.isfinite(est.x)) and np.all(np.isfinite(est.P))
    assert abs(nav.roll) < math.radians(1.0) and abs(nav.yaw) < math.radians(2.0)
    assert nav.airspeed_m_s > 5.0  # the pitot is used again after the bad readings


def test_bad_fix_and_bad_first_sample_are_rejected_and_counted():
    est = Estimator()
    bad_imu = ImuSample(**{**vars(_imu(0.0)), "gyro": np.array([0.0, math.nan, 0.0])})
    est.update(0.0, bad_imu, _gps(0.0))
    assert not est.initialised and est.imu_bad == 1
    est.update(0.02, _imu(0.02), _gps(0.02))
    assert est.initialised
    for k in range(2, 100):
        t = 0.02 * k
        g = _gps(t) if k % 10 else GpsSample(int(round(t * 1e6)), math.nan, 139.0, 100.0,
                                             np.array([9.0, math.inf, 1.0]), 9.0, 0.0, 3, 12, 1.2, 2.0)
        nav = est.update(t, _imu(t), g)
        assert _finite_nav(nav)
    assert est.gps_bad == 9
