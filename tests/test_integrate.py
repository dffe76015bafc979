"""Accuracy of the fixed-step RK4 integrator against a tight adaptive reference.

10 s of the differential-impulse manoeuvre (right brake 0.1 for 0.5 s at
t = 2 s) from the steady glide at 1000 m.  The inputs are piecewise constant,
so the reference integrates each constant-input segment separately with
scipy's Radau (rtol = atol = 1e-11) on :func:`ppg_sitl.model.dynamics.derivatives`,
cross-checked with DOP853 at 1e-13.  (DOP853 at 1e-11 is *not* good enough
here: it is off by ~1e-7 rad/s in r_c and r_pc, the states of the stiff
-121 1/s canopy-yaw mode, more than RK4's own error at 800 Hz.)

RK4 runs at 100, 200, 400 (the default physics rate) and 800 Hz, with the
segment boundaries on step boundaries.  The printed figures go in the README.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ppg_sitl.analysis.openloop import maneuver_inputs
from ppg_sitl.analysis.trim import trim_glide
from ppg_sitl.model.dynamics import derivatives
from ppg_sitl.model.integrate import Stepper, rk4_run
from ppg_sitl.model.model import Model

DURATION = 10.0
SEGMENTS = [(0.0, 2.0, (0.0, 0.0, 0.0)), (2.0, 2.5, (0.0, 0.0, 0.1)), (2.5, DURATION, (0.0, 0.0, 0.0))]
SAMPLE = 0.05
DYN = slice(0, 13)      # velocities, rates, relative and Euler angles (position excluded)


@pytest.fixture(scope="module")
def setup():
    model = Model.load("default")
    tr = trim_glide(model, alt_msl_m=1000.0)
    return model, tr.X.copy(), model.env(1000.0)


def _reference(model, X0, env, method, tol):
    P, ex = model.P, model.extra
    X = X0.copy()
    out = []
    for a, b, u in SEGMENTS:
        u = np.array(u, float)
        te = np.round(np.arange(a, b + 1e-9, SAMPLE), 10)
        sol = solve_ivp(lambda t, x, u=u: derivatives(x, u, env, P, ex), (a, b), X, method=method,
                        rtol=tol, atol=tol, t_eval=te)
        assert sol.success
        last = b == DURATION
        out.append(sol.y.T if last else sol.y.T[:-1])
        X = sol.y[:, -1].copy()
    return np.vstack(out)


@pytest.fixture(scope="module")
def reference(setup):
    model, X0, env = setup
    ref = _reference(model, X0, env, "Radau", 1e-11)
    check = _reference(model, X0, env, "DOP853", 1e-13)
    d = float(np.max(np.abs(ref - check)[:, DYN]))
    print(f"\nreference: Radau 1e-11 vs DOP853 1e-13 differ by {d:.1e}")
    assert d < 2e-8
    return ref


def _rk4(model, X0, env, hz):
    n = int(round(DURATION * hz))
    U = np.array([maneuver_inputs("differential-impulse", i / hz) for i in range(n)])
    return rk4_run(X0, U, env, model.P, model.extra, 1.0 / hz, n)


def _errors(model, X0, env, reference, hz):
    traj = _rk4(model, X0, env, hz)
    idx = np.round(np.arange(len(reference)) * SAMPLE * hz).astype(int)
    e = np.abs(traj[idx] - reference)
    return float(np.max(e[:, DYN])), float(np.max(e[:, 13:16]))


def test_rk4_against_reference(setup, reference):
    model, X0, env = setup
    # the manoeuvre is not trivial: a yaw response of several deg/s
    assert np.ptp(reference[:, 5]) > 0.05
    errs = {hz: _errors(model, X0, env, reference, hz) for hz in (100, 200, 400, 800)}
    for hz, (ed, ep) in errs.items():
        print(f"RK4 {hz:4d} Hz: max state error {ed:.2e} (rad, rad/s, m/s), position {ep:.2e} m")
    rate = model.vehicle.simulation.physics_rate_hz
    assert rate == 400.0
    e400, p400 = errs[400]
    # the default rate: well below sensor noise (gyro 2e-3 rad/s) and GPS (~1 m)
    assert e400 < 2e-6
    assert p400 < 1e-6
    # 100 Hz is much worse, and fails the bound
    assert errs[100][0] > 100 * e400
    assert errs[100][0] > 2e-6
    # fourth order: halving h divides the error by ~16 (100 -> 200 -> 400 Hz)
    for lo, hi in ((100, 200), (200, 400)):
        ratio = errs[lo][0] / errs[hi][0]
        print(f"error ratio {lo}->{hi} Hz: {ratio:.1f} (h^4: 16)")
        assert 10.0 < ratio < 40.0
    order = np.log2(errs[100][0] / errs[400][0]) / 2
    print(f"observed order 100->400 Hz: {order:.2f}")
    assert 3.5 < order < 5.0


def test_stepper_matches_rk4_run(setup):
    """The SITL's one-step-at-a-time Stepper gives the same trajectory as the batch loop."""
    model, X0, env = setup
    hz = model.vehicle.simulation.physics_rate_hz
    traj = _rk4(model, X0, env, hz)[:801]
    s = Stepper(model.P, X0, 1.0 / hz)
    for i in range(800):
        s.step(np.array(maneuver_inputs("differential-impulse", i / hz)), env)
    np.testing.assert_array_equal(s.X, traj[800])
