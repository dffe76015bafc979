"""Regression and consistency tests of the fast dynamics path.

* ``tests/data/dynamics_reference.npz`` holds outputs of the original
  (array-based, np.linalg.solve) implementation at 16 states, inputs, winds
  and extra loads, saved before the fast path was written: every public
  function must still reproduce them to round-off.
* The model's one implementation (:func:`derivatives`, :func:`eom`,
  the body rows of :func:`derivatives_into`) must agree with the independent numpy transcription
  in ``tests/reference_dynamics.py`` (+ ``numpy.linalg.solve``) at random states.
* The separate body balances must close with the recovered tensions.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ppg_sitl.model import packing as k
from ppg_sitl.model.dynamics import (
    _solve_aug,
    derivatives,
    derivatives_into,
    eom,
    tensions,
)
from ppg_sitl.model.frames import T_pc_t
from ppg_sitl.model.integrate import Stepper, rk4_advance, rk4_batch, rk4_run, rk4_step
from tests import reference_dynamics as refdyn
from tests.reference_kinematics import t_pc
from tests.test_model_balance import TENSION_CHECKS

CHECKS = list(TENSION_CHECKS)  #: the tensions() residuals not zero by construction

REF = Path(__file__).parent / "data" / "dynamics_reference.npz"
RTOL = 1e-12


@pytest.fixture(scope="module")
def ref():
    return dict(np.load(REF))


def _close(new, old, rtol=RTOL):
    """Equal to rtol relative to the largest entry (entries near zero compare absolutely)."""
    new, old = np.asarray(new), np.asarray(old)
    scale = max(np.abs(old).max(), 1e-300)
    err = np.abs(new - old).max() / scale
    assert err <= rtol, f"relative error {err:.3e} > {rtol:.0e}"


def _args(ref, i):
    return ref["X"][i], ref["u"][i], ref["env"][i], ref["P"], ref["extra"][i]


def random_cases(P, n, seed):
    """Random states, inputs, winds and extra loads around flight conditions."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        X = np.zeros(16)
        X[0:3] = [rng.uniform(4, 16), rng.normal(0, 2), rng.uniform(-1, 5)]
        X[3:6] = rng.normal(0, 0.5, 3)
        X[6:8] = rng.normal(0, 0.7, 2)
        X[8] = rng.normal(0, 0.4)
        X[9] = rng.normal(0, 0.4)
        X[10] = rng.normal(0, 0.5)
        X[11] = rng.normal(0, 0.4)
        X[12] = rng.uniform(-np.pi, np.pi)
        X[13:16] = rng.normal(0, 500, 3)
        u = np.array([rng.uniform(0, 200), rng.uniform(0, 1), rng.uniform(0, 1)])
        env = np.concatenate([[rng.uniform(0.7, 1.3)], rng.normal(0, 5, 3), rng.normal(0, 2, 3)])
        extra = rng.normal(0, 10, 12) * rng.integers(0, 2)
        yield X, u, env, P, extra


# --- against the stored outputs of the original code --------------------------


def test_derivatives_match_stored_reference(ref):
    for i in range(len(ref["X"])):
        _close(derivatives(*_args(ref, i)), ref["xdot"][i])


@pytest.mark.slow
def test_eom_and_reference_match_stored_reference(ref):
    for i in range(len(ref["X"])):
        for fn in (eom, refdyn.eom):
            E, F = fn(*_args(ref, i))
            _close(E, ref["E"][i])
            _close(F, ref["F"][i])
        bt = np.concatenate([np.ravel(a) for a in refdyn.body_terms(*_args(ref, i))])
        _close(bt, ref["body_terms"][i])


def test_tensions_match_stored_reference(ref):
    for i in range(len(ref["X"])):
        X, u, env, P, extra = _args(ref, i)
        F_R, F_L, res = tensions(X, ref["xdot"][i], u, env, P, extra)
        _close(F_R, ref["F_R"][i], 1e-10)
        _close(F_L, ref["F_L"][i], 1e-10)
        assert np.abs(res[CHECKS]).max() < 1e-9  # the balances that can fail (test_model_balance)


@pytest.mark.slow
def test_integrators_match_stored_reference(ref):
    h = float(ref["h"])
    P = ref["P"]
    for i in range(len(ref["X"])):
        _close(rk4_step(*_args(ref, i), h), ref["step"][i])
    X, u, env, _, extra = _args(ref, 0)
    _close(rk4_run(X, u[None, :], env, P, extra, h, 400), ref["run"], 1e-10)
    for j, i in enumerate(range(2, len(ref["X"]))):
        _close(rk4_advance(*_args(ref, i), h, 100), ref["advance"][j], 1e-10)
    n = len(ref["X"]) - 2
    out = rk4_batch(ref["X"][2:].copy(), ref["u"][2:].copy(), ref["env"][2:].copy(),
                    np.tile(P, (n, 1)), h, 100)
    _close(out, ref["batch"], 1e-10)


# --- the model against the independent reference transcription ------------------


