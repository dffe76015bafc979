"""The compiled per-step work of :class:`~ppg_sitl.sim.simulation.Simulation`: one call per physics step, one per truth.

:func:`physics_step` does, in one crossing into compiled code, what the
simulation step needs besides sampling a non-steady wind field: the air
density at the canopy, the actuators (:func:`~ppg_sitl.sim.actuators.actuators_step`),
the RK4 step, the model-domain check and the ground check.
:func:`truth_vector` evaluates the whole :class:`~ppg_sitl.sim.truth.Truth` into
one flat array (layout ``T_*`` below) that the simulation slices into the
record's arrays.

Extensions (a vehicle overlay's ``extensions``, see :class:`~ppg_sitl.config.vehicle.Extensions`):
the brake lag (``K_TAU``, ``K_LAG``: a first-order lag after the servo slew,
:func:`ppg_sitl.model.loop.lag` as in ``ppg-sitl simulate`` and the identification replay), the
thrust line (``K_THR_*``: the loads of :func:`ppg_sitl.model.loop.thrust_line_into`) and
the relative-roll joint: an 18-entry state steps the 9-DOF model of
:mod:`ppg_sitl.model.dynamics9` (its packed ``P`` from ``pack9``), with the truth from the
payload it moves.  All zero: the paper's 8-DOF step, unchanged.

Both run as plain Python under ``NUMBA_DISABLE_JIT=1``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ppg_sitl.model import dynamics9 as d9
from ppg_sitl.model.dynamics import IN, IPHI, IPSI, IPSPC, ITHE, ITHPC
from ppg_sitl.model.frames import C_bn_t, euler_from_C_bn_t, m_v, mt_v, quat_from_C_bn_t, v3
from ppg_sitl.model.integrate import rk4_step_into, rk4_work
from ppg_sitl.model.isa import isa
from ppg_sitl.model.loop import lag, thrust_line_into
from ppg_sitl.model.packing import G0
from ppg_sitl.model.payload import (
    domain_code,
    payload_acceleration_t,
    payload_down,
    payload_kinematics,
    payload_kinematics_t,
)
from ppg_sitl.sim.actuators import actuators_step

# --- the simulation's constants and step outputs: one float vector ``k`` ---------------
K_DT = 0  #: physics step, s
K_HOME_ALT = 1  #: ground (home) altitude MSL, m
K_LC = 2  #: canopy CG to joint midpoint, m
K_LP = 3  #: joint to payload CG, m
K_AMIN = 4  #: canopy angle-of-attack domain, rad
K_AMAX = 5
K_AIRSPEED = 6  #: canopy airspeed after the last step (the actuators' next airspeed), m/s
K_VALUE = 7  #: the domain check's value when it failed
K_VP = 8  #: payload velocity NED at touchdown (3)
K_LAG = 11  #: per-step gains of the first-order lags of thrust, left, right brake (3; 1: no lag)
K_APPLIED = 14  #: the lagged inputs the model sees (3): thrust, left, right
K_THR_OFF = 17  #: thrust line below the payload CG, m
K_THR_ANG = 18  #: thrust line tilted up from X_p, rad
K_TAU = 19  #: time constants of those lags (3), s (0: none)
N_K = 22

#: :func:`physics_step` return codes besides the domain codes 1..6 of :func:`~ppg_sitl.model.payload.domain_code`
STEP_FLYING = 0
STEP_LANDED = 7
STEP_BAD_POWER = -1


@njit(cache=True)
def physics_step(X, u, env, P, extra, act_s, act_p, k):
    """One physics step of a flying vehicle, in place.

    X (16), u (3), env (7): the simulation's state, inputs and environment;
    env[1:7] (wind and its rate) must hold the wind for this step.  act_s,
    act_p: the actuators' state and parameter vectors; k: the ``K_*`` vector.

    Returns STEP_FLYING, a domain code 1..6 (X kept, k[K_VALUE] set),
    STEP_LANDED (X advanced, k[K_VP:K_VP+3] the payload velocity) or
    STEP_BAD_POWER (the battery refused a non-finite demand; u, env, X kept).
    """
    dt = k[K_DT]
    rho = isa(k[K_HOME_ALT] - X[IN + 2])[2]
    ua = np.empty(3)
    if not actuators_step(act_s, act_p, dt, k[K_AIRSPEED], rho, ua):
        return STEP_BAD_POWER
    for j in range(3):
        if k[K_TAU + j] > 0.0:  # first-order lag (exactly discretised) between actuator and canopy
            a = lag(k[K_APPLIED + j], ua[j], k[K_TAU + j], k[K_LAG + j])
            k[K_APPLIED + j] = a
            u[j] = a
        else:
            u[j] = ua[j]
    env[0] = rho
    ex = extra_at(X, u, extra, k)
    n = X.shape[0]
    Xn = np.empty(n)
    if n == d9.N_STATE9:
        d9.rk4_step9_into(X, u, env, P, ex, dt, Xn, d9.work9())
    else:
        rk4_step_into(X, u, env, P, ex, dt, Xn, rk4_work())
    code, value = domain_code(Xn, env[1:4].copy(), k[K_AMIN], k[K_AMAX])  # C layout: the same code as from Python
    if code != 0:
        k[K_VALUE] = value
        return code
    k[K_AIRSPEED] = value
    for i in range(n):  # (a loop: slice assignment compiles a costly shape-error path)
        X[i] = Xn[i]
    l_c = k[K_LC]
    l_p = k[K_LP]
    if n == d9.N_STATE9:
        r9, v9, _, _, _ = d9.payload_kinematics9_t(X, P)
        if X[IN + 2] + r9[2] >= 0.0:
            k[K_VP] = v9[0]
            k[K_VP + 1] = v9[1]
            k[K_VP + 2] = v9[2]
            return STEP_LANDED
        return STEP_FLYING
    if payload_down(X, l_c, l_p) >= 0.0:
        v_p = payload_kinematics(X, l_c, l_p)[1]  # once per flight: the reference form
        k[K_VP] = v_p[0]
        k[K_VP + 1] = v_p[1]
        k[K_VP + 2] = v_p[2]
        return STEP_LANDED
    return STEP_FLYING


@njit(cache=True)
def extra_at(X, u, extra, k):
    """The extra loads at X with thrust u[0]: ``extra`` itself, or with a thrust line (K_THR_*) a
    new array holding it plus the line's loads."""
    if k[K_THR_OFF] == 0.0 and k[K_THR_ANG] == 0.0:
        return extra
    ex = np.empty(12)
    thrust_line_into(X, u[0], k[K_THR_OFF], k[K_THR_ANG], extra, ex)
    return ex


