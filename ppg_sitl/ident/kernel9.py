"""Compiled batch replay of 9-DOF (relative-roll) variants: :func:`ppg_sitl.ident.kernel.replay_batch`
with the stepper and the sensor outputs of :mod:`ppg_sitl.model.dynamics9`.

The per-sample loop is :func:`ppg_sitl.ident.kernel._run_one` with its 9-DOF
branch (actuator, motor, gust and thrust-line handling shared); only the
state (18 entries), the step and the outputs differ.  The packed parameter rows are
:func:`ppg_sitl.model.dynamics9.pack9` vectors (``N_PARAMS9`` long).
The thrust-line extension uses the 8-DOF joint rotation (the roll joint's
turn of the thrust axis is neglected there).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ppg_sitl.ident.kernel import N_CH, _run_one


@njit(cache=True, parallel=True)
def replay_batch9(X0, ACT, U, throttle, ENV, GUST, PP, XP, h, sub):
    """As :func:`ppg_sitl.ident.kernel.replay_batch` with X0 (N, 18) and PP (N, N_PARAMS9)."""
    N = X0.shape[0]
    n = U.shape[0]
    out = np.empty((N, n, N_CH))
    ok = np.zeros(N, dtype=np.bool_)
    for c in prange(N):
        ok[c] = _run_one(X0[c], ACT[c], U, throttle, ENV[c], GUST, PP[c], XP[c], h, sub, out[c],
                         True)
    return out, ok
