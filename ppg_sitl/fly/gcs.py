"""A small ground-station link for ``fly``: one UDP socket, the messages it needs decoded.

At ``--speedup max`` the vehicle sends its default telemetry (about 70 messages a
simulated second) a hundred or more times faster than real time.  Decoding all
of it with pymavlink would cost the client more CPU than the vehicle spends
flying; each datagram holds one packet, so the message id is read from its
header and only the wanted messages are decoded (CRC-checked by pymavlink).
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Iterable

os.environ.setdefault("MAVLINK20", "1")

from ppg_sitl.fly.missionfile import Item  # noqa: E402
from ppg_sitl.sitl.mavlink.dialect import mavlink as M  # noqa: E402
from ppg_sitl.sitl.mavlink.dialect import new_codec  # noqa: E402

#: what fly decodes; everything else is counted and dropped
WANTED = frozenset({
    M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_MISSION_CURRENT,
    M.MAVLINK_MSG_ID_MISSION_ITEM_REACHED, M.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    M.MAVLINK_MSG_ID_MISSION_REQUEST, M.MAVLINK_MSG_ID_MISSION_ACK, M.MAVLINK_MSG_ID_COMMAND_ACK,
    M.MAVLINK_MSG_ID_STATUSTEXT, M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, M.MAVLINK_MSG_ID_MISSION_COUNT,
    M.MAVLINK_MSG_ID_MISSION_ITEM_INT, M.MAVLINK_MSG_ID_PARAM_VALUE,
})


#: the two frequent ones are unpacked straight from the payload (no CRC check: loopback UDP),
#: several times cheaper than pymavlink's decode
FAST = {M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: M.MAVLink_hil_state_quaternion_message,
        M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: M.MAVLink_servo_output_raw_message}


class FastMsg:
    """A decoded message's fields as attributes (what the recorder reads), with get_type()."""

    def __init__(self, name: str):
        self._name = name

    def get_type(self) -> str:
        return self._name


def fast_decode(cls, payload: bytes) -> FastMsg:
    """Unpack a MAVLink 2 payload (trailing zeros may be truncated) of message class ``cls``."""
    u = cls.unpacker
    vals = u.unpack(payload[:u.size].ljust(u.size, b"\0"))
    m = FastMsg(cls.msgname)
    d = m.__dict__
    i = 0
    for name, n in zip(cls.ordered_fieldnames, cls.array_lengths):
        if n:
            d[name] = vals[i:i + n]
            i += n
        else:
            d[name] = vals[i]
            i += 1
    return m


class LinkError(RuntimeError):
    pass


