"""Parameter store and the MAVLink parameter protocol.

Every parameter is REAL32 (reads the same in QGC, MAVProxy and MAVSDK), has
a name of at most 16 characters, bounds, and an optional ``apply`` callback
that makes a change take effect at once.  The set of names is fixed when the
store is built: ``param_count`` never changes, indices are 0-based in
definition order.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from ppg_sitl.sitl.mavlink.dialect import mavlink

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass
class ParamDef:
    name: str
    default: float
    min: float = -math.inf
    max: float = math.inf
    doc: str = ""
    unit: str = ""
    integer: bool = False  #: value must be a whole number (a flag, an index, a count)
    apply: Callable[[float], None] | None = None  #: called with the new value; raising refuses the set

    def __post_init__(self):
        if not 0 < len(self.name) <= 16:
            raise ValueError(f"parameter name {self.name!r} must be 1..16 characters")


class ParamStore:
    def __init__(self, defs: list[ParamDef]):
        self._defs: list[ParamDef] = []
        self._index: dict[str, int] = {}
        self._values: list[float] = []
        for d in defs:
            if d.name in self._index:
                raise ValueError(f"duplicate parameter {d.name}")
            self._index[d.name] = len(self._defs)
            self._defs.append(d)
            self._values.append(float(d.default))
        self.rejected = 0

    def __len__(self) -> int:
        return len(self._defs)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> float:
        return self._values[self._index[name]]

    def get(self, name: str, default: float | None = None) -> float | None:
        i = self._index.get(name)
        return default if i is None else self._values[i]

    def names(self) -> list[str]:
        return [d.name for d in self._defs]

    def definition(self, name: str) -> ParamDef:
        return self._defs[self._index[name]]

    def index_of(self, name: str) -> int:
        return self._index.get(name, -1)

    def by_index(self, i: int) -> tuple[str, float]:
        return self._defs[i].name, self._values[i]

    def apply_all(self) -> None:
        """Push every value to its target (used once at start-up)."""
        for d, v in zip(self._defs, self._values, strict=True):
            if d.apply is not None:
                d.apply(v)

    def set(self, name: str, value: float) -> tuple[bool, str]:
        """Try to set; returns (accepted, reason).  A refused set leaves the old value."""
        i = self._index.get(name)
        if i is None:
            self.rejected += 1
            return False, "unknown parameter"
        d = self._defs[i]
        try:
            v = float(value)
        except (TypeError, ValueError):
            self.rejected += 1
            return False, "not a number"
        if not math.isfinite(v):
            self.rejected += 1
            return False, "not finite"
        if d.integer:
            if abs(v - round(v)) > 1e-3:
                self.rejected += 1
                return False, "must be a whole number"
            v = float(round(v))
        if v < d.min or v > d.max:
            self.rejected += 1
            return False, f"out of range [{d.min:g}, {d.max:g}]"
        if d.apply is not None:
            try:
                d.apply(v)
            except Exception as exc:  # noqa: BLE001 - the target refused it
                self.rejected += 1
                return False, f"refused: {exc}"
        self._values[i] = v
        return True, ""


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]


class ParamProtocol:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET → PARAM_VALUE.

    ``send(msg)`` answers the requester; the full list is paced through
    :meth:`pump` so that a list request never floods one tick.  The
    PARAM_VALUE that acknowledges a PARAM_SET goes through ``broadcast`` (to
    every link: the spec asks for it, so that every GCS keeps an up-to-date
    table; default ``send``).
    """

    def __init__(self, store: ParamStore, send: Callable, log_event: Callable[[str], None] | None = None,
                 broadcast: Callable | None = None):
        self.store = store
        self.send = send
        self.broadcast = broadcast or send
        self.log_event = log_event
        self._queue: deque[int] = deque()

    def value_msg(self, i: int):
        name, value = self.store.by_index(i)
        return mavlink.MAVLink_param_value_message(
            name.encode("ascii"), float(value), REAL32, len(self.store), i)

    def handle(self, msg) -> bool:
        t = msg.get_type()
        if t == "PARAM_REQUEST_LIST":
            self._queue.extend(i for i in range(len(self.store)) if i not in self._queue)
            return True
        if t == "PARAM_REQUEST_READ":
            idx = int(msg.param_index)
            if idx >= 0:
                if idx < len(self.store):
                    self.send(self.value_msg(idx))
                else:
                    self._error(msg, _name(msg.param_id), idx, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
                return True
            name = _name(msg.param_id)
            i = self.store.index_of(name)
            if i >= 0:
                self.send(self.value_msg(i))
            else:
                self._error(msg, name, -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return True
        if t == "PARAM_SET":
            name = _name(msg.param_id)
            i = self.store.index_of(name)
            if i < 0:
                self.store.rejected += 1
                self._error(msg, name, -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
                return True
            ok, why = self.store.set(name, msg.param_value)
            if not ok:
                if self.log_event is not None:
                    self.log_event(f"PARAM_SET {name} refused: {why}")
                # PARAM_ERROR first: a client that knows it (MAVSDK) stops resending at once
                self._error(msg, name, -1, mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
            self.broadcast(self.value_msg(i))  # new value, or the old one when refused
            return True
        return False

    def _error(self, msg, name: str, idx: int, code: int) -> None:
        self.send(mavlink.MAVLink_param_error_message(
            msg.get_srcSystem(), msg.get_srcComponent(), name.encode("ascii", errors="replace")[:16],
            idx, code))

    def pump(self, max_n: int = 20) -> None:
        q = self._queue
        for _ in range(min(max_n, len(q))):
            self.send(self.value_msg(q.popleft()))

    @property
    def pending(self) -> int:
        return len(self._queue)
