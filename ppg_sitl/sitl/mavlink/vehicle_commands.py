"""The commands the vehicle process serves itself (the autopilot slot serves the rest).

Each handler gets a normalised :class:`~ppg_sitl.sitl.mavlink.command_protocol.Command`
and returns a MAV_RESULT; what must go out after the COMMAND_ACK (the
requested message) is left in ``process.after_ack``.  Served here:
REQUEST_MESSAGE, SET/GET_MESSAGE_INTERVAL, GET_HOME_POSITION,
REQUEST_AUTOPILOT_CAPABILITIES, DO_SET_HOME, DO_SET_MODE and
DO_SET_STANDARD_MODE (through the mode service).

Every parameter that ends up in an integer field is checked before a command
is accepted (a message id must be a whole number that fits MESSAGE_INTERVAL's
uint16, an interval must fit its int32 microseconds, a home altitude must fit
HOME_POSITION's int32 millimetres with room for GLOBAL_POSITION_INT's
relative altitude): anything else is DENIED and changes nothing.  HEARTBEAT
cannot be turned off or slowed below 1 Hz.
"""

from __future__ import annotations

import math

from ppg_sitl.sim.geo import ned_to_geodetic
from ppg_sitl.sitl.mavlink.command_protocol import INT32_MAX, MSG_ID_MAX, whole
from ppg_sitl.sitl.mavlink.dialect import mavlink

M = mavlink
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255  #: 0.1.0, FIRMWARE_VERSION_TYPE_OFFICIAL
HOME_ALT_RANGE_M = (-1000.0, 20000.0)  #: a home below the Dead Sea or above any runway is refused
INTERVAL_ID_MAX = 65535  #: MESSAGE_INTERVAL.message_id is a uint16
HEARTBEAT_MAX_INTERVAL_US = 1e6  #: HEARTBEAT never slower than 1 Hz (MAVSDK drops a link after ~3 s)


class VehicleCommands:
    def __init__(self, process):
        self.p = process

    def register(self, c) -> None:
        """Serve our commands through the CommandDispatcher ``c``."""
        c.register(M.MAV_CMD_REQUEST_MESSAGE, self._cmd_request_message)
        c.register(M.MAV_CMD_SET_MESSAGE_INTERVAL, self._cmd_set_interval)
        c.register(M.MAV_CMD_GET_MESSAGE_INTERVAL, self._cmd_get_interval)
        c.register(M.MAV_CMD_GET_HOME_POSITION, self._cmd_get_home)
        c.register(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, self._cmd_capabilities)
        c.register(M.MAV_CMD_DO_SET_HOME, self._cmd_set_home)
        c.register(M.MAV_CMD_DO_SET_MODE, self.p.modes.cmd_do_set_mode)
        c.register(M.MAV_CMD_DO_SET_STANDARD_MODE, self.p.modes.cmd_do_set_standard_mode)

    def _cmd_request_message(self, cmd):
        mid = whole(cmd.p(1), 0, MSG_ID_MAX)
        if mid is None:
            return M.MAV_RESULT_DENIED
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.p.after_ack = self._autopilot_version
        elif mid == M.MAVLINK_MSG_ID_AVAILABLE_MODES:
            idx = cmd.p(2)
            idx = int(idx) if math.isfinite(idx) else -1
            msgs = self.p.modes.available_modes(idx)
            if not msgs:
                return M.MAV_RESULT_DENIED
            self.p.after_ack = lambda: [self.p.reply(m) for m in msgs]
        elif self.p.streams.supported(mid) or mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            self.p.after_ack = lambda: self.p.send_now(mid)
        else:
            return M.MAV_RESULT_UNSUPPORTED
        return M.MAV_RESULT_ACCEPTED

    def _cmd_set_interval(self, cmd):
        mid, iv = whole(cmd.p(1), 0, MSG_ID_MAX), cmd.p(2)
        if mid is None or not math.isfinite(iv) or iv > INT32_MAX:
            return M.MAV_RESULT_DENIED  # an interval GET_MESSAGE_INTERVAL could not report
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT and (iv < 0 or iv > HEARTBEAT_MAX_INTERVAL_US):
            return M.MAV_RESULT_DENIED  # a silent vehicle is a lost link for every GCS
        return M.MAV_RESULT_ACCEPTED if self.p.streams.set_interval_us(mid, iv, self.p.t) else M.MAV_RESULT_DENIED

    def _cmd_get_interval(self, cmd):
        """MESSAGE_INTERVAL follows the ACK: -1 off, 0 for a message that is not streamed."""
        mid = whole(cmd.p(1), 0, INTERVAL_ID_MAX)
        if mid is None:
            return M.MAV_RESULT_DENIED
        iv = max(-1, min(INT32_MAX, self.p.streams.interval_us(mid)))
        self.p.after_ack = lambda: self.p.reply(M.MAVLink_message_interval_message(mid, iv))
        return M.MAV_RESULT_ACCEPTED

    def _cmd_get_home(self, cmd):
        self.p.after_ack = lambda: self.p.send_now(M.MAVLINK_MSG_ID_HOME_POSITION)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_capabilities(self, cmd):
        self.p.after_ack = self._autopilot_version
        return M.MAV_RESULT_ACCEPTED

    def _cmd_set_home(self, cmd):
        if cmd.p(1) == 1:
            tr = self.p.truth()
            lat, lon, alt = ned_to_geodetic(self.p.origin[0], self.p.origin[1], self.p.origin[2], tr.pos_ned)
        else:
            lat, lon, alt = cmd.p(5), cmd.p(6), cmd.p(7)
            if (lat, lon) == (0, 0):
                return M.MAV_RESULT_DENIED
        lat, lon, alt = float(lat), float(lon), float(alt)
        lo, hi = HOME_ALT_RANGE_M
        if not (all(math.isfinite(v) for v in (lat, lon, alt)) and -90 <= lat <= 90
                and -180 <= lon <= 180 and lo <= alt <= hi):
            return M.MAV_RESULT_DENIED
        self.p.home = (lat, lon, alt)
        self.p.event(f"Home set to {self.p.home[0]:.7f}, {self.p.home[1]:.7f}, {self.p.home[2]:.1f} m")
        self.p.send_now(M.MAVLINK_MSG_ID_HOME_POSITION)
        return M.MAV_RESULT_ACCEPTED

    def _autopilot_version(self):
        uid = 0x5050470000000000 | self.p.sysid  # "PPG" + system id
        uid2 = list(f"ppg-sitl-sys{self.p.sysid:03d}".encode()[:18].ljust(18, b"\0"))
        self.p.reply(M.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0,
            [0] * 8, [0] * 8, [0] * 8, 0, 0, uid, uid2))
