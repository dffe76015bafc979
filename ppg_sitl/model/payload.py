"""Payload kinematics from the canopy state: eqs. (1), (3), (15), (47), compiled.

The flight controller sits on the payload, so sensors, telemetry and the
touchdown check all need the payload CG's position, velocity, attitude and
rates, which the model's canopy-state vector gives only indirectly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ppg_sitl.model.dynamics import IN, IPHI, IPSI, IPSPC, IQPC, IRPC, ITHE, ITHPC, derivatives
from ppg_sitl.model.frames import (
    C_bn,
    C_bn_t,
    T_pc,
    T_pc_t,
    cross,
    m_v,
    mt_m,
    mt_v,
    v3,
    v_add,
    v_cross,
)


@njit(cache=True)
def payload_kinematics(X, l_c, l_p):
    """(r_ned, v_p_ned, C_pn, omega_p, T_pc, C_cn) at state X.

    r_ned: payload CG relative to the canopy CG, NED (eq. 1);
    v_p_ned: payload CG inertial velocity, NED (eq. 3);
    C_pn: NED -> payload frame (eq. 47, T_Ip = T_pc^T T_Ic);
    omega_p: payload angular rate in Sigma_p (eq. 15).
    """
    th = X[ITHPC]
    ps = X[IPSPC]
    q_pc = X[IQPC]
    r_pc = X[IRPC]
    T = T_pc(th, ps)
    st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ps), math.cos(ps)
    r = np.empty(3)
    r[0] = l_p * st * cp
    r[1] = l_p * st * sp
    r[2] = l_p * ct + l_c
    r_dot = np.empty(3)
    r_dot[0] = l_p * ct * cp * q_pc - l_p * st * sp * r_pc
    r_dot[1] = l_p * ct * sp * q_pc + l_p * st * cp * r_pc
    r_dot[2] = -l_p * st * q_pc
    w_c = X[3:6].copy()
    V_pc = X[0:3] + cross(w_c, r) + r_dot
    C_cn = C_bn(X[IPHI], X[ITHE], X[IPSI])
    C_nc = C_cn.T.copy()
    TT = T.T.copy()
    C_pn = TT @ C_cn
    w_rel = w_c.copy()
    w_rel[2] += r_pc
    w_p = TT @ w_rel
    w_p[1] += q_pc
    return C_nc @ r, C_nc @ V_pc, C_pn, w_p, T, C_cn


@njit(cache=True)
def _joint_offset_t(X, l_c, l_p):
    """Payload CG relative to the canopy CG in Sigma_c (eq. 1) and its rate there, as 3-tuples."""
    th = X[ITHPC]
    ps = X[IPSPC]
    q_pc = X[IQPC]
    r_pc = X[IRPC]
    st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ps), math.cos(ps)
    r = (l_p * st * cp, l_p * st * sp, l_p * ct + l_c)
    r_dot = (l_p * ct * cp * q_pc - l_p * st * sp * r_pc,
             l_p * ct * sp * q_pc + l_p * st * cp * r_pc,
             -l_p * st * q_pc)
    return r, r_dot


@njit(cache=True)
def payload_kinematics_t(X, l_c, l_p):
    """:func:`payload_kinematics` without heap allocation: (r_ned, v_p_ned, C_pn, omega_p, C_cn),
    3-vectors as 3-tuples and matrices as row-major 9-tuples (:mod:`ppg_sitl.model.frames`)."""
    r, r_dot = _joint_offset_t(X, l_c, l_p)
    w_c = v3(X, 3)
    V_pc = v_add(v_add(v3(X, 0), v_cross(w_c, r)), r_dot)
    C_cn = C_bn_t(X[IPHI], X[ITHE], X[IPSI])
    T = T_pc_t(X[ITHPC], X[IPSPC])
    C_pn = mt_m(T, C_cn)
    w_p = mt_v(T, (w_c[0], w_c[1], w_c[2] + X[IRPC]))
    w_p = (w_p[0], w_p[1] + X[IQPC], w_p[2])
    return mt_v(C_cn, r), mt_v(C_cn, V_pc), C_pn, w_p, C_cn


@njit(cache=True)
def payload_down(X, l_c, l_p):
    """NED down coordinate of the payload CG (for the ground check)."""
    r, _ = _joint_offset_t(X, l_c, l_p)
    C = C_bn_t(X[IPHI], X[ITHE], X[IPSI])
    return X[IN + 2] + (C[2] * r[0] + C[5] * r[1] + C[8] * r[2])


ACC_STEP = 1e-4  #: state step along X_dot of the payload-acceleration central difference


@njit(cache=True)
def payload_acceleration_t(X, u, env, P, extra, l_c, l_p):
    """Payload CG inertial acceleration, NED, a 3-tuple: the rate of v_p along X_dot
    (central difference, state step ACC_STEP)."""
    Xd = derivatives(X, u, env, P, extra)
    h = ACC_STEP
    Xs = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        Xs[i] = X[i] + h * Xd[i]
    vp1 = payload_kinematics_t(Xs, l_c, l_p)[1]
    for i in range(X.shape[0]):
        Xs[i] = X[i] - h * Xd[i]
    vm1 = payload_kinematics_t(Xs, l_c, l_p)[1]
    return ((vp1[0] - vm1[0]) / (2.0 * h), (vp1[1] - vm1[1]) / (2.0 * h), (vp1[2] - vm1[2]) / (2.0 * h))


@njit(cache=True)
def sensor_channels_into(X, w_p, f, e, r_ned, v_ned, C_cn, env, o):
    """The 16 sensor channels of the replay loop (:mod:`ppg_sitl.model.loop`) into ``o``:
    payload gyro 3, specific force 3, Euler angles 3, position NED 3 (X[13:16] + r_ned),
    velocity NED 3, and the canopy airspeed (the wind env[1:4] turned by C_cn, 9 entries)."""
    for j in range(3):
        o[j] = w_p[j]
        o[3 + j] = f[j]
        o[6 + j] = e[j]
        o[9 + j] = X[13 + j] + r_ned[j]
        o[12 + j] = v_ned[j]
    W = m_v(C_cn, (env[1], env[2], env[3]))
    vr0, vr1, vr2 = X[0] - W[0], X[1] - W[1], X[2] - W[2]
    o[15] = math.sqrt(vr0 * vr0 + vr1 * vr1 + vr2 * vr2)


@njit(cache=True)
def payload_acceleration(X, u, env, P, extra, l_c, l_p):
    """:func:`payload_acceleration_t` as an array."""
    a = payload_acceleration_t(X, u, env, P, extra, l_c, l_p)
    out = np.empty(3)
    out[0] = a[0]
    out[1] = a[1]
    out[2] = a[2]
    return out


@njit(cache=True)
def domain_code(X, wind_ned, a_min, a_max):
    """0 inside the model's domain; else 1 non-finite, 2 airspeed < 1 m/s, 3 alpha below a_min,
    4 alpha above a_max, 5 canopy attitude beyond 85 deg, 6 relative pitch beyond 80 deg."""
    for i in range(X.shape[0]):
        if not math.isfinite(X[i]):
            return 1, 0.0
    W_c = C_bn(X[IPHI], X[ITHE], X[IPSI]) @ wind_ned
    vr0 = X[0] - W_c[0]
    vr1 = X[1] - W_c[1]
    vr2 = X[2] - W_c[2]
    V = math.sqrt(vr0 * vr0 + vr1 * vr1 + vr2 * vr2)
    if V < 1.0:
        return 2, V
    alpha = math.atan2(vr2, vr0)
    if alpha < a_min:
        return 3, alpha
    if alpha > a_max:
        return 4, alpha
    lim = math.radians(85.0)
    if abs(X[ITHE]) > lim or abs(X[IPHI]) > lim:
        return 5, 0.0
    if abs(X[ITHPC]) > math.radians(80.0):
        return 6, X[ITHPC]
    return 0, V
