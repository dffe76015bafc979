"""``ppg-sitl fly MISSION``: the verb (argument parsing and the progress line only)."""

from __future__ import annotations

import argparse
import math
import sys
import time


def _speedup(text: str) -> float:
    if text.lower() in ("max", "inf", "lockstep"):
        return math.inf
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError("--speedup wants a number > 0 or 'max'")
    return v


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        v = float(value)
    except ValueError:
        v = math.nan
    if not sep or not name.strip() or not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"--param wants NAME=NUMBER, got {text!r}")
    return name.strip().upper(), v


def _wind(text: str) -> dict:
    parts = text.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if not 2 <= len(vals) <= 3 or not all(math.isfinite(v) for v in vals) or vals[0] < 0:
        raise argparse.ArgumentTypeError("--wind wants SPEED,FROM_DEG[,TURBULENCE_SIGMA]")
    out = {"speed_m_s": vals[0], "from_deg": vals[1] % 360.0}
    if len(vals) == 3:
        out["turbulence_m_s"] = vals[2]
    return out


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a number > 0: {text!r}")
    return v


def add_fly_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "fly", help="fly a mission headless (.plan, QGC WPL 110 or a YAML scenario) and report",
        description="Start a vehicle on free local ports, upload MISSION over MAVLink as a ground "
                    "station would, arm, switch to AUTO and fly it to completion or a timeout. "
                    "Exit code 0 only when the mission completed (1 not completed, 2 bad input).")
    p.add_argument("mission", help="mission file: .plan, .waypoints (QGC WPL 110) or .yaml scenario")
    p.add_argument("--speedup", type=_speedup, default=math.inf,
                   help="N x real time, or 'max' (default: max, lock-step)")
    p.add_argument("--param", action="append", default=[], type=_param, metavar="NAME=VALUE",
                   help="vehicle parameter at start (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="random seed (turbulence, sensor noise)")
    p.add_argument("--report", metavar="DIR", default=None,
                   help="write DIR/report.json, track.png, timeseries.png and the vehicle's logs")
    p.add_argument("--timeout", type=_positive, default=None, metavar="S",
                   help="simulated seconds after AUTO before giving up (default: from the mission)")
    p.add_argument("--linger", type=_positive, default=None, metavar="S",
                   help="fly on S simulated seconds after completion (measures a final loiter)")
    p.add_argument("--vehicle", default=None, help="vehicle name or YAML (default: the mission's or default)")
    p.add_argument("--wind", type=_wind, default=None, metavar="SPD,FROM[,TURB]",
                   help="steady wind m/s, direction it blows from (deg), Dryden sigma m/s")
    p.add_argument("--no-autopilot", action="store_true",
                   help="vehicle without the bundled autopilot (tests the plumbing: nothing flies)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line")
    p.set_defaults(func=fly_main)
    return p


def fly_main(args) -> int:
    from ppg_sitl.fly import FlyError, MissionFileError, fly

    tty = sys.stderr.isatty()
    state = {"next": 0.0, "len": 0}

    def progress(line: str) -> None:
        if args.quiet:
            return
        if tty:
            pad = max(0, state["len"] - len(line))
            sys.stderr.write("\r" + line + " " * pad)
            state["len"] = len(line)
            if "->" in line or line.startswith(("uploaded", "arm")):
                sys.stderr.write("\n")
                state["len"] = 0
            sys.stderr.flush()
            return
        now = time.monotonic()
        if now >= state["next"] or "->" in line or line.startswith(("uploaded", "arm")):
            state["next"] = now + 10.0
            print(line, file=sys.stderr, flush=True)

    try:
        rep = fly(args.mission, speedup=args.speedup, params=dict(args.param), seed=args.seed,
                  report_dir=args.report, timeout_s=args.timeout, vehicle=args.vehicle,
                  wind=args.wind, autopilot=not args.no_autopilot, progress=progress,
                  linger_s=args.linger)
    except MissionFileError as exc:
        print(f"ppg-sitl fly: error: {exc}", file=sys.stderr)
        return 2
    except FlyError as exc:
        print(f"ppg-sitl fly: {exc}", file=sys.stderr)
        return 1
    d = rep.to_dict()
    keys = ["completed", "waypoints_reached", "waypoints_total", "sim_time_s", "wall_time_s",
            "max_cross_track_m", "rms_cross_track_m", "max_altitude_error_m", "energy_Wh",
            "altitude_undershoot_m", "final_thrust_N", "trim_thrust_N", "final_speed_m_s",
            "final_heading_deg", "alt_msl_m"]
    for k in keys:
        v = d.get(k)
        if v is None and k not in ("completed",):
            continue
        print(f"{k:22s} {v:.4g}" if isinstance(v, float) else f"{k:22s} {v}")
    if args.report:
        print(f"report                 {args.report}/report.json")
    return rep.exit_code
