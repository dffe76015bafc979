"""Independent reference: eqs. (1)-(35) of Ochi & Watanabe (2011), term by term, in plain numpy.

This is NOT the model the package runs (that is :mod:`ppg_sitl.model.dynamics`,
one implementation shared by the integrators, trim, linearisation and the
simulation).  It is a second, deliberately different transcription kept for
the tests: whole matrices with numpy arrays, in the paper's notation, its own
rotation matrices and cross products, no numba and no shared helpers except
the aerodynamic model (:func:`ppg_sitl.model.aero.canopy_aero`,
:func:`~ppg_sitl.model.aero.payload_drag`), which is an input to the
equations, not part of them.  ``tests/test_dynamics_regression.py`` compares
the two, and both against outputs stored before the fast path existed.

``body_terms`` returns the per-body terms before the joint tensions are
eliminated, ``eom`` the paper's E(x) x_dot = F(x, u) (eq. 35, 12 states).
"""

from __future__ import annotations

import math

import numpy as np

from ppg_sitl.model import packing as k
from ppg_sitl.model.aero import canopy_aero, payload_drag

IQPC, IRPC, ITHPC, IPSPC, IPHI, ITHE, IPSI = 6, 7, 8, 9, 10, 11, 12


def _Rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _Ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _dRy(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, 0.0, c], [0.0, 0.0, 0.0], [-c, 0.0, -s]])


def _dRz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


