"""The 8-DOF two-body, two-joint equations of motion, E(x) x_dot = F(x, u): eqs. (1)-(36).

Ochi & Watanabe (2011), section 2.  Everything the paper derives is here, in
the paper's order; read it beside the paper and ``docs/paper-notes.md`` (the
text extraction lost the overdots and some signs; that note says which were
restored here and how each was checked).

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

One implementation, in three layers:

* :func:`joint_kinematics` (eqs. 1-4, 14-17): where the payload is and how it
  moves relative to the canopy for the model's joint degrees of freedom
  (here theta_pc and psi_pc): T_pc, r_pc, its rate, the velocity-product
  part of its acceleration, the payload angular rate and the columns
  d r_pc / d q_j and d omega_p / d q_j_dot of each joint coordinate q_j;
* :func:`body_rows` (eqs. 5-27 without the joint loads): the four separate
  body balances (payload force, canopy force, payload moment, canopy moment)
  as the 12 rows of an augmented matrix [E | R] with one column per canopy
  velocity (6) and joint rate, written allocation-free with 3-tuples and
  9-tuples (see :mod:`ppg_sitl.model.frames`);
* the 8-DOF model, :func:`derivatives_into`: adds the joint spring-damper
  (eqs. 19, 26, :func:`add_joint_moment`), eliminates the two joint tensions
  (:func:`assemble_into`, eqs. 28-34) and solves the 8 dynamic rows of
  eq. (35).

:func:`derivatives` (integrators, trim, linearisation, batch, the
simulation), :func:`eom` and :func:`tensions` all use these.  An
independent, term-by-term numpy transcription of the paper lives in
``tests/reference_dynamics.py``; ``tests/test_dynamics_regression.py``
compares the two.

Adding a degree of freedom (e.g. the relative roll phi_pc of a 9-DOF
sibling): write a ``joint_kinematics`` for the new joint (T_pc = Rz Ry Rx,
r_pc and its derivatives, one more column in ``dr`` and ``dw``), call
:func:`body_rows` unchanged with a work array of 6 + n_joint + 1 columns (the
right-hand side is the last), add that joint's spring-damper moments with
:func:`add_joint_moment`, and write the assembly that eliminates the
tensions the new joint still transmits (the analogue of C_M1 and eq. 28) in
a sibling of :func:`derivatives_into`.  Eqs. (1)-(27) are not copied.  (Keep
the hot path flat: a numba call that passes arrays costs reference counting,
so the helpers it calls with arrays are ``inline="always"``; measured with
``benchmarks/bench_model.py``.)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ppg_sitl.model import packing as k
from ppg_sitl.model.aero import canopy_aero_t, payload_drag_t
from ppg_sitl.model.frames import (
    C_bn_t,
    T_pc_t,
    dT_pc_t,
    euler_rates_t,
    m3,
    m_add,
    m_col,
    m_mt,
    m_scale,
    m_v,
    mt_v,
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
N_JOINT = 2          # joint degrees of freedom of this model: theta_pc, psi_pc
N_DYN = 6 + N_JOINT  # dynamic rows / columns of eq. (35): V_c, omega_c, joint rates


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


# --- joint kinematics of the two-joint model (eqs. 1-4, 14-17) ---------------------


# joint_kinematics, body_rows and _solve_aug are inlined into their callers (derivatives_into,
# dynamics9): no call boundary in the RK4 stages, ~6 % of a step; the same arithmetic
@njit(cache=True, inline="always")
def joint_kinematics(w_c, q_pc, r_pc, th, ps, l_c, l_p):
    """The payload relative to the canopy for the joint coordinates (theta_pc, psi_pc).

    ``w_c`` is omega_c (3-sequence), ``q_pc``, ``r_pc`` the joint rates,
    ``th``, ``ps`` the joint angles, ``l_c``, ``l_p`` the joint geometry.

    Returns ``(T, r, r_dot, a_vp, w_p, Om_p1, dr, dw)``:

      T      T_pc, eq. (2), row-major 9-tuple (Sigma_p -> Sigma_c)
      r      r_pc, eq. (1): payload CG from the canopy CG, Sigma_c
      r_dot  its rate relative to Sigma_c, J_r q_dot
      a_vp   the velocity-product part of its second derivative, d(J_r)/dt q_dot
      w_p    omega_p in Sigma_p, eq. (15)
      Om_p1  Omega_p1 of eq. (16): the part of omega_p_dot free of accelerations
      dr     per joint coordinate q_j, the column d r_pc / d q_j (K_pc2 of eq. 43)
      dw     per joint coordinate, the column d omega_p / d q_j_dot (Omega_p2, eq. 17)
    """
    T = T_pc_t(th, ps)
    st, ct = math.sin(th), math.cos(th)
    sp, cp = math.sin(ps), math.cos(ps)
    r = (l_p * st * cp, l_p * st * sp, l_p * ct + l_c)
    r_th = (l_p * ct * cp, l_p * ct * sp, -l_p * st)     # dr/dtheta_pc
    r_ps = (-l_p * st * sp, l_p * st * cp, 0.0)          # dr/dpsi_pc
    r_dot = v_add(v_scale(q_pc, r_th), v_scale(r_pc, r_ps))
    r_tt = (-l_p * st * cp, -l_p * st * sp, -l_p * ct)
    r_tp = (-l_p * ct * sp, l_p * ct * cp, 0.0)
    r_pp = (-l_p * st * cp, -l_p * st * sp, 0.0)
    a_vp = v_add(v_add(v_scale(q_pc * q_pc, r_tt), v_scale(2.0 * q_pc * r_pc, r_tp)),
                 v_scale(r_pc * r_pc, r_pp))
    w_rel = (w_c[0], w_c[1], w_c[2] + r_pc)
    w_p = mt_v(T, w_rel)
    w_p = (w_p[0], w_p[1] + q_pc, w_p[2])          # eq. (15)
    Tt, Tp = dT_pc_t(th, ps)
    T_dot = m_add(m_scale(q_pc, Tt), m_scale(r_pc, Tp))
    Om_p1 = mt_v(T_dot, w_rel)                      # eq. (16)
    # Omega_p2 of eq. (17) = [[0, -s th], [1, 0], [0, c th]], by columns
    dw = ((0.0, 1.0, 0.0), (-st, 0.0, ct))
    return T, r, r_dot, a_vp, w_p, Om_p1, (r_th, r_ps), dw


# --- the four body balances, eqs. (5)-(27) -------------------------------------------


@njit(cache=True, inline="always")
def body_rows(X, u, env, P, extra, jk, B):
    """The separate body balances as an augmented matrix, without allocation.

    ``jk`` is the output of a joint-kinematics function (:func:`joint_kinematics`
    here).  Fills ``B`` (12 x (6 + n_joint + 1), zeroed by the caller), the
    right-hand side in the last column c = 6 + n_joint:
    B[:, 0:c] x_dot[0:c] = B[:, c] + (line loads) + (joint loads)::

      rows 0-2   E_FpI, R_p     payload force, eq. (6)
      rows 3-5   E_FcI, R_c     canopy force, eq. (12)
      rows 6-8   E_MpI, M_p1    payload moment, eq. (20), Sigma_p
      rows 9-11  E_McI, M_c1    canopy moment, eq. (27)

    Columns 0-5 multiply V_c_dot, omega_c_dot, column 6 + j the joint
    acceleration q_j_ddot.  The joint spring-dampers (eq. 19, 26) are not
    included: see :func:`add_joint_moment`.
    """
    T, r, r_dot, a_vp, w_p, Om_p1, dr, dw = jk
    c = 6 + len(dr)
    V_c = v3(X, IU)
    w_c = v3(X, IP)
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
    delta_e = u[2] + u[1]
    delta_r = u[2] - u[1]

    # --- frames, wind ---------------------------------------------------
    C_cn = C_bn_t(X[IPHI], X[ITHE], X[IPSI])  # T_Ic
    W_c = m_v(C_cn, v3(env, 1))
    # rate of the wind as seen in the rotating canopy frame
    W_c_dot = v_sub(m_v(C_cn, v3(env, 4)), v_cross(w_c, W_c))
    V_r = v_sub(V_c, W_c)
    g_c = v_scale(g, m_col(C_cn, 2))  # g [-s th, c th s phi, c th c phi]

    # --- eq. (3)-(4): payload velocity and acceleration terms in Sigma_c -----
    L_cI1 = v_cross(w_c, V_c)
    L_pI3 = v_add(v_add(a_vp, v_scale(2.0, v_cross(w_c, r_dot))),
                  v_cross(w_c, v_cross(w_c, r)))
    V_pc = v_add(v_add(V_c, v_cross(w_c, r)), r_dot)  # eq. (3)

    # --- eq. (5)-(6): payload force balance --------------------------------
    _put_block(B, 0, 0, (m_p, 0.0, 0.0, 0.0, m_p, 0.0, 0.0, 0.0, m_p))
    _put_block(B, 0, 3, m_scale(-m_p, skew_t(r)))  # L_pI1 = -r^x
    for j in range(len(dr)):
        _put_col(B, 0, 6 + j, v_scale(m_p, dr[j]))  # L_pI2
    F_pA = payload_drag_t(v_sub(V_pc, W_c), rho, P)
    F_pth = v_scale(u[0], m_col(T, 0))
    R_p = v_add(v_sub(v_add(v_add(v_scale(m_p, g_c), F_pA), F_pth),
                      v_scale(m_p, v_add(L_cI1, L_pI3))), v3(extra, 6))
    _put_col(B, 0, c, R_p)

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
    _put_col(B, 3, c, R_c)

    # --- eq. (13)-(20): payload moment balance (Sigma_p) --------------------
    _put_block(B, 6, 3, m_mt(J_p, T))              # J_p T^T
    for j in range(len(dw)):
        _put_col(B, 6, 6 + j, m_v(J_p, dw[j]))     # J_p Omega_p2
    M_pI1 = v_scale(-1.0, v_cross(w_p, m_v(J_p, w_p)))
    M_p1 = v_add(v_sub(M_pI1, m_v(J_p, Om_p1)), v3(extra, 9))  # M_pA = 0 (drag-only payload)
    _put_col(B, 6, c, M_p1)

    # --- eq. (21)-(27): canopy moment balance (Sigma_c) ---------------------
    _put_block(B, 9, 0, A3)
    _put_block(B, 9, 3, m_add(J_c, A4))
    M_c1 = v_add(v_sub(v_sub(v_add(M_AD, M_d), M_cAM0), v_cross(w_c, m_v(J_c, w_c))),
                 v3(extra, 3))
    _put_col(B, 9, c, M_c1)


@njit(cache=True, inline="always")
def add_joint_moment(B, T, M_p):
    """Add an internal joint moment to the body rows: M_p (Sigma_p) on the payload and its
    reaction -T_pc M_p (Sigma_c) on the canopy, to the right-hand side (last column)."""
    c = B.shape[1] - 1
    M_c = v_scale(-1.0, m_v(T, M_p))
    for i in range(3):
        B[6 + i, c] += M_p[i]
        B[9 + i, c] += M_c[i]


# --- the 8-DOF assembly: eqs. (19), (26), (28)-(35) ----------------------------------


@njit(cache=True)
def C_M1_t(th, ps):
    """C_M1 of eq. (30) as four 6-tuples (rows): annihilates the differential tension,
    C_M1 [L_pTd; L_cTd] = 0."""
    st, ct = math.sin(th), math.cos(th)
    sp, cp = math.sin(ps), math.cos(ps)
    return ((ct * cp, 0.0, st * cp, 1.0, 0.0, 0.0),
            (ct * sp, 0.0, st * sp, 0.0, 1.0, 0.0),
            (0.0, 1.0, 0.0, 0.0, 0.0, 0.0),
            (-st, 0.0, ct, 0.0, 0.0, 1.0))


@njit(cache=True, inline="always")
def assemble_into(X, P, B, T, A):
    """The 8 dynamic rows of eq. (35) from the body rows ``B`` (12x9), as the augmented
    matrix A (8x9) = [E | F], the line tensions eliminated.

    Rows 0-2: eq. (29), total force (tensions cancel, F_cT = -F_pT).  Rows 3-6:
    eq. (34), C_M1 times the stacked moment equations with the collective
    tension replaced from the canopy force eq. (12).  Row 7: C_M2 with the
    relative-yaw law eq. (28).
    """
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


@njit(cache=True)
def derivatives_into(X, u, env, P, extra, Xd, B, A):
    """:func:`derivatives` into caller-owned arrays: Xd (16) and the work arrays B (12x9), A (8x9).

    The 8-DOF model: joint kinematics, the body rows, the joint spring-damper
    (eq. 19, 26: M_pdmp on the payload, M_cdmp = -T_pc M_pdmp on the canopy),
    the assembly of eq. (35) and its solution.  On return ``B`` still holds the
    body rows (:func:`eom` and :func:`tensions` read them); ``A`` is spent.
    """
    B[:, :] = 0.0
    jk = joint_kinematics(v3(X, IP), X[IQPC], X[IRPC], X[ITHPC], X[IPSPC], P[k.L_C], P[k.L_P])
    body_rows(X, u, env, P, extra, jk, B)
    T = jk[0]
    tau_m = P[k.K_M] * X[ITHPC] + P[k.C_M] * X[IQPC]
    add_joint_moment(B, T, (0.0, -tau_m, 0.0))
    assemble_into(X, P, B, T, A)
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


@njit(cache=True, inline="always")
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
    """X_dot for the 16-entry navigation state: eq. (35) plus psi_c and position kinematics."""
    return derivatives_into(X, u, env, P, extra, np.empty(N_STATE), np.empty((12, 9)),
                            np.empty((8, 9)))


@njit(cache=True)
def eom(X, u, env, P, extra):
    """E and F of eq. (35), E(x) x_dot = F(x, u), for the 12 paper states.

    Rows 0-7 are the assembled dynamic rows (:func:`assemble_into`), rows 8-11
    the kinematics.  E is not solved here: this is the form the paper prints.
    """
    B = np.empty((12, 9))
    A = np.empty((8, 9))
    derivatives_into(X, u, env, P, extra, np.empty(N_STATE), B, A)
    assemble_into(X, P, B, T_pc_t(X[ITHPC], X[IPSPC]), A)
    E = np.zeros((12, 12))
    F = np.zeros(12)
    for i in range(8):
        for j in range(8):
            E[i, j] = A[i, j]
        F[i] = A[i, 8]
    for i in range(4):
        E[8 + i, 8 + i] = 1.0
    er = euler_rates_t(X[IPHI], X[ITHE], X[IP], X[IQ], X[IR])
    F[8] = X[IQPC]
    F[9] = X[IRPC]
    F[10] = er[0]
    F[11] = er[1]
    return E, F


@njit(cache=True)
def _matrix(t):
    """A row-major 9-tuple as a 3x3 array."""
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = t[3 * i + j]
    return M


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
    B = np.empty((12, 9))
    derivatives_into(X, u, env, P, extra, np.empty(N_STATE), B, np.empty((8, 9)))
    T = _matrix(T_pc_t(X[ITHPC], X[IPSPC]))
    x_dot = np.ascontiguousarray(Xd[0:8])
    # each body balance as E_row x_dot - R_row: payload force, canopy force, payload
    # moment (with M_pdmp), canopy moment (with M_cdmp)
    lhs = np.ascontiguousarray(B[:, 0:8]) @ x_dot - B[:, 8]
    L_pTc, L_pTd, L_cTc, L_cTd = joint_matrices(T, P)
    F_cT = lhs[3:6].copy()
    F_pcl = -(T.T @ F_cT)
    res_pm = lhs[6:9] - L_pTc @ F_pcl
    hb = 0.5 * P[k.B_P]
    F_pdf = np.zeros(3)
    F_pdf[2] = res_pm[0] / hb
    F_pdf[0] = -res_pm[2] / hb
    F_R = 0.5 * (F_pcl + F_pdf)
    F_L = 0.5 * (F_pcl - F_pdf)
    F_pT = T @ (F_R + F_L)
    res = np.zeros(13)
    res[0:3] = lhs[0:3] - F_pT
    res[3:6] = lhs[3:6] - F_cT
    res[6:9] = lhs[6:9] - (L_pTc @ F_pcl + L_pTd @ F_pdf)
    res[9:12] = lhs[9:12] - (L_cTc @ F_pcl + L_cTd @ F_pdf)
    M_cTz = (L_cTc @ F_pcl + L_cTd @ F_pdf)[2]
    res[12] = M_cTz - (P[k.K_YAW] * F_cT[2] * X[IPSPC] + P[k.C_YAW] * X[IRPC])
    return F_R, F_L, res
