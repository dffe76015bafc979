"""The 9-DOF relative-roll model (ppg_sitl.model.dynamics9) and the relative_roll effect."""

import numpy as np
import pytest

from ppg_sitl.analysis.trim import trim_glide
from ppg_sitl.ident import effects as fx
from ppg_sitl.model import dynamics9 as d9
from ppg_sitl.model.dynamics import derivatives
from ppg_sitl.model.integrate import rk4_run
from ppg_sitl.model.model import Model


@pytest.fixture(scope="module")
def model():
    return Model.load()


@pytest.fixture(scope="module")
def trim(model):
    return trim_glide(model, alt_msl_m=1000.0)


def _random_state(trim, rng):
    X = trim.X.copy()
    X[0:3] += rng.normal(0, 0.5, 3)
    X[3:8] += rng.normal(0, 0.2, 5)
    X[8:12] += rng.normal(0, 0.1, 4)
    return X


def test_locked_roll_is_the_8dof_model(model, trim):
    """With the roll law replaced by phi_pc_ddot = 0 the 9-DOF system is eq. (35) exactly."""
    rng = np.random.default_rng(3)
    env = model.env(1000.0)
    P9 = d9.pack9(model.P, 2000.0, 30.0)
    for _ in range(5):
        X = _random_state(trim, rng)
        u = np.array([rng.uniform(0, 200), rng.uniform(0, 0.2), rng.uniform(0, 0.2)])
        a = derivatives(X, u, env, model.P, model.extra)
        b = d9.derivatives9(d9.state9(X), u, env, P9, model.extra, True)
        assert np.max(np.abs(a - b[:16])) <= 1e-10 * np.max(np.abs(a))
        assert abs(b[d9.IPPC]) <= 1e-12


def test_symmetric_trim_is_an_equilibrium_of_the_9dof_model(model, trim):
    env = model.env(1000.0)
    P9 = d9.pack9(model.P, 1500.0, 20.0)
    a = derivatives(trim.X, trim.u, env, model.P, model.extra)
    b = d9.derivatives9(d9.state9(trim.X), trim.u, env, P9, model.extra)
    assert np.max(np.abs(a - b[:16])) <= 1e-9 * np.max(np.abs(a))
    assert abs(b[d9.IPPC]) <= 1e-9


