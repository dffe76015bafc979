"""The 9-DOF relative-roll sibling of :mod:`ppg_sitl.model.dynamics`: a canopy-payload roll joint.

Ochi & Watanabe (2011) traced a high-frequency payload roll-rate oscillation
their 8-DOF model missed to relative roll between canopy and payload: the two
joints of the 8-DOF model (b_p apart on the joint line) lock the payload's roll
to the canopy's.  Here that lock is replaced by a roll joint with a spring and
damper, ``k_roll`` (N m/rad) and ``c_roll`` (N m s/rad).

Geometry (decided from the paper's discussion): the payload rotates relative to
the canopy about the joint midpoint O_m by ``T_pc = Rz(psi_pc) Ry(theta_pc)
Rx(phi_pc)``, the 8-DOF rotation followed by a roll phi_pc about the payload's
own X_p axis through O_m (the line-riser system twisting sideways; X_p is the
thrust axis, so the roll axis is the one the paper's oscillation is about).
At phi_pc = 0 this is the 8-DOF joint exactly.

State (18 entries): the 16 of :mod:`ppg_sitl.model.dynamics` followed by
``16 p_pc = phi_pc_dot`` (relative roll rate, rad/s) and ``17 phi_pc`` (rad).
Parameters: the packed vector ``P`` of :func:`ppg_sitl.model.packing.pack`
with two more slots appended (:func:`pack9`): ``K_ROLL``, ``C_ROLL``.

Reuse: :func:`ppg_sitl.model.dynamics.body_rows` (eqs. 5-27) is called
unchanged with this joint's kinematics (three joint columns); eqs. 1-27 are
not copied.  What differs is the elimination of the joint loads.  With a roll
joint the payload hangs from O_m by a ball joint with three sprung rotations,
so the lines transmit a force F (on the payload at O_m, Sigma_c) and an
internal moment M (on the payload, Sigma_p; -T_pc M on the canopy) whose
generalised forces along the three joint axes are the joint laws::

    pitch  dw_theta . M = -(k_m theta_pc + c_m q_pc)              eq. (19)
    yaw    dw_psi   . M = k psi_pc F_Z - c r_pc                    eq. (28), F_cTZ = -F_Z
    roll   dw_phi   . M = -(k_roll phi_pc + c_roll p_pc)

(dw_j = d omega_p / d q_j_dot).  The twelve body rows, with F and M as six
more unknowns, and these three laws make one 15 x 15 linear system for the
nine accelerations and the six joint loads (:func:`derivatives9_into`).

Limit: with the roll law replaced by the constraint phi_pc_ddot = 0
(``lock_roll``) the system is the 8-DOF model at phi_pc = 0 (the 8-DOF
differential tension is this M's constraint part); ``tests/test_relative_roll.py``
checks both that and the dynamic limit k_roll -> large.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ppg_sitl.model import packing as k
from ppg_sitl.model.dynamics import (
    IN,
    IP,
    IPHI,
    IPSI,
    IPSPC,
    IQ,
    IQPC,
    IR,
    IRPC,
    ITHE,
    ITHPC,
    N_STATE,
    _put_vec,
    _solve_aug,
    body_rows,
)
from ppg_sitl.model.frames import (
    C_bn_t,
    T_pc_t,
    euler_from_C_bn_t,
    euler_rates_t,
    m_col,
    m_mt,
    mt_m,
    mt_v,
    v3,
    v_add,
    v_cross,
    v_scale,
)
from ppg_sitl.model.payload import sensor_channels_into

IPPC = 16          #: relative roll rate phi_pc_dot
IPHPC = 17         #: relative roll phi_pc
N_STATE9 = 18
K_ROLL = k.N_PARAMS
C_ROLL = k.N_PARAMS + 1
N_PARAMS9 = k.N_PARAMS + 2
N_JOINT9 = 3
N_UNK = 6 + N_JOINT9 + 6   #: accelerations (9) and joint loads F (3), M (3)


def pack9(P, k_roll: float, c_roll: float) -> np.ndarray:
    """The 8-DOF packed vector with the roll joint's spring and damper appended."""
    P9 = np.zeros(N_PARAMS9)
    P9[:k.N_PARAMS] = np.asarray(P, float)[:k.N_PARAMS]
    P9[K_ROLL] = float(k_roll)
    P9[C_ROLL] = float(c_roll)
    return P9


