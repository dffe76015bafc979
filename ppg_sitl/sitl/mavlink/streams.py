"""Telemetry streams: which message goes out how often, and REQUEST_DATA_STREAM groups.

Rates are in simulated time.  ``SET_MESSAGE_INTERVAL`` (511) sets one
message's interval (-1 off, 0 default); ``REQUEST_DATA_STREAM`` raises the
rate of a group of messages (it never lowers a rate below its default: that
is the floor) and start_stop = 0 turns the group off.

HIL_STATE_QUATERNION carries the *true* state (payload attitude quaternion,
body rates, position, NED velocity, airspeeds, specific force in mG) for
tests and tools; it is not a sensor reading.
"""

from __future__ import annotations

import math

from ppg_sitl.sitl.mavlink.dialect import mavlink

M = mavlink

#: message id -> default rate in Hz (0 = off unless requested)
DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 4.0,
    M.MAVLINK_MSG_ID_RC_CHANNELS: 2.0,
    M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 0.0,
    M.MAVLINK_MSG_ID_WIND_COV: 1.0,  #: the autopilot's wind estimate (none without one)
    M.MAVLINK_MSG_ID_CURRENT_MODE: 0.5,
    M.MAVLINK_MSG_ID_HIL_SENSOR: 0.0,  #: for an external autopilot (PX4's simulator interface)
    M.MAVLINK_MSG_ID_HIL_GPS: 0.0,
}

#: REQUEST_DATA_STREAM stream id -> messages
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_GPS_RAW_INT),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                                        M.MAVLINK_MSG_ID_MISSION_CURRENT,
                                        M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_RC_CHANNELS, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_SYSTEM_TIME,
                               M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_CURRENT_MODE,
                               M.MAVLINK_MSG_ID_WIND_COV),
}
DATA_STREAMS[M.MAV_DATA_STREAM_ALL] = tuple(sorted({m for v in DATA_STREAMS.values() for m in v}))

MAX_RATE_HZ = 400.0
#: REQUEST_DATA_STREAM rates are capped here: one "all streams at 65535 Hz" would otherwise send
#: every stream at the physics rate (~6000 packets/s; measured: 90 % of the real-time steps
#: late).  SET_MESSAGE_INTERVAL, one message at a time, still goes up to MAX_RATE_HZ.
STREAM_MAX_HZ = 50.0


class StreamScheduler:
    """Per-message intervals and next due times, in simulated seconds."""

    def __init__(self, min_interval_s: float = 1.0 / MAX_RATE_HZ):
        self.min_interval_s = min_interval_s
        self.interval: dict[int, float] = {}
        self.next_due: dict[int, float] = {}
        self._earliest = 0.0
        for mid, hz in DEFAULT_RATES_HZ.items():
            self._set(mid, 1.0 / hz if hz > 0 else -1.0, 0.0)

    def supported(self, msgid: int) -> bool:
        return msgid in DEFAULT_RATES_HZ

    def _set(self, msgid: int, interval_s: float, now: float) -> None:
        if interval_s < 0:
            self.interval[msgid] = -1.0
            self.next_due.pop(msgid, None)
        else:
            interval_s = max(interval_s, self.min_interval_s)
            self.interval[msgid] = interval_s
            self.next_due[msgid] = now
        self._earliest = min(self.next_due.values(), default=math.inf)

    def set_interval_us(self, msgid: int, interval_us: float, now: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics; False for a message that is not streamed."""
        if msgid not in DEFAULT_RATES_HZ or not math.isfinite(interval_us):
            return False
        if interval_us == 0:
            hz = DEFAULT_RATES_HZ[msgid]
            self._set(msgid, 1.0 / hz if hz > 0 else -1.0, now)
        elif interval_us < 0:
            self._set(msgid, -1.0, now)
        else:
            self._set(msgid, interval_us * 1e-6, now)
        return True

    def interval_us(self, msgid: int) -> int:
        iv = self.interval.get(msgid)
        if iv is None:
            return 0
        return -1 if iv < 0 else int(round(iv * 1e6))

    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool, now: float) -> bool:
        ids = DATA_STREAMS.get(stream_id)
        if ids is None:
            return False
        for mid in ids:
            default = DEFAULT_RATES_HZ[mid]
            if not start or rate_hz <= 0:
                if mid != M.MAVLINK_MSG_ID_HEARTBEAT:
                    self._set(mid, -1.0, now)
                continue
            hz = min(max(float(rate_hz), default), max(default, STREAM_MAX_HZ))
            self._set(mid, 1.0 / hz, now)
        return True

    def due(self, now: float) -> list[int]:
        """Message ids due at ``now`` (each rescheduled on its own grid, without drift)."""
        if now + 1e-9 < self._earliest:
            return []
        out = []
        for mid, t in self.next_due.items():
            if now + 1e-9 >= t:
                out.append(mid)
                iv = self.interval[mid]
                nt = t + iv
                if nt + 1e-9 < now:  # fell behind (e.g. a rate raised): skip ahead
                    nt = now + iv
                self.next_due[mid] = nt
        self._earliest = min(self.next_due.values(), default=math.inf)
        return out


def statustext_msgs(text: str, severity: int, text_id: int) -> list:
    """STATUSTEXT, chunked in 50-byte pieces with ``id``/``chunk_seq`` when longer."""
    raw = text.encode("ascii", errors="replace")
    if len(raw) <= 50:
        return [M.MAVLink_statustext_message(severity, raw, 0, 0)]
    chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)]
    return [M.MAVLink_statustext_message(severity, c, text_id, i) for i, c in enumerate(chunks)]


