"""Compiled replay of many model variants along one logged input history.

:func:`replay_batch` advances N candidates (each with its own parameter
vector, wind, actuator lags, thrust-line geometry and gust scale) through the
same sampled inputs, in parallel threads, and writes what the sensors would
read at every sample.  It is the engine of ``ppg-sitl synth`` (N = 1, with a
gust history) and of the diagnosis (N = every parameter perturbation of every
candidate effect at once, for finite-difference Jacobians in one call).

This is the only compiled module of :mod:`ppg_sitl.ident`; keep edits here
rare (every edit recompiles the project's kernels).

Per candidate extension vector ``XP`` (see the ``XP_*`` indices):
brake and motor first-order lags (0: none), the thrust line's offset below
the payload CG and its up-angle, the motor model (used when the logged first
input is a throttle), the brake slew rate (0: none) and the gust scale.

Output channels (``CH_*``) per sample, taken before the step from that sample:
payload gyro (3, rad/s, FRD), payload specific force (3, m/s^2), payload
Euler angles (3, rad), payload position NED (3, m), payload velocity NED (3,
m/s), canopy true airspeed (1, m/s).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ppg_sitl.model import packing as k
from ppg_sitl.model.dynamics import IPSPC, ITHPC
from ppg_sitl.model.dynamics9 import payload_outputs9, rk4_step9_into, work9
from ppg_sitl.model.frames import C_bn_t, T_pc_t, euler_from_C_bn_t, m_v
from ppg_sitl.model.integrate import rk4_step_into, rk4_work
from ppg_sitl.model.payload import payload_acceleration_t, payload_kinematics_t

XP_BRAKE_TAU, XP_MOTOR_TAU, XP_THR_OFFSET, XP_THR_ANGLE = 0, 1, 2, 3
XP_MOTOR_STATIC, XP_MOTOR_V0, XP_MOTOR_SPOOL_TAU, XP_BRAKE_RATE, XP_GUST = 4, 5, 6, 7, 8
N_XP = 9
N_CH = 16
N_ACT = 3  #: actuator states per candidate: left, right deflection, thrust (or spool)


@njit(cache=True)
def _lag(x, target, tau, dt):
    if tau <= 0.0:
        return target
    return x + (target - x) * (1.0 - math.exp(-dt / tau))


@njit(cache=True)
def _thrust_extra(X, F, offset, angle, extra):
    """Extra payload loads of a thrust line tilted up by ``angle`` and ``offset`` below the CG."""
    for j in range(12):
        extra[j] = 0.0
    if F == 0.0 or (offset == 0.0 and angle == 0.0):
        return
    ca, sa = math.cos(angle), math.sin(angle)
    T = T_pc_t(X[ITHPC], X[IPSPC])
    d = m_v(T, (F * (ca - 1.0), 0.0, -F * sa))  # Sigma_p -> Sigma_c
    extra[6] = d[0]
    extra[7] = d[1]
    extra[8] = d[2]
    extra[10] = offset * F * ca


@njit(cache=True)
def _outputs(X, u, env, P, extra, o):
    l_c, l_p = P[k.L_C], P[k.L_P]
    r_ned, v_ned, C_pn, w_p, C_cn = payload_kinematics_t(X, l_c, l_p)
    a = payload_acceleration_t(X, u, env, P, extra, l_c, l_p)
    f = m_v(C_pn, (a[0], a[1], a[2] - P[k.GRAV]))
    e = euler_from_C_bn_t(C_pn)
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
def _airspeed(X, env):
    C = C_bn_t(X[10], X[11], X[12])
    W = m_v(C, (env[1], env[2], env[3]))
    vr0, vr1, vr2 = X[0] - W[0], X[1] - W[1], X[2] - W[2]
    return math.sqrt(vr0 * vr0 + vr1 * vr1 + vr2 * vr2)


@njit(cache=True)
def _run_one(X, act, U, throttle, env0, gust, P, xp, h, sub, out, nine):
    """One candidate along U; ``nine`` selects the 9-DOF (relative-roll) state, step and
    outputs of :mod:`ppg_sitl.model.dynamics9` instead of the 8-DOF ones."""
    n = U.shape[0]
    work = work9() if nine else rk4_work()
    extra = np.zeros(12)
    env = env0.copy()
    u = np.zeros(3)
    dt = h * sub
    gs = xp[XP_GUST]
    for i in range(n):
        if gs != 0.0:
            i1 = i + 1 if i + 1 < n else i
            for j in range(3):
                env[1 + j] = env0[1 + j] + gs * gust[i, j]
                env[4 + j] = env0[4 + j] + gs * (gust[i1, j] - gust[i, j]) / dt
        # actuators over this sample interval (held over its sub-steps)
        for s in range(2):
            target = U[i, 1 + s]
            rate = xp[XP_BRAKE_RATE]
            if rate > 0.0:
                step = rate * dt
                target = act[s] + min(max(target - act[s], -step), step)
            act[s] = _lag(act[s], target, xp[XP_BRAKE_TAU], dt)
        if throttle:
            spool = _lag(act[2], U[i, 0], xp[XP_MOTOR_SPOOL_TAU] + xp[XP_MOTOR_TAU], dt)
            act[2] = spool
            F = 0.0
            if spool > 0.0:
                jr = _airspeed(X, env) / (spool * xp[XP_MOTOR_V0])
                F = xp[XP_MOTOR_STATIC] * spool * spool * max(0.0, 1.0 - jr) * env[0] / k.RHO0
        else:
            act[2] = _lag(act[2], U[i, 0], xp[XP_MOTOR_TAU], dt)
            F = act[2]
        u[0] = F
        u[1] = act[0]
        u[2] = act[1]
        _thrust_extra(X, F, xp[XP_THR_OFFSET], xp[XP_THR_ANGLE], extra)
        if nine:
            payload_outputs9(X, u, env, P, extra, out[i])
            for _ in range(sub):
                rk4_step9_into(X, u, env, P, extra, h, X, work)
        else:
            _outputs(X, u, env, P, extra, out[i])
            for _ in range(sub):
                rk4_step_into(X, u, env, P, extra, h, X, work)
        ok = True
        for j in range(X.shape[0]):
            if not math.isfinite(X[j]):
                ok = False
        if not ok:
            for i2 in range(i + 1, n):
                for j in range(out.shape[1]):
                    out[i2, j] = np.nan
            return False
    return True


@njit(cache=True, parallel=True)
def replay_batch(X0, ACT, U, throttle, ENV, GUST, PP, XP, h, sub):
    """Replay N candidates along the sampled inputs U (n, 3), each held one sample for ``sub``
    RK4 steps of length h.  X0 (N, 16) and ACT (N, 3) are advanced in place to the end state.

    ENV (N, 7) is each candidate's constant environment, GUST (n, 3) a gust history scaled by
    XP[:, XP_GUST], PP (N, n_params) the packed parameters, XP (N, N_XP) the extensions.
    Returns (out (N, n, N_CH), ok (N,)); a candidate that leaves the domain has NaN outputs.
    """
    N = X0.shape[0]
    n = U.shape[0]
    out = np.empty((N, n, N_CH))
    ok = np.zeros(N, dtype=np.bool_)
    for c in prange(N):
        ok[c] = _run_one(X0[c], ACT[c], U, throttle, ENV[c], GUST, PP[c], XP[c], h, sub, out[c],
                         False)
    return out, ok

