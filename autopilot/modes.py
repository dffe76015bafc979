"""Flight modes of the bundled autopilot, in PX4's custom_mode layout, and the arming checks.

=========  ==============  =================  ==========================================
mode       PX4 main/sub    standard mode      what flies
=========  ==============  =================  ==========================================
MANUAL     MANUAL          (none)             RC / joystick straight to the actuators
LOITER     AUTO/LOITER     POSITION_HOLD      a circle (LOITER_RAD) where the mode began
AUTO       AUTO/MISSION    MISSION            the uploaded mission
RTL        AUTO/RTL        SAFE_RECOVERY      home at RTL_ALT, then a loiter there
LAND       AUTO/LAND       LAND               a powered-off glide into the wind
GUIDED     OFFBOARD        (none)             a loiter at the DO_REPOSITION /
                                              SET_POSITION_TARGET_GLOBAL_INT point
=========  ==============  =================  ==========================================

GUIDED is PX4's OFFBOARD main mode (6) so that MAVSDK reports it as
"Offboard", and MAVProxy, with ``ppg-sitl mode-map``, as GUIDED.  HOLD is
another name for LOITER (PX4's and MAVSDK's word); ``mode hold`` needs the
map to say LOITER, so the map lists the names above.
"""

from __future__ import annotations

from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.modes import (
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_AUTO_RTL,
    PX4_MAIN_AUTO,
    PX4_MAIN_MANUAL,
    FlightMode,
)

PX4_MAIN_OFFBOARD = 6

MANUAL = FlightMode("MANUAL", PX4_MAIN_MANUAL)
LOITER = FlightMode("LOITER", PX4_MAIN_AUTO, PX4_AUTO_LOITER, M.MAV_STANDARD_MODE_POSITION_HOLD)
AUTO = FlightMode("AUTO", PX4_MAIN_AUTO, PX4_AUTO_MISSION, M.MAV_STANDARD_MODE_MISSION)
RTL = FlightMode("RTL", PX4_MAIN_AUTO, PX4_AUTO_RTL, M.MAV_STANDARD_MODE_SAFE_RECOVERY)
LAND = FlightMode("LAND", PX4_MAIN_AUTO, PX4_AUTO_LAND, M.MAV_STANDARD_MODE_LAND)
GUIDED = FlightMode("GUIDED", PX4_MAIN_OFFBOARD)

MODES: tuple[FlightMode, ...] = (MANUAL, LOITER, AUTO, RTL, LAND, GUIDED)
BY_NAME = {m.name: m for m in MODES} | {"HOLD": LOITER, "MISSION": AUTO}

#: failsafe actions (FS_RC_ACTION, FS_GCS_ACTION, FS_BATT_ACTION, FENCE_ACTION)
ACT_NONE, ACT_RTL, ACT_LOITER, ACT_LAND = 0, 1, 2, 3
ACTION_MODE = {ACT_RTL: RTL, ACT_LOITER: LOITER, ACT_LAND: LAND}
ACTION_DOC = "0 report only, 1 RTL, 2 LOITER, 3 LAND"


def arming_problems(nav, gps, checks: int = 1) -> list[str]:
    """Why the vehicle may not arm now (empty: it may).  ``checks`` 0 skips them (ARM_CHECK)."""
    if not checks:
        return []
    out = []
    if gps is None or int(getattr(gps, "fix_type", 0)) < 3:
        out.append("no 3D GPS fix")
    if nav is None or not nav.converged:
        out.append("estimator not converged")
    return out
