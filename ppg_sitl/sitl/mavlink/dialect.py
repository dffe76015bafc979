"""The MAVLink dialect spoken by the vehicle (MAVLink 2 only).

``development`` is ``common`` plus the standard-modes messages
(AVAILABLE_MODES, CURRENT_MODE) the autopilot will need; every message the
vehicle sends today is in ``common``.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import development as mavlink  # noqa: E402

__all__ = ["mavlink", "new_codec"]


def new_codec(sysid: int = 1, compid: int = 1):
    """A pymavlink codec object (packer or parser) with robust parsing on."""
    codec = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    codec.robust_parsing = True
    return codec
