"""Trim (eq. 37), linearisation (eq. 38-40) and the state transformation T (eq. 48-54).

* glide, level and turn trims have a ~0 residual of all eight dynamic rows;
  level flight at 8 m/s needs about the 200 N the paper reports (section 4.3);
* at the symmetric trim the linear model separates exactly into the
  longitudinal and lateral-directional blocks, and its kinematic rows are
  the linearised Euler-angle kinematics;
* T of eq. (53) agrees with an independent construction from eqs. (48)-(52)
  (K_pc1..K_pc4 of eqs. 42, 43, 46, 49 written out here);
* the payload-state model (A_p, B_p) of eq. (54) is the linearisation of the
  payload-state dynamics d/dt x_p(x_c(t)), differentiated here from the
  non-linear model and the exact map x_c -> x_p (not from A_c, B_c or T);
* an airspeed beyond the unbraked speed has no level trim (TrimError).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ppg_sitl.analysis.linear import (
    LAT_IDX,
    LONG_IDX,
    coupling_norm,
    linearise,
    payload_model,
    split,
    state_transform,
)
from ppg_sitl.analysis.trim import TrimError, trim_level, trim_turn
from ppg_sitl.model import packing as pk
from ppg_sitl.model.model import paper_to_physical, physical_to_paper

PAPER_LEVEL_THRUST_N = 200.0   # section 4.3: "thrust converges to approximately 200 N" at 8 m/s


@pytest.fixture(scope="module")
def lin(model, glide):
    return linearise(model, glide.X, glide.u)


def _dyn_residual(model, tr):
    return float(np.max(np.abs(model.xdot(tr.X, tr.u, model.env(tr.alt_msl_m))[0:8])))


def test_glide_trim(model, glide):
    assert _dyn_residual(model, glide) < 1e-9
    assert glide.thrust_N == 0 and glide.brake_left == 0 and glide.brake_right == 0
    # a glide descends, at a plausible paraglider glide ratio (4 to 8)
    assert glide.gamma_deg < 0 and glide.sink_m_s > 0
    assert 4.0 < 1.0 / math.tan(math.radians(-glide.gamma_deg)) < 8.0
    # the flight path angle is pitch minus angle of attack (wings level, no wind)
    assert glide.gamma_deg == pytest.approx(glide.theta_c_deg - glide.alpha_deg, abs=1e-9)


def test_level_trim_8ms_paper_thrust(model):
    tr = trim_level(model, 8.0)
    print(f"level flight at 8 m/s: thrust {tr.thrust_N:.1f} N, brake {tr.brake_left:.4f}, "
          f"alpha {tr.alpha_deg:.2f} deg")
    assert _dyn_residual(model, tr) < 1e-9
    Xd = model.xdot(tr.X, tr.u, model.env(0.0))
    assert abs(Xd[15]) < 1e-8        # level: no climb or sink
    assert tr.airspeed_m_s == pytest.approx(8.0)
    assert tr.brake_left == tr.brake_right >= 0
    assert abs(tr.thrust_N - PAPER_LEVEL_THRUST_N) < 0.15 * PAPER_LEVEL_THRUST_N


def test_level_trim_slower_needs_more_brake(model):
    """Brakes slow the canopy: powered level flight at a lower airspeed needs more brake."""
    fast, slow = trim_level(model, 8.0), trim_level(model, 7.0)
    assert slow.brake_left > fast.brake_left >= 0
    assert slow.alpha_deg > fast.alpha_deg
    for tr in (fast, slow):
        assert _dyn_residual(model, tr) < 1e-9


def test_turn_trim(model):
    tr = trim_turn(model, 0.1)
    assert _dyn_residual(model, tr) < 1e-9
    assert tr.turn_rate_deg_s > 1.0 and tr.phi_c_deg > 0      # right brake: right turn, right bank
    left = trim_turn(model, -0.1)
    assert left.turn_rate_deg_s == pytest.approx(-tr.turn_rate_deg_s, rel=1e-6)
    assert left.phi_c_deg == pytest.approx(-tr.phi_c_deg, rel=1e-6)
    # steady turn kinematics: omega_c = psi_dot * (third row of the NED->canopy DCM)
    X = tr.X
    psid = math.radians(tr.turn_rate_deg_s)
    phi, the = X[10], X[11]
    np.testing.assert_allclose(X[3:6], psid * np.array([-math.sin(the), math.sin(phi) * math.cos(the),
                                                        math.cos(phi) * math.cos(the)]), atol=1e-12)


def test_trim_error_above_unbraked_speed(model):
    with pytest.raises(TrimError):
        trim_level(model, 14.0)
    with pytest.raises(TrimError):
        trim_level(model, float("nan"))


def test_longitudinal_lateral_decoupled(lin):
    A, B = lin
    c = coupling_norm(A, B)
    print(f"longitudinal-lateral coupling at the symmetric trim: {c:.1e}")
    assert c < 1e-8
    # and the blocks are not trivially zero
    assert np.max(np.abs(A[np.ix_(LONG_IDX, LONG_IDX)])) > 1.0
    assert np.max(np.abs(A[np.ix_(LAT_IDX, LAT_IDX)])) > 1.0


def test_kinematic_rows(lin, glide):
    A, B = lin
    lon, lat = split(A, B)
    th = glide.X[11]
    # theta_c_dot = q cos(phi) - r sin(phi) -> [0 0 1 0 0 0] at phi = 0
    np.testing.assert_allclose(lon.A[lon.states.index("theta_c")], [0, 0, 1, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(lon.A[lon.states.index("theta_pc")], [0, 0, 0, 0, 1, 0], atol=1e-9)
    # phi_dot = p + (q sin phi + r cos phi) tan theta
    row = np.zeros(7)
    row[1], row[2] = 1.0, math.tan(th)
    np.testing.assert_allclose(lat.A[lat.states.index("phi_c")], row, atol=1e-9)
    # psi_dot = (q sin phi + r cos phi) / cos theta
    row = np.zeros(7)
    row[2] = 1.0 / math.cos(th)
    np.testing.assert_allclose(lat.A[lat.states.index("psi_c")], row, atol=1e-9)
    row = np.zeros(7)
    row[4] = 1.0
    np.testing.assert_allclose(lat.A[lat.states.index("psi_pc")], row, atol=1e-9)
    # heading does not feed back anywhere (a zero column: the zero eigenvalue of Table 1)
    np.testing.assert_allclose(A[:, 12], 0.0, atol=1e-9)
    # inputs do not drive kinematics
    np.testing.assert_allclose(B[8:13], 0.0, atol=1e-12)


def independent_T(X, l_c, l_p):
    """T of eq. (53) from eqs. (48)-(52) at a symmetric trim (psi_pc = phi_c = 0, rates 0)."""
    th_pc, ps = X[8], X[9]
    th_c = X[11]
    assert ps == 0 and X[10] == 0 and np.all(X[3:8] == 0)
    s, c = math.sin(th_pc), math.cos(th_pc)
    sp, cp = math.sin(ps), math.cos(ps)
    Tpc = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1.0]]) @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    K1 = np.array([[0, l_p * c + l_c, -l_p * s * sp],                       # eq. (42)
                   [-(l_p * c + l_c), 0, l_p * s * cp],
                   [l_p * s * sp, -l_p * s * cp, 0]])
    K2 = l_p * np.array([[c * cp, -s * sp], [c * sp, s * cp], [-s, 0]])    # eq. (43), sin psi_pc
    K3 = np.array([[-sp, 0], [cp, 0], [0, 1.0]])                           # eq. (46)
    V_p = Tpc.T @ X[0:3]
    Vp = float(np.linalg.norm(V_p))
    a_p = math.atan2(V_p[2], V_p[0])
    K4 = Vp * np.array([[math.sin(a_p - th_pc), 0], [0, math.cos(a_p - th_pc)],
                        [-math.cos(a_p - th_pc), 0]])                      # eq. (49)
    T = np.zeros((13, 13))
    # eq. (48): dV_c + K1 dw_c + K2 dw_pc = T_pc dV_p + K4 [dth_pc, dps_pc]
    T[0:3, 0:3] = Tpc.T
    T[0:3, 3:6] = Tpc.T @ K1
    T[0:3, 6:8] = Tpc.T @ K2
    T[0:3, 8:10] = -Tpc.T @ K4
    # eq. (50): dw_c = T_pc dw_p - K3 dw_pc
    T[3:6, 3:6] = Tpc.T
    T[3:6, 6:8] = Tpc.T @ K3
    for i in range(6, 10):
        T[i, i] = 1.0
    th_p = th_c + th_pc
    # eq. (51), (52)
    T[11, 11] = T[11, 8] = 1.0
    T[10, 10] = math.cos(th_c) / math.cos(th_p)
    T[10, 9] = math.sin(th_c) / math.cos(th_p)
    T[12, 10] = math.sin(th_pc) / math.cos(th_p)
    T[12, 9] = math.cos(th_pc) / math.cos(th_p)
    T[12, 12] = 1.0
    return T


def test_state_transform_matches_eqs_48_52(model, glide):
    T = state_transform(model, glide.X)
    Ti = independent_T(glide.X, model.P[pk.L_C], model.P[pk.L_P])
    err = float(np.max(np.abs(T - Ti)))
    print(f"max |T - T(eqs. 48-52)| = {err:.1e}")
    assert err < 1e-6


def test_state_transform_is_first_order_map(model, glide):
    """T maps small canopy-state perturbations to payload-state perturbations of the exact map."""
    from ppg_sitl.analysis.linear import canopy_to_payload

    l_c, l_p = model.P[pk.L_C], model.P[pk.L_P]
    T = state_transform(model, glide.X)
    rng = np.random.default_rng(3)
    x0 = glide.X[0:13]
    for _ in range(5):
        d = rng.normal(0, 1e-4, 13)
        dx_p = 0.5 * (canopy_to_payload(x0 + d, l_c, l_p) - canopy_to_payload(x0 - d, l_c, l_p))
        np.testing.assert_allclose(dx_p, T @ d, atol=1e-10)


#: payload_model against the finite-difference payload-state dynamics: per row, max |difference|
#: <= PAYLOAD_ROW_RTOL * max |row| (rows of zeros: absolute, scaled to the matrix).  Measured
#: here: A_p <= 3e-8, B_p <= 5.4e-7 (nested central differences); T^-1 A T instead of T A T^-1,
#: or B_c for B_p, are off by 1e-2 .. 1e4.
PAYLOAD_ROW_RTOL = 1e-5


def _payload_fd(model, X0, u_phys, env):
    """(A_p, B_p) by central differences of x_p_dot(x_c, u) = d/dt canopy_to_payload(x_c(t)).

    The time derivative along the model's flow is itself a central difference of the exact map
    over a 1 ms step of x_c_dot; at an equilibrium (x_c_dot = 0) the Jacobian of x_p_dot with
    respect to x_c is d x_p/d x_c . A_c, so A_p = (d x_p_dot / d x_c) (d x_p / d x_c)^-1, the
    second factor differenced here too."""
    from ppg_sitl.analysis.linear import canopy_to_payload, central_jacobian

    l_c, l_p = model.P[pk.L_C], model.P[pk.L_P]
    angles = (10, 11, 12)

    def g(xc):
        return canopy_to_payload(xc, l_c, l_p)

    def xp_dot(xc, up, h=1e-3):
        X = X0.copy()
        X[0:13] = xc
        f = model.xdot(X, paper_to_physical(up), env)[0:13]
        d = g(xc + h * f) - g(xc - h * f)
        for i in angles:
            d[i] = (d[i] + math.pi) % (2 * math.pi) - math.pi
        return d / (2 * h)

    x0, up0 = X0[0:13], physical_to_paper(u_phys)
    M = central_jacobian(lambda xc: xp_dot(xc, up0), x0, [1e-5 * max(1.0, abs(v)) for v in x0])
    Tfd = central_jacobian(g, x0, [1e-6] * 13, wrap=angles)
    B = central_jacobian(lambda up: xp_dot(x0, up), up0, [1e-5 * max(1.0, abs(v)) for v in up0])
    return M @ np.linalg.inv(Tfd), B


def _rows_close(got, want, rtol):
    floor = 1e-9 * float(np.max(np.abs(want)))
    for i in range(want.shape[0]):
        err = float(np.max(np.abs(got[i] - want[i])))
        assert err <= rtol * max(float(np.max(np.abs(want[i]))), floor), (i, err, got[i], want[i])


def test_payload_model_is_the_linearised_payload_state_dynamics(model, glide, lin):
    A, B = lin
    T = state_transform(model, glide.X)
    Ap, Bp = payload_model(A, B, T)
    Ap_fd, Bp_fd = _payload_fd(model, glide.X, glide.u, model.env(0.0))
    _rows_close(Ap, Ap_fd, PAYLOAD_ROW_RTOL)
    _rows_close(Bp, Bp_fd, PAYLOAD_ROW_RTOL)
    # the check tells the transformation's order and the input matrix's transformation apart
    Ti = np.linalg.inv(T)
    with pytest.raises(AssertionError):
        _rows_close(Ti @ A @ T, Ap_fd, PAYLOAD_ROW_RTOL)
    with pytest.raises(AssertionError):
        _rows_close(B, Bp_fd, PAYLOAD_ROW_RTOL)
    # the payload-state model separates too: T is block diagonal in the same partition
    assert coupling_norm(T, np.zeros((13, 3))) < 1e-9
    assert coupling_norm(Ap, Bp) < 1e-6
    # theta_p = theta_c + theta_pc, so a canopy pitch perturbation moves theta_p one to one
    assert T[11, 11] == pytest.approx(1.0) and T[11, 8] == pytest.approx(1.0)
