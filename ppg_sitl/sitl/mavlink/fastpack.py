"""MAVLink 2 framing for the telemetry hot path (unsigned packets).

pymavlink's ``msg.pack(mav)`` builds a header object, a bytearray and two
CRC objects per packet (~25 µs).  At ``--speedup max`` the vehicle sends
thousands of packets a second, so the unsigned case is framed here from the
same pieces pymavlink defines for each message class (``unpacker``, the
field order, ``crc_extra``, the message id) and the same CRC
(CRC-16/MCRF4XX from ``fastcrc``, which pymavlink itself uses):

    0xFD, len, incompat 0, compat 0, seq, sysid, compid, msgid (3 bytes LE),
    payload (trailing zero bytes stripped, at least one byte kept),
    CRC over everything after 0xFD plus crc_extra.

The payload is built once per message; :meth:`Frame.with_seq` re-stamps
the sequence number and CRC for each link.  Signed packets go through
pymavlink (the signing state lives in its codec).  ``tests/test_fastpack.py``
checks every message the vehicle sends against pymavlink byte for byte.

A value that does not fit its field never raises: when ``struct`` refuses
the payload (an integer out of range, a float for an integer field, a double
beyond float32), every value is saturated to its field's type and packed
again (:func:`saturate`: integers clipped to the type's range, NaN -> 0,
infinities to the range's ends, floats beyond float32 to +-FLT_MAX).
In-range values take the first, unchanged path: the bytes stay pymavlink's.
"""

from __future__ import annotations

import math
import re
import struct
from operator import attrgetter, index

try:
    from fastcrc.crc16 import mcrf4xx as _crc
except ImportError:  # pragma: no cover - pymavlink depends on fastcrc
    _crc = None

from pymavlink.generator.mavcrc import x25crc

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_INT_RANGE = {"b": (-2**7, 2**7 - 1), "B": (0, 2**8 - 1), "h": (-2**15, 2**15 - 1),
              "H": (0, 2**16 - 1), "i": (-2**31, 2**31 - 1), "I": (0, 2**32 - 1),
              "q": (-2**63, 2**63 - 1), "Q": (0, 2**64 - 1)}
FLT_MAX = 3.4028234663852886e38
_TOKEN = re.compile(r"(\d*)([a-zA-Z?])")

#: how often a payload had to be saturated (diagnostics; a well-behaved vehicle keeps it 0)
counts = {"saturated": 0}


def _kinds(fmt: str) -> list[str]:
    """The struct code of each value of a payload format ('4f' -> 4 x 'f', '50s' -> one 's')."""
    out: list[str] = []
    for n, code in _TOKEN.findall(fmt):
        if code in "sp":
            out.append(code)
        else:
            out.extend(code * (int(n) if n else 1))
    return out


def _int_value(v, lo: int, hi: int) -> int:
    try:
        i = index(v)
    except TypeError:
        try:
            f = float(v)
        except (TypeError, ValueError):
            return 0
        if f != f:
            return 0
        if math.isinf(f):
            return lo if f < 0 else hi
        i = int(round(f))
    return lo if i < lo else hi if i > hi else i


def _float_value(v, single: bool) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError, OverflowError):
        return 0.0
    if single and math.isfinite(f) and abs(f) > FLT_MAX:
        return math.copysign(FLT_MAX, f)
    return f


def saturate(values, kinds: list[str]) -> list:
    """``values`` made packable with the struct codes ``kinds`` (see the module docstring)."""
    values = list(values)
    if len(values) < len(kinds):  # a short array: zeros, as pymavlink's unset fields
        values += [0] * (len(kinds) - len(values))
    out = []
    for v, k in zip(values, kinds):
        r = _INT_RANGE.get(k)
        if r is not None:
            out.append(_int_value(v, r[0], r[1]))
        elif k in "fd":
            out.append(_float_value(v, k == "f"))
        elif k in "sp":
            out.append(v.encode("utf-8", "replace") if isinstance(v, str)
                       else bytes(v) if isinstance(v, bytes | bytearray) else b"")
        else:  # pragma: no cover - MAVLink uses none of the other codes
            out.append(v)
    return out


