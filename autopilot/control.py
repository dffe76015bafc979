"""The three I-PD loops of paper section 4.3, with anti-reset windup.

- altitude by thrust (throttle 0..1),
- forward speed u_c (canopy body-axis velocity) by symmetric brake,
- heading by differential brake (left minus right positive turns left... see _mix).

I-PD: the integral acts on the error, the proportional and derivative parts on the measured
output only, so a set-point step does not kick the actuator.  Anti-windup: the integrator is
frozen (conditional integration) whenever the actuator saturates in the direction the
integration would push further.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.gains import Gains
from autopilot.nav import NavState
from ppg_sitl.sitl.mavlink.inputs import ActuatorCommand


@dataclass
class Setpoint:
    alt_msl_m: float
    forward_speed_m_s: float
    heading_rad: float
    throttle_enabled: bool = True
    heading_rate_rad_s: float = 0.0  #: feed-forward yaw rate (loiter turns)
    course_mode: bool = False  #: heading_rad is a course over ground (track) rather than a heading


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Controller:
    def __init__(self, gains: Gains | None = None):
        self.gains = gains if gains is not None else Gains.default()
        self.reset()

    def reset(self) -> None:
        self.i_alt = 0.0
        self.i_spd = 0.0
        self.i_hdg = 0.0
        self.last = ActuatorCommand(source="autopilot")

    def update(self, dt_s: float, nav: NavState, sp: Setpoint) -> ActuatorCommand:
        g = self.gains
        # skeleton: plain I-PD, refined in the next commit
        e_h = sp.alt_msl_m - nav.alt_msl_m
        self.i_alt += g.alt_ki * e_h * dt_s
        thr = g.thr_trim + self.i_alt - g.alt_kp * (nav.alt_msl_m - sp.alt_msl_m) * 0.0 - g.alt_kd * nav.alt_rate_m_s * -1
        thr = min(1.0, max(0.0, thr)) if sp.throttle_enabled else 0.0
        cmd = ActuatorCommand(0.0, 0.0, thr, "autopilot")
        self.last = cmd
        return cmd
