"""Compiled batch replay of 9-DOF (relative-roll) variants: :func:`ppg_sitl.ident.kernel.replay_batch`
with the stepper and the sensor outputs of :mod:`ppg_sitl.model.dynamics9`.

The actuator, motor, gust and thrust-line handling are the helpers of
:mod:`ppg_sitl.ident.kernel` (same order of operations per sample); only the
state (18 entries) and the step differ.  The packed parameter rows are
:func:`ppg_sitl.model.dynamics9.pack9` vectors (``N_PARAMS9`` long).
The thrust-line extension uses the 8-DOF joint rotation (the roll joint's
turn of the thrust axis is neglected there).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ppg_sitl.ident.kernel import (
    XP_BRAKE_RATE,
    XP_BRAKE_TAU,
    XP_GUST,
    XP_MOTOR_SPOOL_TAU,
    XP_MOTOR_STATIC,
    XP_MOTOR_TAU,
    XP_MOTOR_V0,
    XP_THR_ANGLE,
    XP_THR_OFFSET,
    _airspeed,
    _lag,
    _thrust_extra,
)
from ppg_sitl.model import packing as k
from ppg_sitl.model.dynamics9 import N_STATE9, payload_outputs9, rk4_step9_into, work9


@njit(cache=True)
def _run_one9(X, act, U, throttle, env0, gust, P, xp, h, sub, out):
    n = U.shape[0]
    work = work9()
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
        payload_outputs9(X, u, env, P, extra, out[i])
        for _ in range(sub):
            rk4_step9_into(X, u, env, P, extra, h, X, work)
        ok = True
        for j in range(N_STATE9):
            if not math.isfinite(X[j]):
                ok = False
        if not ok:
            for i2 in range(i + 1, n):
                for j in range(out.shape[1]):
                    out[i2, j] = np.nan
            return False
    return True


@njit(cache=True, parallel=True)
def replay_batch9(X0, ACT, U, throttle, ENV, GUST, PP, XP, h, sub):
    """As :func:`ppg_sitl.ident.kernel.replay_batch` with X0 (N, 18) and PP (N, N_PARAMS9)."""
    N = X0.shape[0]
    n = U.shape[0]
    out = np.empty((N, n, 16))
    ok = np.zeros(N, dtype=np.bool_)
    for c in prange(N):
        ok[c] = _run_one9(X0[c], ACT[c], U, throttle, ENV[c], GUST, PP[c], XP[c], h, sub, out[c])
    return out, ok
