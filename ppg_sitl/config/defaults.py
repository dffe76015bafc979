"""Defaults shared by the layers (plain values, no numerics).

``DEFAULT_HOME`` is where a vehicle starts unless told otherwise: the
simulation's flat ground and start point, the SITL's reported home, the
stand-in simulation.  It is PX4's SITL home (Zurich), so a ground station
opens on the same map for either.
"""

from __future__ import annotations

#: latitude (deg), longitude (deg), ground elevation MSL (m), start heading (deg)
DEFAULT_HOME: tuple[float, float, float, float] = (47.397742, 8.545594, 488.0, 0.0)
