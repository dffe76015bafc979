"""Bundled autopilot: estimation, guidance and control, no sockets (issue 8).

``create_autopilot(process)`` plugs it into the vehicle process's slot (see
ppg_sitl/sitl/process.py); ``MODES`` are its flight modes (``ppg-sitl mode-map``).
"""

from autopilot.modes import MODES

__all__ = ["MODES", "create_autopilot"]


def create_autopilot(process=None):
    from autopilot.core import create_autopilot as _create

    return _create(process)
