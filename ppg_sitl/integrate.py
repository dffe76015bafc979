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

from .dynamics import N_STATE, derivatives


@njit(cache=True)
def rk4_step(X, u, env, P, extra, h):
    """One classic fourth-order Runge-Kutta step of length h (s)."""
    k1 = derivatives(X, u, env, P, extra)
    k2 = derivatives(X + 0.5 * h * k1, u, env, P, extra)
    k3 = derivatives(X + 0.5 * h * k2, u, env, P, extra)
    k4 = derivatives(X + h * k3, u, env, P, extra)
    return X + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@njit(cache=True)
def rk4_run(X0, U, env, P, extra, h, n_steps):
    """n_steps RK4 steps; U is (n_steps, 3) or (1, 3) (held). Returns the (n_steps + 1, 16) trajectory."""
    out = np.empty((n_steps + 1, N_STATE))
    out[0] = X0
    X = X0.copy()
    held = U.shape[0] == 1
    for i in range(n_steps):
        u = U[0] if held else U[i]
        X = rk4_step(X, u, env, P, extra, h)
        out[i + 1] = X
    return out


@njit(cache=True)
def rk4_advance(X0, u, env, P, extra, h, n_steps):
    """n_steps RK4 steps with constant inputs, returning only the final state."""
    X = X0.copy()
    for _ in range(n_steps):
        X = rk4_step(X, u, env, P, extra, h)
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
