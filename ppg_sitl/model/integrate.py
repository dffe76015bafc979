"""Fixed-step integration of the navigation state: classic RK4, single vehicle and batch.

Inputs, environment and extra loads are held constant over a step (zero-order
hold), as an autopilot's outputs and a sampled wind field are.  The default
physics rate (``vehicle.simulation.physics_rate_hz``, 400 Hz) puts the
stiffest eigenvalue of the paper's model (-121 1/s, the canopy-yaw
first-order mode) at h*lambda = -0.30, well inside RK4's stability region
(-2.79) and where its local error is ~1e-5 of the mode's amplitude; see
``tests/test_integrate.py`` for the error against a tight solve_ivp reference.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ppg_sitl.model.dynamics import N_STATE, derivatives_into


@njit(cache=True)
def rk4_work():
    """Scratch arrays for :func:`rk4_step_into`: stage derivatives K (4x16), stage state (16),
    and the work arrays of :func:`~ppg_sitl.model.dynamics.derivatives_into`."""
    return np.empty((4, N_STATE)), np.empty(N_STATE), np.empty((12, 9)), np.empty((8, 9))


@njit(cache=True)
def rk4_step_into(X, u, env, P, extra, h, out, work):
    """One classic RK4 step of length h from X into ``out`` (may be X itself), no allocation."""
    K, Xs, B, A = work
    n = X.shape[0]
    derivatives_into(X, u, env, P, extra, K[0], B, A)
    for i in range(n):
        Xs[i] = X[i] + 0.5 * h * K[0, i]
    derivatives_into(Xs, u, env, P, extra, K[1], B, A)
    for i in range(n):
        Xs[i] = X[i] + 0.5 * h * K[1, i]
    derivatives_into(Xs, u, env, P, extra, K[2], B, A)
    for i in range(n):
        Xs[i] = X[i] + h * K[2, i]
    derivatives_into(Xs, u, env, P, extra, K[3], B, A)
    c = h / 6.0
    for i in range(n):
        out[i] = X[i] + c * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
    return out


@njit(cache=True)
def rk4_step(X, u, env, P, extra, h):
    """One classic fourth-order Runge-Kutta step of length h (s)."""
    return rk4_step_into(X, u, env, P, extra, h, np.empty(X.shape[0]), rk4_work())


@njit(cache=True)
def rk4_run(X0, U, env, P, extra, h, n_steps):
    """n_steps RK4 steps; U is (n_steps, 3) or (1, 3) (held). Returns the (n_steps + 1, 16) trajectory."""
    out = np.empty((n_steps + 1, N_STATE))
    out[0] = X0
    work = rk4_work()
    held = U.shape[0] == 1
    for i in range(n_steps):
        u = U[0] if held else U[i]
        rk4_step_into(out[i], u, env, P, extra, h, out[i + 1], work)
    return out


@njit(cache=True)
def rk4_advance(X0, u, env, P, extra, h, n_steps):
    """n_steps RK4 steps with constant inputs, returning only the final state."""
    X = X0.copy()
    work = rk4_work()
    for _ in range(n_steps):
        rk4_step_into(X, u, env, P, extra, h, X, work)
    return X


@njit(cache=True, parallel=True)
def rk4_batch(X, U, ENV, PP, h, n_steps):
    """Advance N vehicles together: X (N, 16), U (N, 3), ENV (N, 7), PP (N, n_params).

    Each vehicle has its own parameters (for identification and Monte Carlo);
    the loop over vehicles runs in parallel threads.  Returns the new (N, 16).
    """
    N = X.shape[0]
    out = np.empty_like(X)
    extra = np.zeros(12)
    for i in prange(N):
        out[i] = rk4_advance(X[i], U[i], ENV[i], PP[i], extra, h, n_steps)
    return out


@njit(cache=True)
def _stepper_step(X, u, env, P, extra, h, work):
    rk4_step_into(X, u, env, P, extra, h, X, work)


class Stepper:
    """A single vehicle stepped from Python one RK4 step at a time, as the SITL loop does.

    Holds the state and the scratch arrays, so a step allocates nothing and
    crosses into compiled code once::

        s = Stepper(model.P, X0, h=model.dt)
        s.step(u, env)          # advances s.X in place
    """

    def __init__(self, P, X0, h, extra=None):
        self.P = np.ascontiguousarray(P, dtype=float)
        self.X = np.array(X0, dtype=float)
        self.h = float(h)
        self.extra = np.zeros(12) if extra is None else np.ascontiguousarray(extra, dtype=float)
        self.work = rk4_work()

    def step(self, u, env):
        """Advance by one step with inputs u (3) and environment env (7), both float64 arrays."""
        _stepper_step(self.X, u, env, self.P, self.extra, self.h, self.work)
        return self.X
