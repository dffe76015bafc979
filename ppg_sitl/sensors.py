"""Flight-controller sensors: IMU, magnetometer, barometer, pitot and GPS.

:class:`SensorSuite` turns a :class:`~ppg_sitl.truth.Truth` record into what
the autopilot's sensors would read.  Noise levels start from the vehicle's
:class:`~ppg_sitl.vehicle.Sensors` section and are plain mutable attributes
(so MAVLink parameters can change them in flight).  All random numbers come
from one ``numpy.random.Generator`` seeded at construction, so a run is
reproducible; every call draws the same number of variates whatever the
noise levels, so changing a level does not reshuffle the others.

Frames: the IMU and magnetometer sit at the payload CG aligned with the
payload frame; ``q_p`` = [w, x, y, z] rotates payload-frame vectors into NED.
Noise figures are 1-sigma per sample (per axis for vectors).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .atmosphere import isa, pressure_altitude
from .geo import ned_to_geodetic
from .truth import Truth
from .vehicle import Sensors

#: eph/epv reported without a fix: 655.35 m, i.e. UINT16_MAX in cm ("unknown" in MAVLink)
UNKNOWN_ACCURACY_M = 655.35


def quat_to_dcm(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion [w, x, y, z] (body -> NED: v_ned = R v_body)."""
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


def earth_field_ned(strength_gauss: float, declination_deg: float, inclination_deg: float) -> np.ndarray:
    """Earth magnetic field in NED, gauss (inclination positive pointing down)."""
    d, i = math.radians(declination_deg), math.radians(inclination_deg)
    return strength_gauss * np.array([math.cos(i) * math.cos(d), math.cos(i) * math.sin(d), math.sin(i)])


@dataclass(frozen=True)
class ImuSample:
    time_usec: int  #: sample time, microseconds of simulated time
    accel: np.ndarray  #: specific force in the payload frame, m/s^2 (level at rest: ~[0, 0, -9.81])
    gyro: np.ndarray  #: angular rate in the payload frame, rad/s
    mag: np.ndarray  #: magnetic field in the payload frame, gauss
    abs_pressure_hPa: float  #: static pressure, hPa
    diff_pressure_hPa: float  #: pitot dynamic pressure, hPa (>= 0)
    pressure_alt_m: float  #: ISA pressure altitude of abs_pressure, m
    temperature_C: float  #: air temperature, deg C


@dataclass(frozen=True)
class GpsSample:
    time_usec: int  #: time the fix is delivered, microseconds (the data are gps_latency_s older)
    lat_deg: float  #: 0 without a fix
    lon_deg: float  #: 0 without a fix
    alt_msl_m: float  #: 0 without a fix
    vel_ned: np.ndarray  #: m/s (zeros without a fix)
    ground_speed_m_s: float
    course_deg: float  #: course over ground, 0..360 deg from true north
    fix_type: int  #: 0 no GPS, 1 no fix, 2 2-D, 3 3-D, ... (MAVLink GPS_FIX_TYPE)
    satellites: int
    eph_m: float  #: horizontal 1-sigma accuracy (DRMS), m
    epv_m: float  #: vertical 1-sigma accuracy, m


