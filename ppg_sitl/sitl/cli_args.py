"""Argument checking shared by every ``ppg-sitl`` verb (``run`` here in sitl/, the others in cli.py).

Each converter is an argparse ``type=``: it returns the value or raises
``argparse.ArgumentTypeError`` with a short reason.  :class:`Parser` prints a
parse error as one line (``ppg-sitl VERB: error: ...``) and exits with code 2,
the same as a :class:`CliError` raised by a verb once the arguments are parsed
(a check that needs two options at once, a file that cannot be read).
"""

from __future__ import annotations

import argparse
import math
import sys

from ppg_sitl.model.isa import H_BOTTOM_M, H_TOP_M

#: the modelled atmosphere (ppg_sitl.model.isa): -500 m .. 20 km MSL
ALT_MIN_M = H_BOTTOM_M
ALT_MAX_M = H_TOP_M
#: the longest run or manoeuvre accepted (simulated seconds: about 11.6 days)
DURATION_MAX_S = 1e6
#: the highest finite real-time factor (beyond it, 'max' is what is meant)
SPEEDUP_MAX = 1e4


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2 (no usage block)."""

    def error(self, message: str):  # noqa: D102 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def number(kind=float, lo=None, hi=None, lo_open=False, what="value"):
    """A finite number (``kind`` float or int) in [lo, hi] (``lo_open``: lo excluded)."""
    def conv(text):
        try:
            v = kind(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(
                f"not {'an integer' if kind is int else 'a number'}: {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{what} must be finite: {text!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise argparse.ArgumentTypeError(f"{what} must be {'>' if lo_open else '>='} {lo:g}: {text!r}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"{what} must be <= {hi:g}: {text!r}")
        return v
    conv.__name__ = kind.__name__  # argparse names the type in its messages
    return conv


def positive(hi=None, what="value"):
    return number(float, lo=0.0, hi=hi, lo_open=True, what=what)


def altitude(text):
    """An altitude MSL inside the modelled atmosphere."""
    return number(float, ALT_MIN_M, ALT_MAX_M, what="altitude")(text)


def duration(text):
    return positive(DURATION_MAX_S, "duration")(text)


def port(text):
    """A UDP port, 0 meaning none."""
    return number(int, 0, 65535, what="port")(text)


def byte(text):
    return number(int, 0, 255)(text)


def seed(text):
    return number(int, 0, 2**63 - 1, what="seed")(text)


def home(text: str) -> tuple[float, float, float, float]:
    """``LAT,LON,ALT[,HEADING]``: degrees, ground elevation MSL in m, heading in degrees."""
    parts = [p for p in text.replace(" ", "").split(",") if p != ""]
    if len(parts) not in (3, 4):
        raise argparse.ArgumentTypeError(f"wants LAT,LON,ALT[,HEADING], got {text!r}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not numbers: {text!r}") from None
    if len(vals) == 3:
        vals.append(0.0)
    lat, lon, alt, hdg = vals
    if not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"must be finite: {text!r}")
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"latitude -90..90 and longitude -180..180, got {text!r}")
    if not ALT_MIN_M <= alt <= ALT_MAX_M:
        raise argparse.ArgumentTypeError(
            f"ground elevation {ALT_MIN_M:g}..{ALT_MAX_M:g} m MSL, got {alt:g}")
    return lat, lon, alt, hdg % 360.0


def speedup(text: str) -> float:
    """A real-time factor > 0, or ``max`` (``inf``, ``lockstep``): as fast as possible."""
    if text.strip().lower() in ("max", "inf", "lockstep"):
        return math.inf
    return number(float, 0.0, SPEEDUP_MAX, lo_open=True, what="speedup (or 'max')")(text)


def hostport(text: str):
    """``HOST:PORT``, ``:PORT`` or ``PORT`` (port 1..65535)."""
    # imported here: the endpoint module loads the MAVLink dialect, which verbs such as
    # `simulate` (a benchmarked whole process) do not need
    from ppg_sitl.sitl.mavlink.endpoint import parse_hostport

    try:
        return parse_hostport(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"wants HOST:PORT: {exc}") from None


def param(text: str) -> tuple[str, float]:
    """``NAME=NUMBER`` (the name upper-cased; whether it exists is checked by the vehicle)."""
    name, sep, value = text.partition("=")
    name = name.strip().upper()
    try:
        v = float(value)
    except ValueError:
        v = math.nan
    if not sep or not name or len(name) > 16 or not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"wants NAME=NUMBER (name <= 16 characters), got {text!r}")
    return name, v


def factory_spec(text: str) -> str:
    """``MODULE[:CALLABLE]`` (loaded later; here only its form is checked)."""
    mod, _, attr = text.partition(":")
    if not mod or not all(p.isidentifier() for p in mod.split(".")) or (attr and not attr.isidentifier()):
        raise argparse.ArgumentTypeError(f"wants MODULE[:CALLABLE], got {text!r}")
    return text


def exit_now(rc: int):
    """End the process at once with ``rc``, skipping the interpreter's teardown (numba, numpy:
    0.1-0.4 s): the logging handlers and standard streams are flushed first, so nothing said is
    lost.  Only for a process whose files are already closed."""
    import logging
    import os

    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more to say
            pass
    os._exit(rc)


def main_exit(func, args, verb: str) -> int:
    """Run a verb: CliError -> one line and 2, Ctrl-C -> 130, a closed pipe -> 0."""
    try:
        return int(func(args) or 0)
    except CliError as exc:
        print(f"ppg-sitl {verb}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `ppg-sitl params | head`
        sys.stderr.close()
        return 0
