"""CSV rows of floats as Python's ``"%.9g"`` writes them, formatted in compiled code.

:func:`format_rows` writes the same bytes as ``",".join("%.9g" % v for v in row) + "\\r\\n"``
per row (what :mod:`ppg_sitl.analysis.openloop` writes, and csv.writer with f"{v:.9g}"),
4-5 times faster than Python's per-value formatting and without the GIL, so that
``simulate`` formats a block of rows in its worker thread.

A value is rounded to nine significant digits from its scaled double ``|x| 10^(8-e)``,
which is within a few ulps (< 4e-7 for the 9-digit integer part) of the exact product: where
the fraction lies within ``TIE_MARGIN`` of one half the rounding is not certain from it, and
that row (like a row with a NaN, an infinity or a subnormal) is left to Python's formatter
(``ok[r]`` False).  ``tests/test_openloop_speed.py`` checks the bytes against Python's on
values of every magnitude.
"""

from __future__ import annotations

import math

import numpy as np
from numba import config, njit

TIE_MARGIN = 4e-6
_POW10 = np.array([10.0 ** j for j in range(23)])  # exact doubles
_IPOW10 = np.array([10 ** j for j in range(10)], np.int64)


@njit(cache=True, inline="always")
def _scaled(a, s):
    """a * 10**s with at most three roundings (exact powers up to 10**22)."""
    if s >= 0:
        if s <= 22:
            return a * _POW10[s]
        return a * _POW10[22] * 10.0 ** (s - 22)
    if s >= -22:
        return a / _POW10[-s]
    return a / _POW10[22] / 10.0 ** (-s - 22)


@njit(cache=True)
def _put_value(x, buf, pos):
    """``"%.9g" % x`` into buf[pos:]; returns the end, or -1 (left to Python)."""
    if not math.isfinite(x):
        return -1
    if x == 0.0:
        if math.copysign(1.0, x) < 0.0:
            buf[pos] = 45  # '-'
            pos += 1
        buf[pos] = 48
        return pos + 1
    a = abs(x)
    if a < 2.2250738585072014e-308:  # subnormal
        return -1
    e = int(math.floor(math.log10(a)))
    N = -1
    for _ in range(3):
        y = _scaled(a, 8 - e)
        if not math.isfinite(y):
            return -1
        fl = math.floor(y)
        fr = y - fl
        if abs(fr - 0.5) < TIE_MARGIN:
            return -1
        N = int(fl) + (1 if fr > 0.5 else 0)
        if N >= 1000000000:
            e += 1
        elif N < 100000000:
            e -= 1
        else:
            break
    if N < 100000000 or N >= 1000000000:
        return -1
    last = 8  # the last significant digit (trailing zeros dropped)
    while last > 0 and N % 10 == 0:
        N //= 10
        last -= 1
    if x < 0.0:
        buf[pos] = 45
        pos += 1
    if -4 <= e < 9:
        if e >= 0:
            for j in range(e + 1):
                buf[pos] = 48 + (N // _IPOW10[last - j]) % 10 if j <= last else 48
                pos += 1
            if last > e:
                buf[pos] = 46  # '.'
                pos += 1
                for j in range(e + 1, last + 1):
                    buf[pos] = 48 + (N // _IPOW10[last - j]) % 10
                    pos += 1
        else:
            buf[pos] = 48
            buf[pos + 1] = 46
            pos += 2
            for _ in range(-e - 1):
                buf[pos] = 48
                pos += 1
            for j in range(last + 1):
                buf[pos] = 48 + (N // _IPOW10[last - j]) % 10
                pos += 1
        return pos
    buf[pos] = 48 + N // _IPOW10[last]
    pos += 1
    if last > 0:
        buf[pos] = 46
        pos += 1
        for j in range(1, last + 1):
            buf[pos] = 48 + (N // _IPOW10[last - j]) % 10
            pos += 1
    buf[pos] = 101  # 'e'
    buf[pos + 1] = 45 if e < 0 else 43
    pos += 2
    ea = -e if e < 0 else e
    if ea >= 100:
        buf[pos] = 48 + ea // 100
        pos += 1
    buf[pos] = 48 + (ea // 10) % 10
    buf[pos + 1] = 48 + ea % 10
    return pos + 2


#: bytes a value takes at most: sign, 9 digits, point, "e-308" (and a separator)
VALUE_MAX = 18


@njit(cache=True, nogil=True)
def format_rows(rows, buf, ends, ok):
    """The rows (n, m) as CSV lines into ``buf`` (uint8, >= n (m VALUE_MAX + 2)); ``ends[r]``
    the end of row r in buf, ``ok[r]`` False where row r is left to Python (then empty)."""
    pos = 0
    for r in range(rows.shape[0]):
        start = pos
        good = True
        for c in range(rows.shape[1]):
            if c:
                buf[pos] = 44  # ','
                pos += 1
            pos = _put_value(rows[r, c], buf, pos)
            if pos < 0:
                good = False
                break
        if good:
            buf[pos] = 13
            buf[pos + 1] = 10
            pos += 2
        else:
            pos = start
        ends[r] = pos
        ok[r] = good
    return pos


def _python_rows(rows) -> str:
    fmt = ",".join(["%.9g"] * rows.shape[1]) + "\r\n"
    return "".join(fmt % tuple(r) for r in rows.tolist())


def csv_bytes(rows) -> bytes:
    """The rows (n, m float64) as ``"%.9g"`` CSV lines (CRLF), the bytes Python would write."""
    rows = np.ascontiguousarray(rows, dtype=float)
    if config.DISABLE_JIT or rows.ndim != 2 or not rows.size:
        return _python_rows(rows.reshape(len(rows), -1)).encode()
    n, m = rows.shape
    buf = np.empty(n * (m * VALUE_MAX + 2), np.uint8)
    ends = np.empty(n, np.int64)
    ok = np.empty(n, np.bool_)
    end = format_rows(rows, buf, ends, ok)
    if ok.all():
        return buf[:end].tobytes()
    parts, start = [], 0
    for r in np.flatnonzero(~ok):
        parts.append(buf[start:ends[r]].tobytes())
        parts.append(_python_rows(rows[r:r + 1]).encode())
        start = ends[r]
    parts.append(buf[start:end].tobytes())
    return b"".join(parts)