def crc16(data: bytes) -> int:
    if _crc is not None:
        return _crc(data, 0xFFFF)
    return x25crc(data).crc


class _Layout:
    """How to turn one message class's instance into its payload bytes."""

    __slots__ = ("unpacker", "crc_extra", "msgid", "values", "has_char", "kinds", "fields")

    def __init__(self, cls):
        self.unpacker = cls.unpacker
        self.crc_extra = bytes([cls.crc_extra])
        self.msgid = cls.id
        self.kinds = _kinds(cls.unpacker.format)
        names = list(cls.ordered_fieldnames)
        lengths = dict(zip(names, cls.array_lengths))  # array_lengths follow the wire order,
        types = dict(zip(cls.fieldnames, cls.fieldtypes))  # fieldtypes the declared order
        arrays = [n for n in names if lengths.get(n, 0) and types.get(n) != "char"]
        #: (name, number of values, is char[]) in wire order: how saturated values go back
        self.fields = [(n, lengths.get(n, 0) if n in arrays else 1, types.get(n) == "char") for n in names]
        self.has_char = any(types.get(n) == "char" for n in names)
        if not arrays:
            get = attrgetter(*names)
            self.values = (lambda m: (get(m),)) if len(names) == 1 else get
        else:
            spec = [(n, n in arrays) for n in names]

            def values(m, spec=spec):
                out = []
                for n, is_array in spec:
                    v = getattr(m, n)
                    if is_array:
                        out.extend(v)
                    else:
                        out.append(v)
                return out

            self.values = values


_layouts: dict[type, _Layout] = {}


def _layout(cls) -> _Layout:
    lay = _layouts.get(cls)
    if lay is None:
        lay = _layouts[cls] = _Layout(cls)
    return lay


def _wire_values(lay: _Layout, msg) -> list:
    values = lay.values(msg)
    if lay.has_char:  # char[] fields are held as str: bytes on the wire, as pymavlink packs them
        values = [v.encode() if isinstance(v, str) else v for v in values]
    return values


def packable(msg):
    """``msg`` itself, its fields saturated in place if one does not fit its type: for packing by
    pymavlink (the signed path), which raises on such a value.  Costs one ``struct.pack`` when
    everything fits (and then changes nothing)."""
    lay = _layout(type(msg))
    values = _wire_values(lay, msg)
    try:
        lay.unpacker.pack(*values)
        return msg
    except (struct.error, OverflowError, TypeError, ValueError):
        pass
    counts["saturated"] += 1
    fixed = saturate(values, lay.kinds)
    i = 0
    for name, n, is_char in lay.fields:
        if is_char:
            setattr(msg, name, fixed[i].split(b"\0", 1)[0].decode("ascii", errors="replace"))
        elif n > 1 or isinstance(getattr(msg, name), list | tuple):
            setattr(msg, name, list(fixed[i:i + n]))
        else:
            setattr(msg, name, fixed[i])
        i += n
    return msg


class Frame:
    """One message framed for sending; ``with_seq(seq)`` gives the wire bytes."""

    __slots__ = ("_head", "_body", "_crc_extra")

    def __init__(self, msg, sysid: int, compid: int):
        lay = _layout(type(msg))
        values = _wire_values(lay, msg)
        try:
            payload = lay.unpacker.pack(*values)
        except (struct.error, OverflowError, TypeError, ValueError):
            counts["saturated"] += 1
            payload = lay.unpacker.pack(*saturate(values, lay.kinds))
        body = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 truncation, at least one byte
        n = len(body)
        self._body = body
        mid = lay.msgid
        self._head = (n, sysid, compid, mid & 0xFFFF, mid >> 16)
        self._crc_extra = lay.crc_extra

    def with_seq(self, seq: int) -> bytes:
        n, sysid, compid, mid_lo, mid_hi = self._head
        head = _HEADER.pack(0xFD, n, 0, 0, seq & 0xFF, sysid, compid, mid_lo, mid_hi)
        body = self._body
        crc = crc16(head[1:] + body + self._crc_extra)
        return head + body + _CRC.pack(crc)