def state9(X16, phi_pc: float = 0.0, p_pc: float = 0.0) -> np.ndarray:
    """An 18-entry state from a 16-entry 8-DOF one."""
    X = np.zeros(N_STATE9)
    X[:N_STATE] = X16
    X[IPPC] = p_pc
    X[IPHPC] = phi_pc
    return X


@njit(cache=True)
def T_pc9_t(th, ps, ph):
    """Rz(psi) Ry(theta) Rx(phi) as a row-major 9-tuple (Sigma_p -> Sigma_c)."""
    cf, sf = math.cos(ph), math.sin(ph)
    # T8 Rx = T8 (Rx^T)^T
    return m_mt(T_pc_t(th, ps), (1.0, 0.0, 0.0, 0.0, cf, sf, 0.0, -sf, cf))


@njit(cache=True)
def joint_kinematics9(w_c, q_pc, r_pc, p_pc, th, ps, ph, l_c, l_p):
    """:func:`ppg_sitl.model.dynamics.joint_kinematics` for the joint coordinates
    (theta_pc, psi_pc, phi_pc); the same outputs with three columns in ``dr`` and ``dw``.

    The joint axes in Sigma_c are g_psi = Z_c, g_theta = Rz Y, g_phi = Rz Ry X; the
    relative angular velocity is w_rel = sum g_j q_j_dot, the payload direction
    n = T_pc Z_p, r_pc = l_c Z_c + l_p n.
    """
    T = T_pc9_t(th, ps, ph)
    st, ct = math.sin(th), math.cos(th)
    sp, cp = math.sin(ps), math.cos(ps)
    g_ps = (0.0, 0.0, 1.0)
    g_th = (-sp, cp, 0.0)
    g_ph = (ct * cp, ct * sp, -st)
    w_rel = v_add(v_add(v_scale(r_pc, g_ps), v_scale(q_pc, g_th)), v_scale(p_pc, g_ph))
    # rates of the moving axes: g_theta turns with psi, g_phi with psi and theta
    gd_th = v_cross(v_scale(r_pc, g_ps), g_th)
    gd_ph = v_cross(v_add(v_scale(r_pc, g_ps), v_scale(q_pc, g_th)), g_ph)
    gdot = v_add(v_scale(q_pc, gd_th), v_scale(p_pc, gd_ph))
    n = m_col(T, 2)
    r = v_add((0.0, 0.0, l_c), v_scale(l_p, n))
    r_dot = v_scale(l_p, v_cross(w_rel, n))
    a_vp = v_scale(l_p, v_add(v_cross(gdot, n), v_cross(w_rel, v_cross(w_rel, n))))
    w_p = mt_v(T, v_add(w_c, w_rel))
    Om_p1 = mt_v(T, v_add(v_cross(w_c, w_rel), gdot))
    dr = (v_scale(l_p, v_cross(g_th, n)), v_scale(l_p, v_cross(g_ps, n)),
          v_scale(l_p, v_cross(g_ph, n)))
    dw = (mt_v(T, g_th), mt_v(T, g_ps), mt_v(T, g_ph))
    return T, r, r_dot, a_vp, w_p, Om_p1, dr, dw


@njit(cache=True)
def _jk9(X, P):
    return joint_kinematics9(v3(X, IP), X[IQPC], X[IRPC], X[IPPC], X[ITHPC], X[IPSPC], X[IPHPC],
                             P[k.L_C], P[k.L_P])