def _sk(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def body_terms(X, u, env, P, extra):
    """Per-body terms of eqs. (6), (12), (20), (27) before the tensions are eliminated.

    Returns ``(E_FpI, R_p, E_FcI, R_c, E_MpI, M_p1, E_McI, M_c1, T, M_pdmp, M_cdmp)``:
    E_FpI x_dot = R_p + F_pT, E_FcI x_dot = R_c + F_cT,
    E_MpI x_dot = M_p1 + M_pT + M_pdmp, E_McI x_dot = M_c1 + M_cT + M_cdmp
    (E blocks 3x12, x_dot the 12 paper states), T = T_pc.
    """
    X = np.asarray(X, float)
    V_c, w_c = X[0:3], X[3:6]
    q_pc, r_pc, th, ps = X[IQPC], X[IRPC], X[ITHPC], X[IPSPC]
    rho = env[0]
    dens = rho / k.RHO0
    g, m_c, m_p = P[k.GRAV], P[k.M_C], P[k.M_P]
    A00 = rho * P[k.V_AIR]
    J_c = P[k.J_C:k.J_C + 9].reshape(3, 3)
    J_p = P[k.J_P:k.J_P + 9].reshape(3, 3)
    A_am = P[k.A_AM:k.A_AM + 36].reshape(6, 6) * dens
    A1, A2, A3, A4 = A_am[:3, :3], A_am[:3, 3:], A_am[3:, :3], A_am[3:, 3:]
    l_c, l_p = P[k.L_C], P[k.L_P]
    delta_e, delta_r = u[2] + u[1], u[2] - u[1]

    # T_Ic: NED -> canopy, 3-2-1 Euler angles
    C_cn = (_Rz(X[IPSI]) @ _Ry(X[ITHE]) @ _Rx(X[IPHI])).T
    W_c = C_cn @ env[1:4]
    W_c_dot = C_cn @ env[4:7] - np.cross(w_c, W_c)
    V_r = V_c - W_c
    g_c = C_cn @ np.array([0.0, 0.0, g])

    # eq. (1)-(2): r_pc = l_c e3 + T_pc (l_p e3), T_pc = Rz(psi_pc) Ry(theta_pc)
    T = _Rz(ps) @ _Ry(th)
    T_th = _Rz(ps) @ _dRy(th)
    T_ps = _dRz(ps) @ _Ry(th)
    e3 = np.array([0.0, 0.0, 1.0])
    r = l_c * e3 + l_p * (T @ e3)
    # r depends on the joint angles only: dr/dq = l_p dT/dq e3 (K_pc2, eq. 43)
    K = np.zeros((3, 12))
    K[:, IQPC] = l_p * (T_th @ e3)
    K[:, IRPC] = l_p * (T_ps @ e3)
    r_dot = K[:, IQPC] * q_pc + K[:, IRPC] * r_pc
    # velocity-product part of r_ddot: second derivatives of l_p T e3
    T_thth = _Rz(ps) @ (-_Ry(th) + np.diag([0.0, 1.0, 0.0]))
    T_thps = _dRz(ps) @ _dRy(th)
    T_psps = (-_Rz(ps) + np.diag([0.0, 0.0, 1.0])) @ _Ry(th)
    r_vp = l_p * ((T_thth * q_pc * q_pc + 2.0 * T_thps * q_pc * r_pc
                   + T_psps * r_pc * r_pc) @ e3)
    # eq. (4): A_pc = V_c_dot + w x V_c + r_ddot + w_dot x r + 2 w x r_dot + w x (w x r)
    L_cI1 = np.cross(w_c, V_c)
    L_pI3 = r_vp + 2.0 * np.cross(w_c, r_dot) + np.cross(w_c, np.cross(w_c, r))
    V_pc = V_c + r_dot + np.cross(w_c, r)  # eq. (3)

    # eq. (5)-(6): m_p A_pc = m_p g + F_pA + F_pth + F_pT
    E_FpI = np.zeros((3, 12))
    E_FpI[:, 0:3] = m_p * np.eye(3)
    E_FpI[:, 3:6] = -m_p * _sk(r)         # w_dot x r = -r^x w_dot
    E_FpI[:, 6:8] = m_p * K[:, 6:8]
    R_p = (m_p * g_c + payload_drag(V_pc - W_c, rho, P) + u[0] * T[:, 0]
           - m_p * (L_cI1 + L_pI3) + extra[6:9])

    # eq. (7)-(12): (m_c + A00) (V_c_dot + w x V_c) = m_c g + F_cA - F_cAM + F_cT
    F_A0, F_d, M_AD, M_d, A_ad = canopy_aero(V_r, w_c, rho, delta_e, delta_r, P)
    P_am = A1 @ V_r + A2 @ w_c
    H_am = A3 @ V_r + A4 @ w_c
    E_FcI = np.zeros((3, 12))
    E_FcI[:, 0:3] = (m_c + A00) * np.eye(3) + A1 - A_ad   # A_ad moves to the left: sign flips
    E_FcI[:, 3:6] = A2
    R_c = (m_c * g_c + F_A0 + F_d - A_ad @ W_c_dot          # F_cA = F_A0 + F_d + A_ad V_r_dot
           - (np.cross(w_c, P_am) - A1 @ W_c_dot)           # F_cAM without its accelerations
           - (m_c + A00) * L_cI1 + extra[0:3])

    # eq. (13)-(20): payload Euler equation in Sigma_p, w_p = T^T (w_c + r_pc e3) + q_pc e2
    w_rel = w_c + r_pc * e3
    w_p = T.T @ w_rel + q_pc * np.array([0.0, 1.0, 0.0])
    Om_p1 = (T_th * q_pc + T_ps * r_pc).T @ w_rel
    Om_p2 = np.column_stack([[0.0, 1.0, 0.0], T.T @ e3])
    E_MpI = np.zeros((3, 12))
    E_MpI[:, 3:6] = J_p @ T.T
    E_MpI[:, 6:8] = J_p @ Om_p2
    M_p1 = -np.cross(w_p, J_p @ w_p) - J_p @ Om_p1 + extra[9:12]
    tau_m = P[k.K_M] * th + P[k.C_M] * q_pc
    M_pdmp = np.array([0.0, -tau_m, 0.0])   # eq. (19), about the joint line Y_p
    M_cdmp = -(T @ M_pdmp)                  # eq. (26), the reaction on the canopy

    # eq. (21)-(27): canopy Euler equation with the apparent inertia
    E_McI = np.zeros((3, 12))
    E_McI[:, 0:3] = A3
    E_McI[:, 3:6] = J_c + A4
    M_c1 = (M_AD + M_d - (np.cross(V_r, P_am) + np.cross(w_c, H_am) - A3 @ W_c_dot)
            - np.cross(w_c, J_c @ w_c) + extra[3:6])
    return E_FpI, R_p, E_FcI, R_c, E_MpI, M_p1, E_McI, M_c1, T, M_pdmp, M_cdmp


def eom(X, u, env, P, extra):
    """E, F of eq. (35) from :func:`body_terms`, the tensions eliminated with numpy matrices."""
    E_FpI, R_p, E_FcI, R_c, E_MpI, M_p1, E_McI, M_c1, T, M_pdmp, M_cdmp = body_terms(
        X, u, env, P, extra)
    th, ps = X[ITHPC], X[IPSPC]
    l_c, l_p = P[k.L_C], P[k.L_P]
    E = np.zeros((12, 12))
    F = np.zeros(12)
    E[0:3] = E_FpI + E_FcI          # eq. (29): F_pT = -F_cT
    F[0:3] = R_p + R_c
    # moments of the collective tension F_pTpcl (Sigma_p), eq. (18), (25)
    Jx = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    L_Tc = np.vstack([l_p * Jx, l_c * (Jx @ T)])
    st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ps), math.cos(ps)
    C1 = np.array([[ct * cp, 0.0, st * cp, 1.0, 0.0, 0.0],
                   [ct * sp, 0.0, st * sp, 0.0, 1.0, 0.0],
                   [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
                   [-st, 0.0, ct, 0.0, 0.0, 1.0]])       # eq. (30)
    E_M = np.vstack([E_MpI, E_McI])
    M = np.concatenate([M_p1 + M_pdmp, M_c1 + M_cdmp])
    # F_pTpcl = -T^T F_cT, F_cT = E_FcI x_dot - R_c: eq. (31)-(34)
    LT = C1 @ L_Tc @ T.T
    E[3:7] = C1 @ E_M + LT @ E_FcI
    F[3:7] = C1 @ M + LT @ R_c
    # C_M2 with eq. (28): the canopy yaw moment of the lines is k F_cTZ psi_pc + c r_pc
    kk = P[k.K_YAW] * ps
    E[7] = E_McI[2] - kk * E_FcI[2]
    F[7] = M_c1[2] + M_cdmp[2] - kk * R_c[2] + P[k.C_YAW] * X[IRPC]
    E[8:12, 8:12] = np.eye(4)
    phi, the = X[IPHI], X[ITHE]
    p, q, rr = X[3:6]
    F[8] = X[IQPC]
    F[9] = X[IRPC]
    F[10] = p + (q * math.sin(phi) + rr * math.cos(phi)) * math.tan(the)
    F[11] = q * math.cos(phi) - rr * math.sin(phi)
    return E, F
