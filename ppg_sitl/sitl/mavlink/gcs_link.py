"""Ground-station data-link monitor: the GCS heartbeat and its loss failsafe.

A ground station announces itself with HEARTBEAT type MAV_TYPE_GCS (QGC,
MAVProxy and MAVSDK all do).  Once one has been heard, silence longer than
``FS_GCS_TIMEOUT`` is a data-link loss; ``FS_GCS_ENABLE`` = 1 turns the
failsafe on (0: the loss is only reported in the log).

The link is real even when the simulation is not: the loss is declared when
the GCS has been silent for the timeout both in simulated time and on the
wall clock.  In real time the two agree; at ``--speedup 50`` a GCS beating
at 1 Hz (wall) is not lost because 50 simulated seconds pass between its
heartbeats; in slow motion the simulated clock decides.  Lock-step runs
without a GCS are unaffected and stay deterministic.

On loss and on regain the monitor calls ``on_change(lost: bool, text)``;
the process reports it (STATUSTEXT, system_status CRITICAL) and hands it to
the autopilot slot (``autopilot.on_failsafe("gcs", lost)``).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from ppg_sitl.sitl.mavlink.dialect import mavlink

M = mavlink


class GcsLink:
    def __init__(self, timeout_s: float = 5.0, enabled: bool = True,
                 on_change: Callable[[bool, str], None] | None = None, clock=time.monotonic):
        self.timeout_s = float(timeout_s)
        self.enabled = bool(enabled)
        self.on_change = on_change
        self.clock = clock
        self.last_sim: float | None = None
        self.last_wall: float | None = None
        self.lost = False

    @property
    def failsafe(self) -> bool:
        """The failsafe is in force (enabled and the link lost)."""
        return self.enabled and self.lost

    def heartbeat(self, t_sim: float, msg) -> None:
        """Feed every HEARTBEAT received; only GCS heartbeats count."""
        if int(msg.type) != M.MAV_TYPE_GCS:
            return
        self.last_sim = t_sim
        self.last_wall = self.clock()
        if self.lost:
            self.lost = False
            if self.on_change is not None:
                self.on_change(False, "GCS link regained")

    def poll(self, t_sim: float) -> None:
        """Check for a loss (call at a few Hz)."""
        if self.lost or self.last_sim is None:
            return
        silent_sim = t_sim - self.last_sim
        silent_wall = self.clock() - self.last_wall
        if silent_sim > self.timeout_s and silent_wall > self.timeout_s:
            self.lost = True
            if self.on_change is not None:
                self.on_change(True, f"GCS link lost: no heartbeat for {min(silent_sim, silent_wall):.1f} s")
