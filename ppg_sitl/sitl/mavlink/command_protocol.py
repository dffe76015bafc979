"""COMMAND_LONG / COMMAND_INT dispatch: every command gets one COMMAND_ACK.

Handlers are registered per command id and receive a :class:`Command`
(COMMAND_LONG and COMMAND_INT normalised: ``params[0..6]`` are param1..7, with
x/y of COMMAND_INT scaled to degrees).  A handler returns a MAV_RESULT, or
(result, result_param2).  A command nobody serves is answered UNSUPPORTED at
once; a handler that raises is answered FAILED.  A ``fallback`` (the
autopilot slot) is asked before UNSUPPORTED and returns None to pass.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from ppg_sitl.sitl.mavlink.dialect import mavlink

M = mavlink
log = logging.getLogger(__name__)


@dataclass
class Command:
    command: int
    params: tuple  #: param1..param7 (x, y of COMMAND_INT as degrees, z as is)
    source: tuple[int, int]
    is_int: bool = False
    frame: int = 0
    confirmation: int = 0
    x_int: int = 0
    y_int: int = 0

    def p(self, n: int) -> float:
        return self.params[n - 1]


Handler = Callable[[Command], "int | tuple[int, int]"]


class CommandDispatcher:
    def __init__(self, send: Callable):
        self.send = send
        self.handlers: dict[int, Handler] = {}
        self.fallback: Callable[[Command], int | tuple[int, int] | None] | None = None
        self.counts = {"served": 0, "unsupported": 0, "failed": 0}

    def register(self, command: int, handler: Handler) -> None:
        self.handlers[command] = handler

    def handle(self, msg) -> bool:
        t = msg.get_type()
        if t == "COMMAND_LONG":
            cmd = Command(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4,
                                             msg.param5, msg.param6, msg.param7),
                          (msg.get_srcSystem(), msg.get_srcComponent()), False, 0,
                          int(msg.confirmation))
        elif t == "COMMAND_INT":
            cmd = Command(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4,
                                             msg.x * 1e-7, msg.y * 1e-7, msg.z),
                          (msg.get_srcSystem(), msg.get_srcComponent()), True, int(msg.frame), 0,
                          int(msg.x), int(msg.y))
        else:
            return False
        result, rp2 = self.execute(cmd)
        self.send(M.MAVLink_command_ack_message(cmd.command, result, 0, rp2, cmd.source[0],
                                                cmd.source[1]))
        return True

    def execute(self, cmd: Command) -> tuple[int, int]:
        h = self.handlers.get(cmd.command)
        try:
            res = h(cmd) if h is not None else None
            if res is None and self.fallback is not None:
                res = self.fallback(cmd)
        except Exception as exc:  # noqa: BLE001 - a bad command must not stop the vehicle
            log.warning("command %d failed: %s", cmd.command, exc)
            self.counts["failed"] += 1
            return M.MAV_RESULT_FAILED, 0
        if res is None:
            self.counts["unsupported"] += 1
            return M.MAV_RESULT_UNSUPPORTED, 0
        self.counts["served"] += 1
        if isinstance(res, tuple):
            return int(res[0]), int(res[1])
        return int(res), 0


def all_finite(*vals) -> bool:
    return all(isinstance(v, float | int) and math.isfinite(v) for v in vals)


INT32_MAX = 2**31 - 1
MSG_ID_MAX = 2**24 - 1  #: MAVLink 2 message ids are 24 bits


def whole(v, lo: int, hi: int) -> int | None:
    """``v`` (a float parameter) as a whole number in ``lo..hi``, or None (NaN, inf, a fraction,
    out of range): how a command parameter that ends up in an integer field is checked."""
    if not isinstance(v, float | int) or not math.isfinite(v):
        return None
    i = int(round(v))
    if abs(v - i) > 1e-3 or not lo <= i <= hi:
        return None
    return i
