"""The one compiled loop that steps the model along sampled inputs (8- or 9-DOF).

:func:`run_inputs` is what ``ppg-sitl simulate`` (:mod:`ppg_sitl.analysis.openloop`)
and the identification replay (:mod:`ppg_sitl.ident.kernel`) both run: per input
sample the actuators (first-order lags, brake slew limit, or a motor model from a
throttle), a gust, the thrust-line loads, a record of the sensor channels every
``every`` samples, then ``sub`` RK4 steps of length h with the inputs held.

The pieces are compiled functions of their own for a stepper that takes one step
at a time: :func:`lag`, :func:`thrust_line_into`, :func:`outputs_into`,
:func:`step_into` (with :func:`make_work`).

Per run, an extension vector ``xp`` (``XP_*`` indices): brake and motor lags
(0: none), the thrust line's offset below the payload CG (m) and its up-angle
(rad), the motor model (static thrust N, speed V0 m/s of zero thrust at full
throttle, spool lag; used when the first input is a throttle), the brake slew
rate (/s, 0: none) and the scale of the gust history.

Sensor channels (``N_CH``, before the steps from that sample): payload gyro (3,
rad/s, FRD), payload specific force (3, m/s^2), payload Euler angles (3, rad),
payload position NED (3, m), payload velocity NED (3, m/s), canopy true airspeed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import config, njit
from numba.core import cgutils, types
from numba.extending import intrinsic

from ppg_sitl.model import packing as k
from ppg_sitl.model.dynamics import IPSPC, ITHPC
from ppg_sitl.model.dynamics9 import payload_outputs9, rk4_step9_into, work9
from ppg_sitl.model.frames import C_bn_t, T_pc_t, euler_from_C_bn_t, m_v
from ppg_sitl.model.integrate import rk4_step_into, rk4_work
from ppg_sitl.model.payload import (
    payload_acceleration_t,
    payload_kinematics_t,
    sensor_channels_into,
)

XP_BRAKE_TAU, XP_MOTOR_TAU, XP_THR_OFFSET, XP_THR_ANGLE = 0, 1, 2, 3
XP_MOTOR_STATIC, XP_MOTOR_V0, XP_MOTOR_SPOOL_TAU, XP_BRAKE_RATE, XP_GUST = 4, 5, 6, 7, 8
N_XP = 9
N_CH = 16
N_ACT = 3  #: actuator states: left, right deflection, thrust (or spool)


@njit(cache=True)
def lag(x, target, tau, gain):
    """One first-order lag step towards ``target`` (``gain`` = 1 - exp(-dt/tau); tau <= 0: none)."""
    if tau <= 0.0:
        return target
    return x + (target - x) * gain


@njit(cache=True)
def _gain(tau, dt):
    return 1.0 - math.exp(-dt / tau) if tau > 0.0 else 1.0


@njit(cache=True)
def thrust_line_into(X, F, offset, angle, base, extra):
    """``extra`` = ``base`` plus the loads of a thrust F along a line ``offset`` below the
    payload CG and tilted up by ``angle`` (rad), beyond the paper's thrust along X_p
    through the CG (layout of the dynamics' ``extra``)."""
    for j in range(12):
        extra[j] = base[j]
    if F == 0.0:
        return
    ca, sa = math.cos(angle), math.sin(angle)
    d = m_v(T_pc_t(X[ITHPC], X[IPSPC]), (F * (ca - 1.0), 0.0, -F * sa))  # Sigma_p -> Sigma_c
    extra[6] += d[0]
    extra[7] += d[1]
    extra[8] += d[2]
    extra[10] += offset * F * ca


@njit(cache=True)
def outputs_into(X, u, env, P, extra, nine, o):
    """The ``N_CH`` sensor channels of the state X (16, or 18 with ``nine``) into ``o``."""
    if nine:
        payload_outputs9(X, u, env, P, extra, o)
        return
    l_c, l_p = P[k.L_C], P[k.L_P]
    r_ned, v_ned, C_pn, w_p, C_cn = payload_kinematics_t(X, l_c, l_p)
    a = payload_acceleration_t(X, u, env, P, extra, l_c, l_p)
    f = m_v(C_pn, (a[0], a[1], a[2] - P[k.GRAV]))
    sensor_channels_into(X, w_p, f, euler_from_C_bn_t(C_pn), r_ned, v_ned, C_cn, env, o)


@njit(cache=True)
def make_work(nine):
    """Scratch arrays of :func:`step_into`."""
    return work9() if nine else rk4_work()


@njit(cache=True)
def step_into(X, u, env, P, extra, h, nine, work):
    """One RK4 step of length h in place, 8-DOF or (``nine``) 9-DOF."""
    if nine:
        rk4_step9_into(X, u, env, P, extra, h, X, work)
    else:
        rk4_step_into(X, u, env, P, extra, h, X, work)


@njit(cache=True)
def _airspeed(X, env):
    W = m_v(C_bn_t(X[10], X[11], X[12]), (env[1], env[2], env[3]))
    vr0, vr1, vr2 = X[0] - W[0], X[1] - W[1], X[2] - W[2]
    return math.sqrt(vr0 * vr0 + vr1 * vr1 + vr2 * vr2)


def _unowned_codegen(context, builder, ty, value):
    ary = context.make_array(ty)(context, builder, value=value)
    ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
    return ary._getvalue()


if config.DISABLE_JIT:
    def unowned(a):
        return a
else:
    @intrinsic
    def unowned(typingctx, a):
        """``a`` (an array or a tuple of arrays) without its owner: the same data and shape,
        the NRT meminfo pointer NULL, so that the reference counting of every compiled call
        it is passed to is a null test instead of an atomic add (a fifth of an RK4 step's
        time: about 110 of them per step).  The caller keeps ``a`` itself alive meanwhile."""
        if isinstance(a, types.Array):
            def codegen(context, builder, sig, args):
                return _unowned_codegen(context, builder, sig.args[0], args[0])
            return a(a), codegen
        if isinstance(a, types.BaseTuple) and all(isinstance(t, types.Array) for t in a):
            def codegen_tuple(context, builder, sig, args):
                tup = args[0]
                for j, t in enumerate(sig.args[0]):
                    v = _unowned_codegen(context, builder, t, builder.extract_value(tup, j))
                    tup = builder.insert_value(tup, v, j)
                return tup
            return a(a), codegen_tuple
        return None


@njit(cache=True, nogil=True)
def run_inputs(X, act, U, throttle, env0, gust, P, xp, base, h, sub, every, n_step, i0, i1, nine,
               full, out):
    """Samples i0 .. i1 - 1 of the inputs U (thrust N or, with ``throttle``, throttle 0..1;
    left, right deflection), each held for ``sub`` RK4 steps of length h (none from sample
    ``n_step`` on).  X and ``act`` (the ``N_ACT`` actuator states) are advanced in place, so
    that a run may be cut into calls.

    env0 (7) is the environment; ``gust`` (len(U), 3) a wind history scaled by xp[XP_GUST]
    (any shape when that is 0); ``base`` (12) the dynamics' constant ``extra`` loads.
    Every ``every``-th sample i writes row i // every of ``out``: the ``N_CH`` channels, or
    with ``full`` the applied inputs (3: thrust, left, right), the state, then the channels.
    Returns -1, or the sample after whose steps the state is not finite (X then kept).
    """
    work = make_work(nine)
    extra = base.copy()
    env = env0.copy()
    u = np.empty(3)
    o = np.empty(N_CH)
    # the arrays themselves are this call's arguments (alive until it returns), the loop works
    # on views of them without an owner (see :func:`unowned`): the same arithmetic, same bits
    return _run(unowned(X), unowned(act), unowned(U), throttle, unowned(env0), unowned(gust),
                unowned(P), unowned(xp), unowned(base), h, sub, every, n_step, i0, i1, nine, full,
                unowned(out), work, unowned(work), extra, unowned(extra), env, unowned(env), u,
                unowned(u), o, unowned(o))


@njit(cache=True, nogil=True)
def _run(X, act, U, throttle, env0, gust, P, xp, base, h, sub, every, n_step, i0, i1, nine, full,
         out, work_owner, work, extra_owner, extra, env_owner, env, u_owner, u, o_owner, o):
    """:func:`run_inputs` on unowned views (the ``*_owner`` arguments keep their data alive)."""
    n = U.shape[0]
    nx = X.shape[0]
    dt = h * sub
    gs = xp[XP_GUST]
    rate = xp[XP_BRAKE_RATE]
    tau_b = xp[XP_BRAKE_TAU]
    tau_m = xp[XP_MOTOR_SPOOL_TAU] + xp[XP_MOTOR_TAU] if throttle else xp[XP_MOTOR_TAU]
    g_b, g_m = _gain(tau_b, dt), _gain(tau_m, dt)
    offset, angle = xp[XP_THR_OFFSET], xp[XP_THR_ANGLE]
    thrust_line = offset != 0.0 or angle != 0.0
    for i in range(i0, i1):
        if gs != 0.0:
            i1g = i + 1 if i + 1 < n else i
            for j in range(3):
                env[1 + j] = env0[1 + j] + gs * gust[i, j]
                env[4 + j] = env0[4 + j] + gs * (gust[i1g, j] - gust[i, j]) / dt
        # actuators over this sample interval (held over its sub-steps)
        for s in range(2):
            target = U[i, 1 + s]
            if rate > 0.0:
                step = rate * dt
                target = act[s] + min(max(target - act[s], -step), step)
            act[s] = lag(act[s], target, tau_b, g_b)
        act[2] = lag(act[2], U[i, 0], tau_m, g_m)
        F = act[2]
        if throttle:
            spool = act[2]
            F = 0.0
            if spool > 0.0:
                jr = _airspeed(X, env) / (spool * xp[XP_MOTOR_V0])
                F = xp[XP_MOTOR_STATIC] * spool * spool * max(0.0, 1.0 - jr) * env[0] / k.RHO0
        u[0] = F
        u[1] = act[0]
        u[2] = act[1]
        if thrust_line:
            thrust_line_into(X, F, offset, angle, base, extra)
        if i % every == 0:
            r = i // every
            if full:
                outputs_into(X, u, env, P, extra, nine, o)
                for j in range(3):
                    out[r, j] = u[j]
                for j in range(nx):
                    out[r, 3 + j] = X[j]
                for j in range(N_CH):
                    out[r, 3 + nx + j] = o[j]
            else:
                outputs_into(X, u, env, P, extra, nine, out[r])
        if i < n_step:
            for _ in range(sub):
                step_into(X, u, env, P, extra, h, nine, work)
            for j in range(nx):
                if not math.isfinite(X[j]):
                    return i
    return -1
