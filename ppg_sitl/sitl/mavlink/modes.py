"""Flight modes on the wire: custom_mode numbers, DO_SET_MODE, the standard-modes service.

The vehicle reports its mode in HEARTBEAT.custom_mode in PX4's layout
(``main << 16 | sub << 24``), so that MAVSDK, which decodes a vehicle that is
neither PX4 nor ArduPilot that way, follows the mode; see
../../docs/design.md and the MAVLink checklist.

Who owns the modes: the autopilot in the process's slot, when it has a
``modes`` sequence of :class:`FlightMode`, a ``custom_mode`` and
``set_mode(mode) -> bool``; otherwise :class:`ManualOnly` (the vehicle flown
by RC or an external autopilot has only MANUAL).

Three ways in, one decision (:meth:`ModeService.request`):

* ``MAV_CMD_DO_SET_MODE`` (176): param1 has MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
  param2 < 256 is a PX4-layout main mode with param3 its sub mode (MAVSDK),
  a larger param2 is the full custom_mode number (MAVProxy with a mode map).
* the ``SET_MODE`` message (custom_mode as is);
* ``MAV_CMD_DO_SET_STANDARD_MODE`` (262): param1 a MAV_STANDARD_MODE.

The standard-modes service (development dialect): ``AVAILABLE_MODES`` (435)
on MAV_CMD_REQUEST_MESSAGE, param2 = 0 for all or a 1-based index;
``CURRENT_MODE`` (436) on change, on request and at 0.5 Hz.

MAVProxy has no mode table for MAV_TYPE_PARAFOIL; :func:`write_mavproxy_mode_map`
writes (merges) pymavlink's user table ``~/.pymavlink/custom_mode_map.json``
(``ppg-sitl mode-map``), after which ``mode auto`` works at its prompt.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ppg_sitl.sitl.mavlink.command_protocol import all_finite
from ppg_sitl.sitl.mavlink.dialect import mavlink

M = mavlink

#: PX4 main modes (px4_custom_mode.h numbering; facts, used for MAVSDK compatibility)
PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
#: PX4 AUTO sub modes
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION, PX4_AUTO_RTL, PX4_AUTO_LAND = (
    1, 2, 3, 4, 5, 6)


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """custom_mode in PX4's layout: main mode in byte 2, sub mode in byte 3."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


@dataclass(frozen=True)
class FlightMode:
    """One flight mode as the ground stations see it."""

    name: str  #: shown by GCSs (AVAILABLE_MODES.mode_name, MAVProxy's prompt); <= 34 characters
    main: int  #: PX4-layout main mode
    sub: int = 0  #: PX4-layout sub mode
    standard: int = M.MAV_STANDARD_MODE_NON_STANDARD  #: MAV_STANDARD_MODE it behaves as, if any
    properties: int = 0  #: MAV_MODE_PROPERTY bits

    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(self.main, self.sub)


MANUAL = FlightMode("MANUAL", PX4_MAIN_MANUAL)