class GcsLink:
    """The GCS end: bound on a free port on 127.0.0.1; learns the vehicle's address from its
    first packet.  ``on_message(msg)`` sees every decoded message from ``sysid``."""

    def __init__(self, sysid: int = 1, on_message: Callable | None = None,
                 wanted: Iterable[int] = WANTED):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.sysid = sysid
        self.codec = new_codec(255, M.MAV_COMP_ID_MISSIONPLANNER)
        self.decoder = new_codec(255, M.MAV_COMP_ID_MISSIONPLANNER)
        self.decoder.robust_parsing = True
        self.peer = None
        self.on_message = on_message
        self.wanted = frozenset(wanted)
        self.received = 0
        self.decoded = 0
        self.bad = 0
        self._hb_next = 0.0
        self._queue: list = []  #: decoded messages waited for by the protocol helpers
        self.statustexts: list[str] = []

    def close(self) -> None:
        self.sock.close()

    # ------------------------------------------------------------------ wire
    def send(self, msg) -> None:
        if self.peer is None:
            raise LinkError("no packet from the vehicle yet")
        self.sock.sendto(msg.pack(self.codec), self.peer)

    def heartbeat(self, now: float | None = None) -> None:
        """A GCS heartbeat once a wall second (the vehicle's GCS-loss failsafe listens for it)."""
        now = time.monotonic() if now is None else now
        if now >= self._hb_next and self.peer is not None:
            self._hb_next = now + 1.0
            self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  M.MAV_STATE_ACTIVE, 3))

    def pump(self, timeout: float = 0.05, limit: int = 5000) -> int:
        """Receive what has arrived (waiting up to ``timeout`` for the first datagram; 0: none)."""
        sock = self.sock
        if timeout > 0:
            sock.settimeout(timeout)
        else:
            sock.setblocking(False)
        n = 0
        try:
            data, addr = sock.recvfrom(65536)
        except (TimeoutError, BlockingIOError):
            return 0
        sock.setblocking(False)
        wanted = self.wanted
        while True:
            n += 1
            self.received += 1
            if len(data) >= 10:
                b0 = data[0]
                if b0 == 0xFD:
                    mid = data[7] | data[8] << 8 | data[9] << 16
                    sysid = data[5]
                elif b0 == 0xFE:
                    mid = data[5]
                    sysid = data[3]
                else:
                    mid = -1
                    sysid = -1
                if mid in wanted and sysid == self.sysid:
                    if self.peer is None:
                        self.peer = addr
                    cls = FAST.get(mid) if b0 == 0xFD else None
                    if cls is not None and self.on_message is not None:
                        self.decoded += 1
                        self.on_message(fast_decode(cls, data[10:10 + data[1]]))
                    else:
                        self._decode(data)
                elif self.peer is None and sysid == self.sysid:
                    self.peer = addr
            if n >= limit:
                break
            try:
                data, addr = sock.recvfrom(65536)
            except (BlockingIOError, TimeoutError):
                break
        return n

    def _decode(self, data: bytes) -> None:
        try:
            msgs = (self.decoder.decode(bytearray(data)),)
        except Exception:  # noqa: BLE001 - a bad packet is counted, never fatal
            self.bad += 1
            return
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad += 1
                continue
            self.decoded += 1
            if m.get_type() == "STATUSTEXT":
                self.statustexts.append(m.text)
            if self.on_message is not None:
                self.on_message(m)
            self._queue.append(m)
        if len(self._queue) > 2000:
            del self._queue[:1000]

    def wait(self, types: str | Iterable[str], timeout: float, cond=None, idle: Callable | None = None):
        """The next decoded message of ``types`` (pumping the socket) or None after ``timeout``."""
        types = {types} if isinstance(types, str) else set(types)
        deadline = time.monotonic() + timeout
        while True:
            for i, m in enumerate(self._queue):
                if m.get_type() in types and (cond is None or cond(m)):
                    del self._queue[:i + 1]
                    return m
            self._queue.clear()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.pump(min(left, 0.05))
            if self.peer is not None:
                self.heartbeat()
            if idle is not None:
                idle()

    # ------------------------------------------------------------------ protocols
    def command_long(self, command: int, *params: float, timeout: float = 1.5, tries: int = 3,
                     idle: Callable | None = None):
        """COMMAND_LONG with re-sends (confirmation counting up); the COMMAND_ACK or None."""
        p = list(params) + [0.0] * (7 - len(params))
        for k in range(tries):
            self._queue.clear()
            self.send(M.MAVLink_command_long_message(self.sysid, 1, command, k, *p))
            ack = self.wait("COMMAND_ACK", timeout, cond=lambda m: m.command == command, idle=idle)
            if ack is not None and ack.result != M.MAV_RESULT_IN_PROGRESS:
                return ack
        return None

    def command_int(self, command: int, frame: int, p1: float = 0.0, p2: float = 0.0,
                    p3: float = 0.0, p4: float = 0.0, lat_deg: float = 0.0, lon_deg: float = 0.0,
                    alt_m: float = 0.0, timeout: float = 1.5, tries: int = 3,
                    idle: Callable | None = None):
        """COMMAND_INT (lat/lon as degE7, ``alt_m`` in ``frame``) with re-sends; the COMMAND_ACK
        or None."""
        x, y = int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7))
        for _ in range(tries):
            self._queue.clear()
            self.send(M.MAVLink_command_int_message(self.sysid, 1, frame, command, 0, 0,
                                                    p1, p2, p3, p4, x, y, float(alt_m)))
            ack = self.wait("COMMAND_ACK", timeout, cond=lambda m: m.command == command, idle=idle)
            if ack is not None and ack.result != M.MAV_RESULT_IN_PROGRESS:
                return ack
        return None

    def param_set(self, name: str, value: float, timeout: float = 1.5, tries: int = 3,
                  idle: Callable | None = None):
        """PARAM_SET (REAL32) with re-sends; the PARAM_VALUE echo of ``name`` or None."""
        pid = name.encode()
        for _ in range(tries):
            self._queue.clear()
            self.send(M.MAVLink_param_set_message(self.sysid, 1, pid, float(value),
                                                  M.MAV_PARAM_TYPE_REAL32))
            m = self.wait("PARAM_VALUE", timeout, idle=idle,
                          cond=lambda m: (m.param_id.decode(errors="replace") if isinstance(m.param_id, bytes)
                                          else m.param_id).rstrip("\0") == name)
            if m is not None:
                return m
        return None

    def upload_mission(self, items: list[Item], mission_type: int = 0, timeout: float = 20.0,
                       idle: Callable | None = None) -> int:
        """MISSION_COUNT, then MISSION_ITEM_INT for each MISSION_REQUEST_INT (or the old
        MISSION_REQUEST) until MISSION_ACK; returns its MAV_MISSION_RESULT (raises on timeout)."""
        deadline = time.monotonic() + timeout
        self._queue.clear()
        count = M.MAVLink_mission_count_message(self.sysid, 1, len(items), mission_type)
        self.send(count)
        sent_any = False
        sent_last = False
        restarts = 0
        while time.monotonic() < deadline:
            m = self.wait(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), 3.0,
                          cond=lambda m: getattr(m, "mission_type", 0) == mission_type, idle=idle)
            if m is None:
                if not sent_any:
                    self.send(count)  # the COUNT was lost
                continue
            if m.get_type() == "MISSION_ACK":
                # a refusal before the last item went out may belong to an upload the vehicle
                # restarted (a COUNT sent twice): start over, a few times
                if (int(m.type) == M.MAV_MISSION_OPERATION_CANCELLED and not sent_last
                        and restarts < 3):
                    restarts += 1
                    sent_any = False
                    self._queue.clear()
                    self.send(count)
                    continue
                return int(m.type)
            seq = int(m.seq)
            if not 0 <= seq < len(items):
                continue
            sent_any = True
            sent_last = sent_last or seq == len(items) - 1
            it = items[seq]
            self.send(M.MAVLink_mission_item_int_message(
                self.sysid, 1, seq, it.frame, it.command, it.current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4,
                int(round(it.lat_deg * 1e7)), int(round(it.lon_deg * 1e7)), it.alt_m, mission_type))
        raise LinkError(f"mission upload of {len(items)} items timed out")

    def download_mission(self, mission_type: int = 0, timeout: float = 20.0) -> list:
        """MISSION_REQUEST_LIST, then MISSION_REQUEST_INT only (as QGroundControl does)."""
        deadline = time.monotonic() + timeout
        self._queue.clear()
        req = M.MAVLink_mission_request_list_message(self.sysid, 1, mission_type)
        self.send(req)
        cnt = None
        while cnt is None and time.monotonic() < deadline:
            cnt = self.wait("MISSION_COUNT", 1.0)
            if cnt is None:
                self.send(req)
        if cnt is None:
            raise LinkError("no MISSION_COUNT")
        out = []
        while len(out) < cnt.count and time.monotonic() < deadline:
            seq = len(out)
            self.send(M.MAVLink_mission_request_int_message(self.sysid, 1, seq, mission_type))
            m = self.wait("MISSION_ITEM_INT", 1.0, cond=lambda m, s=seq: m.seq == s)
            if m is not None:
                out.append(m)
        if len(out) < cnt.count:
            raise LinkError(f"mission download: {len(out)} of {cnt.count} items")
        self.send(M.MAVLink_mission_ack_message(self.sysid, 1, M.MAV_MISSION_ACCEPTED, mission_type))
        return out
