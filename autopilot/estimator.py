"""Navigation filter: attitude, position, velocity, airspeed and wind from the payload's sensors.

Skeleton (the EKF follows): see the class docstring.
"""

from __future__ import annotations

import numpy as np

from autopilot.nav import NavState
from autopilot.params import estimator_defaults


class Estimator:
    """Estimator(params) ; update(t_s, imu, gps) -> NavState."""

    def __init__(self, params: dict[str, float] | None = None):
        self.params = estimator_defaults()
        if params:
            self.params.update({k: float(v) for k, v in params.items() if k in self.params})
        self.reset()

    def reset(self, *args, **kwargs) -> None:
        self._nav = NavState()
        self._last_gps_us = None

    @property
    def nav(self) -> NavState:
        return self._nav

    def update(self, t_s: float, imu=None, gps=None) -> NavState:
        n = self._nav
        n.t_s = float(t_s)
        if gps is not None and gps.fix_type >= 3 and gps.time_usec != self._last_gps_us:
            self._last_gps_us = gps.time_usec
            n.lat_deg, n.lon_deg, n.alt_msl_m = gps.lat_deg, gps.lon_deg, gps.alt_msl_m
            n.vel_ned_m_s = np.array(gps.vel_ned, dtype=float)
        return n
