"""Per-body force and moment balances of the two-body model (eqs. 5, 7, 13, 21, 28).

Two independent checks of the elimination of the joint forces that leads to
E(x) x_dot = F(x, u) (eq. 35):

1. at random states, inputs, winds and extra loads, the joint forces
   recovered by :func:`ppg_sitl.model.dynamics.tensions` close the separate body
   balances that do not hold by the way they were recovered (TENSION_CHECKS:
   payload force eq. 5, payload moment about Y_p of eq. 13, canopy moment
   eq. 21, relative-yaw law eq. 28);
2. along an RK4 trajectory, the payload's inertial acceleration and angular
   acceleration obtained by *numerically differentiating* the payload
   velocity and rate (computed here from the state with our own kinematics,
   eqs. 1, 3, 15 and a 3-2-1 DCM) satisfy Newton's and Euler's laws for the
   payload alone with the recovered joint forces.  Nothing of the model's
   acceleration terms (eqs. 4, 16) is used for this.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ppg_sitl.model import packing as pk
from ppg_sitl.model.dynamics import N_EXTRA, derivatives, tensions
from ppg_sitl.model.integrate import rk4_run
from tests.reference_kinematics import dcm_nc, t_pc

G = 9.80665

#: The 13 residuals of tensions() (eq. 5 payload force [0:3], eq. 7 canopy force [3:6], eq. 13
#: payload moment [6:9], eq. 21 canopy moment [9:12], eq. 28 relative yaw [12]) and which of them
#: are zero by construction, so that a test does not count them as checks:
#: * [3:6]: tensions() defines the canopy's joint force F_cT as the canopy force balance's
#:   left-hand side (dynamics.py, ``F_cT = lhs[3:6]``): that residual is lhs - lhs;
#: * [6] and [8]: the differential line force F_pdf (X_p and Z_p components) is solved from the
#:   payload moment balance's X_p and Z_p components, so those two cancel.
#: What is left is independent of how the forces were recovered:
#: * [0:3] the payload force balance: the payload's joint force is the canopy's mirrored through
#:   T_pc (F_pT = -F_cT, Newton's third law at the joints), so this checks that the payload and
#:   canopy force rows of E x_dot = F sum to the joint-free system balance;
#: * [7] the payload moment about Y_p: the differential forces (at +-b_p/2 along Y_p) have no
#:   Y_p moment, so the collective force alone must balance it;
#: * [9:12] the canopy moment, with the same forces at the canopy's ends of the lines;
#: * [12] the relative-yaw law (eq. 28) against the canopy's Z_c joint moment.
TENSION_BY_CONSTRUCTION = (3, 4, 5, 6, 8)
TENSION_CHECKS = (0, 1, 2, 7, 9, 10, 11, 12)


# --- our own kinematics (eqs. 1, 3, 15; rotations in reference_kinematics.py) ---
def payload_velocity_ned(X, l_c, l_p):
    """Inertial velocity of the payload CG in NED, from eq. (1) and (3) differentiated here."""
    th, ps, q_pc, r_pc = X[8], X[9], X[6], X[7]
    T = t_pc(th, ps)
    r = T @ np.array([0.0, 0.0, l_p]) + np.array([0.0, 0.0, l_c])
    # d/dt (T [0 0 l_p]) in Sigma_c, by differentiating T by hand
    dT_dth = t_pc(th + math.pi / 2, ps) @ np.diag([1.0, 0.0, 1.0])  # Rz dRy/dth
    dRz = np.array([[-math.sin(ps), -math.cos(ps), 0], [math.cos(ps), -math.sin(ps), 0], [0, 0, 0]])
    c, s = math.cos(th), math.sin(th)
    Ry = np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])
    dT_dps = dRz @ Ry
    r_dot = (dT_dth * q_pc + dT_dps * r_pc) @ np.array([0.0, 0.0, l_p])
    V_pc = X[0:3] + np.cross(X[3:6], r) + r_dot
    return dcm_nc(X[10], X[11], X[12]) @ V_pc


def payload_rate(X):
    """omega_p in Sigma_p (eq. 15): omega_c plus the relative rates r_pc about Z_c and q_pc about Y_p."""
    T = t_pc(X[8], X[9])
    return T.T @ (X[3:6] + np.array([0.0, 0.0, X[7]])) + np.array([0.0, X[6], 0.0])


def random_case(rng, glide):
    X = glide.X.copy()
    X[0:3] += rng.normal(0, [1.5, 1.5, 1.0])
    X[3:6] = rng.normal(0, 0.4, 3)
    X[6:8] = rng.normal(0, 0.6, 2)
    X[8] += rng.normal(0, 0.3)
    X[9] = rng.normal(0, 0.3)
    X[10:13] = rng.normal(0, [0.3, 0.2, 1.0])
    X[13:16] = rng.normal(0, 100, 3)
    u = np.array([rng.uniform(0, 300), rng.uniform(0, 0.25), rng.uniform(0, 0.25)])
    env = np.array([rng.uniform(0.9, 1.3), *rng.normal(0, 3, 3), *rng.normal(0, 1, 3)])
    return X, u, env


@pytest.mark.slow
def test_tension_residuals_random_states(model, glide):
    """The independent body balances (TENSION_CHECKS) close with the recovered joint forces."""
    rng = np.random.default_rng(1234)
    worst = 0.0
    for i in range(60):
        X, u, env = random_case(rng, glide)
        extra = rng.normal(0, 20, N_EXTRA) if i % 2 else np.zeros(N_EXTRA)
        Xd = derivatives(X, u, env, model.P, extra)
        F_R, F_L, res = tensions(X, Xd, u, env, model.P, extra)
        scale = model.P[pk.M_P] * G  # ~ 900 N; moments have the same order in N m
        assert np.all(np.isfinite(res))
        worst = max(worst, float(np.max(np.abs(res[list(TENSION_CHECKS)]))) / scale)
        # the lines carry the payload: positive tension roughly along -Z_p
        assert (F_R + F_L)[2] < 0
    print(f"max balance residual / (m_p g): {worst:.2e}")
    assert worst < 1e-10


def test_tension_residuals_model_api(model, glide):
    X = glide.X.copy()
    X[3:10] = [0.1, -0.2, 0.15, 0.3, -0.4, -0.05, 0.2]
    X[10] = 0.2
    F_R, F_L, res = model.tensions(X, [120.0, 0.02, 0.15], model.env(300.0, (2.0, -3.0, 0.5)))
    assert np.max(np.abs(res[list(TENSION_CHECKS)])) < 1e-9 * model.P[pk.M_P] * G
    # steady glide: total line force balances payload weight and drag, ~ m_p g
    F_R, F_L, res = model.tensions(glide.X, glide.u, model.env(0.0))
    F = F_R + F_L
    assert F[2] < 0
    tot = np.linalg.norm(F)
    # weight minus drag component: within 10 % of m_p g
    assert abs(tot - model.P[pk.M_P] * G) < 0.1 * model.P[pk.M_P] * G
    # symmetric glide: both lines pull equally
    np.testing.assert_allclose(F_R, F_L, rtol=1e-9, atol=1e-9)


def test_tension_checks_fail_for_a_wrong_derivative(model, glide):
    """The TENSION_CHECKS slots detect an x_dot that is not the model's; the by-construction
    slots stay zero whatever x_dot is (which is why they are not checks)."""
    rng = np.random.default_rng(7)
    X, u, env = random_case(rng, glide)
    extra = np.zeros(N_EXTRA)
    Xd = derivatives(X, u, env, model.P, extra)
    scale = model.P[pk.M_P] * G
    for j in range(8):  # each acceleration in turn, wrong by 0.5 (m/s^2 or rad/s^2)
        bad = Xd.copy()
        bad[j] += 0.5
        _, _, res = tensions(X, bad, u, env, model.P, extra)
        assert np.max(np.abs(res[list(TENSION_BY_CONSTRUCTION)])) < 1e-9 * scale, j
        assert np.max(np.abs(res[list(TENSION_CHECKS)])) > 1e-3 * scale, (j, res)


def _five_point(y, h):
    """4th-order central derivative of samples y (axis 0) at interior points 2..n-3."""
    return (y[:-4] - 8 * y[1:-3] + 8 * y[3:-1] - y[4:]) / (12 * h)


@pytest.mark.slow
def test_payload_newton_euler_along_trajectory(model, glide):
    """m_p a_p = m_p g + F_pA + F_pth + F_pT and J_p w_p_dot + w_p x J_p w_p = M_pT + M_pdmp."""
    P = model.P
    l_c, l_p, b_p = P[pk.L_C], P[pk.L_P], P[pk.B_P]
    m_p = P[pk.M_P]
    J_p = P[pk.J_P:pk.J_P + 9].reshape(3, 3)
    cds = P[pk.CDS_P]
    k_m, c_m = P[pk.K_M], P[pk.C_M]
    X0 = glide.X.copy()
    X0[3:6] = [0.15, -0.1, 0.2]     # canopy rates
    X0[6:8] = [0.5, -0.6]           # relative pitch and yaw rates
    X0[8] += 0.15                   # relative pitch offset
    X0[9] = 0.12                    # relative yaw
    X0[10] = 0.1                    # roll
    u = np.array([150.0, 0.04, 0.15])
    wind = np.array([2.0, -1.0, 0.3])    # constant wind (NED)
    env = model.env(200.0, wind)
    rho = env[0]
    h = 1.0 / 4000.0
    n = 8000                             # 2 s
    traj = rk4_run(X0, u.reshape(1, 3), env, P, model.extra, h, n)
    assert np.all(np.isfinite(traj))
    Vp = np.array([payload_velocity_ned(X, l_c, l_p) for X in traj])
    wp = np.array([payload_rate(X) for X in traj])
    ap = _five_point(Vp, h)
    wpd = _five_point(wp, h)
    r_R = np.array([0.0, 0.5 * b_p, -l_p])
    r_L = np.array([0.0, -0.5 * b_p, -l_p])
    f_err, m_err = 0.0, 0.0
    f_scale = m_p * G
    m_scale = 0.0
    for j in range(0, len(ap), 97):
        X = traj[j + 2]
        C_nc = dcm_nc(X[10], X[11], X[12])
        T = t_pc(X[8], X[9])
        C_np = C_nc @ T
        F_R, F_L, res = model.tensions(X, u, env)
        v_rel = Vp[j + 2] - wind
        F_pA = -0.5 * rho * cds * np.linalg.norm(v_rel) * v_rel
        F_th = u[0] * C_np[:, 0]
        F_T = C_np @ (F_R + F_L)
        lhs = m_p * ap[j]
        rhs = m_p * np.array([0.0, 0.0, G]) + F_pA + F_th + F_T
        f_err = max(f_err, float(np.linalg.norm(lhs - rhs)))
        w = wp[j + 2]
        M_T = np.cross(r_R, F_R) + np.cross(r_L, F_L)
        M_dmp = np.array([0.0, -(k_m * X[8] + c_m * X[6]), 0.0])
        lhs_m = J_p @ wpd[j] + np.cross(w, J_p @ w)
        rhs_m = M_T + M_dmp
        m_err = max(m_err, float(np.linalg.norm(lhs_m - rhs_m)))
        m_scale = max(m_scale, float(np.linalg.norm(M_T)), float(np.linalg.norm(J_p @ wpd[j])))
    print(f"payload Newton residual {f_err:.3e} N (m_p g = {f_scale:.0f} N); "
          f"Euler residual {m_err:.3e} N m (moment scale {m_scale:.1f} N m)")
    assert f_err < 1e-6 * f_scale
    assert m_scale > 1.0          # the test case really has joint moments
    assert m_err < 1e-6 * max(m_scale, 1.0) + 1e-6