def test_fast_path_agrees_with_eom_and_numpy_solve(ref):
    worst = 0.0
    for X, u, env, P, extra in random_cases(ref["P"], 300, seed=1):
        E, F = refdyn.eom(X, u, env, P, extra)
        x12 = np.linalg.solve(E, F)
        Xd = derivatives(X, u, env, P, extra)
        scale = np.abs(x12).max()
        worst = max(worst, np.abs(Xd[0:12] - x12).max() / scale)
    assert worst < 1e-12, worst


def test_body_rows_agree_with_body_terms(ref):
    for X, u, env, P, extra in random_cases(ref["P"], 50, seed=2):
        E_FpI, R_p, E_FcI, R_c, E_MpI, M_p1, E_McI, M_c1, T, M_pdmp, M_cdmp = refdyn.body_terms(
            X, u, env, P, extra)
        B = np.empty((12, 9))
        derivatives_into(X, u, env, P, extra, np.empty(16), B, np.empty((8, 9)))  # leaves B
        R = B[:, 8]
        # T_pc against two independent constructions, Rz(psi_pc) @ Ry(theta_pc) written out in
        # tests/reference_dynamics.py and in tests/reference_kinematics.py
        _close(np.array(T_pc_t(X[8], X[9])).reshape(3, 3), T, 1e-15)
        _close(T, t_pc(X[8], X[9]), 1e-15)
        E_ref = np.vstack([E_FpI, E_FcI, E_MpI, E_McI])
        assert np.all(E_ref[:, 8:] == 0.0)
        _close(B[:, 0:8], E_ref[:, 0:8], 1e-13)
        _close(R, np.concatenate([R_p, R_c, M_p1 + M_pdmp, M_c1 + M_cdmp]), 1e-13)


def test_tension_residuals_vanish_at_random_states(ref):
    for X, u, env, P, extra in random_cases(ref["P"], 100, seed=3):
        Xd = derivatives(X, u, env, P, extra)
        _, _, res = tensions(X, Xd, u, env, P, extra)
        # residuals are forces (N) / moments (N m) of bodies of ~100 kg at ~10 m/s^2
        assert np.abs(res[CHECKS]).max() < 1e-8, res  # (the 5 slots zero by construction left out)


def test_low_airspeed_branch(ref):
    P = ref["P"]
    X = np.zeros(16)
    X[0] = 0.1
    env = np.array([1.225, 0, 0, 0, 0, 0, 0.0])
    E, F = refdyn.eom(X, np.zeros(3), env, P, np.zeros(12))
    _close(derivatives(X, np.zeros(3), env, P, np.zeros(12))[0:12], np.linalg.solve(E, F))


def test_gaussian_elimination_pivots():
    rng = np.random.default_rng(4)
    for n in (2, 3, 8):
        for _ in range(20):
            M = rng.normal(size=(n, n))
            M[0, 0] = 0.0  # forces a row exchange
            b = rng.normal(size=n)
            A = np.empty((n, n + 1))
            A[:, :n] = M
            A[:, n] = b
            _solve_aug(A)
            np.testing.assert_allclose(A[:, n], np.linalg.solve(M, b), rtol=1e-9, atol=1e-12)
    A = np.zeros((2, 3))
    with pytest.raises(ZeroDivisionError):
        _solve_aug(A)


def test_stepper_matches_rk4_step(ref):
    X, u, env, P, extra = _args(ref, 3)
    h = float(ref["h"])
    s = Stepper(P, X, h, extra)
    x = X.copy()
    for _ in range(10):
        s.step(u, env)
        x = rk4_step(x, u, env, P, extra, h)
    np.testing.assert_array_equal(s.X, x)


def test_parameter_vector_untouched(ref):
    P = ref["P"].copy()
    derivatives(*_args(ref, 5))
    rk4_step(*_args(ref, 5), 0.0025)
    np.testing.assert_array_equal(ref["P"], P)
    assert P.shape == (k.N_PARAMS,)


def test_runs_without_jit():
    """The same numbers come out of the plain-Python path (NUMBA_DISABLE_JIT=1)."""
    code = (
        "import numpy as np\n"
        f"d = np.load({str(REF)!r})\n"
        "from ppg_sitl.model.dynamics import derivatives\n"
        "from ppg_sitl.model.integrate import rk4_step\n"
        "err = 0.0\n"
        "for i in range(len(d['X'])):\n"
        "    a = (d['X'][i], d['u'][i], d['env'][i], d['P'], d['extra'][i])\n"
        "    x = derivatives(*a)\n"
        "    err = max(err, abs(x - d['xdot'][i]).max() / abs(d['xdot'][i]).max())\n"
        "    s = rk4_step(*a, float(d['h']))\n"
        "    err = max(err, abs(s - d['step'][i]).max() / abs(d['step'][i]).max())\n"
        "print(err)\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True)
    assert float(out.stdout.strip()) < RTOL


def test_fast_path_agrees_with_reference_for_current_default_vehicle():
    from ppg_sitl.model.model import Model

    P = Model.load().P
    for X, u, env, P_, extra in random_cases(P, 100, seed=5):
        E, F = refdyn.eom(X, u, env, P_, extra)
        x12 = np.linalg.solve(E, F)
        Xd = derivatives(X, u, env, P_, extra)
        assert np.abs(Xd[0:12] - x12).max() <= 1e-12 * np.abs(x12).max()