@njit(cache=True)
def assemble9_into(X, P, B, jk, A, lock_roll):
    """The 15 x 16 augmented system [E | F] in the nine accelerations and the joint loads."""
    T = jk[0]
    dw = jk[7]
    l_c = P[k.L_C]
    l_p = P[k.L_P]
    c = 6 + N_JOINT9
    A[:, :] = 0.0
    for i in range(12):
        for j in range(c):
            A[i, j] = B[i, j]
        A[i, N_UNK] = B[i, c]
    for i in range(3):
        A[i, 9 + i] = -1.0          # payload force: + F
        A[3 + i, 9 + i] = 1.0       # canopy force: - F
        A[6 + i, 12 + i] = -1.0     # payload moment: + M
        for m in range(3):
            A[9 + i, 12 + m] = T[3 * i + m]   # canopy moment: - T M
    # payload moment of F at O_m (l_p above the CG along Z_p): l_p Jx T^T F
    for m in range(3):
        A[6, 9 + m] = -l_p * T[3 * m + 1]
        A[7, 9 + m] = l_p * T[3 * m + 0]
    # canopy moment of -F at O_m (l_c below the CG along Z_c): l_c Jx F
    A[9, 10] = -l_c
    A[10, 9] = l_c
    # joint laws
    for m in range(3):
        A[12, 12 + m] = dw[0][m]
        A[13, 12 + m] = dw[1][m]
        A[14, 12 + m] = dw[2][m]
    A[12, N_UNK] = -(P[k.K_M] * X[ITHPC] + P[k.C_M] * X[IQPC])
    A[13, 11] = -P[k.K_YAW] * X[IPSPC]
    A[13, N_UNK] = -P[k.C_YAW] * X[IRPC]
    if lock_roll:
        for m in range(N_UNK + 1):
            A[14, m] = 0.0
        A[14, 8] = 1.0
    else:
        A[14, N_UNK] = -(P[K_ROLL] * X[IPHPC] + P[C_ROLL] * X[IPPC])


@njit(cache=True)
def derivatives9_into(X, u, env, P, extra, Xd, B, A, lock_roll=False):
    """X_dot (18) of the 9-DOF model into caller-owned arrays; B (12 x 10), A (15 x 16) are work.

    On return A[9:12, 15] holds F (the line force on the payload at O_m, Sigma_c) and
    A[12:15, 15] the internal joint moment M on the payload (Sigma_p).
    """
    B[:, :] = 0.0
    jk = _jk9(X, P)
    body_rows(X, u, env, P, extra, jk, B)
    assemble9_into(X, P, B, jk, A, lock_roll)
    _solve_aug(A)
    for i in range(6):
        Xd[i] = A[i, N_UNK]
    Xd[IQPC] = A[6, N_UNK]
    Xd[IRPC] = A[7, N_UNK]
    Xd[IPPC] = A[8, N_UNK]
    Xd[ITHPC] = X[IQPC]
    Xd[IPSPC] = X[IRPC]
    Xd[IPHPC] = X[IPPC]
    er = euler_rates_t(X[IPHI], X[ITHE], X[IP], X[IQ], X[IR])
    Xd[IPHI] = er[0]
    Xd[ITHE] = er[1]
    Xd[IPSI] = er[2]
    C_cn = C_bn_t(X[IPHI], X[ITHE], X[IPSI])
    _put_vec(Xd, IN, mt_v(C_cn, v3(X, 0)))
    return Xd



@njit(cache=True)
def work9():
    """Scratch arrays of :func:`rk4_step9_into`: K (4 x 18), stage state, B (12 x 10), A (15 x 16)."""
    return (np.empty((4, N_STATE9)), np.empty(N_STATE9), np.empty((12, 10)),
            np.empty((N_UNK, N_UNK + 1)))


@njit(cache=True)
def derivatives9(X, u, env, P, extra, lock_roll=False):
    """X_dot of the 18-entry state."""
    return derivatives9_into(X, u, env, P, extra, np.empty(N_STATE9), np.empty((12, 10)),
                             np.empty((N_UNK, N_UNK + 1)), lock_roll)


@njit(cache=True)
def joint_loads9(X, u, env, P, extra):
    """(F, M): the line force on the payload at O_m (Sigma_c) and the internal joint moment on
    the payload (Sigma_p) at state X."""
    A = np.empty((N_UNK, N_UNK + 1))
    derivatives9_into(X, u, env, P, extra, np.empty(N_STATE9), np.empty((12, 10)), A, False)
    return A[9:12, N_UNK].copy(), A[12:15, N_UNK].copy()


