"""The navigation estimate the autopilot flies on (produced by :mod:`autopilot.estimator`).

Frames: NED about the estimator's origin (its first GPS fix, or the reset position); the
attitude is the payload's (quaternion [w, x, y, z] rotating payload-frame vectors into NED).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _z3() -> np.ndarray:
    return np.zeros(3)


@dataclass
class NavState:
    t_s: float = 0.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_msl_m: float = 0.0
    pos_ned_m: np.ndarray = field(default_factory=_z3)  #: from the estimator's origin
    vel_ned_m_s: np.ndarray = field(default_factory=_z3)  #: ground velocity
    quat: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    roll: float = 0.0  #: payload, rad
    pitch: float = 0.0
    yaw: float = 0.0
    omega_p: np.ndarray = field(default_factory=_z3)  #: bias-corrected gyro, payload frame, rad/s
    airspeed_m_s: float = 0.0  #: true airspeed
    wind_ned_m_s: np.ndarray = field(default_factory=_z3)  #: velocity of the air over the ground
    forward_speed_m_s: float = 0.0  #: estimate of the canopy's body-axis velocity u_c
    alt_rate_m_s: float = 0.0  #: climb rate (positive up)
    converged: bool = False
    pos_sigma_m: float = float("inf")  #: horizontal 1-sigma
    wind_sigma_m_s: float = float("inf")  #: horizontal 1-sigma
    att_sigma_rad: float = float("inf")

    @property
    def heading_rad(self) -> float:
        """Payload yaw (the heading the heading loop holds)."""
        return self.yaw

    @property
    def course_rad(self) -> float:
        """Course over ground (atan2 of the ground velocity)."""
        return float(np.arctan2(self.vel_ned_m_s[1], self.vel_ned_m_s[0]))

    @property
    def ground_speed_m_s(self) -> float:
        return float(np.hypot(self.vel_ned_m_s[0], self.vel_ned_m_s[1]))
