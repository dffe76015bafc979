"""Canopy and payload aerodynamics: F_cA0, A_alphad, F_cdelta, M_cAD, M_cdelta of eq. (8), (22); F_pA of eq. (5).

The paper does not print its canopy model (it comes from Azuma 1996, wind
tunnel tests and DATCOM).  We use the standard linear stability-derivative
parafoil model used by Slegers & Costello (2003, 2005), Mooij et al. (2003)
and Yakimenko (2005, 2015), written about the canopy CG in the canopy frame:

    alpha = atan2(w_r, u_r),  beta = asin(v_r / V),  qbar = rho V^2 / 2
    C_L = C_L0 + C_L_alpha alpha + C_L_q q^ + C_L_de delta_e
    C_D = C_D0 + C_D_alpha2 alpha^2 + C_D_de delta_e
    C_Y = C_Y_beta beta + C_Y_p p^ + C_Y_r r^ + C_Y_dr delta_r
    C_l = C_l_beta beta + C_l_p p^ + C_l_r r^ + C_l_dr delta_r
    C_m = C_m0 + C_m_alpha alpha + C_m_q q^ + C_m_de delta_e
    C_n = C_n_beta beta + C_n_p p^ + C_n_r r^ + C_n_dr delta_r

with p^ = p b / 2V, q^ = q c / 2V, r^ = r b / 2V (rates relative to the air),
delta_e = delta_R + delta_L and delta_r = delta_R - delta_L.  Lift acts along
e_L = [sin alpha, 0, -cos alpha] (perpendicular to the air velocity in the
symmetry plane), drag against the air velocity, side force along Y_c.  Force
= qbar S C, moment = qbar S [b C_l, c C_m, b C_n].

The alpha-dot lift (the A_alphad V_c_dot term of eq. 8) is
qbar S C_L_alphadot (c / 2V) alpha_dot e_L with
alpha_dot = (u_r w_r_dot - w_r u_r_dot) / (u_r^2 + w_r^2), which is linear in
the acceleration: it returns as the 3x3 matrix A_alphad, F = A_alphad V_r_dot.

The payload is a bluff body with drag only, F_pA = -rho/2 CDS |V_pr| V_pr,
acting at its CG (so M_pA = 0).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ppg_sitl.model import packing as k

V_MIN = 0.5  # m/s: below this the canopy carries no aerodynamic load


@njit(cache=True)
def air_angles(v_r: np.ndarray) -> tuple[float, float, float]:
    """(V, alpha, beta) of an air-relative velocity in a body frame."""
    V = math.sqrt(v_r[0] ** 2 + v_r[1] ** 2 + v_r[2] ** 2)
    alpha = math.atan2(v_r[2], v_r[0])
    if V > 1e-9:
        s = v_r[1] / V
        s = min(1.0, max(-1.0, s))
        beta = math.asin(s)
    else:
        beta = 0.0
    return V, alpha, beta


@njit(cache=True)
def canopy_aero_t(v_r, omega_c, rho: float, delta_e: float, delta_r: float, P: np.ndarray):
    """Canopy aerodynamic loads in Sigma_c about the canopy CG, allocation-free.

    ``v_r`` and ``omega_c`` are 3-sequences (tuples or arrays).  Returns
    ``(F_A0, F_delta, M_AD, M_delta, A_alphad)`` as 3-tuples and a row-major
    9-tuple; see :func:`canopy_aero`.
    """
    z3 = (0.0, 0.0, 0.0)
    V = math.sqrt(v_r[0] ** 2 + v_r[1] ** 2 + v_r[2] ** 2)
    if V < V_MIN:
        return z3, z3, z3, z3, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    alpha = math.atan2(v_r[2], v_r[0])
    beta = math.asin(min(1.0, max(-1.0, v_r[1] / V)))
    b = P[k.SPAN]
    c = P[k.CHORD]
    qS = 0.5 * rho * V * V * P[k.S_REF]
    ph = omega_c[0] * b / (2.0 * V)
    qh = omega_c[1] * c / (2.0 * V)
    rh = omega_c[2] * b / (2.0 * V)
    sa, ca = math.sin(alpha), math.cos(alpha)
    eL0, eL2 = sa, -ca
    vx, vy, vz = v_r[0] / V, v_r[1] / V, v_r[2] / V

    CL = P[k.CL0] + P[k.CLA] * alpha + P[k.CLQ] * qh
    CD = P[k.CD0] + P[k.CDA2] * alpha * alpha
    CY = P[k.CYB] * beta + P[k.CYP] * ph + P[k.CYR] * rh
    Cl = P[k.ClB] * beta + P[k.ClP] * ph + P[k.ClR] * rh
    Cm = P[k.CM0] + P[k.CMA] * alpha + P[k.CMQ] * qh
    Cn = P[k.CNB] * beta + P[k.CNP] * ph + P[k.CNR] * rh
    F0 = (qS * (CL * eL0 - CD * vx), qS * (-CD * vy + CY), qS * (CL * eL2 - CD * vz))
    M0 = (qS * b * Cl, qS * c * Cm, qS * b * Cn)

    CLd = P[k.CLDE] * delta_e
    CDd = P[k.CDDE] * delta_e
    Fd = (qS * (CLd * eL0 - CDd * vx),
          qS * (-CDd * vy + P[k.CYDR] * delta_r),
          qS * (CLd * eL2 - CDd * vz))
    Md = (qS * b * P[k.ClDR] * delta_r, qS * c * P[k.CMDE] * delta_e, qS * b * P[k.CNDR] * delta_r)

    uw2 = v_r[0] ** 2 + v_r[2] ** 2
    if uw2 > 1e-9:
        gain = qS * P[k.CLAD] * c / (2.0 * V) / uw2
        # alpha_dot = (u w_dot - w u_dot) / (u^2 + w^2)
        Aad = (gain * eL0 * (-v_r[2]), 0.0, gain * eL0 * v_r[0],
               0.0, 0.0, 0.0,
               gain * eL2 * (-v_r[2]), 0.0, gain * eL2 * v_r[0])
    else:
        Aad = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return F0, Fd, M0, Md, Aad


@njit(cache=True)
def _arr(t) -> np.ndarray:
    out = np.empty(len(t))
    for i in range(len(t)):
        out[i] = t[i]
    return out


@njit(cache=True)
def canopy_aero(v_r: np.ndarray, omega_c: np.ndarray, rho: float, delta_e: float, delta_r: float,
                P: np.ndarray):
    """Canopy aerodynamic loads in Sigma_c about the canopy CG.

    Returns ``(F_A0, F_delta, M_AD, M_delta, A_alphad)``: the clean-canopy force
    (N) and moment (N m), the brake force and moment (F_cdelta, M_cdelta), and
    the 3x3 alpha-dot matrix (N per m/s^2).
    """
    F0, Fd, M0, Md, Aad = canopy_aero_t(v_r, omega_c, rho, delta_e, delta_r, P)
    return _arr(F0), _arr(Fd), _arr(M0), _arr(Md), _arr(Aad).reshape((3, 3))


@njit(cache=True)
def payload_drag_t(v_pr, rho: float, P: np.ndarray):
    """F_pA as a 3-tuple (see :func:`payload_drag`)."""
    V = math.sqrt(v_pr[0] ** 2 + v_pr[1] ** 2 + v_pr[2] ** 2)
    f = -0.5 * rho * P[k.CDS_P] * V
    return (f * v_pr[0], f * v_pr[1], f * v_pr[2])


@njit(cache=True)
def payload_drag(v_pr: np.ndarray, rho: float, P: np.ndarray) -> np.ndarray:
    """F_pA: quadratic drag of the payload on its air-relative velocity (same frame as v_pr)."""
    return _arr(payload_drag_t(v_pr, rho, P))