@njit(cache=True)
def rk4_step9_into(X, u, env, P, extra, h, out, work):
    """One classic RK4 step of the 9-DOF model (the scheme of :mod:`ppg_sitl.model.integrate`)."""
    K, Xs, B, A = work
    n = X.shape[0]
    derivatives9_into(X, u, env, P, extra, K[0], B, A, False)
    for i in range(n):
        Xs[i] = X[i] + 0.5 * h * K[0, i]
    derivatives9_into(Xs, u, env, P, extra, K[1], B, A, False)
    for i in range(n):
        Xs[i] = X[i] + 0.5 * h * K[1, i]
    derivatives9_into(Xs, u, env, P, extra, K[2], B, A, False)
    for i in range(n):
        Xs[i] = X[i] + h * K[2, i]
    derivatives9_into(Xs, u, env, P, extra, K[3], B, A, False)
    c = h / 6.0
    for i in range(n):
        out[i] = X[i] + c * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
    return out


@njit(cache=True)
def rk4_run9(X0, U, env, P, extra, h, n_steps):
    """n_steps RK4 steps, U (n_steps, 3) or (1, 3) held. Returns the (n_steps + 1, 18) trajectory."""
    out = np.empty((n_steps + 1, N_STATE9))
    out[0] = X0
    work = work9()
    held = U.shape[0] == 1
    for i in range(n_steps):
        u = U[0] if held else U[i]
        rk4_step9_into(out[i], u, env, P, extra, h, out[i + 1], work)
    return out


# --- what the payload's sensors see -----------------------------------------------------


@njit(cache=True)
def payload_kinematics9_t(X, P):
    """(r_ned, v_p_ned, C_pn, omega_p, C_cn) of the 9-DOF state (as
    :func:`ppg_sitl.model.payload.payload_kinematics_t`), tuples."""
    T, r, r_dot, _, w_p, _, _, _ = _jk9(X, P)
    w_c = v3(X, IP)
    V_pc = v_add(v_add(v3(X, 0), v_cross(w_c, r)), r_dot)
    C_cn = C_bn_t(X[IPHI], X[ITHE], X[IPSI])
    C_pn = mt_m(T, C_cn)
    return mt_v(C_cn, r), mt_v(C_cn, V_pc), C_pn, w_p, C_cn


ACC_STEP9 = 1e-4


@njit(cache=True)
def payload_outputs9(X, u, env, P, extra, o):
    """Sensor channels of the 9-DOF state into ``o`` in the layout of the ident replay kernel
    (gyro 3, specific force 3, payload Euler 3, payload position NED 3, velocity NED 3,
    canopy airspeed 1)."""
    Xd = derivatives9(X, u, env, P, extra, False)
    Xs = np.empty(X.shape[0])
    for i in range(X.shape[0]):
        Xs[i] = X[i] + ACC_STEP9 * Xd[i]
    vp1 = payload_kinematics9_t(Xs, P)[1]
    for i in range(X.shape[0]):
        Xs[i] = X[i] - ACC_STEP9 * Xd[i]
    vm1 = payload_kinematics9_t(Xs, P)[1]
    r_ned, v_ned, C_pn, w_p, C_cn = payload_kinematics9_t(X, P)
    a = ((vp1[0] - vm1[0]) / (2 * ACC_STEP9), (vp1[1] - vm1[1]) / (2 * ACC_STEP9),
         (vp1[2] - vm1[2]) / (2 * ACC_STEP9) - P[k.GRAV])
    f = (C_pn[0] * a[0] + C_pn[1] * a[1] + C_pn[2] * a[2],
         C_pn[3] * a[0] + C_pn[4] * a[1] + C_pn[5] * a[2],
         C_pn[6] * a[0] + C_pn[7] * a[1] + C_pn[8] * a[2])
    sensor_channels_into(X, w_p, f, euler_from_C_bn_t(C_pn), r_ned, v_ned, C_cn, env, o)
