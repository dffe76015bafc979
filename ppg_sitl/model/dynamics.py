"""The 8-DOF two-body, two-joint equations of motion, E(x) x_dot = F(x, u): eqs. (1)-(36).

Ochi & Watanabe (2011), section 2.  Everything the paper derives is here, in
the paper's order; read it beside the paper (and ``paper-notes.md``: the text
extraction lost the overdots and some signs, restored here).

State (``X``, 16 entries; the first 12 are the paper's x of eq. 6)::

    0-2   V_c = [u_c, v_c, w_c]     canopy CG velocity in Sigma_c, m/s
    3-5   omega_c = [p_c, q_c, r_c] canopy angular rate in Sigma_c, rad/s
    6     q_pc = theta_pc_dot       relative pitch rate, rad/s
    7     r_pc = psi_pc_dot         relative yaw rate, rad/s
    8     theta_pc                  relative pitch (about the joint line Y_p), rad
    9     psi_pc                    relative yaw (about Z_c), rad
    10    phi_c                     canopy roll, rad
    11    theta_c                   canopy pitch, rad
    12    psi_c                     canopy yaw (navigation; kinematics only), rad
    13-15 canopy CG position, NED, m

Inputs ``u = [F_pthX, delta_L, delta_R]``: thrust along X_p (N) and the left
and right brake deflections (pull / chord).  The paper's inputs are
delta_e = delta_R + delta_L and delta_r = delta_R - delta_L.

Environment ``env = [rho, W_N, W_E, W_D, dW_N/dt, dW_E/dt, dW_D/dt]``: air
density and the wind (velocity of the air, NED) at the vehicle and its time
derivative.  Aerodynamics and apparent mass use the air-relative velocity.

Extensions hook in through ``extra``: a 12-vector of additional loads,
``[F_c (Sigma_c), M_c (Sigma_c), F_p (Sigma_c), M_p (Sigma_p)]``, added to the
canopy and payload balances before the tensions are eliminated (used for
effects the paper does not model; zero for the paper's model).

Two paths compute the same equations:

* the reference path, :func:`body_terms` -> :func:`eom` (and :func:`tensions`),
  builds every matrix of the paper with numpy arrays, term by term;
* the fast path, :func:`derivatives`, used by the integrators, evaluates the
  same terms with 3-tuples and 9-tuples (no heap allocation, see
  :mod:`ppg_sitl.model.frames`) into one 12x8 stack of body rows, forms eq. (29),
  (34) and (28) from it and solves the 8x8 system by Gaussian elimination.

``tests/test_dynamics_regression.py`` checks that both agree to round-off.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ppg_sitl.model import packing as k
from ppg_sitl.model.aero import canopy_aero, canopy_aero_t, payload_drag, payload_drag_t
from ppg_sitl.model.frames import (
    C_bn,
    C_bn_t,
    T_pc,
    T_pc_t,
    cross,
    dT_pc,
    dT_pc_t,
    euler_rates,
    euler_rates_t,
    m3,
    m_add,
    m_col,
    m_mt,
    m_scale,
    m_v,
    mt_v,
    skew,
    skew_t,
    v3,
    v_add,
    v_cross,
    v_scale,
    v_sub,
)

# state indices
IU, IV, IW, IP, IQ, IR, IQPC, IRPC, ITHPC, IPSPC, IPHI, ITHE, IPSI, IN, IE, ID = range(16)
N_STATE = 16
N_ENV = 7
N_INPUT = 3
N_EXTRA = 12


@njit(cache=True)
def _mat(P: np.ndarray, i: int, n: int) -> np.ndarray:
    return P[i:i + n * n].copy().reshape((n, n))


@njit(cache=True)
def body_terms(X, u, env, P, extra):
    """Per-body terms of eqs. (6), (12), (20), (27) before the tensions are eliminated.

    Returns a tuple::

      E_FpI (3x12), R_p (3)   payload force (6):  E_FpI x_dot = R_p + F_pT
      E_FcI (3x12), R_c (3)   canopy force (12):  E_FcI x_dot = R_c + F_cT
      E_MpI (3x12), M_p1 (3)  payload moment (20): E_MpI x_dot = M_p1 + M_pT + M_pdmp
      E_McI (3x12), M_c1 (3)  canopy moment (27):  E_McI x_dot = M_c1 + M_cT + M_cdmp
      T (3x3), M_pdmp (3), M_cdmp (3)
    where F_pT, F_cT are the line forces on each body (Sigma_c) and M_pT
    (Sigma_p), M_cT (Sigma_c) their moments, eqs. (18) and (25).
    """
    V_c = X[0:3]
    w_c = X[3:6]
    q_pc = X[IQPC]
    r_pc = X[IRPC]
    th = X[ITHPC]
    ps = X[IPSPC]
    phi = X[IPHI]
    the = X[ITHE]
    psi = X[IPSI]
    rho = env[0]
    dens = rho / k.RHO0
    g = P[k.GRAV]
    m_c = P[k.M_C]
    m_p = P[k.M_P]
    A00 = rho * P[k.V_AIR]
    J_c = _mat(P, k.J_C, 3)
    J_p = _mat(P, k.J_P, 3)
    A_am = _mat(P, k.A_AM, 6) * dens
    A1 = A_am[0:3, 0:3].copy()
    A2 = A_am[0:3, 3:6].copy()
    A3 = A_am[3:6, 0:3].copy()
    A4 = A_am[3:6, 3:6].copy()
    l_c = P[k.L_C]
    l_p = P[k.L_P]
    delta_e = u[2] + u[1]
    delta_r = u[2] - u[1]

    # --- frames, wind ---------------------------------------------------
    C_cn = C_bn(phi, the, psi)  # T_Ic
    W_c = C_cn @ env[1:4]
    # rate of the wind as seen in the rotating canopy frame
    W_c_dot = C_cn @ env[4:7] - cross(w_c, W_c)
    V_r = V_c - W_c
    g_c = g * C_cn[:, 2]  # gravity direction in Sigma_c: g[-s th, c th s phi, c th c phi]

    # --- eq. (1)-(4): payload position, velocity, acceleration in Sigma_c ----
    T = T_pc(th, ps)
    Tt, Tp = dT_pc(th, ps)
    st, ct = math.sin(th), math.cos(th)
    sp, cp = math.sin(ps), math.cos(ps)
    r = np.empty(3)
    r[0] = l_p * st * cp
    r[1] = l_p * st * sp
    r[2] = l_p * ct + l_c
    # J_r = [dr/dtheta_pc, dr/dpsi_pc] = K_pc2 of eq. (43)
    J_r = np.zeros((3, 12))
    J_r[0, IQPC] = l_p * ct * cp
    J_r[1, IQPC] = l_p * ct * sp
    J_r[2, IQPC] = -l_p * st
    J_r[0, IRPC] = -l_p * st * sp
    J_r[1, IRPC] = l_p * st * cp
    r_dot = J_r[:, IQPC] * q_pc + J_r[:, IRPC] * r_pc
    # second-derivative terms of r: d(J_r)/dt * omega_pc
    r_tt = np.array([-l_p * st * cp, -l_p * st * sp, -l_p * ct])
    r_tp = np.array([-l_p * ct * sp, l_p * ct * cp, 0.0])
    r_pp = np.array([-l_p * st * cp, -l_p * st * sp, 0.0])
    Jdot_w = r_tt * q_pc * q_pc + 2.0 * r_tp * q_pc * r_pc + r_pp * r_pc * r_pc
    L_cI1 = cross(w_c, V_c)
    L_pI3 = Jdot_w + 2.0 * cross(w_c, r_dot) + cross(w_c, cross(w_c, r))
    V_pc = V_c + cross(w_c, r) + r_dot  # eq. (3)

    # --- eq. (5)-(6): payload force balance --------------------------------
    E_FpI = np.zeros((3, 12))
    for i in range(3):
        E_FpI[i, i] = m_p
    E_FpI[:, 3:6] = -m_p * skew(r)   # L_pI1 = -r^x
    E_FpI[:, 6:8] = m_p * J_r[:, 6:8]  # L_pI2
    F_pA = payload_drag(V_pc - W_c, rho, P)
    F_pth = u[0] * T[:, 0]
    R_p = m_p * g_c + F_pA + F_pth - m_p * (L_cI1 + L_pI3) + extra[6:9]

    # --- eq. (7)-(12): canopy force balance, apparent mass -----------------
    F_A0, F_d, M_AD, M_d, A_ad = canopy_aero(V_r, w_c, rho, delta_e, delta_r, P)
    P_am = A1 @ V_r + A2 @ w_c
    H_am = A3 @ V_r + A4 @ w_c
    # eq. (10): F_cAM = A1 V_r_dot + A2 w_dot + w x P_am, with V_r_dot = V_c_dot - W_c_dot
    F_cAM0 = cross(w_c, P_am) - A1 @ W_c_dot
    # eq. (23): M_cAM = A3 V_r_dot + A4 w_dot + V_r x P_am + w x H_am
    M_cAM0 = cross(V_r, P_am) + cross(w_c, H_am) - A3 @ W_c_dot
    E_FcI = np.zeros((3, 12))
    E_FcI[:, 0:3] = A1 - A_ad
    for i in range(3):
        E_FcI[i, i] += m_c + A00
    E_FcI[:, 3:6] = A2
    R_c = (m_c * g_c + F_A0 + F_d - F_cAM0 - A_ad @ W_c_dot
           - (m_c + A00) * L_cI1 + extra[0:3])

    # --- eq. (13)-(20): payload moment balance (Sigma_p) --------------------
    TT = T.T.copy()
    w_rel = w_c.copy()
    w_rel[2] += r_pc
    w_p = TT @ w_rel
    w_p[1] += q_pc                       # eq. (15)
    T_dot = Tt * q_pc + Tp * r_pc
    Om_p1 = T_dot.T @ w_rel              # Omega_p1 of eq. (16)
    E_MpI = np.zeros((3, 12))
    E_MpI[:, 3:6] = J_p @ TT
    Om_p2 = np.zeros((3, 2))             # eq. (17)
    Om_p2[1, 0] = 1.0
    Om_p2[0, 1] = -st
    Om_p2[2, 1] = ct
    E_MpI[:, 6:8] = J_p @ Om_p2
    M_pI1 = -cross(w_p, J_p @ w_p)
    M_p1 = M_pI1 - J_p @ Om_p1 + extra[9:12]   # M_pA = 0 for a drag-only payload
    tau_m = P[k.K_M] * th + P[k.C_M] * q_pc
    M_pdmp = np.array([0.0, -tau_m, 0.0])      # eq. (19)
    M_cdmp = tau_m * T[:, 1]                   # eq. (26)

    # --- eq. (21)-(27): canopy moment balance (Sigma_c) ---------------------
    E_McI = np.zeros((3, 12))
    E_McI[:, 0:3] = A3
    E_McI[:, 3:6] = J_c + A4
    M_c1 = M_AD + M_d - M_cAM0 - cross(w_c, J_c @ w_c) + extra[3:6]
    return E_FpI, R_p, E_FcI, R_c, E_MpI, M_p1, E_McI, M_c1, T, M_pdmp, M_cdmp


@njit(cache=True)
def joint_matrices(T, P):
    """L_pTc, L_pTd (eq. 18) and L_cTc, L_cTd (eq. 25): moments of the collective and
    differential joint forces (Sigma_p) on the payload (Sigma_p) and canopy (Sigma_c)."""
    l_c = P[k.L_C]
    l_p = P[k.L_P]
    hb = 0.5 * P[k.B_P]
    Jx = np.zeros((3, 3))
    Jx[0, 1] = 1.0
    Jx[1, 0] = -1.0
    Kd = np.zeros((3, 3))
    Kd[0, 2] = 1.0
    Kd[2, 0] = -1.0
    L_pTc = l_p * Jx
    L_pTd = hb * Kd
    L_cTc = l_c * (Jx @ T)
    # L_cTd = -T (hb Kd): the differential forces act on the canopy at T [0, +-b_p/2, 0]
    L_cTd = -hb * (T @ Kd)
    return L_pTc, L_pTd, L_cTc, L_cTd


@njit(cache=True)
def C_M1_t(th, ps):
    """C_M1 of eq. (30) as four 6-tuples (rows)."""
    st, ct = math.sin(th), math.cos(th)
    sp, cp = math.sin(ps), math.cos(ps)
    return ((ct * cp, 0.0, st * cp, 1.0, 0.0, 0.0),
            (ct * sp, 0.0, st * sp, 0.0, 1.0, 0.0),
            (0.0, 1.0, 0.0, 0.0, 0.0, 0.0),
            (-st, 0.0, ct, 0.0, 0.0, 1.0))


@njit(cache=True)
def C_M1_matrix(th, ps):
    """C_M1 of eq. (30): annihilates the differential tension, C_M1 [L_pTd; L_cTd] = 0."""
    rows = C_M1_t(th, ps)
    C = np.empty((4, 6))
    for i in range(4):
        for j in range(6):
            C[i, j] = rows[i][j]
    return C


@njit(cache=True)
def eom(X, u, env, P, extra):
    """E and F of eq. (35), E(x) x_dot = F(x, u), for the 12 paper states.

    Rows 0-2: eq. (29), total force (tensions cancel, F_cT = -F_pT).
    Rows 3-7: eq. (34), C_M times the stacked moment equations with the
    collective tension replaced from the canopy force eq. (12) and the
    relative-yaw law eq. (28).  Rows 8-11: kinematics.
    """
    (E_FpI, R_p, E_FcI, R_c, E_MpI, M_p1, E_McI, M_c1, T, M_pdmp, M_cdmp) = body_terms(
        X, u, env, P, extra)
    th = X[ITHPC]
    ps = X[IPSPC]
    E = np.zeros((12, 12))
    F = np.zeros(12)
    # eq. (29)
    E[0:3, :] = E_FpI + E_FcI
    F[0:3] = R_p + R_c
    # eq. (30)-(34)
    L_pTc, L_pTd, L_cTc, L_cTd = joint_matrices(T, P)
    C1 = C_M1_matrix(th, ps)
    E_Mst = np.zeros((6, 12))
    E_Mst[0:3, :] = E_MpI
    E_Mst[3:6, :] = E_McI
    M_st = np.zeros(6)
    M_st[0:3] = M_p1 + M_pdmp
    M_st[3:6] = M_c1 + M_cdmp
    L_Tc = np.zeros((6, 3))
    L_Tc[0:3, :] = L_pTc
    L_Tc[3:6, :] = L_cTc
    L_pc = C1 @ L_Tc                       # eq. (33)
    # F_pTpcl = -T^T F_cT and F_cT = E_FcI x_dot - R_c (eq. 12)
    LT = L_pc @ T.T
    E[3:7, :] = C1 @ E_Mst + LT @ E_FcI
    F[3:7] = C1 @ M_st + LT @ R_c
    # C_M2 row with eq. (28): e3' M_cT = k F_cTZ psi_pc + c r_pc
    kk = P[k.K_YAW] * ps
    E[7, :] = E_McI[2, :] - kk * E_FcI[2, :]
    F[7] = M_c1[2] + M_cdmp[2] - kk * R_c[2] + P[k.C_YAW] * X[IRPC]
    # kinematics
    for i in range(4):
        E[8 + i, 8 + i] = 1.0
    er = euler_rates(X[IPHI], X[ITHE], X[IP], X[IQ], X[IR])
    F[8] = X[IQPC]
    F[9] = X[IRPC]
    F[10] = er[0]
    F[11] = er[1]
    return E, F


# --- fast path -----------------------------------------------------------------


@njit(cache=True)
def _put_block(B, i, j, M):
    """B[i:i+3, j:j+3] = M (row-major 9-tuple)."""
    for a in range(3):
        for b in range(3):
            B[i + a, j + b] = M[3 * a + b]


@njit(cache=True)
def _put_col(B, i, j, v):
    """B[i:i+3, j] = v."""
    B[i, j] = v[0]
    B[i + 1, j] = v[1]
    B[i + 2, j] = v[2]


@njit(cache=True)
def _put_vec(R, i, v):
    """R[i:i+3] = v."""
    R[i] = v[0]
    R[i + 1] = v[1]
    R[i + 2] = v[2]


@njit(cache=True)
def _am_block(P, r0, c0, dens):
    """A 3x3 block of the apparent-mass matrix (eq. 9-11, 22) scaled to density, as a 9-tuple."""
    i = k.A_AM + 6 * r0 + c0
    return (P[i] * dens, P[i + 1] * dens, P[i + 2] * dens,
            P[i + 6] * dens, P[i + 7] * dens, P[i + 8] * dens,
            P[i + 12] * dens, P[i + 13] * dens, P[i + 14] * dens)


@njit(cache=True)
def body_rows(X, u, env, P, extra, B):
    """The terms of :func:`body_terms` for the 8 dynamic columns, without allocation.

    Fills ``B`` (12x9, zeroed by the caller) with the stacked body balances as
    an augmented matrix [E | R], B[:, 0:8] x_dot[0:8] = B[:, 8] + (line loads)::

      rows 0-2   E_FpI, R_p               payload force, eq. (6)
      rows 3-5   E_FcI, R_c               canopy force, eq. (12)
      rows 6-8   E_MpI, M_p1 + M_pdmp     payload moment, eq. (20) with (19)
      rows 9-11  E_McI, M_c1 + M_cdmp     canopy moment, eq. (27) with (26)

    (columns 8-11 of the E blocks are zero) and returns T_pc as a 9-tuple.
    """
    V_c = v3(X, IU)
    w_c = v3(X, IP)
    q_pc = X[IQPC]
    r_pc = X[IRPC]
    th = X[ITHPC]
    ps = X[IPSPC]
    rho = env[0]
    dens = rho / k.RHO0
    g = P[k.GRAV]
    m_c = P[k.M_C]
    m_p = P[k.M_P]
    A00 = rho * P[k.V_AIR]
    J_c = m3(P, k.J_C)
    J_p = m3(P, k.J_P)
    A1 = _am_block(P, 0, 0, dens)
    A2 = _am_block(P, 0, 3, dens)
    A3 = _am_block(P, 3, 0, dens)
    A4 = _am_block(P, 3, 3, dens)
    l_c = P[k.L_C]
    l_p = P[k.L_P]
    delta_e = u[2] + u[1]
    delta_r = u[2] - u[1]

    # --- frames, wind ---------------------------------------------------
    C_cn = C_bn_t(X[IPHI], X[ITHE], X[IPSI])  # T_Ic
    W_c = m_v(C_cn, v3(env, 1))
    W_c_dot = v_sub(m_v(C_cn, v3(env, 4)), v_cross(w_c, W_c))
    V_r = v_sub(V_c, W_c)
    g_c = v_scale(g, m_col(C_cn, 2))

    # --- eq. (1)-(4): payload position, velocity, acceleration in Sigma_c ----
    T = T_pc_t(th, ps)
    st, ct = math.sin(th), math.cos(th)
    sp, cp = math.sin(ps), math.cos(ps)
    r = (l_p * st * cp, l_p * st * sp, l_p * ct + l_c)
    r_th = (l_p * ct * cp, l_p * ct * sp, -l_p * st)     # dr/dtheta_pc  } K_pc2 of
    r_ps = (-l_p * st * sp, l_p * st * cp, 0.0)          # dr/dpsi_pc    } eq. (43)
    r_dot = v_add(v_scale(q_pc, r_th), v_scale(r_pc, r_ps))
    r_tt = (-l_p * st * cp, -l_p * st * sp, -l_p * ct)
    r_tp = (-l_p * ct * sp, l_p * ct * cp, 0.0)
    r_pp = (-l_p * st * cp, -l_p * st * sp, 0.0)
    Jdot_w = v_add(v_add(v_scale(q_pc * q_pc, r_tt), v_scale(2.0 * q_pc * r_pc, r_tp)),
                   v_scale(r_pc * r_pc, r_pp))
    L_cI1 = v_cross(w_c, V_c)
    L_pI3 = v_add(v_add(Jdot_w, v_scale(2.0, v_cross(w_c, r_dot))),
                  v_cross(w_c, v_cross(w_c, r)))
    V_pc = v_add(v_add(V_c, v_cross(w_c, r)), r_dot)  # eq. (3)

    # --- eq. (5)-(6): payload force balance --------------------------------
    _put_block(B, 0, 0, (m_p, 0.0, 0.0, 0.0, m_p, 0.0, 0.0, 0.0, m_p))
    _put_block(B, 0, 3, m_scale(-m_p, skew_t(r)))  # L_pI1 = -r^x
    _put_col(B, 0, IQPC, v_scale(m_p, r_th))       # L_pI2
    _put_col(B, 0, IRPC, v_scale(m_p, r_ps))
    F_pA = payload_drag_t(v_sub(V_pc, W_c), rho, P)
    F_pth = v_scale(u[0], m_col(T, 0))
    R_p = v_add(v_sub(v_add(v_add(v_scale(m_p, g_c), F_pA), F_pth),
                      v_scale(m_p, v_add(L_cI1, L_pI3))), v3(extra, 6))
    _put_col(B, 0, 8, R_p)

    # --- eq. (7)-(12): canopy force balance, apparent mass -----------------
    F_A0, F_d, M_AD, M_d, A_ad = canopy_aero_t(V_r, w_c, rho, delta_e, delta_r, P)
    P_am = v_add(m_v(A1, V_r), m_v(A2, w_c))
    H_am = v_add(m_v(A3, V_r), m_v(A4, w_c))
    # eq. (10): F_cAM = A1 V_r_dot + A2 w_dot + w x P_am, with V_r_dot = V_c_dot - W_c_dot
    F_cAM0 = v_sub(v_cross(w_c, P_am), m_v(A1, W_c_dot))
    # eq. (23): M_cAM = A3 V_r_dot + A4 w_dot + V_r x P_am + w x H_am
    M_cAM0 = v_sub(v_add(v_cross(V_r, P_am), v_cross(w_c, H_am)), m_v(A3, W_c_dot))
    m_ca = m_c + A00
    _put_block(B, 3, 0, m_add(m_add(A1, m_scale(-1.0, A_ad)),
                              (m_ca, 0.0, 0.0, 0.0, m_ca, 0.0, 0.0, 0.0, m_ca)))
    _put_block(B, 3, 3, A2)
    R_c = v_add(v_sub(v_sub(v_sub(v_add(v_add(v_scale(m_c, g_c), F_A0), F_d), F_cAM0),
                            m_v(A_ad, W_c_dot)), v_scale(m_ca, L_cI1)), v3(extra, 0))
    _put_col(B, 3, 8, R_c)

    # --- eq. (13)-(20): payload moment balance (Sigma_p) --------------------
    w_rel = (w_c[0], w_c[1], w_c[2] + r_pc)
    w_p = mt_v(T, w_rel)
    w_p = (w_p[0], w_p[1] + q_pc, w_p[2])          # eq. (15)
    Tt, Tp = dT_pc_t(th, ps)
    T_dot = m_add(m_scale(q_pc, Tt), m_scale(r_pc, Tp))
    Om_p1 = mt_v(T_dot, w_rel)                      # Omega_p1 of eq. (16)
    _put_block(B, 6, 3, m_mt(J_p, T))              # J_p T^T
    # J_p Omega_p2, eq. (17): Omega_p2 = [[0, -s th], [1, 0], [0, c th]]
    _put_col(B, 6, IQPC, m_col(J_p, 1))
    _put_col(B, 6, IRPC, v_add(v_scale(-st, m_col(J_p, 0)), v_scale(ct, m_col(J_p, 2))))
    M_pI1 = v_scale(-1.0, v_cross(w_p, m_v(J_p, w_p)))
    M_p1 = v_add(v_sub(M_pI1, m_v(J_p, Om_p1)), v3(extra, 9))  # M_pA = 0
    tau_m = P[k.K_M] * th + P[k.C_M] * q_pc
    _put_col(B, 6, 8, (M_p1[0], M_p1[1] - tau_m, M_p1[2]))    # + M_pdmp, eq. (19)
    M_cdmp = v_scale(tau_m, m_col(T, 1))                     # eq. (26)

    # --- eq. (21)-(27): canopy moment balance (Sigma_c) ---------------------
    _put_block(B, 9, 0, A3)
    _put_block(B, 9, 3, m_add(J_c, A4))
    M_c1 = v_add(v_sub(v_sub(v_add(M_AD, M_d), M_cAM0), v_cross(w_c, m_v(J_c, w_c))),
                 v3(extra, 3))
    _put_col(B, 9, 8, v_add(M_c1, M_cdmp))
    return T


@njit(cache=True)
def derivatives_into(X, u, env, P, extra, Xd, B, A):
    """:func:`derivatives` into caller-owned arrays: Xd (16) and the work arrays B (12x9), A (8x9).

    Forms the dynamic rows of eq. (35) exactly as :func:`eom` does, from the
    stacked body rows of :func:`body_rows`, as the augmented matrix
    A = [E | F] (rows 0-7, columns 0-7 and the right-hand side in column 8),
    and solves them.
    """
    B[:, :] = 0.0
    T = body_rows(X, u, env, P, extra, B)
    ps = X[IPSPC]
    l_c = P[k.L_C]
    l_p = P[k.L_P]
    # eq. (29): total force, the line forces cancel
    for i in range(3):
        for j in range(9):
            A[i, j] = B[i, j] + B[3 + i, j]
    # eq. (30)-(34): rows 3-6 = C_M1 [E_MpI | M_p; E_McI | M_c] + L_pc T_pc^T [E_FcI | R_c],
    # the collective tension taken from the canopy force eq. (12)
    C1 = C_M1_t(X[ITHPC], ps)
    # L_Tc = [L_pTc; L_cTc], eq. (18), (25): l_p Jx and l_c Jx T_pc, Jx = [[0, 1, 0], [-1, 0, 0], 0]
    L_Tc = ((0.0, l_p, 0.0), (-l_p, 0.0, 0.0), (0.0, 0.0, 0.0),
            v_scale(l_c, v3(T, 3)), v_scale(-l_c, v3(T, 0)), (0.0, 0.0, 0.0))
    for n in range(4):
        c = C1[n]
        L_pc = (0.0, 0.0, 0.0)                  # row n of L_pc = C_M1 L_Tc, eq. (33)
        for s in range(6):
            L_pc = v_add(L_pc, v_scale(c[s], L_Tc[s]))
        LT = m_v(T, L_pc)                       # row n of L_pc T_pc^T
        for j in range(9):
            acc = LT[0] * B[3, j] + LT[1] * B[4, j] + LT[2] * B[5, j]
            for s in range(6):
                acc += c[s] * B[6 + s, j]
            A[3 + n, j] = acc
    # C_M2 row with eq. (28): e3' M_cT = k F_cTZ psi_pc + c r_pc
    kk = P[k.K_YAW] * ps
    for j in range(9):
        A[7, j] = B[11, j] - kk * B[5, j]
    A[7, 8] += P[k.C_YAW] * X[IRPC]
    _solve_aug(A)
    for i in range(8):
        Xd[i] = A[i, 8]
    # kinematics rows of eq. (35), psi_c and position
    Xd[ITHPC] = X[IQPC]
    Xd[IPSPC] = X[IRPC]
    er = euler_rates_t(X[IPHI], X[ITHE], X[IP], X[IQ], X[IR])
    Xd[IPHI] = er[0]
    Xd[ITHE] = er[1]
    Xd[IPSI] = er[2]
    C_cn = C_bn_t(X[IPHI], X[ITHE], X[IPSI])
    _put_vec(Xd, IN, mt_v(C_cn, v3(X, IU)))
    return Xd


@njit(cache=True)
def _solve_aug(A):
    """Solve the n x (n+1) augmented system [M | b] in place (partial pivoting); x ends in A[:, n]."""
    n = A.shape[0]
    for c in range(n):
        p = c
        big = abs(A[c, c])
        for i in range(c + 1, n):
            if abs(A[i, c]) > big:
                big = abs(A[i, c])
                p = i
        if big == 0.0:
            raise ZeroDivisionError("singular E(x) in derivatives")
        if p != c:
            for j in range(c, n + 1):
                A[c, j], A[p, j] = A[p, j], A[c, j]
        inv = 1.0 / A[c, c]
        for i in range(c + 1, n):
            f = A[i, c] * inv
            if f != 0.0:
                for j in range(c + 1, n + 1):
                    A[i, j] -= f * A[c, j]
    for c in range(n - 1, -1, -1):
        s = A[c, n]
        for j in range(c + 1, n):
            s -= A[c, j] * A[j, n]
        A[c, n] = s / A[c, c]


@njit(cache=True)
def derivatives(X, u, env, P, extra):
    """X_dot for the 16-entry navigation state: eq. (35) plus psi_c and position kinematics.

    The fast path (see the module docstring); :func:`eom` is the reference.
    """
    return derivatives_into(X, u, env, P, extra, np.empty(N_STATE), np.empty((12, 9)),
                            np.empty((8, 9)))


@njit(cache=True)
def tensions(X, Xd, u, env, P, extra):
    """Recover the joint forces from a state and its derivative, and each body's balance residual.

    Returns ``(F_R, F_L, residuals)``: the line forces on the payload at the
    right and left joints in Sigma_p (N), and a 13-vector of residuals of the
    separate balances, eq. (5) payload force [0:3], eq. (7) canopy force [3:6],
    eq. (13) payload moment [6:9], eq. (21) canopy moment [9:12] and eq. (28)
    [12].  The collective force comes from eq. (12), the differential from
    the payload moment eq. (20); its component along Y_p (the joints pulling
    against each other) produces no moment and is not observable; it is 0.
    """
    (E_FpI, R_p, E_FcI, R_c, E_MpI, M_p1, E_McI, M_c1, T, M_pdmp, M_cdmp) = body_terms(
        X, u, env, P, extra)
    x_dot = Xd[0:12]
    L_pTc, L_pTd, L_cTc, L_cTd = joint_matrices(T, P)
    F_cT = E_FcI @ x_dot - R_c
    F_pcl = -(T.T @ F_cT)
    res_pm = E_MpI @ x_dot - M_p1 - M_pdmp - L_pTc @ F_pcl
    hb = 0.5 * P[k.B_P]
    F_pdf = np.zeros(3)
    F_pdf[2] = res_pm[0] / hb
    F_pdf[0] = -res_pm[2] / hb
    F_R = 0.5 * (F_pcl + F_pdf)
    F_L = 0.5 * (F_pcl - F_pdf)
    F_pT = T @ (F_R + F_L)
    res = np.zeros(13)
    res[0:3] = E_FpI @ x_dot - R_p - F_pT
    res[3:6] = E_FcI @ x_dot - R_c - F_cT
    res[6:9] = E_MpI @ x_dot - M_p1 - M_pdmp - (L_pTc @ F_pcl + L_pTd @ F_pdf)
    res[9:12] = E_McI @ x_dot - M_c1 - M_cdmp - (L_cTc @ F_pcl + L_cTd @ F_pdf)
    M_cTz = (L_cTc @ F_pcl + L_cTd @ F_pdf)[2]
    res[12] = M_cTz - (P[k.K_YAW] * F_cT[2] * X[IPSPC] + P[k.C_YAW] * X[IRPC])
    return F_R, F_L, res