def decode_do_set_mode(p1: float, p2: float, p3: float) -> int | None:
    """The custom_mode a DO_SET_MODE asks for, or None when it names none."""
    if not all_finite(p1, p2, p3):
        return None
    if not int(p1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or p2 < 0 or p2 >= 2 ** 32:
        return None
    if p2 < 256:
        if not 0 <= p3 < 256:
            return None
        return px4_custom_mode(int(p2), int(p3))
    return int(p2)


class ManualOnly:
    """The mode owner without an autopilot: MANUAL, always."""

    modes = (MANUAL,)
    custom_mode = MANUAL.custom_mode

    def set_mode(self, mode: FlightMode) -> bool:
        return mode == MANUAL


class ModeService:
    """Mode requests and the standard-modes messages for one mode owner.

    ``owner`` has ``modes``, ``custom_mode`` and ``set_mode(mode) -> bool``
    (see the module docstring); ``send`` broadcasts a message, ``reply``
    answers the requester, ``event`` reports a STATUSTEXT.
    """

    def __init__(self, owner, send, reply, event=None):
        self.owner = owner
        self.send = send
        self.reply = reply
        self.event = event
        self.modes: tuple[FlightMode, ...] = tuple(owner.modes)
        if not self.modes:
            raise ValueError("a mode owner must have at least one mode")
        names = [m.name for m in self.modes]
        if len(set(names)) != len(names) or len({m.custom_mode for m in self.modes}) != len(names):
            raise ValueError(f"mode names and custom_mode numbers must be unique: {names}")
        self._by_custom = {m.custom_mode: m for m in self.modes}
        self._intended = self.current_custom_mode
        self._reported = None

    @property
    def current_custom_mode(self) -> int:
        return int(self.owner.custom_mode)

    def mode_by_custom(self, custom_mode: int) -> FlightMode | None:
        return self._by_custom.get(int(custom_mode))

    def mode_by_standard(self, standard: int) -> FlightMode | None:
        if standard == M.MAV_STANDARD_MODE_NON_STANDARD:
            return None
        return next((m for m in self.modes if m.standard == standard), None)

    # --- requests --------------------------------------------------------------
    def request(self, mode: FlightMode | None) -> int:
        """Switch to ``mode``; a MAV_RESULT."""
        if mode is None:
            return M.MAV_RESULT_DENIED
        if mode.properties & M.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE:
            return M.MAV_RESULT_DENIED
        self._intended = mode.custom_mode
        ok = self.owner.set_mode(mode)
        if isinstance(ok, bool):
            result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED
        else:
            result = int(ok)
        self.poll()
        return result

    def cmd_do_set_mode(self, cmd) -> int:
        custom = decode_do_set_mode(cmd.p(1), cmd.p(2), cmd.p(3))
        if custom is None:
            return M.MAV_RESULT_DENIED
        return self.request(self.mode_by_custom(custom))

    def cmd_do_set_standard_mode(self, cmd) -> int:
        s = cmd.p(1)
        if not math.isfinite(s):
            return M.MAV_RESULT_DENIED
        return self.request(self.mode_by_standard(int(s)))

    def set_mode_message(self, msg) -> int:
        """SET_MODE (11): no ACK is defined; the heartbeat shows the outcome."""
        if not int(msg.base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return M.MAV_RESULT_DENIED
        return self.request(self.mode_by_custom(int(msg.custom_mode)))

    # --- messages --------------------------------------------------------------
    def available_modes(self, index: int) -> list:
        """AVAILABLE_MODES for a 1-based index, or for all of them with index 0."""
        n = len(self.modes)
        idx = range(1, n + 1) if index == 0 else [index] if 1 <= index <= n else []
        out = []
        for i in idx:
            m = self.modes[i - 1]
            name = "" if m.standard != M.MAV_STANDARD_MODE_NON_STANDARD else m.name
            out.append(M.MAVLink_available_modes_message(n, i, m.standard, m.custom_mode, m.properties,
                                                         name.encode()[:34]))
        return out

    def current_mode_msg(self):
        cm = self.current_custom_mode
        mode = self.mode_by_custom(cm)
        std = mode.standard if mode is not None else M.MAV_STANDARD_MODE_NON_STANDARD
        return M.MAVLink_current_mode_message(std, cm, self._intended)

    def name_of(self, custom_mode: int) -> str:
        m = self.mode_by_custom(custom_mode)
        return m.name if m is not None else f"custom {custom_mode:#x}"

    def poll(self) -> None:
        """Send CURRENT_MODE and report when the mode changed (called every telemetry tick)."""
        cm = self.current_custom_mode
        if cm == self._reported:
            return
        first = self._reported is None
        self._reported = cm
        if not first and self.event is not None:
            self.event(f"Mode {self.name_of(cm)}")
        self.send(self.current_mode_msg())


def bundled_modes() -> tuple[FlightMode, ...]:
    """The modes of the bundled autopilot (its ``MODES``), or MANUAL alone without one."""
    try:
        import autopilot
    except ImportError:
        return ManualOnly.modes
    modes = tuple(getattr(autopilot, "MODES", ()) or ())
    return modes or ManualOnly.modes


# --- MAVProxy / pymavlink user mode table -------------------------------------------
def default_mode_map_path() -> Path:
    return Path(os.path.expanduser("~")) / ".pymavlink" / "custom_mode_map.json"


def mavproxy_mode_map(modes: Sequence[FlightMode]) -> dict[str, str]:
    """custom_mode number (as a string) -> mode name, as pymavlink's user table wants."""
    return {str(m.custom_mode): m.name for m in modes}


def write_mavproxy_mode_map(modes: Sequence[FlightMode], mav_type: int = M.MAV_TYPE_PARAFOIL,
                            path: str | Path | None = None) -> Path:
    """Merge our modes for ``mav_type`` into pymavlink's user mode table; returns its path.

    Entries for other vehicle types are kept.  A file that is not a JSON
    object raises ValueError naming the file (it is not overwritten).
    """
    p = Path(path) if path is not None else default_mode_map_path()
    table: dict = {}
    if p.exists():
        try:
            table = json.loads(p.read_text() or "{}")
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p}: not valid JSON ({exc}); fix or remove it") from None
        if not isinstance(table, dict):
            raise ValueError(f"{p}: expected a JSON object keyed by MAV_TYPE")
    table[str(int(mav_type))] = mavproxy_mode_map(modes)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(table, indent=2, sort_keys=True) + "\n")
    tmp.replace(p)
    return p
