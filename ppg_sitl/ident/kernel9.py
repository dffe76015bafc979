"""Compiled batch replay of 9-DOF (relative-roll) variants: :func:`ppg_sitl.ident.kernel.replay_batch`
with the stepper and the sensor outputs of :mod:`ppg_sitl.model.dynamics9`.

The per-sample loop is :func:`ppg_sitl.model.loop.run_inputs` (actuator, motor,
gust and thrust-line handling shared with the 8-DOF replay and ``simulate``); only the
state (18 entries), the step and the outputs differ.  The packed parameter rows are
:func:`ppg_sitl.model.dynamics9.pack9` vectors (``N_PARAMS9`` long).
The thrust-line extension uses the 8-DOF joint rotation (the roll joint's
turn of the thrust axis is neglected there).
"""

from __future__ import annotations

from ppg_sitl.ident.kernel import replay_batch


def replay_batch9(X0, ACT, U, throttle, ENV, GUST, PP, XP, h, sub, every=1):
    """As :func:`ppg_sitl.ident.kernel.replay_batch` with X0 (N, 18) and PP (N, N_PARAMS9)."""
    return replay_batch(X0, ACT, U, throttle, ENV, GUST, PP, XP, h, sub, True, every)
