"""Flight-controller sensors: IMU, magnetometer, barometer, pitot and GPS.

:class:`SensorSuite` turns a :class:`~ppg_sitl.sim.truth.Truth` record into what
the autopilot's sensors would read.  Noise levels start from the vehicle's
:class:`~ppg_sitl.config.vehicle.Sensors` section and are plain mutable attributes
(so MAVLink parameters can change them in flight).  All random numbers come
from one ``numpy.random.Generator`` seeded at construction, so a run is
reproducible; every call draws the same number of variates whatever the
noise levels, so changing a level does not reshuffle the others.  (They are
standard normals, scaled by the noise level at the time of use, taken from
the generator in blocks: the stream is the one the generator gives draw by
draw.)

Frames: the IMU and magnetometer sit at the payload CG aligned with the
payload frame (a vehicle overlay's ``imu_misalignment_deg`` turns the IMU's accelerometer and
gyro axes: :attr:`SensorSuite.imu_rotation`); ``q_p`` = [w, x, y, z] rotates payload-frame vectors into NED.
Noise figures are 1-sigma per sample (per axis for vectors).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numba
import numpy as np

from ppg_sitl.config.vehicle import Sensors
from ppg_sitl.model.isa import isa, pressure_altitude
from ppg_sitl.sim.geo import radii_of_curvature
from ppg_sitl.sim.truth import Truth

#: eph/epv reported without a fix: 655.35 m, i.e. UINT16_MAX in cm ("unknown" in MAVLink)
UNKNOWN_ACCURACY_M = 655.35

#: standard normals drawn from the generator at a time (used in order, see SensorSuite._refill)
_BLOCK = 1024
#: rows of the block the IMU vectors are written into (3 a sample; the samples are views of its rows)
_OUT_ROWS = 768
_SQRT2 = math.sqrt(2.0)
_new = object.__new__
_set = object.__setattr__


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


_IMU_SIG = "UniTuple(f8, 4)(" + ", ".join(["f8[:]"] * 7 + ["i8", "f8[:, :]", "i8"] + ["f8"] * 11) + ")"


def _imu_kernel_py(sf, om, q, ab, gb, v_air, z, i, out, k, sa, sg, sm, sb, sd, st, b0, b1, b2, alt, rho):
    """The IMU sample from the truth and the normals z[i:i+12] (see SensorSuite.imu).

    Writes accel, gyro and mag into out[k], out[k+1], out[k+2]; returns
    (abs_pressure_hPa, diff_pressure_hPa, pressure_alt_m, temperature_C).
    Compiled for float64 arrays only (other inputs: TypeError, see
    SensorSuite.imu), so an unusual input never triggers a compilation.
    The expressions are those of the numpy formulation (R(q).T @ b_ned with
    R(q) the body -> NED matrix of the unit quaternion q, ...), evaluated in
    the same order, so the results are the same to the bit (numba without fastmath neither reassociates nor fuses).
    """
    for j in range(3):
        out[k, j] = sf[j] + ab[j] + (0.0 + sa * z[i + j])
        out[k + 1, j] = om[j] + gb[j] + (0.0 + sg * z[i + 3 + j])
    w, x, y, zz = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    n = math.sqrt(w * w + x * x + y * y + zz * zz)
    w, x, y, zz = w / n, x / n, y / n, zz / n
    # R^T b with R = R(q) (body -> NED): column j of R dotted with b, summed in row order
    out[k + 2, 0] = ((1 - 2 * (y * y + zz * zz)) * b0 + 2 * (x * y + w * zz) * b1 + 2 * (x * zz - w * y) * b2
                     + (0.0 + sm * z[i + 6]))
    out[k + 2, 1] = (2 * (x * y - w * zz) * b0 + (1 - 2 * (x * x + zz * zz)) * b1 + 2 * (y * zz + w * x) * b2
                     + (0.0 + sm * z[i + 7]))
    out[k + 2, 2] = (2 * (x * zz + w * y) * b0 + 2 * (y * zz - w * x) * b1 + (1 - 2 * (x * x + y * y)) * b2
                     + (0.0 + sm * z[i + 8]))
    t_k, p_pa, _ = isa(alt)
    p_pa += 0.0 + sb * z[i + 9]
    u = float(v_air[0])
    if 0.0 > u:  # max(u, 0.0), exactly as Python's (NaN and -0.0 pass)
        u = 0.0
    q_pa = 0.5 * rho * u * u + (0.0 + sd * z[i + 10])
    if 0.0 > q_pa:
        q_pa = 0.0
    return p_pa / 100.0, q_pa / 100.0, pressure_altitude(p_pa), t_k - 273.15 + (0.0 + st * z[i + 11])


#: _imu_kernel_py compiled for _IMU_SIG (numba.njit, cache=True), made at the first IMU sample like
#: the lazily compiled kernels elsewhere, so importing this module compiles nothing
_imu_kernel = None


def _compile_imu_kernel():
    global _imu_kernel
    if _imu_kernel is None:
        _imu_kernel = numba.njit(_IMU_SIG, cache=True)(_imu_kernel_py)
    return _imu_kernel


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
    position error, default 60 s; not in the vehicle file).  All are read at
    every call, so a change takes effect at the next sample.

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

    Random numbers: after the turn-on draws (accel bias, gyro bias, initial
    GPS error), every :meth:`imu` call uses 12 standard normals (accel x3,
    gyro x3, mag x3, baro, pitot, temperature) and every due GPS fix 6
    (position x3, velocity x3), each scaled by its noise level at the time
    (``0.0 + sigma * z``, exactly what ``Generator.normal(0, sigma)`` gives).
    They are drawn from ``rng`` ahead of use, in blocks, which gives the same
    numbers in the same order as one draw at a time; ``rng`` is therefore
    ahead of what has been used: draw nothing else from it.

    Speed (this runs at the autopilot's rate): the IMU is one compiled call
    writing into a preallocated block (the sample's vectors are views of its
    rows), the GPS works on Python floats; both give bit-identical results to
    the straightforward numpy code (``tests/test_sensors_regression.py``).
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
        #: payload -> IMU axes of a misaligned IMU (3 x 3; None: aligned, the default)
        self.imu_rotation = None
        self.accel_bias = self.rng.normal(0.0, s.accel_bias_m_s2, 3)
        self.gyro_bias = self.rng.normal(0.0, s.gyro_bias_rad_s, 3)
        # GPS state: unit-variance Gauss-Markov errors (N, E, D), scaled on output
        self._gps_err = self.rng.standard_normal(3).tolist()
        # truth history from index _gps_head on: times, and (pos [n, e, d], vel [vn, ve, vd], alt_msl)
        self._gps_times: list = []
        self._gps_data: list = []
        self._gps_head = 0
        self._gps_next_t: float | None = None
        self._gps_last_fix_t: float | None = None
        # standard normals drawn from rng and not used yet: self._z[self._zi:]
        self._z = np.empty(0)
        self._zi = 0
        # the IMU vectors are rows _out[_out_k:] of this block, handed out 3 at a time
        self._out = np.empty((0, 3))
        self._out_k = 0
        # caches of values that depend only on rarely changed attributes
        self._mag_key = None
        self._mag_ned = (0.0, 0.0, 0.0)
        self._geo_home = None
        self._geo_k = (1.0, 1.0)
        self._gm_key = None  # (dt, tau) of the Gauss-Markov coefficients _gm
        self._gm = (0.0, 0.0)

    def _refill(self, n: int) -> tuple[np.ndarray, int]:
        """Make at least ``n`` unused normals available: (pool, index of the first unused)."""
        z = np.concatenate((self._z[self._zi:], self.rng.standard_normal(max(_BLOCK, n))))
        self._z = z
        self._zi = 0
        return z, 0

    def _mag_field(self) -> tuple:
        """Earth field in NED (cached while the three field attributes keep their values)."""
        key = (self.mag_field_gauss, self.mag_declination_deg, self.mag_inclination_deg)
        if key != self._mag_key:
            self._mag_ned = tuple(earth_field_ned(*key).tolist())
            self._mag_key = key
        return self._mag_ned

    def _geo(self) -> tuple[float, float]:
        """(R_N + h0, (R_E + h0) cos lat0): the ned_to_geodetic divisors at home (cached per home)."""
        home = self.home
        if home is not self._geo_home:
            lat0, _, alt0 = home
            rn, re = radii_of_curvature(lat0)
            self._geo_k = (rn + alt0, (re + alt0) * math.cos(math.radians(lat0)))
            self._geo_home = home
        return self._geo_k

    # ------------------------------------------------------------------ IMU
    def draw_imu_noise(self) -> np.ndarray:
        """The 12 standard normals the next :meth:`imu` call would use, taken from the stream (a
        copy): ``imu(truth, noise)`` later gives the sample they make.  A scheduler draws them at
        every IMU tick, so the stream advances at the IMU rate whether or not the sample is
        computed (and read) then."""
        z = self._z
        i = self._zi
        if i + 12 > len(z):
            z, i = self._refill(12)
        self._zi = i + 12
        return z[i:i + 12].copy()

    def imu(self, truth: Truth, noise: np.ndarray | None = None) -> ImuSample:
        """IMU, magnetometer, barometer and pitot reading at ``truth.t``.

        ``noise``: 12 normals from :meth:`draw_imu_noise` (default: the next 12 of the stream)."""
        sa = self.accel_noise_m_s2
        sg = self.gyro_noise_rad_s
        sm = self.mag_noise_gauss
        sb = self.baro_noise_pa
        sd = self.diff_pressure_noise_pa
        st = self.temperature_noise_K
        if sa < 0.0 or sg < 0.0 or sm < 0.0 or sb < 0.0 or sd < 0.0 or st < 0.0:
            raise ValueError("scale < 0")  # as numpy's Generator.normal
        if noise is None:
            z = self._z
            i = self._zi
            if i + 12 > len(z):
                z, i = self._refill(12)
            self._zi = i + 12
        else:
            z, i = noise, 0
        out = self._out
        k = self._out_k
        if k + 3 > len(out):
            out = self._out = np.empty((_OUT_ROWS, 3))
            k = 0
        self._out_k = k + 3
        mk = self._mag_key
        if (mk is None or self.mag_field_gauss != mk[0] or self.mag_declination_deg != mk[1]
                or self.mag_inclination_deg != mk[2]):
            self._mag_field()
        b0, b1, b2 = self._mag_ned
        alt, rho = float(truth.alt_msl_m), float(truth.rho_kg_m3)
        kernel = _imu_kernel or _compile_imu_kernel()
        sf, om = truth.specific_force_p, truth.omega_p
        rot = self.imu_rotation
        if rot is not None:  # a misaligned IMU reads the payload-axis vectors in its own axes
            sf = rot @ np.asarray(sf, float)
            om = rot @ np.asarray(om, float)
        try:
            p_hpa, q_hpa, p_alt, temp_c = kernel(
                sf, om, truth.q_p, self.accel_bias, self.gyro_bias, truth.v_air_p,
                z, i, out, k, sa, sg, sm, sb, sd, st, b0, b1, b2, alt, rho)
        except TypeError:  # not float64 arrays (lists, ints, float32...): as float64 arrays, as np.asarray did
            vecs = [np.ascontiguousarray(v, dtype=float) for v in (sf, om, truth.q_p,
                                                                    self.accel_bias, self.gyro_bias, truth.v_air_p)]
            p_hpa, q_hpa, p_alt, temp_c = kernel(*vecs, z, i, out, k, sa, sg, sm, sb, sd, st, b0, b1, b2, alt, rho)
        obj = _new(ImuSample)
        _set(obj, "__dict__", {
            "time_usec": int(round(truth.t * 1e6)), "accel": out[k], "gyro": out[k + 1], "mag": out[k + 2],
            "abs_pressure_hPa": p_hpa, "diff_pressure_hPa": q_hpa, "pressure_alt_m": p_alt,
            "temperature_C": temp_c,
        })
        return obj

    # ------------------------------------------------------------------ GPS
    def gps(self, truth: Truth) -> GpsSample | None:
        """Buffer ``truth``; return a fix if one is due at ``truth.t``, else None.

        None is also returned until the buffer reaches back ``gps_latency_s``.
        With ``gps_enabled = False`` a due fix comes with fix_type 0, no
        satellites and zero position/velocity.
        """
        t = float(truth.t)
        times = self._gps_times
        data = self._gps_data
        if times and t < times[-1]:
            times.clear()  # time went backwards (reset): start again
            data.clear()
            self._gps_head = 0
            self._gps_next_t = None
        pos, vel = truth.pos_ned, truth.vel_ned
        try:
            pos, vel = pos.tolist(), vel.tolist()
        except AttributeError:
            pos, vel = [float(c) for c in pos], [float(c) for c in vel]
        times.append(t)
        data.append((pos, vel, float(truth.alt_msl_m)))
        period = 1.0 / self.gps_rate_hz
        nxt = self._gps_next_t
        if nxt is None:
            nxt = self._gps_next_t = t
        if t < nxt - 1e-9:
            return None
        while nxt <= t + 1e-9:
            nxt += period
        self._gps_next_t = nxt

        # the truth gps_latency_s ago, interpolated linearly in the buffer (None: not that far back yet)
        tm = t - self.gps_latency_s
        head = self._gps_head
        state = None
        if not tm < times[head] - 1e-9:
            # drop the records before the last one at or before tm (times never decrease)
            if tm == tm:
                head = max(bisect_right(times, tm, head) - 1, head)
                if head >= 256:
                    del times[:head], data[:head]
                    head = 0
                self._gps_head = head
            (n, e, _), v, alt = data[head]
            t0 = times[head]
            if head + 1 < len(times) and tm > t0:
                t1 = times[head + 1]
                (n1, e1, _), v1, a1 = data[head + 1]
                f = (tm - t0) / (t1 - t0) if t1 > t0 else 1.0
                n, e = n + f * (n1 - n), e + f * (e1 - e)  # (down: not used, alt is interpolated)
                v = [v[0] + f * (v1[0] - v[0]), v[1] + f * (v1[1] - v[1]), v[2] + f * (v1[2] - v[2])]
                alt = alt + f * (a1 - alt)
            state = True

        # draw every variate whatever happens, for reproducibility: position x3 then velocity x3
        sv = self.gps_vel_noise_m_s
        if sv < 0.0:
            raise ValueError("scale < 0")  # as numpy's Generator.normal
        z = self._z
        i = self._zi
        if i + 6 > len(z):
            z, i = self._refill(6)
        self._zi = i + 6
        if state is None:
            return None
        z0, z1, z2, zv0, zv1, zv2 = z[i:i + 6].tolist()
        last = self._gps_last_fix_t
        dt = 0.0 if last is None else t - last
        self._gps_last_fix_t = t
        tau = self.gps_pos_tau_s
        key = self._gm_key
        if key is None or dt != key[0] or tau != key[1]:
            a = math.exp(-dt / tau) if tau > 0 else 0.0
            self._gm = (a, math.sqrt(max(1.0 - a * a, 0.0)))
            self._gm_key = (dt, tau)
        a, c = self._gm
        x0, x1, x2 = self._gps_err
        x0, x1, x2 = a * x0 + c * z0, a * x1 + c * z1, a * x2 + c * z2
        self._gps_err = [x0, x1, x2]
        usec = round(t * 1e6)  # t is a float: an int
        obj = _new(GpsSample)
        if not self.gps_enabled:
            _set(obj, "__dict__", {
                "time_usec": usec, "lat_deg": 0.0, "lon_deg": 0.0, "alt_msl_m": 0.0, "vel_ned": np.zeros(3),
                "ground_speed_m_s": 0.0, "course_deg": 0.0, "fix_type": 0, "satellites": 0,
                "eph_m": UNKNOWN_ACCURACY_M, "epv_m": UNKNOWN_ACCURACY_M,
            })
            return obj
        eph = self.gps_eph_m
        epv = self.gps_epv_m
        sh = eph / _SQRT2
        # ned_to_geodetic(*home, pos + err), its home-only divisors cached
        if self.home is not self._geo_home:
            self._geo()
        k_lat, k_lon = self._geo_k
        lat0, lon0, _ = self.home
        lon = lon0 + math.degrees((e + x1 * sh) / k_lon)
        vn = v[0] + (0.0 + sv * zv0)
        ve = v[1] + (0.0 + sv * zv1)
        _set(obj, "__dict__", {
            "time_usec": usec,
            "lat_deg": lat0 + math.degrees((n + x0 * sh) / k_lat),
            "lon_deg": (lon + 180.0) % 360.0 - 180.0,
            "alt_msl_m": alt - x2 * epv,
            "vel_ned": np.array((vn, ve, v[2] + (0.0 + sv * zv2))),
            "ground_speed_m_s": math.hypot(vn, ve),
            "course_deg": math.degrees(math.atan2(ve, vn)) % 360.0,
            "fix_type": int(self.gps_fix_type),
            "satellites": int(self.gps_satellites),
            "eph_m": eph,
            "epv_m": epv,
        })
        return obj
