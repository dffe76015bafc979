"""Invariants of the non-linear model: conservation laws and lateral symmetry.

Conservation laws of the unforced two-body model with apparent mass:

A vehicle built from the default with every aerodynamic coefficient, the
payload drag, the joint springs and dampers (k, c, k_m, c_m) and the thrust
set to zero, in still air, but with the (diagonal, symmetric) apparent mass
and the enclosed air mass A00 kept, is a conservative system of two rigid
bodies, a frictionless joint and the Kirchhoff fluid.  Its energy

    E = 1/2 (m_c + A00) |V_c|^2 + 1/2 w_c' J_c w_c + 1/2 nu' A_AM nu
        + 1/2 m_p |V_p|^2 + 1/2 w_p' J_p w_p + g (m_c h_c + m_p h_p),

nu = [V_c; w_c], h = height (gravity acts on m_c and m_p only: A00 and the
apparent mass carry no weight), is constant, and the total impulse of canopy,
enclosed air, apparent mass and payload in NED changes only by the weight:
horizontal components constant, vertical rate (m_c + m_p) g.  The kinetic
terms are computed here from the state with our own kinematics (eq. 1, 3, 15).

Symmetry: symmetric inputs (thrust, equal brakes) from the symmetric glide keep
every lateral state exactly zero; a right brake turns right, a left brake left,
with mirror-image responses.
"""

from __future__ import annotations

import numpy as np
import pytest

from ppg_sitl.config.schema import to_mapping
from ppg_sitl.config.vehicle import load_vehicle, vehicle_from_mapping
from ppg_sitl.model import packing as pk
from ppg_sitl.model.integrate import rk4_run
from ppg_sitl.model.model import Model
from tests.reference_kinematics import dcm_nc, t_pc

G = 9.80665
RHO = 1.225


@pytest.fixture(scope="module")
def conservative():
    d = to_mapping(load_vehicle("default"))
    for key in d["aerodynamics"]:
        if key.startswith("C_") or key == "payload_drag_area_m2":
            d["aerodynamics"][key] = 0.0
    for key in ("k", "c", "k_m", "c_m"):
        d["joints"][key] = 0.0
    assert d["apparent_mass"]["model"] == "lissaman_brown"
    assert d["mass"]["enclosed_air_volume_m3"] > 0
    model = Model(vehicle_from_mapping(d, source="conservative"))
    A = model.P[pk.A_AM:pk.A_AM + 36].reshape(6, 6)
    assert np.all(np.diag(A) > 0) and np.allclose(A, np.diag(np.diag(A)))
    return model


def invariants(P, X, rho=RHO):
    """(kinetic energy, potential energy, total NED impulse) of state X."""
    A = P[pk.A_AM:pk.A_AM + 36].reshape(6, 6) * rho / pk.RHO0
    m_c, m_p, A00 = P[pk.M_C], P[pk.M_P], rho * P[pk.V_AIR]
    J_c = P[pk.J_C:pk.J_C + 9].reshape(3, 3)
    J_p = P[pk.J_P:pk.J_P + 9].reshape(3, 3)
    l_c, l_p = P[pk.L_C], P[pk.L_P]
    V_c, w_c = X[0:3], X[3:6]
    q_pc, r_pc, th, ps = X[6:10]
    T = t_pc(th, ps)
    C_nc = dcm_nc(X[10], X[11], X[12])
    r = T @ [0.0, 0.0, l_p] + np.array([0.0, 0.0, l_c])
    h = 1e-6  # r_dot by differentiating r(theta_pc, psi_pc) along the relative rates
    r_dot = ((t_pc(th + h * q_pc, ps + h * r_pc) - t_pc(th - h * q_pc, ps - h * r_pc))
             @ [0.0, 0.0, l_p]) / (2 * h)
    V_p = V_c + np.cross(w_c, r) + r_dot
    w_p = T.T @ (w_c + [0.0, 0.0, r_pc]) + [0.0, q_pc, 0.0]
    nu = X[0:6]
    KE = (0.5 * (m_c + A00) * V_c @ V_c + 0.5 * w_c @ J_c @ w_c + 0.5 * nu @ A @ nu
          + 0.5 * m_p * V_p @ V_p + 0.5 * w_p @ J_p @ w_p)
    z_c = X[15]
    z_p = z_c + (C_nc @ r)[2]
    PE = G * (m_c * (-z_c) + m_p * (-z_p))
    impulse = C_nc @ ((m_c + A00) * V_c + (A @ nu)[0:3]) + m_p * (C_nc @ V_p)
    return KE, PE, impulse


def initial_state():
    X0 = np.zeros(16)
    X0[0:3] = [9.0, 0.5, 2.0]
    X0[3:6] = [0.2, -0.3, 0.25]
    X0[6:8] = [0.4, -0.5]
    X0[8] = -0.2
    X0[9] = 0.15
    X0[10] = 0.1
    X0[11] = 0.05
    return X0


