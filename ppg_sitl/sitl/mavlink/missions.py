"""Mission store and the MAVLink mission protocol (upload, download, clear).

The store keeps one list of MISSION_ITEM_INT-like items per mission_type
(0 mission, 1 fence, 2 rally).  The autopilot reads ``store.items(0)`` and
``store.current``; it may set ``store.supported_commands`` to reject items it
cannot fly (MAV_MISSION_UNSUPPORTED) and ``store.on_change`` to hear about a
new mission.  Nothing here flies the mission.

Upload: MISSION_COUNT → MISSION_REQUEST_INT 0..n-1 (re-requested every 250 ms,
cancelled after 5 s without an item, as PX4) → MISSION_ACK after the last item.  A failed upload leaves
the old mission in place.  Download: MISSION_REQUEST_LIST → MISSION_COUNT →
MISSION_ITEM_INT per request (MISSION_REQUEST and MISSION_ITEM are answered
with the _INT forms).  MISSION_CLEAR_ALL and COUNT 0 clear.

Lossy links: an item with the previous sequence number (our request was lost)
is requested again at once; other out-of-order items are ignored.  When the
final MISSION_ACK is lost, the client resends the last item: as PX4 does
(mavlink_mission.cpp), that duplicate after a completed upload is answered
MISSION_ACK ACCEPTED again.  Every item is checked on arrival (:func:`check_item`):
a NaN or infinite coordinate, or one that no int32 field holds, is answered
with its MAV_MISSION_INVALID_PARAMn error and aborts the upload.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from ppg_sitl.sitl.mavlink.dialect import mavlink
from ppg_sitl.sitl.mavlink.mission_item import MissionItem

M = mavlink


class MissionStore:
    def __init__(self):
        self._items: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        self.current = 0
        self.supported_commands: set[int] | None = None  #: None = accept every command
        self.mission_state = 0  #: MAV_MISSION_STATE for MISSION_CURRENT, kept by the autopilot (0 unknown)
        self.mission_mode = 0  #: MISSION_CURRENT.mission_mode: 1 in mission mode, 2 suspended (0 unknown)
        self.on_change: Callable[[int], None] | None = None

    def items(self, mission_type: int = 0) -> list[MissionItem]:
        return list(self._items.get(mission_type, []))

    def replace(self, mission_type: int, items: list[MissionItem]) -> None:
        self._items[mission_type] = list(items)
        if mission_type == 0:
            self.current = 0
        if self.on_change is not None:
            self.on_change(mission_type)


GLOBAL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                           M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                           M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
INT32_MAX = 2**31 - 1
_PARAM_ERRORS = (M.MAV_MISSION_INVALID_PARAM1, M.MAV_MISSION_INVALID_PARAM2, M.MAV_MISSION_INVALID_PARAM3,
                 M.MAV_MISSION_INVALID_PARAM4)


def check_item(msg, is_float: bool) -> tuple[int | None, int, int]:
    """(MAV_MISSION error or None, x, y as stored) for an uploaded MISSION_ITEM(_INT).

    param1..4 may be NaN ("unset", QGC sends a NaN yaw) but not infinite; x and y
    (MISSION_ITEM's floats stored with MISSION_ITEM_INT's scaling) must fit MISSION_ITEM_INT's int32 fields, and
    in a global frame be a latitude and a longitude; z must be finite.  What is refused here
    could not be downloaded again."""
    for v, err in zip((msg.param1, msg.param2, msg.param3, msg.param4), _PARAM_ERRORS, strict=True):
        if math.isinf(v):
            return err, 0, 0
    if is_float:  # MISSION_ITEM_INT's scaling: degrees * 1e7, local metres * 1e4, params as is
        scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1.0 if msg.frame == M.MAV_FRAME_MISSION else 1e4
        xy = []
        for v in (msg.x, msg.y):
            f = v * scale
            xy.append(int(round(f)) if math.isfinite(f) and abs(f) <= INT32_MAX else None)
        x, y = xy
    else:
        x, y = int(msg.x), int(msg.y)
    if x is None or (msg.frame in GLOBAL_FRAMES and abs(x) > 900000000):
        return M.MAV_MISSION_INVALID_PARAM5_X, 0, 0
    if y is None or (msg.frame in GLOBAL_FRAMES and abs(y) > 1800000000):
        return M.MAV_MISSION_INVALID_PARAM6_Y, 0, 0
    if not math.isfinite(msg.z):
        return M.MAV_MISSION_INVALID_PARAM7, 0, 0
    return None, x, y


class MissionProtocol:
    ITEM_TIMEOUT_S = 0.25  #: re-request a missing item after this long (PX4: 250 ms)
    PROTOCOL_TIMEOUT_S = 5.0  #: cancel an upload when nothing came for this long (PX4: 5 s)

    def __init__(self, store: MissionStore, send: Callable, sysid: int, compid: int = 1):
        self.store = store
        self.send = send
        self.sysid = sysid
        self.compid = compid
        self._up = None  # (peer, mission_type, count, items, next_seq, deadline, last_received)
        self._done = None  # (peer, mission_type, count) of the last upload that completed

    def _item(self, t, msg, typ, peer, mtype) -> None:
        up = self._up
        if up is None:
            done = self._done
            if done is not None and done[:2] == (peer, mtype) and msg.seq == done[2] - 1:
                # the last item again after the upload completed: our final ACK was lost and the
                # client resends that item (MAVSDK, QGC); as PX4 does, ACK the stored mission again
                self._ack(peer, mtype, M.MAV_MISSION_ACCEPTED)
            else:
                self._ack(peer, mtype, M.MAV_MISSION_DENIED)  # no upload in progress
            return
        upeer, utype, count, items, seq, _, _ = up
        if utype != mtype:
            self._ack(peer, mtype, M.MAV_MISSION_DENIED)
            return
        if msg.seq != seq:
            if msg.seq == seq - 1:
                self._request(t)  # our request for the next one was lost: ask again at once
            return  # any other sequence number is ignored (as PX4 does); the timeout re-requests
        err, x, y = check_item(msg, typ == "MISSION_ITEM")
        if err is None:
            sup = self.store.supported_commands
            if mtype == 0 and sup is not None and msg.command not in sup:
                err = M.MAV_MISSION_UNSUPPORTED
        if err is not None:
            self._ack(peer, mtype, err)
            self._up = None
            return
        items = items + [MissionItem(seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                                     float(msg.param1), float(msg.param2), float(msg.param3),
                                     float(msg.param4), x, y, float(msg.z), mtype)]
        if len(items) == count:
            self.store.replace(mtype, items)
            self._up = None
            self._done = (upeer, mtype, count)
            self._ack(upeer, mtype, M.MAV_MISSION_ACCEPTED)
        else:
            self._up = (upeer, mtype, count, items, seq + 1, 0.0, t)
            self._request(t)

    def _ack(self, peer, mtype, result):
        self.send(M.MAVLink_mission_ack_message(peer[0], peer[1], result, mtype))

    def _request(self, t):
        peer, mtype, count, items, seq, _, last = self._up
        self.send(M.MAVLink_mission_request_int_message(peer[0], peer[1], seq, mtype))
        self._up = (peer, mtype, count, items, seq, t + self.ITEM_TIMEOUT_S, last)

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
            self._done = None
            if n == 0:
                self.store.replace(mtype, [])
                self._up = None
                self._ack(peer, mtype, M.MAV_MISSION_ACCEPTED)
                return True
            if n > 1000:
                self._ack(peer, mtype, M.MAV_MISSION_NO_SPACE)
                return True
            self._up = (peer, mtype, n, [], 0, 0.0, t)
            self._request(t)
            return True
        if typ in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(t, msg, typ, peer, mtype)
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
            self._done = None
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
        return M.MAVLink_mission_current_message(self.store.current if n else 0, n, self.store.mission_state,
                                                 self.store.mission_mode)

    def poll(self, t: float) -> None:
        """Re-request a missing item every ITEM_TIMEOUT_S; cancel after PROTOCOL_TIMEOUT_S of silence."""
        up = self._up
        if up is None or t < up[5]:
            return
        if t - up[6] > self.PROTOCOL_TIMEOUT_S:
            self._ack(up[0], up[1], M.MAV_MISSION_OPERATION_CANCELLED)
            self._up = None
            return
        self._request(t)
