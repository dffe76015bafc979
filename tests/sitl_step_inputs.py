"""An open-loop stand-in autopilot for subprocess tests: ``--autopilot tests.sitl_step_inputs:create_autopilot``.

Throttle off; no brake until STEP_T_S, then the right brake at STEP_COMMAND (a servo step).  The
inputs never depend on the sensors, so two runs that differ only in sensor errors fly the same
trajectory.
"""

from __future__ import annotations

from ppg_sitl.sitl.mavlink.inputs import ActuatorCommand

STEP_T_S = 4.0
STEP_COMMAND = 0.4  #: normalised (x brakes.max_deflection 0.25 of the default vehicle: 0.1)

_OFF = ActuatorCommand(0.0, 0.0, 0.0, "step")
_ON = ActuatorCommand(0.0, STEP_COMMAND, 0.0, "step")


class StepInputs:
    control_rate_hz = 50.0

    def update(self, t, imu, gps, inbox):
        return _ON if t >= STEP_T_S else _OFF


def create_autopilot(process=None):
    return StepInputs()


class PoweredInputs:
    """Throttle 0.6 from the start, no brake."""

    control_rate_hz = 50.0
    _cmd = ActuatorCommand(0.0, 0.0, 0.6, "powered")

    def update(self, t, imu, gps, inbox):
        return self._cmd


def create_powered(process=None):
    return PoweredInputs()
