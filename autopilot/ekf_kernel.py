"""Compiled hot path of the navigation EKF (see :mod:`autopilot.estimator` for the design).

Everything here works on plain float64 arrays, written with numpy vector operations so the same
code is fast compiled (numba) and still reasonable interpreted (``NUMBA_DISABLE_JIT=1``).

Error state (14): dp (3, NED m), dv (3, NED m/s), dtheta (3, NED-frame attitude error, rad:
R_true = (I + [dtheta]x) R), dbg (3, gyro bias rad/s), dwind (2, N and E m/s).
Nominal state x (19): p (0:3), v (3:6), q (6:10, w x y z payload -> NED), bg (10:13),
wind (13:15), low-passed yaw rate (15), spare (16:19).
"""

from __future__ import annotations

import math

import numba
import numpy as np

import ppg_sitl  # noqa: F401  (points numba's cache at the project's directory first)

N_ERR = 14
N_X = 19
IP, IV, IQ, IBG, IW = 0, 3, 6, 10, 13
IRF = 15  #: low-passed yaw rate (turn rate) for the side-slip reference
EP, EV, ETH, EBG, EW = 0, 3, 6, 9, 12
G = 9.80665

_jit = numba.njit(cache=True, fastmath=False)


@_jit
def dcm(q):
    """Rotation matrix (payload -> NED) of the unit quaternion q = [w, x, y, z]."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    return R


@_jit
def skew(a):
    S = np.zeros((3, 3))
    S[0, 1] = -a[2]
    S[0, 2] = a[1]
    S[1, 0] = a[2]
    S[1, 2] = -a[0]
    S[2, 0] = -a[1]
    S[2, 1] = a[0]
    return S


@_jit
def quat_mul(a, b):
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@_jit
def rotvec_quat(r):
    """Quaternion of the rotation vector r (rad)."""
    a = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    out = np.empty(4)
    if a < 1e-9:
        out[0] = 1.0
        out[1] = 0.5 * r[0]
        out[2] = 0.5 * r[1]
        out[3] = 0.5 * r[2]
    else:
        s = math.sin(0.5 * a) / a
        out[0] = math.cos(0.5 * a)
        out[1] = s * r[0]
        out[2] = s * r[1]
        out[3] = s * r[2]
    return out


@_jit
def _mv(A, v):
    """A v for a 3 x 3 A (written out: a BLAS call costs more than the product)."""
    out = np.empty(3)
    for i in range(3):
        out[i] = A[i, 0] * v[0] + A[i, 1] * v[1] + A[i, 2] * v[2]
    return out


@_jit
def _mtv(A, v):
    """A^T v for a 3 x 3 A."""
    out = np.empty(3)
    for i in range(3):
        out[i] = A[0, i] * v[0] + A[1, i] * v[1] + A[2, i] * v[2]
    return out


@_jit
def _mt_skew(A, a):
    """A^T skew(a) for a 3 x 3 A: row i is (column i of A) x a."""
    out = np.empty((3, 3))
    for i in range(3):
        r0, r1, r2 = A[0, i], A[1, i], A[2, i]
        out[i, 0] = r1 * a[2] - r2 * a[1]
        out[i, 1] = r2 * a[0] - r0 * a[2]
        out[i, 2] = r0 * a[1] - r1 * a[0]
    return out


@_jit
def _f_rows(P, dt, Mv, Mt, out):
    """out = F P for F = I + A dt (see predict); explicit loops (14 x 14 is too small for BLAS)."""
    n = P.shape[0]
    for j in range(n):
        for i in range(3):
            out[EP + i, j] = P[EP + i, j] + dt * P[EV + i, j]
            sv = P[EV + i, j]
            st = P[ETH + i, j]
            for k in range(3):
                sv += Mv[i, k] * P[ETH + k, j]
                st += Mt[i, k] * P[EBG + k, j]
            out[EV + i, j] = sv
            out[ETH + i, j] = st
        for i in range(EBG, n):
            out[i, j] = P[i, j]


@_jit
def predict(x, P, gyro, accel, gyro_prev, accel_prev, dt, q_acc, q_gyr, q_bg, q_wind):
    """Strapdown propagation of the nominal state and the error covariance over dt.

    Trapezoidal mean of the previous and present IMU samples (the samples are instantaneous
    readings at the control rate).  Returns the NED specific force (for the outputs).
    """
    bg = x[IBG:IBG + 3]
    w = 0.5 * (gyro + gyro_prev) - bg
    f_b = 0.5 * (accel + accel_prev)
    q = x[IQ:IQ + 4]
    R0 = dcm(q)
    # attitude: rotate by w dt in the body frame
    qn = quat_mul(q, rotvec_quat(w * dt))
    n = math.sqrt(qn[0] ** 2 + qn[1] ** 2 + qn[2] ** 2 + qn[3] ** 2)
    qn = qn / n
    R1 = dcm(qn)
    f_n = 0.5 * (_mv(R0, f_b) + _mv(R1, f_b))
    a = f_n.copy()
    a[2] += G
    x[IP:IP + 3] += x[IV:IV + 3] * dt + 0.5 * a * dt * dt
    x[IV:IV + 3] += a * dt
    x[IQ:IQ + 4] = qn
    # covariance P <- F P F^T with F = I + A dt, A sparse (dp/dv = I, dv/dtheta = -[f_n]x,
    # dtheta/dbg = -R): F P is three block-row updates; F P F^T = (F (F P)^T)^T
    Mv = -skew(f_n) * dt
    Mt = -R1 * dt
    Pa = np.empty((N_ERR, N_ERR))
    _f_rows(P, dt, Mv, Mt, Pa)
    _f_rows(Pa.T, dt, Mv, Mt, P)  # F (F P)^T = F P F^T (symmetric)
    for i in range(3):
        P[EV + i, EV + i] += q_acc * q_acc * dt
        P[ETH + i, ETH + i] += q_gyr * q_gyr * dt
        P[EBG + i, EBG + i] += q_bg * q_bg * dt
    for i in range(2):
        P[EW + i, EW + i] += q_wind * q_wind * dt
    return f_n


@_jit
def _ph(P, h, ph):
    """ph = P h; returns h^T P h."""
    n = P.shape[0]
    hph = 0.0
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += P[i, j] * h[j]
        ph[i] = acc
        hph += h[i] * acc
    return hph


@_jit
def scalar_update(P, dx, h, y, r, gate):
    """Sequential scalar Kalman update: innovation y (against the nominal state, before dx),
    measurement row h (14), noise variance r.  Innovations beyond ``gate`` sigmas are
    rejected (returns 0 then, 1 if used)."""
    n = P.shape[0]
    ph = np.empty(n)
    s = _ph(P, h, ph) + r
    nu = y
    for i in range(n):
        nu -= h[i] * dx[i]
    if nu * nu > gate * gate * s:
        return 0
    for i in range(n):
        ki = ph[i] / s
        dx[i] += ki * nu
        for j in range(n):
            P[i, j] -= ki * ph[j]
    return 1


@_jit
def wind_only_update(P, dx, h, y, r, gate):
    """Scalar update whose gain is restricted to the wind states (a model-based pseudo-measurement
    must not steer position, velocity or attitude); Joseph form, so P stays consistent with
    the sub-optimal gain: P - k ph^T - ph k^T + s k k^T."""
    n = P.shape[0]
    ph = np.empty(n)
    s = _ph(P, h, ph) + r
    nu = y
    for i in range(n):
        nu -= h[i] * dx[i]
    if nu * nu > gate * gate * s:
        return 0
    k0 = ph[EW] / s
    k1 = ph[EW + 1] / s
    dx[EW] += k0 * nu
    dx[EW + 1] += k1 * nu
    for j in range(n):
        P[EW, j] -= k0 * ph[j]
        P[EW + 1, j] -= k1 * ph[j]
        P[j, EW] -= ph[j] * k0
        P[j, EW + 1] -= ph[j] * k1
    P[EW, EW] += s * k0 * k0
    P[EW, EW + 1] += s * k0 * k1
    P[EW + 1, EW] += s * k1 * k0
    P[EW + 1, EW + 1] += s * k1 * k1
    return 1


@_jit
def inject(x, P, dx):
    """Fold the error estimate into the nominal state; dx is zeroed."""
    x[IP:IP + 3] += dx[EP:EP + 3]
    x[IV:IV + 3] += dx[EV:EV + 3]
    qc = quat_mul(rotvec_quat(dx[ETH:ETH + 3]), x[IQ:IQ + 4])
    x[IQ:IQ + 4] = qc / math.sqrt(qc[0] ** 2 + qc[1] ** 2 + qc[2] ** 2 + qc[3] ** 2)
    x[IBG:IBG + 3] += dx[EBG:EBG + 3]
    x[IW:IW + 2] += dx[EW:EW + 2]
    dx[:] = 0.0
    n = P.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            m = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = m
            P[j, i] = m


@_jit
def air_rows(x, P, dx, u_pitot, r_along, r_side, side_ref, tan_alpha, gate):
    """The horizontal air velocity from the air-direction model: in the payload frame the air
    velocity is a_b = (u_pitot, side_ref, u_pitot tan(alpha)) (the pitot's x component, the
    side-slip reference, the x-z angle EK_ALPHA); its horizontal NED part c = (R a_b)_h must equal
    v_h - w.  Two rows, along and across the model's horizontal air velocity:
    h(x) = e^T (v_h - w - c_h(theta)), d/dtheta = -(c x e).  Formed on the horizontal only, the
    vertical wind (not a state) does not enter them: the payload-x row R^T (v - w) with w
    horizontal read the vertical gusts through the payload's pitch (~0.3 m/s RMS in moderate
    turbulence).  Both are wind-only updates (model-based: they must not steer v or attitude)."""
    R = dcm(x[IQ:IQ + 4])
    ab0, ab1, ab2 = u_pitot, side_ref, u_pitot * tan_alpha
    c = np.empty(3)
    for i in range(3):
        c[i] = R[i, 0] * ab0 + R[i, 1] * ab1 + R[i, 2] * ab2
    ch = math.sqrt(c[0] * c[0] + c[1] * c[1])
    if not ch > 1.0:
        return 0
    a0 = x[IV] - x[IW]
    a1 = x[IV + 1] - x[IW + 1]
    used = 0
    for axis in range(2):
        if axis == 0:
            e0, e1 = c[0] / ch, c[1] / ch
        else:
            e0, e1 = -c[1] / ch, c[0] / ch
        h = np.zeros(N_ERR)
        h[EV] = e0
        h[EV + 1] = e1
        h[EW] = -e0
        h[EW + 1] = -e1
        # -(c x e), e = (e0, e1, 0)
        h[ETH] = c[2] * e1
        h[ETH + 1] = -c[2] * e0
        h[ETH + 2] = -(c[0] * e1 - c[1] * e0)
        y = e0 * (c[0] - a0) + e1 * (c[1] - a1)
        used += wind_only_update(P, dx, h, y, r_along if axis == 0 else r_side, gate)
    return used


@_jit
def mag_rows(x, P, dx, m_unit_b, m_ref_n, r_mag, gate):
    """Magnetometer direction: h = R^T m_n (unit vectors), three scalar rows."""
    R = dcm(x[IQ:IQ + 4])
    pred = _mtv(R, m_ref_n)
    J = _mt_skew(R, m_ref_n)
    used = 0
    for i in range(3):
        h = np.zeros(N_ERR)
        h[ETH:ETH + 3] = J[i]
        used += scalar_update(P, dx, h, m_unit_b[i] - pred[i], r_mag, gate)
    return used


@_jit
def gps_rows(P, dx, pos_err, vel_err, r_pos, r_vel, gate):
    """GPS horizontal position (2 rows) and velocity (3 rows); the innovations are formed by the
    caller against the delayed nominal state."""
    used = 0
    for i in range(2):
        h = np.zeros(N_ERR)
        h[EP + i] = 1.0
        used += scalar_update(P, dx, h, pos_err[i], r_pos, gate)
    for i in range(3):
        h = np.zeros(N_ERR)
        h[EV + i] = 1.0
        used += scalar_update(P, dx, h, vel_err[i], r_vel, gate)
    return used


@_jit
def height_row(P, dx, d_err, r):
    """A measurement of the down position (baro: -(altitude - origin))."""
    h = np.zeros(N_ERR)
    h[EP + 2] = 1.0
    return scalar_update(P, dx, h, d_err, r, 1e9)


# prm layout of imu_step
K_QACC, K_QGYR, K_QBG, K_QWIND, K_RMAG, K_MREF, K_RBARO, K_RPITOT, K_RSIDE, K_GATE, K_VMIN = (
    0, 1, 2, 3, 4, 5, 8, 9, 10, 11, 12)
K_BETA_K, K_BETA_MAX, K_BETA_TAU, K_ARM = 13, 14, 15, 16
K_UC_K0, K_UC_K1, K_UC_U0, K_TAN_ALPHA = 17, 18, 19, 20  #: the outputs' u_c fit and tan(EK_ALPHA)
K_BETA_R = 21  #: side-slip reference per rad/s of yaw rate above the low-passed turn rate
N_PRM = 22


@_jit
def imu_step(x, P, dx, gyro, accel, gyro_prev, accel_prev, dt, mag_b, baro_d, u_pitot, prm):
    """One filter step at an IMU sample: predict, then magnetometer, barometer, pitot and
    side-slip rows, then inject.  ``baro_d`` is the baro down position (NaN: none),
    ``u_pitot`` the pitot airspeed (below prm[K_VMIN]: not used).  Returns the NED specific
    force of the step and a status: 0 used, 1 rejected (a non-finite gyro or accelerometer
    sample: nothing changed), 2 reverted (the step left a non-finite state: x and P are restored).
    A non-finite magnetometer, barometer or pitot reading only drops its own row."""
    s_in = 0.0
    for k in range(3):
        s_in += gyro[k] + accel[k] + gyro_prev[k] + accel_prev[k]
    if not math.isfinite(s_in) or not math.isfinite(dt):
        return np.zeros(3), 1
    x0 = x.copy()
    P0 = P.copy()
    f_n = predict(x, P, gyro, accel, gyro_prev, accel_prev, dt, prm[K_QACC], prm[K_QGYR], prm[K_QBG],
                  prm[K_QWIND])
    mn = math.sqrt(mag_b[0] ** 2 + mag_b[1] ** 2 + mag_b[2] ** 2)
    if 1e-6 < mn < 1e6:
        mag_rows(x, P, dx, mag_b / mn, prm[K_MREF:K_MREF + 3], prm[K_RMAG], prm[K_GATE])
    if -1e6 < baro_d < 1e6:
        height_row(P, dx, baro_d - x[IP + 2], prm[K_RBARO])
    if prm[K_VMIN] < u_pitot < 1e3:
        # side-slip reference: the canopy skids out of a turn, ~ K V r (fit over the model's turn trims)
        R = dcm(x[IQ:IQ + 4])
        w = gyro - x[IBG:IBG + 3]
        r_n = R[2, 0] * w[0] + R[2, 1] * w[1] + R[2, 2] * w[2]
        # the canopy's turn rate: the payload's yaw rate low-passed (its relative yaw swings out)
        x[IRF] += (r_n - x[IRF]) * min(1.0, dt / prm[K_BETA_TAU])
        side = prm[K_BETA_K] * u_pitot * x[IRF]
        lim = prm[K_BETA_MAX]
        side = -lim if side < -lim else lim if side > lim else side
        # the payload swings under the canopy: its y velocity relative to the canopy's is -p L
        side -= w[0] * prm[K_ARM]
        # a side gust sideslips the canopy, which yaws into it: the yaw rate above the turn rate
        side += prm[K_BETA_R] * (r_n - x[IRF])
        air_rows(x, P, dx, u_pitot, prm[K_RPITOT], prm[K_RSIDE], side, prm[K_TAN_ALPHA], prm[K_GATE])
    inject(x, P, dx)
    s_out = 0.0
    for k in range(N_X):
        s_out += x[k]
    for k in range(N_ERR):
        s_out += P[k, k]
    if not math.isfinite(s_out):
        x[:] = x0
        P[:, :] = P0
        dx[:] = 0.0
        return np.zeros(3), 2
    return f_n, 0


@_jit
def gps_step(x, P, dx, pos_err, vel_err, r_pos, r_vel, gate):
    """GPS rows (innovations against the delayed state, formed by the caller), then inject."""
    used = gps_rows(P, dx, pos_err, vel_err, r_pos, r_vel, gate)
    inject(x, P, dx)
    return used


@_jit
def delayed(hist, hk, t, out):
    """out[0:6] = the nominal p, v at time t, interpolated in the ring buffer ``hist`` (rows t, p,
    v; the newest at hk - 1).  False: the history does not reach back to t."""
    n = hist.shape[0]
    for j in range(1, n):
        i = (hk - j) % n
        ti = hist[i, 0]
        if ti <= t:
            if ti == -math.inf:  # an empty slot
                return False
            i1 = (i + 1) % n
            t1 = hist[i1, 0]
            if j == 1 or not t1 > ti:  # the newest entry, or two sharing a time stamp
                for c in range(6):
                    out[c] = hist[i, 1 + c]
                return True
            f = (t - ti) / (t1 - ti)
            for c in range(6):
                out[c] = hist[i, 1 + c] + f * (hist[i1, 1 + c] - hist[i, 1 + c])
            return True
    return False


@_jit
def gps_fix(x, P, dx, hist, hk, t_meas, n, e, vel, r_pos, r_vel, gate, past):
    """A GPS fix (NED position n, e and velocity ``vel``, measured at t_meas): innovations against
    the delayed state (``past`` receives it), the rows, inject; the history moves with the
    correction, so a later fix is compared consistently.  Returns the rows used, -1 when the
    history does not reach back to t_meas (nothing changed)."""
    if not delayed(hist, hk, t_meas, past):
        return -1
    pos_err = np.empty(2)
    pos_err[0] = n - past[0]
    pos_err[1] = e - past[1]
    vel_err = np.empty(3)
    for i in range(3):
        vel_err[i] = vel[i] - past[3 + i]
    before = x[0:6].copy()
    used = gps_step(x, P, dx, pos_err, vel_err, r_pos, r_vel, gate)
    for c in range(6):
        d = x[c] - before[c]
        for i in range(hist.shape[0]):
            hist[i, 1 + c] += d
    return used


@_jit
def imu_update(x, P, dx, gyro, accel, gyro_prev, accel_prev, dt, mag_b, baro_d, u_pitot, prm, hist,
               hk, t, out):
    """:func:`imu_step`, then (when used) the history row ``hk`` (t, p, v) and the
    :func:`outputs` with the NED specific force in out[28:31], in one call.  Returns the status
    of imu_step (out is not written unless 0)."""
    f_n, status = imu_step(x, P, dx, gyro, accel, gyro_prev, accel_prev, dt, mag_b, baro_d, u_pitot,
                           prm)
    if status == 0:
        hist[hk, 0] = t
        for c in range(6):
            hist[hk, 1 + c] = x[c]
        outputs(x, P, gyro, u_pitot, prm, out)
        out[28:31] = f_n
    return status


N_OUT = 31


@_jit
def outputs(x, P, gyro, u_pitot, prm, out):
    """The navigation outputs in one vector: pos (0:3), vel (3:6), quat (6:10), roll pitch yaw
    (10:13), bias-corrected gyro (13:16), wind N E 0 (16:19), 1-sigma horizontal position (19),
    horizontal wind (20), attitude (21), payload-y, -x air velocity (22, 23), |air velocity| (24),
    payload-z air velocity (25), true airspeed and u_c (26, 27; 0 without a pitot reading,
    u_pitot <= 0); out[28:31] is left to :func:`imu_update` (the specific force)."""
    out[0:6] = x[0:6]
    q = x[IQ:IQ + 4]
    out[6:10] = q
    w, qx, qy, qz = q[0], q[1], q[2], q[3]
    out[10] = math.atan2(2 * (w * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    s = 2 * (w * qy - qz * qx)
    out[11] = math.asin(-1.0 if s < -1.0 else 1.0 if s > 1.0 else s)
    out[12] = math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    out[13:16] = gyro - x[IBG:IBG + 3]
    out[16:18] = x[IW:IW + 2]
    out[18] = 0.0
    out[19] = math.sqrt(P[EP, EP] + P[EP + 1, EP + 1])
    out[20] = math.sqrt(P[EW, EW] + P[EW + 1, EW + 1])
    out[21] = math.sqrt(P[ETH, ETH] + P[ETH + 1, ETH + 1] + P[ETH + 2, ETH + 2])
    R = dcm(q)
    a0 = x[IV] - x[IW]
    a1 = x[IV + 1] - x[IW + 1]
    a2 = x[IV + 2]
    side = R[0, 1] * a0 + R[1, 1] * a1 + R[2, 1] * a2
    ab_x = R[0, 0] * a0 + R[1, 0] * a1 + R[2, 0] * a2
    ab_n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    ab_z = R[0, 2] * a0 + R[1, 2] * a1 + R[2, 2] * a2
    out[22] = side
    out[23] = ab_x
    out[24] = ab_n
    out[25] = ab_z
    u = u_pitot
    if u > 0.0:
        # the payload's air velocity: the estimated direction a_b = R^T (v - w), scaled to the
        # pitot's reading of its x component; then the canopy's: minus the swing w x (0, 0, L)
        if ab_x > 0.5 * ab_n > 0.0:
            k = u / ab_x
            ax, ay, az = u, side * k, ab_z * k
        else:
            ax, ay, az = u, 0.0, u * prm[K_TAN_ALPHA]
        arm = prm[K_ARM]
        ax -= out[14] * arm
        ay += out[13] * arm
        airspeed = math.sqrt(ax * ax + ay * ay + az * az)
        out[26] = airspeed
        out[27] = airspeed * (prm[K_UC_K0] + prm[K_UC_K1] * (airspeed - prm[K_UC_U0]))
    else:
        out[26] = 0.0
        out[27] = 0.0