# --- the truth vector -------------------------------------------------------------
T_POS, T_VEL, T_ACC, T_Q, T_EULER_P, T_OMEGA_P, T_SF, T_VAIR_P, T_WIND = 0, 3, 6, 9, 13, 16, 19, 22, 25
T_EULER_C, T_OMEGA_C, T_V_C = 28, 31, 34
T_SCALARS = 37  #: airspeed, alpha_c, beta_c, theta_pc, psi_pc, alt_msl, rho, delta_left, delta_right, thrust
N_TRUTH = 47

@njit(cache=True)
def _put3(out, i, v):
    out[i] = v[0]
    out[i + 1] = v[1]
    out[i + 2] = v[2]


@njit(cache=True)
def truth_vector(X, u, env, P, extra, k, flying):
    """The :class:`~ppg_sitl.sim.truth.Truth` values at state X as one flat array (``T_*`` layout).

    ``flying`` False: resting on the ground -- upright payload at its present
    heading, at ground level, at rest (as after touchdown or a failure).
    """
    out = np.empty(N_TRUTH)
    l_c = k[K_LC]
    l_p = k[K_LP]
    nine = X.shape[0] == d9.N_STATE9
    if nine:
        r_ned, v_p, C_pn, w_p, C_cn = d9.payload_kinematics9_t(X, P)
    else:
        r_ned, v_p, C_pn, w_p, C_cn = payload_kinematics_t(X, l_c, l_p)
    pos = (X[IN] + r_ned[0], X[IN + 1] + r_ned[1], X[IN + 2] + r_ned[2])
    wind = v3(env, 1)
    if flying:
        ex = extra_at(X, u, extra, k)
        if nine:  # the 9-DOF sensor outputs' specific force, back to the NED acceleration
            o = np.empty(16)
            d9.payload_outputs9(X, u, env, P, ex, o)
            a = mt_v(C_pn, (o[3], o[4], o[5]))
            acc = (a[0], a[1], a[2] + G0)
        else:
            acc = payload_acceleration_t(X, u, env, P, ex, l_c, l_p)
        W_c = m_v(C_cn, wind)
        v_air_c = (X[0] - W_c[0], X[1] - W_c[1], X[2] - W_c[2])
    else:
        pos = (pos[0], pos[1], 0.0)
        C_pn = C_bn_t(0.0, 0.0, euler_from_C_bn_t(C_pn)[2])
        v_p = (0.0, 0.0, 0.0)
        acc = (0.0, 0.0, 0.0)
        w_p = (0.0, 0.0, 0.0)
        W_c = m_v(C_cn, wind)
        v_air_c = (-W_c[0], -W_c[1], -W_c[2])
    _put3(out, T_POS, pos)
    _put3(out, T_VEL, v_p)
    _put3(out, T_ACC, acc)
    q = quat_from_C_bn_t(C_pn)
    out[T_Q] = q[0]
    out[T_Q + 1] = q[1]
    out[T_Q + 2] = q[2]
    out[T_Q + 3] = q[3]
    _put3(out, T_EULER_P, euler_from_C_bn_t(C_pn))
    _put3(out, T_OMEGA_P, w_p)
    _put3(out, T_SF, m_v(C_pn, (acc[0], acc[1], acc[2] - G0)))
    _put3(out, T_VAIR_P, m_v(C_pn, (v_p[0] - wind[0], v_p[1] - wind[1], v_p[2] - wind[2])))
    _put3(out, T_WIND, wind)
    _put3(out, T_EULER_C, (X[IPHI], X[ITHE], X[IPSI]))
    _put3(out, T_OMEGA_C, v3(X, 3))
    _put3(out, T_V_C, v3(X, 0))
    V = math.sqrt(v_air_c[0] * v_air_c[0] + v_air_c[1] * v_air_c[1] + v_air_c[2] * v_air_c[2])
    alpha = 0.0
    beta = 0.0
    if V > 1e-6:
        alpha = math.atan2(v_air_c[2], v_air_c[0])
        beta = math.asin(max(-1.0, min(1.0, v_air_c[1] / V)))
    alt = k[K_HOME_ALT] - pos[2]
    i = T_SCALARS
    out[i] = V
    out[i + 1] = alpha
    out[i + 2] = beta
    out[i + 3] = X[ITHPC]
    out[i + 4] = X[IPSPC]
    out[i + 5] = alt
    out[i + 6] = isa(alt)[2]
    out[i + 7] = u[1]
    out[i + 8] = u[2]
    out[i + 9] = u[0]
    return out
