"""Failsafes: RC loss, GCS loss, low battery, geofence breach; each with an action parameter.

Actions (see :data:`autopilot.modes.ACTION_DOC`): 0 report only, 1 RTL,
2 LOITER, 3 LAND.

- RC loss (FS_RC_ACTION, default RTL): the RC receiver had a signal and lost
  it (RC_FS_TIMEOUT, or SIM_RC_FAIL).  Acted on in MANUAL only, the one mode
  the RC flies; in the automatic modes it is reported and the mode goes on.
- GCS loss (FS_GCS_ACTION, default RTL; the process's FS_GCS_ENABLE gates the
  hook): acted on in LOITER, AUTO, GUIDED and MANUAL; RTL and LAND go on.
- Low battery (FS_BATT_ACTION, default RTL): remaining charge below
  FS_BATT_PCT percent, or the battery failed; LAND is not interrupted.
- Geofence (FENCE_ACTION, default RTL; FENCE_ENABLE): a fence uploaded as
  mission type FENCE (inclusion/exclusion polygons and circles) and
  FENCE_ALT_MAX above home (0 = none).  Outside: the action, once per breach.

A failsafe switches the mode once when it starts; the operator can switch
away again (the failsafe is not re-applied until it clears and comes back).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ppg_sitl.sitl.mavlink.dialect import mavlink as M

FENCE_POLY_IN = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
FENCE_POLY_OUT = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
FENCE_CIRCLE_IN = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
FENCE_CIRCLE_OUT = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


def point_in_polygon(p, poly) -> bool:
    """Even-odd rule; ``poly`` a list of (north, east)."""
    x, y = p
    inside = False
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        if (y1 > y) != (y2 > y):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < xc:
                inside = not inside
    return inside


@dataclass
class Fence:
    """Fence zones in local north/east metres (from MissionStore items of type FENCE)."""

    inclusion: list = field(default_factory=list)  #: ("poly", [(n, e)...]) or ("circle", (n, e), r)
    exclusion: list = field(default_factory=list)

    @property
    def empty(self) -> bool:
        return not self.inclusion and not self.exclusion

    @classmethod
    def from_items(cls, items, frame) -> Fence:
        f = cls()
        i = 0
        items = list(items)
        while i < len(items):
            it = items[i]
            cmd = it.command
            if cmd in (FENCE_POLY_IN, FENCE_POLY_OUT):
                n = max(1, int(it.param1))
                pts = [frame.ne(v.x * 1e-7, v.y * 1e-7) for v in items[i:i + n]]
                (f.inclusion if cmd == FENCE_POLY_IN else f.exclusion).append(("poly", pts))
                i += n
                continue
            if cmd in (FENCE_CIRCLE_IN, FENCE_CIRCLE_OUT):
                c = frame.ne(it.x * 1e-7, it.y * 1e-7)
                (f.inclusion if cmd == FENCE_CIRCLE_IN else f.exclusion).append(("circle", c, float(it.param1)))
            i += 1
        return f

    @staticmethod
    def _inside(zone, p) -> bool:
        if zone[0] == "poly":
            return point_in_polygon(p, zone[1])
        c, r = zone[1], zone[2]
        return math.hypot(p[0] - c[0], p[1] - c[1]) <= r

    def breach(self, p) -> str:
        """Why ``p`` is outside the fence ('' when inside)."""
        if self.inclusion and not all(self._inside(z, p) for z in self.inclusion):
            return "outside the inclusion fence"
        if any(self._inside(z, p) for z in self.exclusion):
            return "inside an exclusion zone"
        return ""


class Failsafes:
    """Latches each failsafe and tells the caller when one starts or clears."""

    KINDS = ("rc", "gcs", "battery", "fence")

    def __init__(self):
        self.active: dict[str, bool] = dict.fromkeys(self.KINDS, False)
        self.reason: dict[str, str] = dict.fromkeys(self.KINDS, "")

    def set(self, kind: str, on: bool, reason: str = "") -> int:
        """+1 when ``kind`` starts, -1 when it clears, 0 otherwise."""
        was = self.active[kind]
        self.active[kind] = bool(on)
        if on:
            self.reason[kind] = reason
        if on and not was:
            return 1
        if was and not on:
            return -1
        return 0

    @property
    def any(self) -> bool:
        return any(self.active.values())
