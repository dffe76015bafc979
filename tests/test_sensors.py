"""Sensor models against known physics and their own noise parameters."""

import dataclasses
import math

import numpy as np
import pytest

from ppg_sitl.config.vehicle import Sensors
from ppg_sitl.model.isa import isa
from ppg_sitl.sim.geo import geodetic_to_ned
from ppg_sitl.sim.sensors import SensorSuite
from ppg_sitl.sim.truth import Truth

HOME = (46.5, 6.6, 400.0)
G = 9.80665


def quat_from_euler(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_to_dcm(q) -> np.ndarray:
    """Rotation matrix (body -> NED) of a unit quaternion [w, x, y, z]."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def make_truth(t=0.0, pos=(0, 0, 0), vel=(0, 0, 0), euler=(0, 0, 0), v_air=(0, 0, 0), omega=(0, 0, 0)):
    q = quat_from_euler(*euler)
    r = quat_to_dcm(q)
    sf = r.T @ np.array([0.0, 0.0, -G])  # at rest / unaccelerated: -g in the body frame
    alt = HOME[2] - pos[2]
    return Truth(
        t=t, pos_ned=np.array(pos, float), vel_ned=np.array(vel, float), acc_ned=np.zeros(3),
        q_p=q, euler_p=np.array(euler, float), omega_p=np.array(omega, float), specific_force_p=sf,
        v_air_p=np.array(v_air, float), wind_ned=np.zeros(3), airspeed_m_s=float(np.linalg.norm(v_air)),
        alpha_c=0.0, beta_c=0.0, euler_c=np.array(euler, float), omega_c=np.zeros(3), v_c=np.zeros(3),
        theta_pc=0.0, psi_pc=0.0, alt_msl_m=alt, rho_kg_m3=isa(alt)[2], delta_left=0.0,
        delta_right=0.0, thrust_N=0.0, on_ground=True,
    )


def quiet(**kw):
    """Sensors with no noise and no bias unless given."""
    base = dict(
        accel_noise_m_s2=0.0, accel_bias_m_s2=0.0, gyro_noise_rad_s=0.0, gyro_bias_rad_s=0.0,
        mag_noise_gauss=0.0, baro_noise_pa=0.0, diff_pressure_noise_pa=0.0, temperature_noise_K=0.0,
        gps_eph_m=0.0, gps_epv_m=0.0, gps_vel_noise_m_s=0.0, gps_latency_s=0.0,
    )
    base.update(kw)
    return Sensors(**base)


def test_rotation_convention():
    # yaw 90 deg: body x points east
    r = quat_to_dcm(quat_from_euler(0, 0, math.pi / 2))
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # pitch up 30 deg: body x points up (negative down)
    r = quat_to_dcm(quat_from_euler(0, math.radians(30), 0))
    np.testing.assert_allclose(r @ [1, 0, 0], [math.cos(math.radians(30)), 0, -0.5], atol=1e-12)


def test_accelerometer_level_at_rest_with_bias_and_noise():
    s = SensorSuite(Sensors(), *HOME, seed=1)
    tr = make_truth()
    acc = np.array([s.imu(tr).accel for _ in range(4000)])
    mean = acc.mean(axis=0)
    np.testing.assert_allclose(mean, [0, 0, -G], atol=0.25)  # bias 1-sigma 0.05
    np.testing.assert_allclose(mean, np.array([0, 0, -G]) + s.accel_bias, atol=0.005)
    np.testing.assert_allclose(acc.std(axis=0), 0.05, rtol=0.06)
    # rolled 20 deg right wing down: the support force (up) has a -y_p component
    tr = make_truth(euler=(math.radians(20), 0, 0))
    q = SensorSuite(quiet(), *HOME)
    s20, c20 = math.sin(math.radians(20)), math.cos(math.radians(20))
    np.testing.assert_allclose(q.imu(tr).accel, [0, -G * s20, -G * c20], atol=1e-9)


def test_noise_std_follows_mutable_parameters():
    s = SensorSuite(Sensors(), *HOME, seed=2)
    s.gyro_noise_rad_s = 0.01
    s.baro_noise_pa = 5.0
    tr = make_truth(omega=(0.1, -0.2, 0.3))
    samples = [s.imu(tr) for _ in range(5000)]
    g = np.array([x.gyro for x in samples])
    np.testing.assert_allclose(g.std(axis=0), 0.01, rtol=0.05)
    np.testing.assert_allclose(g.mean(axis=0), np.array([0.1, -0.2, 0.3]) + s.gyro_bias, atol=5e-4)
    p = np.array([x.abs_pressure_hPa for x in samples]) * 100
    assert p.std() == pytest.approx(5.0, rel=0.05)
    assert p.mean() == pytest.approx(isa(HOME[2])[1], abs=0.3)
    s.gyro_noise_rad_s = 0.0
    s.gyro_bias = np.zeros(3)
    np.testing.assert_array_equal(s.imu(tr).gyro, [0.1, -0.2, 0.3])


@pytest.mark.parametrize("yaw_deg", [0.0, 37.0, 135.0, -100.0])
@pytest.mark.parametrize("decl", [0.0, 12.0])
def test_magnetometer_heading_matches_yaw(yaw_deg, decl):
    s = SensorSuite(quiet(mag_declination_deg=decl, mag_inclination_deg=63.0), *HOME)
    roll, pitch = math.radians(15), math.radians(-8)
    m = s.imu(make_truth(euler=(roll, pitch, math.radians(yaw_deg)))).mag
    assert np.linalg.norm(m) == pytest.approx(0.48)
    # tilt-compensated heading
    xh = m[0] * math.cos(pitch) + m[1] * math.sin(pitch) * math.sin(roll) + m[2] * math.sin(pitch) * math.cos(roll)
    yh = m[1] * math.cos(roll) - m[2] * math.sin(roll)
    heading = math.degrees(math.atan2(-yh, xh)) + decl
    assert (heading - yaw_deg + 180) % 360 - 180 == pytest.approx(0.0, abs=1e-9)
    # level: the vertical component is the downward field
    m0 = s.imu(make_truth()).mag
    assert m0[2] == pytest.approx(0.48 * math.sin(math.radians(63.0)))


def test_baro_pitot_and_temperature():
    s = SensorSuite(quiet(), *HOME)
    tr = make_truth(pos=(0, 0, -600.0), v_air=(12.0, 1.0, 2.0))
    x = s.imu(tr)
    t, p, rho = isa(1000.0)
    assert x.abs_pressure_hPa == pytest.approx(p / 100)
    assert x.pressure_alt_m == pytest.approx(1000.0, abs=1e-6)
    assert x.temperature_C == pytest.approx(t - 273.15)
    assert x.diff_pressure_hPa == pytest.approx(0.5 * rho * 144.0 / 100)
    # flying backwards or at rest: never negative, even with noise
    n = SensorSuite(Sensors(diff_pressure_noise_pa=2.0), *HOME, seed=3)
    vals = [n.imu(make_truth(v_air=(-5.0, 0, 0))).diff_pressure_hPa for _ in range(500)]
    assert min(vals) >= 0.0 and max(vals) > 0.0


def _run_gps(s, speed, duration, dt=0.0025):
    fixes = []
    for k in range(int(round(duration / dt)) + 1):
        t = k * dt
        f = s.gps(make_truth(t=t, pos=(speed * t, 0.0, -100.0), vel=(speed, 0.0, 0.0)))
        if f is not None:
            fixes.append((t, f))
    return fixes


def test_gps_rate_and_latency():
    s = SensorSuite(quiet(gps_latency_s=0.2, gps_rate_hz=5.0), *HOME)
    fixes = _run_gps(s, 10.0, 3.0)
    times = np.array([t for t, _ in fixes])
    np.testing.assert_allclose(np.diff(times), 0.2, atol=1e-9)
    assert times[0] == pytest.approx(0.2)  # nothing until the buffer covers the latency
    for t, f in fixes:
        n, e, d = geodetic_to_ned(*HOME, f.lat_deg, f.lon_deg, f.alt_msl_m)
        assert n == pytest.approx(10.0 * (t - 0.2), abs=1e-6)  # 2 m behind at 10 m/s
        assert f.alt_msl_m == pytest.approx(500.0)
        assert f.time_usec == int(round(t * 1e6))
        assert f.fix_type == 3 and f.satellites == 12
        assert f.ground_speed_m_s == pytest.approx(10.0) and f.course_deg == pytest.approx(0.0)


def test_gps_latency_interpolates_between_sparse_calls():
    s = SensorSuite(quiet(gps_latency_s=0.13, gps_rate_hz=10.0), *HOME)
    fixes = _run_gps(s, 8.0, 2.0, dt=0.1)
    for t, f in fixes:
        n = geodetic_to_ned(*HOME, f.lat_deg, f.lon_deg, f.alt_msl_m)[0]
        assert n == pytest.approx(8.0 * (t - 0.13), abs=1e-6)


def test_gps_loss_gives_no_fix():
    s = SensorSuite(quiet(), *HOME)
    _run_gps(s, 5.0, 1.0)
    s.gps_enabled = False
    f = s.gps(make_truth(t=1.2, pos=(6.0, 0, 0)))
    assert f is not None and f.fix_type == 0 and f.satellites == 0
    assert f.lat_deg == 0.0 and f.lon_deg == 0.0
    s.gps_enabled = True
    f = s.gps(make_truth(t=1.4, pos=(7.0, 0, 0)))
    assert f.fix_type == 3 and f.lat_deg == pytest.approx(HOME[0], abs=1e-3)


def test_gps_position_error_is_gauss_markov_with_eph_epv():
    sensors = dataclasses.replace(quiet(), gps_eph_m=2.0, gps_epv_m=3.0, gps_vel_noise_m_s=0.2, gps_rate_hz=10.0)
    s = SensorSuite(sensors, *HOME, seed=7)
    s.gps_pos_tau_s = 2.0
    errs, vels = [], []
    tr0 = make_truth()
    for k in range(20000):
        tr = dataclasses.replace(tr0, t=k * 0.1)
        f = s.gps(tr)
        errs.append(geodetic_to_ned(*HOME, f.lat_deg, f.lon_deg, f.alt_msl_m))
        vels.append(f.vel_ned)
    errs, vels = np.array(errs), np.array(vels)
    assert math.sqrt(np.mean(errs[:, 0] ** 2 + errs[:, 1] ** 2)) == pytest.approx(2.0, rel=0.1)
    assert errs[:, 2].std() == pytest.approx(3.0, rel=0.1)
    np.testing.assert_allclose(vels.std(axis=0), 0.2, rtol=0.05)
    # slow random walk, not white jumps: correlation exp(-0.1/2) from fix to fix, e^-1 at tau
    x = errs[:, 0] - errs[:, 0].mean()
    r1 = np.dot(x[:-1], x[1:]) / np.dot(x, x)
    r20 = np.dot(x[:-20], x[20:]) / np.dot(x, x)
    assert r1 == pytest.approx(math.exp(-0.05), abs=0.01)
    assert r20 == pytest.approx(math.exp(-1.0), abs=0.08)


def test_deterministic_for_seed():
    a = SensorSuite(Sensors(), *HOME, seed=9)
    b = SensorSuite(Sensors(), *HOME, seed=9)
    tr = make_truth(v_air=(10, 0, 0))
    for _ in range(10):
        xa, xb = a.imu(tr), b.imu(tr)
        np.testing.assert_array_equal(xa.accel, xb.accel)
        assert xa.diff_pressure_hPa == xb.diff_pressure_hPa
