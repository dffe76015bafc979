"""The mission item record the vehicle's MissionStore keeps and the bundled autopilot flies.

One type shared by both sides of the MAVLink mission protocol (listed among the
autopilot's shared imports in ``tests/test_layering.py``): the fields of
MISSION_ITEM_INT, x/y latitude/longitude * 1e7 in the global frames.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MissionItem:
    """One mission item, the fields of MISSION_ITEM_INT."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int  #: latitude * 1e7 (or local x)
    y: int  #: longitude * 1e7
    z: float
    mission_type: int = 0

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7
