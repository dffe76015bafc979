"""SensorSuite against a frozen reference copy of its original (pre-optimisation) code.

The optimised :class:`~ppg_sitl.sim.sensors.SensorSuite` must give the same
samples as this straightforward implementation for the same seed, call for
call: the same random numbers used for the same things, the same noise, bias,
latency and Gauss-Markov models, and run-time changes of every mutable
attribute taking effect at once.  Everything is compared bit for bit except
the magnetometer, whose rotation the reference does with a numpy matmul: the
BLAS kernel numpy picks depends on the CPU (fused multiply-adds, vector width,
summation order), so the reference itself rounds differently from one machine
to the next.  The other values are computed by the same sequence of IEEE
operations on both sides (isa() and pressure_altitude() are the same compiled
functions; numba without fastmath neither fuses nor reassociates), which any
CPU rounds identically.

The magnetometer tolerance is a few ulps of the vector's largest component,
not of each component (see tests/tolerances.py): each component is a sum of
three products R_ij b_j (|R_ij| <= 1, |b_j| <= |b|, max|mag| >= |b|/sqrt(3))
plus the noise, so a fused or reordered evaluation differs by at most ~4 ulps
of |b| per component, i.e. < 8 eps max|mag|; MAG_ULPS = 16 leaves a factor 2.
A real change (another random number: ~mag_noise_gauss = 5e-3 G; another
declination, field or rotation) moves it by ~1e11 of those units.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pytest

from ppg_sitl.config.vehicle import Sensors
from ppg_sitl.model.isa import isa, pressure_altitude
from ppg_sitl.sim.geo import ned_to_geodetic
from ppg_sitl.sim.sensors import GpsSample, ImuSample, SensorSuite
from ppg_sitl.sim.truth import Truth
from tests.tolerances import assert_close_to_norm

HOME = (46.5, 6.6, 400.0)
UNKNOWN_ACCURACY_M = 655.35
MAG_ULPS = 16  # the magnetometer's tolerance, in eps * max|mag| (derivation in the module docstring)

# ---------------------------------------------------------------------------
# Reference: the original implementation, verbatim apart from the names.


def _ref_quat_to_dcm(q) -> np.ndarray:
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _ref_earth_field_ned(strength_gauss, declination_deg, inclination_deg) -> np.ndarray:
    d, i = math.radians(declination_deg), math.radians(inclination_deg)
    return strength_gauss * np.array([math.cos(i) * math.cos(d), math.cos(i) * math.sin(d), math.sin(i)])


@dataclass(frozen=True)
class _RefImu:
    time_usec: int
    accel: np.ndarray
    gyro: np.ndarray
    mag: np.ndarray
    abs_pressure_hPa: float
    diff_pressure_hPa: float
    pressure_alt_m: float
    temperature_C: float


@dataclass(frozen=True)
class _RefGps:
    time_usec: int
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    vel_ned: np.ndarray
    ground_speed_m_s: float
    course_deg: float
    fix_type: int
    satellites: int
    eph_m: float
    epv_m: float


class RefSensorSuite:
    def __init__(self, sensors, home_lat_deg, home_lon_deg, home_alt_m, seed=0):
        s = sensors
        self.params = s
        self.home = (float(home_lat_deg), float(home_lon_deg), float(home_alt_m))
        self.rng = np.random.default_rng(seed)
        self.accel_noise_m_s2 = s.accel_noise_m_s2
        self.gyro_noise_rad_s = s.gyro_noise_rad_s
        self.mag_noise_gauss = s.mag_noise_gauss
        self.mag_field_gauss = s.mag_field_gauss
        self.mag_declination_deg = s.mag_declination_deg
        self.mag_inclination_deg = s.mag_inclination_deg
        self.baro_noise_pa = s.baro_noise_pa
        self.diff_pressure_noise_pa = s.diff_pressure_noise_pa
        self.temperature_noise_K = s.temperature_noise_K
        self.gps_rate_hz = s.gps_rate_hz
        self.gps_latency_s = s.gps_latency_s
        self.gps_fix_type = s.gps_fix_type
        self.gps_satellites = s.gps_satellites
        self.gps_eph_m = s.gps_eph_m
        self.gps_epv_m = s.gps_epv_m
        self.gps_vel_noise_m_s = s.gps_vel_noise_m_s
        self.gps_pos_tau_s = 60.0
        self.gps_enabled = True
        self.accel_bias = self.rng.normal(0.0, s.accel_bias_m_s2, 3)
        self.gyro_bias = self.rng.normal(0.0, s.gyro_bias_rad_s, 3)
        self._gps_err = self.rng.standard_normal(3)
        self._gps_buf: deque = deque()
        self._gps_next_t = None
        self._gps_last_fix_t = None

    def imu(self, truth):
        rng = self.rng
        accel = np.asarray(truth.specific_force_p, float) + self.accel_bias + rng.normal(0.0, self.accel_noise_m_s2, 3)
        gyro = np.asarray(truth.omega_p, float) + self.gyro_bias + rng.normal(0.0, self.gyro_noise_rad_s, 3)
        b_ned = _ref_earth_field_ned(self.mag_field_gauss, self.mag_declination_deg, self.mag_inclination_deg)
        mag = _ref_quat_to_dcm(truth.q_p).T @ b_ned + rng.normal(0.0, self.mag_noise_gauss, 3)
        t_k, p_pa, _ = isa(float(truth.alt_msl_m))
        p_pa += rng.normal(0.0, self.baro_noise_pa)
        u = max(float(truth.v_air_p[0]), 0.0)
        q_pa = 0.5 * float(truth.rho_kg_m3) * u * u + rng.normal(0.0, self.diff_pressure_noise_pa)
        temp_c = t_k - 273.15 + rng.normal(0.0, self.temperature_noise_K)
        return _RefImu(
            time_usec=int(round(truth.t * 1e6)),
            accel=accel,
            gyro=gyro,
            mag=mag,
            abs_pressure_hPa=p_pa / 100.0,
            diff_pressure_hPa=max(q_pa, 0.0) / 100.0,
            pressure_alt_m=float(pressure_altitude(p_pa)),
            temperature_C=temp_c,
        )

    def _delayed(self, tm):
        buf = self._gps_buf
        if not buf or tm < buf[0][0] - 1e-9:
            return None
        while len(buf) >= 2 and buf[1][0] <= tm:
            buf.popleft()
        t0, p0, v0, a0 = buf[0]
        if len(buf) == 1 or tm <= t0:
            return p0, v0, a0
        t1, p1, v1, a1 = buf[1]
        f = (tm - t0) / (t1 - t0) if t1 > t0 else 1.0
        return p0 + f * (p1 - p0), v0 + f * (v1 - v0), a0 + f * (a1 - a0)

    def gps(self, truth):
        t = float(truth.t)
        buf = self._gps_buf
        if buf and t < buf[-1][0]:
            buf.clear()
            self._gps_next_t = None
        buf.append((t, np.array(truth.pos_ned, float), np.array(truth.vel_ned, float), float(truth.alt_msl_m)))
        period = 1.0 / self.gps_rate_hz
        if self._gps_next_t is None:
            self._gps_next_t = t
        if t < self._gps_next_t - 1e-9:
            return None
        while self._gps_next_t <= t + 1e-9:
            self._gps_next_t += period
        state = self._delayed(t - self.gps_latency_s)
        n_pos = self.rng.standard_normal(3)
        n_vel = self.rng.normal(0.0, self.gps_vel_noise_m_s, 3)
        if state is None:
            return None
        dt = 0.0 if self._gps_last_fix_t is None else t - self._gps_last_fix_t
        self._gps_last_fix_t = t
        a = math.exp(-dt / self.gps_pos_tau_s) if self.gps_pos_tau_s > 0 else 0.0
        self._gps_err = a * self._gps_err + math.sqrt(max(1.0 - a * a, 0.0)) * n_pos
        usec = int(round(t * 1e6))
        if not self.gps_enabled:
            return _RefGps(usec, 0.0, 0.0, 0.0, np.zeros(3), 0.0, 0.0, 0, 0, UNKNOWN_ACCURACY_M, UNKNOWN_ACCURACY_M)
        pos, vel, alt = state
        sh = self.gps_eph_m / math.sqrt(2.0)
        err = self._gps_err * np.array([sh, sh, self.gps_epv_m])
        lat, lon, _ = ned_to_geodetic(*self.home, pos + err)
        vel = vel + n_vel
        return _RefGps(
            time_usec=usec,
            lat_deg=lat,
            lon_deg=lon,
            alt_msl_m=alt - err[2],
            vel_ned=vel,
            ground_speed_m_s=math.hypot(vel[0], vel[1]),
            course_deg=math.degrees(math.atan2(vel[1], vel[0])) % 360.0,
            fix_type=int(self.gps_fix_type),
            satellites=int(self.gps_satellites),
            eph_m=self.gps_eph_m,
            epv_m=self.gps_epv_m,
        )


# ---------------------------------------------------------------------------
# Comparison


def _bits(x) -> bytes:
    return np.asarray(x, dtype=np.float64).tobytes()


IMU_FIELDS = ("time_usec", "accel", "gyro", "mag", "abs_pressure_hPa", "diff_pressure_hPa", "pressure_alt_m",
              "temperature_C")
GPS_FIELDS = ("time_usec", "lat_deg", "lon_deg", "alt_msl_m", "vel_ned", "ground_speed_m_s", "course_deg",
              "fix_type", "satellites", "eph_m", "epv_m")


def _same(new, ref, fields, where):
    if ref is None:
        assert new is None, where
        return
    assert new is not None, where
    for name in fields:
        a, b = getattr(new, name), getattr(ref, name)
        w = f"{where}: {name} {a!r} != {b!r}"
        if isinstance(b, np.ndarray):
            assert isinstance(a, np.ndarray) and a.dtype == np.float64 and a.shape == (3,), w
            if name == "mag":
                assert_close_to_norm(a, b, MAG_ULPS, w)
            else:
                assert _bits(a) == _bits(b), w
        elif isinstance(b, int) and not isinstance(b, bool):
            assert type(a) is int and a == b, w
        else:
            assert isinstance(a, float) and _bits(a) == _bits(b), w


def _truth(t, k, as_lists=False, scale_q=1.0):
    """A deterministic, varied truth record at time t (k: step index, for variety)."""
    roll, pitch, yaw = 0.4 * math.sin(0.7 * t), 0.2 * math.cos(0.31 * t), 2.0 * math.sin(0.05 * t) + 0.1 * k % 7
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                  cr * cp * sy - sr * sp * cy]) * scale_q
    pos = np.array([9.0 * t + 0.3 * math.sin(3 * t), 4.0 * math.sin(0.2 * t), -150.0 + 1.5 * t])
    vel = np.array([9.0 + 0.9 * math.cos(3 * t), 0.8 * math.cos(0.2 * t), 1.5 + 0.01 * (k % 5)])
    omega = np.array([0.28 * math.cos(0.7 * t), -0.06 * math.sin(0.31 * t), 0.1 * math.cos(0.05 * t)])
    sf = np.array([0.3 * math.sin(t), -9.80665 * math.sin(roll), -9.80665 * math.cos(roll)])
    u = 10.0 * math.sin(0.9 * t) + 0.5  # negative now and then: the pitot reads 0
    v_air = np.array([u, 0.2 * math.cos(t), -0.7])
    alt = HOME[2] - pos[2]
    fields = dict(
        t=t, pos_ned=pos, vel_ned=vel, acc_ned=np.zeros(3), q_p=q, euler_p=np.array([roll, pitch, yaw]),
        omega_p=omega, specific_force_p=sf, v_air_p=v_air, wind_ned=np.zeros(3), airspeed_m_s=abs(u),
        alpha_c=0.0, beta_c=0.0, euler_c=np.zeros(3), omega_c=np.zeros(3), v_c=np.zeros(3), theta_pc=0.0,
        psi_pc=0.0, alt_msl_m=alt, rho_kg_m3=isa(alt)[2], delta_left=0.0, delta_right=0.0, thrust_N=0.0,
        on_ground=False,
    )
    if as_lists:
        for name in ("pos_ned", "vel_ned", "q_p", "omega_p", "specific_force_p", "v_air_p"):
            fields[name] = list(fields[name]) if k % 2 else tuple(fields[name].tolist())
    return Truth(**fields)


def _changes(k, s):
    """Run-time changes applied to both suites at step k (the way parameters set them)."""
    if k == 300:
        s.accel_bias[1] = 0.3
        s.gyro_bias[0] = -0.01
    elif k == 500:
        s.gps_enabled = False
    elif k == 800:
        s.gps_enabled = True
    elif k == 900:
        s.gps_rate_hz = 20.0
    elif k == 1200:
        s.gps_latency_s = 0.25
        s.accel_noise_m_s2 = 0.0
        s.mag_noise_gauss = 0.01
        s.baro_noise_pa = 0.0
        s.gyro_noise_rad_s = 0.05
    elif k == 1500:
        s.gps_rate_hz = 2.0
        s.gps_eph_m = 3.0
        s.gps_epv_m = 0.0
        s.gps_vel_noise_m_s = 0.0
        s.gps_pos_tau_s = 0.0
    elif k == 1800:
        s.mag_declination_deg = 10.0
        s.mag_inclination_deg = 60.0
        s.mag_field_gauss = 0.5
        s.gps_pos_tau_s = 5.0
        s.temperature_noise_K = 0.3
        s.diff_pressure_noise_pa = 3.0
        s.gps_vel_noise_m_s = 0.4
        s.gps_epv_m = 1.0
    elif k == 1850:
        s.mag_inclination_deg = 55.0
    elif k == 1900:
        s.mag_declination_deg = -4.0
    elif k == 1950:
        s.mag_field_gauss = 0.45
    elif k == 2200:
        s.accel_bias = np.array([0.01, -0.02, 0.03])
        s.gyro_bias[2] = 0.002
        s.gps_fix_type = 2
        s.gps_satellites = 5
        s.gps_rate_hz = 7.0
        s.gps_latency_s = 0.0
    elif k == 2700:
        s.gps_latency_s = 0.13
        s.gps_enabled = False
    elif k == 2750:
        s.gps_enabled = True


def _scenario(seed, sensors, n=3200, dt=0.0025):
    new = SensorSuite(sensors, *HOME, seed=seed)
    ref = RefSensorSuite(sensors, *HOME, seed=seed)
    assert _bits(new.accel_bias) == _bits(ref.accel_bias) and _bits(new.gyro_bias) == _bits(ref.gyro_bias)
    n_imu = n_fix = n_nofix = 0
    for k in range(n):
        _changes(k, new)
        _changes(k, ref)
        t = k * dt if k < 2000 else (k - 2000) * dt  # time restarts (reset) at step 2000
        tr = _truth(t, k, as_lists=100 <= k < 160, scale_q=1.02 if 600 <= k < 700 else 1.0)
        if k % 4 == 0 or 1000 <= k < 1010:
            _same(new.imu(tr), ref.imu(tr), IMU_FIELDS, f"imu k={k}")
            n_imu += 1
        sparse = 2400 <= k < 2600 and k % 37
        if not sparse:
            a, b = new.gps(tr), ref.gps(tr)
            _same(a, b, GPS_FIELDS, f"gps k={k}")
            if b is not None:
                n_fix += 1
                n_nofix += b.fix_type == 0
    return n_imu, n_fix, n_nofix


@pytest.mark.parametrize("seed", [0, 11, 12345])
def test_same_samples_as_reference_with_noise(seed):
    n_imu, n_fix, n_nofix = _scenario(seed, Sensors())
    assert n_imu > 800 and n_fix > 50 and n_nofix >= 3


def test_same_samples_as_reference_without_noise():
    quiet = Sensors(accel_noise_m_s2=0.0, accel_bias_m_s2=0.0, gyro_noise_rad_s=0.0, gyro_bias_rad_s=0.0,
                    mag_noise_gauss=0.0, baro_noise_pa=0.0, diff_pressure_noise_pa=0.0, temperature_noise_K=0.0,
                    gps_eph_m=0.0, gps_epv_m=0.0, gps_vel_noise_m_s=0.0, gps_latency_s=0.0, gps_rate_hz=10.0)
    _scenario(4, quiet)


@pytest.mark.slow
def test_same_samples_as_reference_on_simulation_truth():
    """The simulator's truth records (array views into one buffer) and its call pattern."""
    from ppg_sitl.config.vehicle import load_vehicle
    from ppg_sitl.sim.simulation import Simulation

    sim = Simulation(load_vehicle("default"), seed=5)
    ref = RefSensorSuite(sim.vehicle.sensors, *sim.home[:3], seed=5)
    new = sim.sensors
    n_fix = 0
    for k in range(1200):
        sim.step()
        tr = sim.truth()
        if k % 8 == 0:
            _same(new.imu(tr), ref.imu(tr), IMU_FIELDS, f"imu k={k}")
        b = ref.gps(tr)
        _same(new.gps(tr), b, GPS_FIELDS, f"gps k={k}")
        n_fix += b is not None
    assert n_fix > 10