def run(model, rate_hz, duration=20.0):
    env = np.array([RHO, 0, 0, 0, 0, 0, 0.0])
    n = int(round(duration * rate_hz))
    tr = rk4_run(initial_state(), np.zeros((1, 3)), env, model.P, model.extra, 1.0 / rate_hz, n)
    every = int(rate_hz // 10)
    t = np.arange(0, n + 1, every) / rate_hz
    inv = [invariants(model.P, X) for X in tr[::every]]
    KE = np.array([i[0] for i in inv])
    E = np.array([i[0] + i[1] for i in inv])
    imp = np.array([i[2] for i in inv])
    return t, KE, E, imp, tr


def test_energy_conserved(conservative):
    t, KE, E, imp, tr = run(conservative, 400.0)
    assert np.all(np.isfinite(tr))
    # the motion is non-trivial: the relative joints keep moving and KE grows (free fall)
    assert np.ptp(tr[:, 8]) > 0.1 and np.ptp(tr[:, 9]) > 0.1
    drift = float(np.max(np.abs(E - E[0])) / np.max(KE))
    print(f"energy drift over 20 s at 400 Hz: {drift:.2e} of max KE {np.max(KE):.3e} J")
    assert drift < 1e-6
    t2, KE2, E2, _, _ = run(conservative, 800.0)
    drift2 = float(np.max(np.abs(E2 - E2[0])) / np.max(KE2))
    print(f"energy drift over 20 s at 800 Hz: {drift2:.2e}")
    assert drift2 < drift / 8    # an integration error, not a modelling one


def test_impulse_changes_only_by_weight(conservative):
    t, KE, E, imp, tr = run(conservative, 400.0)
    P = conservative.P
    scale = float(np.max(np.linalg.norm(imp, axis=1)))
    horiz = float(np.max(np.abs(imp[:, 0:2] - imp[0, 0:2])))
    expected_z = imp[0, 2] + (P[pk.M_C] + P[pk.M_P]) * G * t
    vert = float(np.max(np.abs(imp[:, 2] - expected_z)))
    print(f"impulse: horizontal drift {horiz:.2e}, vertical error {vert:.2e} (scale {scale:.3e} N s)")
    assert horiz < 1e-6 * scale
    assert vert < 1e-6 * scale


# --- symmetry of the full model ---------------------------------------------------
LAT = [1, 3, 5, 7, 9, 10, 12, 14]       # v, p, r, r_pc, psi_pc, phi, psi, east
LON = [0, 2, 4, 6, 8, 11, 13, 15]       # u, w, q, q_pc, theta_pc, theta, north, down


def _schedule(rate_hz, duration, fn):
    n = int(round(duration * rate_hz))
    return np.array([fn(i / rate_hz) for i in range(n)], float), n


def test_symmetric_inputs_keep_lateral_states_zero():
    from ppg_sitl.analysis.trim import trim_glide

    model = Model.load("default")
    tr = trim_glide(model)
    hz = model.vehicle.simulation.physics_rate_hz

    def u(t):
        thrust = 180.0 if t >= 1.0 else 0.0
        b = 0.12 if 3.0 <= t < 8.0 else (0.05 if t >= 12.0 else 0.0)
        return (thrust, b, b)

    U, n = _schedule(hz, 20.0, u)
    traj = rk4_run(tr.X, U, model.env(500.0), model.P, model.extra, 1.0 / hz, n)
    assert np.all(np.isfinite(traj))
    # the longitudinal motion is excited ...
    assert np.ptp(traj[:, 11]) > np.radians(2) and np.ptp(traj[:, 0]) > 0.2
    # ... the lateral one is not
    lat = float(np.max(np.abs(traj[:, LAT])))
    print(f"max |lateral state| under symmetric inputs: {lat:.1e}")
    assert lat < 1e-12


def _brake_step(model, side):
    from ppg_sitl.analysis.trim import trim_glide

    tr = trim_glide(model)
    hz = model.vehicle.simulation.physics_rate_hz

    def u(t):
        on = 0.1 if t >= 2.0 else 0.0
        return (0.0, on, 0.0) if side == "left" else (0.0, 0.0, on)

    U, n = _schedule(hz, 20.0, u)
    return rk4_run(tr.X, U, model.env(500.0), model.P, model.extra, 1.0 / hz, n)


def test_brakes_turn_their_side_mirror_symmetric():
    model = Model.load("default")
    right = _brake_step(model, "right")
    left = _brake_step(model, "left")
    psi_r, psi_l = np.degrees(right[-1, 12]), np.degrees(left[-1, 12])
    print(f"heading after 18 s of 0.1 brake: right {psi_r:.1f} deg, left {psi_l:.1f} deg")
    assert psi_r > 30.0          # right brake: yaw to the right (heading increases)
    assert psi_l < -30.0
    assert right[-1, 10] > 0     # and bank to the right
    scale = np.max(np.abs(right), axis=0) + 1e-9
    np.testing.assert_allclose(left[:, LAT] / scale[LAT], -right[:, LAT] / scale[LAT], atol=1e-9)
    np.testing.assert_allclose(left[:, LON] / scale[LON], right[:, LON] / scale[LON], atol=1e-9)
