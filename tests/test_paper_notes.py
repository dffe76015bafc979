"""Signs restored from the paper's text extraction (docs/paper-notes.md), each checked
against physics that does not use the term in question."""

from __future__ import annotations

import math

import numpy as np

from ppg_sitl.config.schema import to_mapping
from ppg_sitl.config.vehicle import load_vehicle, vehicle_from_mapping
from ppg_sitl.model import packing as pk
from ppg_sitl.model.dynamics import derivatives
from ppg_sitl.model.integrate import rk4_run
from ppg_sitl.model.model import Model
from tests.test_model_energy import RHO, initial_state, invariants


def test_alpha_dot_lift_enters_with_the_right_sign():
    """eq. (8), (12): F_cA = F_cA0 + A_alphad V_r_dot on the right, so -A_alphad in E_FcI.

    The alpha-dot lift computed by hand from the model's own x_dot and handed in
    as an external canopy force to a model without C_L_alphadot must give the
    same x_dot: only then is the matrix term where and with the sign it should be.
    """
    model = Model.load()
    P = model.P
    assert P[pk.CLAD] > 0.5
    P0 = P.copy()
    P0[pk.CLAD] = 0.0
    rng = np.random.default_rng(7)
    for _ in range(20):
        X = np.zeros(16)
        X[0:3] = [rng.uniform(7, 12), rng.normal(0, 1), rng.uniform(1, 4)]
        X[3:6] = rng.normal(0, 0.3, 3)
        X[6:8] = rng.normal(0, 0.5, 2)
        X[8:12] = rng.normal(0, 0.2, 4)
        u = np.array([rng.uniform(0, 150), rng.uniform(0, 0.4), rng.uniform(0, 0.4)])
        env = model.env(500.0)           # still air: V_r = V_c, V_r_dot = V_c_dot
        Xd = derivatives(X, u, env, P, model.extra)
        ur, vr, wr = X[0:3]
        V = math.sqrt(ur * ur + vr * vr + wr * wr)
        alpha = math.atan2(wr, ur)
        alpha_dot = (ur * Xd[2] - wr * Xd[0]) / (ur * ur + wr * wr)
        qS = 0.5 * env[0] * V * V * P[pk.S_REF]
        lift = qS * P[pk.CLAD] * P[pk.CHORD] / (2 * V) * alpha_dot
        extra = np.zeros(12)
        extra[0:3] = lift * np.array([math.sin(alpha), 0.0, -math.cos(alpha)])
        Xd0 = derivatives(X, u, env, P0, extra)
        assert np.abs(Xd0 - Xd).max() <= 1e-9 * np.abs(Xd).max()
        assert abs(lift) > 1e-3  # the term is exercised


def test_joint_spring_conserves_energy():
    """eq. (19), (26): M_cdmp = -T_pc M_pdmp.  With the relative-pitch spring k_m on and every
    dissipative or external term off, energy + k_m theta_pc^2 / 2 is constant."""
    d = to_mapping(load_vehicle("default"))
    for key in d["aerodynamics"]:
        if key.startswith("C_") or key == "payload_drag_area_m2":
            d["aerodynamics"][key] = 0.0
    for key in ("k", "c", "c_m"):
        d["joints"][key] = 0.0
    d["joints"]["k_m"] = 80.0
    model = Model(vehicle_from_mapping(d, source="spring"))
    P = model.P
    rate = 400.0
    n = int(10 * rate)
    env = np.array([RHO, 0, 0, 0, 0, 0, 0.0])
    tr = rk4_run(initial_state(), np.zeros((1, 3)), env, P, model.extra, 1.0 / rate, n)
    assert np.all(np.isfinite(tr))
    E, KE, SPRING = [], [], []
    for X in tr[::40]:
        ke, pe, _ = invariants(P, X)
        spring = 0.5 * P[pk.K_M] * X[8] ** 2
        E.append(ke + pe + spring)
        KE.append(ke)
        SPRING.append(spring)
    E = np.array(E)
    assert np.ptp(SPRING) > 1.0          # the spring does work
    drift = float(np.max(np.abs(E - E[0])) / np.max(KE))
    assert drift < 1e-6, drift