class SensorSuite:
    """All sensors of the flight controller.

    Mutable attributes (initialised from ``sensors``): ``accel_noise_m_s2``,
    ``gyro_noise_rad_s``, ``mag_noise_gauss``, ``mag_field_gauss``,
    ``mag_declination_deg``, ``mag_inclination_deg``, ``baro_noise_pa``,
    ``diff_pressure_noise_pa``, ``temperature_noise_K``, ``gps_rate_hz``,
    ``gps_latency_s``, ``gps_fix_type``, ``gps_satellites``, ``gps_eph_m``,
    ``gps_epv_m``, ``gps_vel_noise_m_s``, ``gps_enabled``; the turn-on biases
    ``accel_bias`` and ``gyro_bias`` (3-vectors, drawn once with the 1-sigma of
    the vehicle file); and ``gps_pos_tau_s`` (correlation time of the GPS
    position error, default 60 s; not in the vehicle file).

    Accelerometer: specific force + bias + white noise.  Gyro likewise.
    Magnetometer: the Earth field rotated into the payload frame + noise.
    Barometer: ISA static pressure at the true altitude + noise; temperature
    the ISA temperature + noise.  Pitot: q = 0.5 rho u^2 with u the forward
    (X_p) component of the air-relative velocity when positive, + noise,
    clipped at 0.

    GPS: fixes at ``gps_rate_hz``, each reporting the truth as it was
    ``gps_latency_s`` earlier (linear interpolation between the truth records
    passed in -- call :meth:`gps` every physics or IMU step so the buffer is
    dense).  Position error: first-order Gauss-Markov processes (exactly
    discretised), per horizontal axis sigma = eph/sqrt(2) so the horizontal
    rms error is eph, vertical sigma = epv; velocity: white noise.
    """

    def __init__(self, sensors: Sensors, home_lat_deg: float, home_lon_deg: float, home_alt_m: float, seed: int = 0):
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
        # GPS state: unit-variance Gauss-Markov errors (N, E, D), scaled on output
        self._gps_err = self.rng.standard_normal(3)
        self._gps_buf: deque = deque()
        self._gps_next_t: float | None = None
        self._gps_last_fix_t: float | None = None

    # ------------------------------------------------------------------ IMU
    def imu(self, truth: Truth) -> ImuSample:
        """IMU, magnetometer, barometer and pitot reading at ``truth.t``."""
        rng = self.rng
        accel = np.asarray(truth.specific_force_p, float) + self.accel_bias + rng.normal(0.0, self.accel_noise_m_s2, 3)
        gyro = np.asarray(truth.omega_p, float) + self.gyro_bias + rng.normal(0.0, self.gyro_noise_rad_s, 3)
        b_ned = earth_field_ned(self.mag_field_gauss, self.mag_declination_deg, self.mag_inclination_deg)
        mag = quat_to_dcm(truth.q_p).T @ b_ned + rng.normal(0.0, self.mag_noise_gauss, 3)
        t_k, p_pa, _ = isa(float(truth.alt_msl_m))
        p_pa += rng.normal(0.0, self.baro_noise_pa)
        u = max(float(truth.v_air_p[0]), 0.0)
        q_pa = 0.5 * float(truth.rho_kg_m3) * u * u + rng.normal(0.0, self.diff_pressure_noise_pa)
        temp_c = t_k - 273.15 + rng.normal(0.0, self.temperature_noise_K)
        return ImuSample(
            time_usec=int(round(truth.t * 1e6)),
            accel=accel,
            gyro=gyro,
            mag=mag,
            abs_pressure_hPa=p_pa / 100.0,
            diff_pressure_hPa=max(q_pa, 0.0) / 100.0,
            pressure_alt_m=float(pressure_altitude(p_pa)),
            temperature_C=temp_c,
        )

    # ------------------------------------------------------------------ GPS
    def _delayed(self, tm: float):
        """Truth (pos_ned, vel_ned, alt_msl) at time tm by linear interpolation, or None."""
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

    def gps(self, truth: Truth) -> GpsSample | None:
        """Buffer ``truth``; return a fix if one is due at ``truth.t``, else None.

        None is also returned until the buffer reaches back ``gps_latency_s``.
        With ``gps_enabled = False`` a due fix comes with fix_type 0, no
        satellites and zero position/velocity.
        """
        t = float(truth.t)
        buf = self._gps_buf
        if buf and t < buf[-1][0]:
            buf.clear()  # time went backwards (reset): start again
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
        # draw every variate whatever happens, for reproducibility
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
            return GpsSample(usec, 0.0, 0.0, 0.0, np.zeros(3), 0.0, 0.0, 0, 0, UNKNOWN_ACCURACY_M, UNKNOWN_ACCURACY_M)
        pos, vel, alt = state
        sh = self.gps_eph_m / math.sqrt(2.0)
        err = self._gps_err * np.array([sh, sh, self.gps_epv_m])
        lat, lon, _ = ned_to_geodetic(*self.home, pos + err)
        vel = vel + n_vel
        return GpsSample(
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
