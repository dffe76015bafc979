"""Compiled replay of many model variants along one logged input history.

:func:`replay_batch` advances N candidates (each with its own parameter
vector, wind, actuator lags, thrust-line geometry and gust scale) through the
same sampled inputs, in parallel threads, and writes what the sensors would
read at every sample.  It is the engine of ``ppg-sitl synth`` (N = 1, with a
gust history) and of the diagnosis (N = every parameter perturbation of every
candidate effect at once, for finite-difference Jacobians in one call).

Each candidate runs :func:`ppg_sitl.model.loop.run_inputs`, the loop that
``ppg-sitl simulate`` runs too; the extension vector (``XP_*``) and the output
channels (``N_CH``) are documented there.  With ``nine`` the candidates are
9-DOF (relative-roll) states and :func:`ppg_sitl.model.dynamics9.pack9`
parameter rows (:mod:`ppg_sitl.ident.kernel9`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ppg_sitl.model.loop import (  # noqa: F401  (re-exported: the replay's layout)
    N_ACT,
    N_CH,
    N_XP,
    XP_BRAKE_RATE,
    XP_BRAKE_TAU,
    XP_GUST,
    XP_MOTOR_SPOOL_TAU,
    XP_MOTOR_STATIC,
    XP_MOTOR_TAU,
    XP_MOTOR_V0,
    XP_THR_ANGLE,
    XP_THR_OFFSET,
    run_inputs,
)


@njit(cache=True)
def _run_one(X, act, U, throttle, env0, gust, P, xp, h, sub, out, nine, every):
    """One candidate along U; a candidate that leaves the domain gets NaN from the next row."""
    n = U.shape[0]
    code = run_inputs(X, act, U, throttle, env0, gust, P, xp, np.zeros(12), h, sub, every, n, 0, n,
                      nine, False, out)
    if code < 0:
        return True
    for i2 in range(code // every + 1, out.shape[0]):
        for j in range(out.shape[1]):
            out[i2, j] = np.nan
    return False


@njit(cache=True, parallel=True)
def replay_batch(X0, ACT, U, throttle, ENV, GUST, PP, XP, h, sub, nine=False, every=1):
    """Replay N candidates along the sampled inputs U (n, 3), each held one sample for ``sub``
    RK4 steps of length h, with an output row every ``every`` samples (inputs finer than the
    rows: n = rows x every).  X0 (N, 16; with ``nine`` N, 18) and ACT (N, 3) are advanced in
    place to the end state.

    ENV (N, 7) is each candidate's constant environment, GUST (n, 3) a gust history scaled by
    XP[:, XP_GUST], PP (N, n_params) the packed parameters, XP (N, N_XP) the extensions.
    Returns (out (N, n // every, N_CH), ok (N,)); a candidate that leaves the domain has NaN
    outputs.
    """
    N = X0.shape[0]
    n = U.shape[0]
    out = np.empty((N, n // every, N_CH))
    ok = np.zeros(N, dtype=np.bool_)
    for c in prange(N):
        ok[c] = _run_one(X0[c], ACT[c], U, throttle, ENV[c], GUST, PP[c], XP[c], h, sub, out[c],
                         nine, every)
    return out, ok
