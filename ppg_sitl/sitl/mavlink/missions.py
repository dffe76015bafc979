"""Mission store and the MAVLink mission protocol (upload, download, clear).

The store keeps one list of MISSION_ITEM_INT-like items per mission_type
(0 mission, 1 fence, 2 rally).  The autopilot reads ``store.items(0)`` and
``store.current``; it may set ``store.supported_commands`` to reject items it
cannot fly (MAV_MISSION_UNSUPPORTED) and ``store.on_change`` to hear about a
new mission.  Nothing here flies the mission.

Upload: MISSION_COUNT → MISSION_REQUEST_INT 0..n-1 (re-requested after a
timeout, 5 tries) → MISSION_ACK after the last item.  A failed upload leaves
the old mission in place.  Download: MISSION_REQUEST_LIST → MISSION_COUNT →
MISSION_ITEM_INT per request (MISSION_REQUEST and MISSION_ITEM are answered
with the _INT forms).  MISSION_CLEAR_ALL and COUNT 0 clear.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ppg_sitl.sitl.mavlink.dialect import mavlink

M = mavlink


@dataclass(frozen=True)
class MissionItem:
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


class MissionStore:
    def __init__(self):
        self._items: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        self.current = 0
        self.supported_commands: set[int] | None = None  #: None = accept every command
        self.on_change: Callable[[int], None] | None = None

    def items(self, mission_type: int = 0) -> list[MissionItem]:
        return list(self._items.get(mission_type, []))

    def replace(self, mission_type: int, items: list[MissionItem]) -> None:
        self._items[mission_type] = list(items)
        if mission_type == 0:
            self.current = 0
        if self.on_change is not None:
            self.on_change(mission_type)


class MissionProtocol:
    ITEM_TIMEOUT_S = 0.5
    RETRIES = 5

    def __init__(self, store: MissionStore, send: Callable, sysid: int, compid: int = 1):
        self.store = store
        self.send = send
        self.sysid = sysid
        self.compid = compid
        self._up = None  # (peer, mission_type, count, items, next_seq, deadline, tries)

    def _ack(self, peer, mtype, result):
        self.send(M.MAVLink_mission_ack_message(peer[0], peer[1], result, mtype))

    def _request(self, t):
        peer, mtype, count, items, seq, _, tries = self._up
        self.send(M.MAVLink_mission_request_int_message(peer[0], peer[1], seq, mtype))
        self._up = (peer, mtype, count, items, seq, t + self.ITEM_TIMEOUT_S, tries)

    def handle(self, t: float, msg) -> bool:
        """``t`` is the wall clock: the item timeouts are the link's, not the simulation's."""
        typ = msg.get_type()
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = int(getattr(msg, "mission_type", 0))
        if typ == "MISSION_COUNT":
            if mtype not in (0, 1, 2):
                self._ack(peer, mtype, M.MAV_MISSION_UNSUPPORTED)
                return True
            n = int(msg.count)
            if n == 0:
                self.store.replace(mtype, [])
                self._up = None
                self._ack(peer, mtype, M.MAV_MISSION_ACCEPTED)
                return True
            if n > 1000:
                self._ack(peer, mtype, M.MAV_MISSION_NO_SPACE)
                return True
            self._up = (peer, mtype, n, [], 0, 0.0, 0)
            self._request(t)
            return True
        if typ in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self._up
            if up is None or up[1] != mtype:
                self._ack(peer, mtype, M.MAV_MISSION_DENIED)
                return True
            upeer, _, count, items, seq, _, _ = up
            if msg.seq != seq:
                if msg.seq < seq:
                    return True  # a duplicate of one we already have
                self._ack(peer, mtype, M.MAV_MISSION_INVALID_SEQUENCE)
                return True
            if typ == "MISSION_ITEM_INT":
                x, y = int(msg.x), int(msg.y)
            else:
                x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
            vals = (msg.param1, msg.param2, msg.param3, msg.param4, msg.z)
            if any(v != v for v in (msg.z,)):  # NaN altitude is never valid
                self._ack(peer, mtype, M.MAV_MISSION_INVALID_PARAM7)
                self._up = None
                return True
            sup = self.store.supported_commands
            if mtype == 0 and sup is not None and msg.command not in sup:
                self._ack(peer, mtype, M.MAV_MISSION_UNSUPPORTED)
                self._up = None
                return True
            items = items + [MissionItem(seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                                         *vals[:4], x, y, float(vals[4]), mtype)]
            if len(items) == count:
                self.store.replace(mtype, items)
                self._up = None
                self._ack(upeer, mtype, M.MAV_MISSION_ACCEPTED)
            else:
                self._up = (upeer, mtype, count, items, seq + 1, 0.0, 0)
                self._request(t)
            return True
        if typ == "MISSION_REQUEST_LIST":
            self.send(M.MAVLink_mission_count_message(peer[0], peer[1], len(self.store.items(mtype)),
                                                      mtype))
            return True
        if typ in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self.store.items(mtype)
            if not 0 <= msg.seq < len(items):
                self._ack(peer, mtype, M.MAV_MISSION_INVALID_SEQUENCE)
                return True
            it = items[msg.seq]
            self.send(M.MAVLink_mission_item_int_message(
                peer[0], peer[1], it.seq, it.frame, it.command,
                1 if (mtype == 0 and it.seq == self.store.current) else 0, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype))
            return True
        if typ == "MISSION_CLEAR_ALL":
            if mtype == M.MAV_MISSION_TYPE_ALL:
                for k in (0, 1, 2):
                    self.store.replace(k, [])
            else:
                self.store.replace(mtype, [])
            self._ack(peer, mtype, M.MAV_MISSION_ACCEPTED)
            return True
        if typ == "MISSION_ACK":
            return True  # end of a download
        if typ == "MISSION_SET_CURRENT":
            if 0 <= msg.seq < len(self.store.items(0)):
                self.store.current = int(msg.seq)
                self.send(self.current_msg())
            return True
        return False

    def current_msg(self):
        n = len(self.store.items(0))
        return M.MAVLink_mission_current_message(self.store.current if n else 0, n, 0, 0)

    def poll(self, t: float) -> None:
        """Re-request a missing item after a timeout; give up after RETRIES."""
        up = self._up
        if up is None or t < up[5]:
            return
        if up[6] >= self.RETRIES:
            self._ack(up[0], up[1], M.MAV_MISSION_OPERATION_CANCELLED)
            self._up = None
            return
        self._up = up[:6] + (up[6] + 1,)
        self._request(t)
        self._up = self._up[:6] + (up[6] + 1,)