def test_joint_kinematics_match_finite_differences_at_a_rolled_joint():
    """r_pc_dot, omega_p and the joint columns of the roll joint against differences of T_pc."""
    th, ps, ph = 0.2, -0.3, 0.25
    qd = np.array([0.4, -0.7, 1.1])      # theta, psi, phi rates
    w_c = (0.1, -0.2, 0.3)
    l_c, l_p = 6.5, 0.33
    T, r, r_dot, a_vp, w_p, Om_p1, dr, dw = d9.joint_kinematics9(w_c, qd[0], qd[1], qd[2], th, ps,
                                                                 ph, l_c, l_p)
    h = 1e-6

    def rr(q):
        return np.array(d9.joint_kinematics9(w_c, 0.0, 0.0, 0.0, *q, l_c, l_p)[1])

    def TT(q):
        return np.array(d9.T_pc9_t(*q)).reshape(3, 3)

    q = np.array([th, ps, ph])
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        np.testing.assert_allclose(dr[j], (rr(q + e) - rr(q - e)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(r_dot, (rr(q + h * qd) - rr(q - h * qd)) / (2 * h), atol=1e-8)
    # second derivative along the rates: the velocity-product part of r_pc_ddot
    r2 = (rr(q + 1e-4 * qd) - 2 * rr(q) + rr(q - 1e-4 * qd)) / 1e-8
    np.testing.assert_allclose(a_vp, r2, atol=1e-5)
    # relative angular velocity from T^T T_dot, in Sigma_p
    Td = (TT(q + h * qd) - TT(q - h * qd)) / (2 * h)
    W = TT(q).T @ Td
    w_rel_p = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(np.array(w_p) - TT(q).T @ np.array(w_c), w_rel_p, atol=1e-8)
    np.testing.assert_allclose(sum(np.array(dw[j]) * qd[j] for j in range(3)), w_rel_p, atol=1e-8)


def test_stiff_roll_joint_reduces_to_the_8dof_model(model, trim):
    """The trajectory difference of a differential-brake response shrinks like 1/k_roll."""
    env = model.env(1000.0)
    h = 0.0025
    n = 800
    U = np.zeros((n, 3))
    U[40:440, 2] = 0.1
    ref = rk4_run(trim.X, U, env, model.P, model.extra, h, n)
    errs = []
    for kr in (2.0e4, 2.0e5):
        J = 20.0
        P9 = d9.pack9(model.P, kr, 1.0 * np.sqrt(kr * J))
        out = d9.rk4_run9(d9.state9(trim.X), U, env, P9, model.extra, h, n)
        errs.append(np.max(np.abs(out[:, 3] - ref[:, 3])))  # canopy roll rate
    scale = np.max(np.abs(ref[:, 3]))
    assert errs[1] < 0.35 * errs[0]
    assert errs[0] < 0.01 * scale


def test_relative_roll_effect_selects_the_9dof_model(model):
    e = fx.get("relative_roll")
    v = fx.nominal_variant(model)
    e.apply(v, e.nominal(model))
    assert v.roll is None                       # nominal: the rigid 8-DOF roll
    e.apply(v, fx.values_of(e, model, {"k_roll": 1500.0, "c_roll": 20.0}))
    np.testing.assert_allclose(v.roll, [1500.0, 20.0])
    assert v.copy().roll is not v.roll


@pytest.mark.slow
def test_hidden_relative_roll_raises_the_high_frequency_roll_rate(model):
    """synth with a soft roll joint: the payload roll rate carries more power above 1 Hz."""
    from ppg_sitl.ident.synth import synthesize

    def hf(s):
        g = s.log.channels["gyro_x"]
        f = np.fft.rfftfreq(len(g), 0.01)
        p = np.abs(np.fft.rfft(g - g.mean())) ** 2
        return p[f > 1.0].sum()

    a = synthesize(model, "none", {}, manoeuvre="rich", duration_s=30, noise="low", seed=1)
    b = synthesize(model, "relative_roll", {"k_roll": 1500.0, "c_roll": 20.0}, manoeuvre="rich",
                   duration_s=30, noise="low", seed=1)
    assert hf(b) > 1.5 * hf(a)


def test_fitted_overlay_flies_in_simulate_and_in_the_sitl_simulation(model, tmp_path):
    """The overlay of a fitted relative_roll flies the 9-DOF model in `simulate` and in the SITL
    simulation (its stepper steps the 18-entry state; tests/test_sitl_overlay.py flies it in
    `ppg-sitl run`)."""
    import dataclasses

    from ppg_sitl.analysis import openloop
    from ppg_sitl.ident.overlay import overlay_mapping
    from ppg_sitl.sim.simulation import Simulation

    ext = overlay_mapping(model.vehicle, "relative_roll", {"k_roll": 1500.0, "c_roll": 20.0})
    assert ext == {"extensions": {"k_roll": 1500.0, "c_roll": 20.0}}
    rigid = overlay_mapping(model.vehicle, "relative_roll", {"k_roll": fx.K_ROLL_RIGID, "c_roll": 5.0})
    assert rigid["extensions"]["k_roll"] == 0.0
    veh = dataclasses.replace(model.vehicle, extensions=dataclasses.replace(
        model.vehicle.extensions, **ext["extensions"]))
    names, rows = openloop.simulate(Model(veh), 3.0, "differential-impulse")
    assert names[-2:] == ["p_pc", "phi_pc"] and np.all(np.isfinite(rows))
    sim = Simulation(veh)
    sim.actuators.command(0.0, 0.4, 0.0)
    for _ in range(400):
        sim.step()
    assert sim.status == "flying" and sim.state.shape == (18,) and np.all(np.isfinite(sim.state))
    tr = sim.truth()
    assert np.all(np.isfinite(tr.omega_p)) and abs(tr.euler_p[0]) > 0.0