def test_sample_types():
    s = SensorSuite(Sensors(), *HOME, seed=1)
    x = s.imu(_truth(0.0, 0))
    assert isinstance(x, ImuSample) and "ImuSample(time_usec=0, accel=array(" in repr(x)
    for k in range(200):
        f = s.gps(_truth(k * 0.0025, k))
        if f is not None:
            break
    assert isinstance(f, GpsSample) and repr(f).startswith("GpsSample(time_usec=")


def test_negative_noise_level_raises_like_numpy():
    for cls in (SensorSuite, RefSensorSuite):
        s = cls(Sensors(), *HOME, seed=2)
        s.baro_noise_pa = -1.0
        with pytest.raises(ValueError):
            s.imu(_truth(0.0, 0))
        s.baro_noise_pa = 1.0
        s.gps_vel_noise_m_s = -0.1
        s.gps_latency_s = 0.0
        with pytest.raises(ValueError):
            s.gps(_truth(0.0, 0))


def test_mag_tolerance_rejects_a_real_change():
    """MAG_ULPS passes round-off only: a 1e-6 deg declination change or one other noise draw fails."""
    tr = _truth(0.7, 3)
    mag = SensorSuite(Sensors(), *HOME, seed=3).imu(tr).mag
    assert_close_to_norm(mag, RefSensorSuite(Sensors(), *HOME, seed=3).imu(tr).mag, MAG_ULPS, "same")
    turned = RefSensorSuite(Sensors(), *HOME, seed=3)
    turned.mag_declination_deg += 1e-6
    other = RefSensorSuite(Sensors(), *HOME, seed=4)
    other.accel_bias, other.gyro_bias = turned.accel_bias, turned.gyro_bias
    for ref in (turned, other):
        with pytest.raises(AssertionError, match="eps"):
            assert_close_to_norm(mag, ref.imu(tr).mag, MAG_ULPS, "changed")
