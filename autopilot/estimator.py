"""Navigation filter: attitude, position, velocity, airspeed and wind from the payload's sensors.

An error-state (multiplicative) EKF, run at every IMU sample the autopilot gets (its control
rate), with 14 error states: position and velocity (NED), attitude (NED-frame small angle), gyro
bias and the horizontal wind.  The accelerometer and gyro drive a strapdown propagation
(trapezoidal over the two samples around each step); the corrections are sequential scalar
updates (:mod:`autopilot.ekf_kernel`, compiled with numba):

- GPS horizontal position and 3-D velocity at each new fix, formed against the state the
  filter had ``EK_GPS_DELAY`` earlier (a ring buffer of the nominal state) and applied to the
  present state (the error is taken constant over the latency);
- barometric altitude every step (the GPS altitude is not used: its error is larger);
- the magnetometer's direction (declination and inclination are parameters) every step;
- the air-direction rows: the pitot measures the air velocity's component along the payload's
  x axis; with the side-slip reference (below) and the x-z angle EK_ALPHA it gives the air
  velocity in the payload frame, a_b = (u, side, u tan(EK_ALPHA)), whose horizontal NED part
  must equal v_h - w: two wind-only rows, along and across that horizontal air velocity (noise
  EK_TAS_NSE and EK_BETA_NSE).  They use the horizontal only, so the vertical air motion (not a
  state) does not enter: the payload-x row R^T (v - w) of the vertical-free wind had read the
  vertical gusts through the payload's pitch (~13 deg in level flight, sigma_w 1.5 m/s in
  moderate turbulence: 0.3 m/s RMS along, the largest part of the along-track wind error);
- the side-slip reference: the payload-y component of the air velocity is ~ EK_BETA_K V r
  (r the yaw rate low-passed over EK_BETA_TAU: the steady turn's skid) minus the roll swing
  p EK_ARM, plus EK_BETA_R (r_now - r): a side gust sideslips the canopy, which yaws into it
  (2.0 m/s per rad/s, a least-squares fit over three closed-loop turbulent flights, 1.9-2.2
  from each alone; the reference's error 0.39-0.45 -> 0.33-0.39 m/s RMS, the canopy's own
  sideslip being the rest).  Noise EK_BETA_NSE.

Air-velocity direction (the assumption): the air velocity lies in the payload's x-z plane
(no side-slip, above); its angle below the x axis is not measured (the canopy flies at
alpha ~ 15-19 deg and the payload hangs ~5 deg nose-down from it, so the air meets the
payload ~10-12 deg below x).  The wind model is horizontal (vertical air motion is not a
state); the x-z angle EK_ALPHA closes the air direction in the air rows (above; measured
12-14 deg in powered level flight, 11 is the glide's) and turns the pitot reading into the true
airspeed when the estimated air direction is unusable.  The horizontal wind is a random walk
(EK_WIND_NSE 0.47 m/s/s^0.5: the Dryden u spectrum's sigma_u sqrt(2 V / L_u) for moderate
turbulence at 150 m, 1.9 m/s over 287 m at 8.4 m/s; with its 1/omega^2 tail a first-order lag
of 1 s behind the instantaneous wind is 0.42 m/s RMS off it, of 0.1 s 0.06, so the filter must
follow at ~0.1-0.3 s, which the pitot at the control rate and the inertial velocity between GPS
fixes allow).  The canopy's
body-axis speed u_c (which the speed loop holds) is V (EK_UC_K0 + EK_UC_K1 (V - EK_UC_U0)),
a linear fit of cos(alpha_c) over the model's straight trims (`ppg-sitl gains` re-fits it),
where V is the pitot reading scaled by the estimated air direction in the payload frame,
|a_b| / a_b_x with a_b = R^T (v - w): robust to the payload swinging under the canopy (the
pitot alone reads the payload-x component, which swings with the relative pitch).  In wind,
u_c here is air-relative (the canopy's body-axis velocity through the air, the paper's u_c in
calm air).

The wind becomes observable through the two air rows against GPS velocity and improves with
heading changes (turns).  Outputs go to a fresh :class:`~autopilot.nav.NavState` per update.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot import ekf_kernel as K
from autopilot.nav import NavState
from autopilot.params import estimator_defaults

WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3
R_AIR = 287.05287
_HIST = 64
_new = object.__new__


def _radii(lat_deg: float, alt_m: float) -> tuple[float, float]:
    s = math.sin(math.radians(lat_deg))
    d = 1.0 - WGS84_E2 * s * s
    rn = WGS84_A * (1.0 - WGS84_E2) / d ** 1.5
    re = WGS84_A / math.sqrt(d)
    return rn + alt_m, (re + alt_m) * math.cos(math.radians(lat_deg))


def _imu_finite(imu, with_mag: bool = False) -> bool:
    a, g, m = imu.accel, imu.gyro, imu.mag
    s = float(a[0] + a[1] + a[2] + g[0] + g[1] + g[2])
    if with_mag:
        s += float(m[0] + m[1] + m[2])
    return math.isfinite(s)


def _gps_finite(gps) -> bool:
    v = gps.vel_ned
    return (math.isfinite(float(gps.lat_deg) + float(gps.lon_deg) + float(gps.alt_msl_m))
            and math.isfinite(float(v[0] + v[1] + v[2])) and abs(float(gps.lat_deg)) <= 90.0)


def _euler(q) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = 2 * (w * y - z * x)
    pitch = math.asin(-1.0 if s < -1.0 else 1.0 if s > 1.0 else s)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _quat_from_euler(roll, pitch, yaw) -> np.ndarray:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


_warm = False


def warm_kernels() -> None:
    """Load (or compile) the filter's kernels once per process, with the argument types the
    filter passes (C-contiguous float64 arrays, floats), so that their first call in a flight
    does not load them inside the control loop (~0.1-2 s on a loaded machine)."""
    global _warm
    if _warm:
        return
    _warm = True
    x = np.zeros(K.N_X)
    x[K.IQ] = 1.0
    P = np.eye(K.N_ERR)
    dx = np.zeros(K.N_ERR)
    v3 = np.array([0.0, 0.0, -K.G])
    prm = np.ones(K.N_PRM)  # positive noises and gate (no division by zero)
    hist = np.zeros((_HIST, 7))
    out = np.empty(K.N_OUT)
    K.dcm(x[K.IQ:K.IQ + 4])
    K.imu_update(x, P, dx, v3, v3, v3, v3, 0.02, v3, 0.0, 0.0, prm, hist, 0, 0.02, out)
    K.gps_fix(x, P, dx, hist, 1, 0.02, 0.0, 0.0, v3, 1.0, 1.0, 5.0, np.empty(6))
    K.outputs(x, P, v3, 0.0, prm, out)


class Estimator:
    """EKF of attitude, position, velocity, gyro bias and wind (see the module docstring).

    ``update(t_s, imu, gps)``: call at each IMU sample; ``gps`` may be the last fix again (a
    fix is used once, by its time stamp) or None.  Until the first 3-D fix the state is not
    initialised and ``nav.converged`` is False.
    """

    def __init__(self, params: dict[str, float] | None = None, origin: tuple | None = None):
        warm_kernels()
        self.params = estimator_defaults()
        if params:
            self.set_params(params)
        self.reset(origin)

    # ------------------------------------------------------------------ set-up
    def set_params(self, values: dict[str, float]) -> None:
        """Take over the EK_* entries of ``values`` (others are ignored)."""
        for k, v in values.items():
            if k in self.params:
                self.params[k] = float(v)
        self._prm = None
        self._tan_alpha = math.tan(math.radians(self.params["EK_ALPHA"]))

    def _prm_vector(self) -> np.ndarray:
        p = self.params
        prm = np.zeros(K.N_PRM)
        prm[K.K_QACC] = p["EK_ACC_NSE"]
        prm[K.K_QGYR] = p["EK_GYR_NSE"]
        prm[K.K_QBG] = p["EK_GBIAS_NSE"]
        prm[K.K_QWIND] = p["EK_WIND_NSE"]
        prm[K.K_RMAG] = p["EK_MAG_NSE"] ** 2
        dec, inc = math.radians(p["EK_MAG_DEC"]), math.radians(p["EK_MAG_INC"])
        prm[K.K_MREF:K.K_MREF + 3] = (math.cos(inc) * math.cos(dec), math.cos(inc) * math.sin(dec), math.sin(inc))
        prm[K.K_RBARO] = p["EK_BARO_NSE"] ** 2
        prm[K.K_RPITOT] = p["EK_TAS_NSE"] ** 2
        prm[K.K_RSIDE] = p["EK_BETA_NSE"] ** 2
        prm[K.K_GATE] = p["EK_GATE"]
        prm[K.K_VMIN] = 3.0
        prm[K.K_BETA_K] = p["EK_BETA_K"]
        prm[K.K_BETA_MAX] = p["EK_BETA_MAX"]
        prm[K.K_BETA_TAU] = p["EK_BETA_TAU"]
        prm[K.K_BETA_R] = p["EK_BETA_R"]
        prm[K.K_ARM] = p["EK_ARM"]
        prm[K.K_UC_K0] = p["EK_UC_K0"]
        prm[K.K_UC_K1] = p["EK_UC_K1"]
        prm[K.K_UC_U0] = p["EK_UC_U0"]
        prm[K.K_TAN_ALPHA] = math.tan(math.radians(p["EK_ALPHA"]))
        return prm

    def reset(self, origin: tuple | None = None) -> None:
        """Forget everything; ``origin`` = (lat_deg, lon_deg, alt_msl_m) of the NED frame (default:
        the first 3-D fix)."""
        self._origin = None if origin is None else tuple(float(v) for v in origin)
        self._k_geo = None if origin is None else _radii(self._origin[0], self._origin[2])
        self.x = np.zeros(K.N_X)
        self.x[K.IQ] = 1.0
        self.P = np.eye(K.N_ERR)
        self._dx = np.zeros(K.N_ERR)
        self._hist = np.zeros((_HIST, 7))
        self._hist[:, 0] = -np.inf
        self._hk = 0
        self._initialised = False
        self._t_init = math.nan
        self._t_imu = None
        self._gyro_prev = None
        self._accel_prev = None
        self._last_gps_us = None
        self._last_imu = None
        self._prm = None
        self._f_n = np.array([0.0, 0.0, -K.G])
        self._out = None  #: the outputs of the last filter step (None: compute them afresh)
        self._past = np.empty(6)
        self.gps_used = 0
        self.gps_rejected = 0
        self.imu_bad = 0  #: IMU samples rejected for a non-finite gyro / accelerometer value
        self.gps_bad = 0  #: fixes rejected for a non-finite position or velocity
        self.reverted = 0  #: filter steps undone because they left a non-finite state
        self._u_pitot = 0.0
        self._side = 0.0
        self._nav = NavState()
        self._att_ok = math.radians(3.0)
        self._tan_alpha = math.tan(math.radians(self.params["EK_ALPHA"]))

    @property
    def nav(self) -> NavState:
        return self._nav

    @property
    def initialised(self) -> bool:
        return self._initialised

    # ------------------------------------------------------------------ helpers
    def _ned_of(self, lat, lon, alt) -> tuple[float, float, float]:
        lat0, lon0, alt0 = self._origin
        kn, ke = self._k_geo
        dlon = (lon - lon0 + 180.0) % 360.0 - 180.0
        return math.radians(lat - lat0) * kn, math.radians(dlon) * ke, alt0 - alt

    def _pitot(self, imu) -> float:
        q_pa = float(imu.diff_pressure_hPa) * 100.0
        rho = float(imu.abs_pressure_hPa) * 100.0 / (R_AIR * (float(imu.temperature_C) + 273.15))
        if not (0.0 < q_pa < 1e6 and 1e-3 < rho < 10.0):  # also NaN / inf: no usable reading
            return 0.0
        return math.sqrt(2.0 * q_pa / rho)

    def _initialise(self, imu, gps) -> None:
        if self._origin is None:
            self._origin = (float(gps.lat_deg), float(gps.lon_deg), float(gps.alt_msl_m))
            self._k_geo = _radii(self._origin[0], self._origin[2])
        p = self.params
        f = np.asarray(imu.accel, float)
        roll = math.atan2(-f[1], -f[2])
        pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
        m = np.asarray(imu.mag, float)
        # tilt-compensated heading (mag field rotated to the level frame)
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        mx = m[0] * cp + m[1] * sr * sp + m[2] * cr * sp
        my = m[1] * cr - m[2] * sr
        yaw = math.atan2(-my, mx) + math.radians(p["EK_MAG_DEC"])
        x = self.x
        x[:] = 0.0
        x[K.IQ:K.IQ + 4] = _quat_from_euler(roll, pitch, yaw)
        n, e, d = self._ned_of(gps.lat_deg, gps.lon_deg, gps.alt_msl_m)
        v = np.asarray(gps.vel_ned, float)
        delay = p["EK_GPS_DELAY"]
        x[K.IP:K.IP + 3] = (n + v[0] * delay, e + v[1] * delay,
                            self._baro_d(imu) if math.isfinite(float(imu.pressure_alt_m)) else d)
        x[K.IV:K.IV + 3] = v
        u = self._pitot(imu)
        if u > 3.0:
            R = K.dcm(x[K.IQ:K.IQ + 4])
            air = R @ np.array([u, 0.0, u * math.tan(math.radians(p["EK_ALPHA"]))])
            x[K.IW:K.IW + 2] = v[0:2] - air[0:2]
        P = np.zeros((K.N_ERR, K.N_ERR))
        sig = [3.0] * 3 + [0.5] * 3 + [math.radians(3.0)] * 2 + [math.radians(10.0)] + [0.005] * 3 + [3.0] * 2
        np.fill_diagonal(P, np.square(sig))
        self.P = P
        self._initialised = True
        self._t_init = float(imu.time_usec) * 1e-6

    def _baro_d(self, imu) -> float:
        return self._origin[2] - float(imu.pressure_alt_m)

    def _delayed(self, t: float) -> np.ndarray | None:
        """Nominal p, v at time t, interpolated in the history (None: not that far back)."""
        out = np.empty(6)
        return out if K.delayed(self._hist, self._hk, float(t), out) else None

    # ------------------------------------------------------------------ update
    def update(self, t_s: float, imu=None, gps=None) -> NavState:
        new_gps = (gps is not None and gps.time_usec != self._last_gps_us and gps.fix_type >= 3)
        if gps is not None:
            self._last_gps_us = gps.time_usec
            if new_gps and not _gps_finite(gps):
                self.gps_bad += 1
                new_gps = False
        if imu is not None and not self._initialised and not _imu_finite(imu, with_mag=True):
            self.imu_bad += 1  # (once running, the kernel checks the sample)
            imu = None
        if imu is not None:
            if not self._initialised:
                self._last_imu = imu
                if new_gps:
                    self._initialise(imu, gps)
                    new_gps = False
                self._gyro_prev = np.asarray(imu.gyro, float)
                self._accel_prev = np.asarray(imu.accel, float)
                self._t_imu = float(imu.time_usec) * 1e-6
            else:
                self._imu_step(imu)
        if new_gps and self._initialised:
            self._gps_step(gps)
        self._nav = self._output(t_s)
        return self._nav

    def _imu_step(self, imu) -> None:
        t = float(imu.time_usec) * 1e-6
        dt = t - self._t_imu
        gyro = imu.gyro
        accel = imu.accel
        if not 0.0 < dt < 1.0:  # a repeated sample, or a gap: restart the integration there
            self._t_imu = t
            self._gyro_prev, self._accel_prev = gyro, accel
            return
        if self._prm is None:
            self._prm = self._prm_vector()
        baro_d = self._origin[2] - float(imu.pressure_alt_m)  # NaN / inf: the kernel drops it
        u = self._pitot(imu)
        self._u_pitot = u
        o = np.empty(K.N_OUT)  # fresh each time: the NavState's vectors are views of it
        # the step, the history row and the outputs in one call
        status = K.imu_update(self.x, self.P, self._dx, gyro, accel, self._gyro_prev, self._accel_prev,
                              dt, imu.mag, baro_d, u, self._prm, self._hist, self._hk, t, o)
        if status:  # not used: keep the last good sample as the start of the next step
            if status == 1:
                self.imu_bad += 1
            else:
                self.reverted += 1
            return
        self._out = o
        self._f_n = o[28:31]
        self._gyro_prev, self._accel_prev = gyro, accel
        self._t_imu = t
        self._hk = (self._hk + 1) % _HIST

    def _gps_step(self, gps) -> None:
        p = self.params
        t_meas = float(gps.time_usec) * 1e-6 - p["EK_GPS_DELAY"]
        n, e, _ = self._ned_of(gps.lat_deg, gps.lon_deg, gps.alt_msl_m)
        v = np.ascontiguousarray(gps.vel_ned, dtype=np.float64)
        eph = float(gps.eph_m)
        sp = max(p["EK_GPS_P_NSE"], min(eph, 1e4) / math.sqrt(2.0) if eph == eph else 0.0)
        sv = p["EK_GPS_V_NSE"]
        # innovations against the delayed state, the rows, and the history moved with the
        # correction (so that a later fix is compared consistently), in one call
        used = K.gps_fix(self.x, self.P, self._dx, self._hist, self._hk, t_meas, n, e, v, sp * sp,
                         sv * sv, p["EK_GATE"], self._past)
        if used < 0:  # the history does not reach back to the fix
            return
        self._out = None
        self.gps_used += used
        self.gps_rejected += 5 - used

    def _output(self, t_s: float) -> NavState:
        if not self._initialised:
            n = NavState()
            n.t_s = float(t_s)
            return n
        o = self._out
        self._out = None
        if o is None:  # no filter step since the last output (or a GPS fix after it)
            if self._prm is None:
                self._prm = self._prm_vector()
            o = np.empty(K.N_OUT)  # fresh each time: the NavState's vectors are views of it
            K.outputs(self.x, self.P, self._gyro_prev, self._u_pitot, self._prm, o)
        v = o.tolist()
        lat0, lon0, alt0 = self._origin
        kn, ke = self._k_geo
        s_pos, s_att = v[19], v[21]
        n = _new(NavState)
        n.__dict__ = {
            "t_s": float(t_s), "lat_deg": lat0 + math.degrees(v[0] / kn),
            "lon_deg": lon0 + math.degrees(v[1] / ke), "alt_msl_m": alt0 - v[2], "pos_ned_m": o[0:3],
            "vel_ned_m_s": o[3:6], "quat": o[6:10], "roll": v[10], "pitch": v[11], "yaw": v[12],
            "omega_p": o[13:16], "airspeed_m_s": v[26], "wind_ned_m_s": o[16:19],
            "forward_speed_m_s": v[27], "alt_rate_m_s": -v[5], "pos_sigma_m": s_pos,
            "wind_sigma_m_s": v[20], "att_sigma_rad": s_att,
            "converged": (self._t_imu - self._t_init > 10.0 and s_att < self._att_ok and s_pos < 10.0),
        }
        return n
