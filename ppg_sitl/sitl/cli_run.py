"""``ppg-sitl run``: start the SITL vehicle process.

Wire into ppg_sitl/cli.py with::

    from ppg_sitl.sitl.cli_run import add_run_parser, run_main
    add_run_parser(subparsers)          # adds "run" with set_defaults(func=run_main)

Standalone: ``python -m ppg_sitl.sitl.cli_run [options]``.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys

from ppg_sitl.sitl.mavlink.endpoint import parse_hostport


def _home(text: str) -> tuple[float, float, float, float]:
    parts = [p for p in text.replace(" ", "").split(",") if p != ""]
    if len(parts) not in (3, 4):
        raise argparse.ArgumentTypeError("--home wants LAT,LON,ALT[,HEADING]")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--home: not numbers: {text!r}") from None
    if len(vals) == 3:
        vals.append(0.0)
    lat, lon, alt, hdg = vals
    if not (all(math.isfinite(v) for v in vals) and -90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"--home out of range: {text!r}")
    return lat, lon, alt, hdg % 360.0


def _speedup(text: str) -> float:
    if text.lower() in ("max", "inf", "lockstep"):
        return math.inf
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("--speedup wants a number > 0 or 'max'") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError("--speedup wants a number > 0 or 'max'")
    return v


def _hostport(text: str):
    try:
        return parse_hostport(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        v = float(value)
    except ValueError:
        v = math.nan
    if not sep or not name.strip() or not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"--param wants NAME=NUMBER, got {text!r}")
    return name.strip().upper(), v


def configure_parser(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    from ppg_sitl.sitl.process import API_PORT_BASE, DEFAULT_HOME, GCS_PORT

    h = ",".join(f"{v:g}" for v in DEFAULT_HOME)
    p.add_argument("--vehicle", default="default", help="bundled vehicle name or a YAML file (default: default)")
    p.add_argument("--home", type=_home, default=DEFAULT_HOME,
                   help=f"home LAT,LON,GROUND_ALT_MSL,HEADING; the vehicle starts --start-agl above it "
                        f"in trimmed flight on that heading (default {h})")
    p.add_argument("--start-agl", type=float, default=150.0, help="start height above home, m (default 150)")
    p.add_argument("--instance", "-I", type=int, default=0,
                   help=f"instance N: system id N+1, API port {API_PORT_BASE}+N (default 0)")
    p.add_argument("--speedup", type=_speedup, default=1.0, help="N x real time, or 'max' for lock-step as fast as possible")
    p.add_argument("--seed", type=int, default=0, help="random seed (turbulence, sensor noise)")
    p.add_argument("--gcs-port", type=int, default=GCS_PORT,
                   help=f"ground-station port on 127.0.0.1 (default {GCS_PORT}; 0 = none)")
    p.add_argument("--api-port", type=int, default=None,
                   help=f"API/MAVSDK port on 127.0.0.1 (default {API_PORT_BASE}+instance; 0 = none)")
    p.add_argument("--out", type=_hostport, action="append", default=[], metavar="HOST:PORT",
                   help="additional UDP endpoint (repeatable)")
    p.add_argument("--log-dir", default=".", help="directory for the .tlog and truth CSV (default: cwd)")
    p.add_argument("--no-tlog", action="store_true", help="do not write a telemetry log")
    p.add_argument("--truth-log", action="store_true", help="write the true state as CSV at the physics rate")
    p.add_argument("--no-autopilot", action="store_true",
                   help="no bundled autopilot: actuators from RC, servo outputs or HIL_ACTUATOR_CONTROLS")
    p.add_argument("--disarmed", action="store_true",
                   help="start disarmed: gliding with the motor off until armed (default: armed, LOITER)")
    p.add_argument("--autopilot", default="bundled", help="autopilot factory MODULE:CALLABLE (default: bundled)")
    p.add_argument("--mav-type", type=int, default=28, help="HEARTBEAT type (default 28, MAV_TYPE_PARAFOIL)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    p.add_argument("--signing-key", default=None, metavar="KEY",
                   help="MAVLink 2 signing: 64 hex digits or a passphrase (SHA-256, as MAVProxy's "
                        "'signing setup'); default $PPG_SITL_SIGNING_KEY, else no signing")
    p.add_argument("--signing-allow-unsigned", action="store_true",
                   help="with a signing key, still accept unsigned packets")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", type=_param,
                   help="set a parameter at start (repeatable), e.g. --param SIM_WIND_SPD=5")
    p.add_argument("--sim", default="model", help=argparse.SUPPRESS)  # or a stand-in's MODULE:FACTORY
    p.add_argument("--verbose", "-v", action="store_true")
    return p


def add_run_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("run", help="start the SITL vehicle (MAVLink 2 over UDP)",
                              description="Start the SITL vehicle: MAVLink 2 to 127.0.0.1:14550 (GCS) "
                                          "and 127.0.0.1:14540+N (API).")
    configure_parser(p)
    p.set_defaults(func=run_main)
    return p


def config_from_args(args):
    from ppg_sitl.sitl.process import SitlConfig

    api = None
    if args.api_port is not None:
        api = ("127.0.0.1", args.api_port) if args.api_port > 0 else None
    cfg = SitlConfig(
        vehicle=args.vehicle, home=tuple(args.home), seed=args.seed, instance=args.instance,
        speedup=args.speedup, gcs=("127.0.0.1", args.gcs_port) if args.gcs_port > 0 else None,
        api=api, outs=list(args.out), log_dir=args.log_dir, tlog=not args.no_tlog,
        truth_log=args.truth_log, autopilot=None if args.no_autopilot else args.autopilot,
        mav_type=args.mav_type, duration_s=args.duration, sim=args.sim,
        start_agl_m=args.start_agl, start_disarmed=args.disarmed)
    key = args.signing_key if args.signing_key is not None else os.environ.get("PPG_SITL_SIGNING_KEY")
    if key:
        from ppg_sitl.sitl.mavlink.signing import key_from_text

        cfg.signing_key = key_from_text(key)
        cfg.signing_allow_unsigned = args.signing_allow_unsigned
    cfg.params = dict(args.param)
    if args.api_port == 0:
        cfg.api = ("127.0.0.1", 0)  # marker: no API endpoint
    return cfg


def run_main(args) -> int:
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from ppg_sitl.config.schema import SchemaError

    if not 0 <= args.instance <= 250:
        print("ppg-sitl run: --instance must be 0..250", file=sys.stderr)
        return 2
    try:
        from ppg_sitl.sitl.process import VehicleProcess

        cfg = config_from_args(args)
        proc = VehicleProcess(cfg)
    except SchemaError as exc:
        print(f"ppg-sitl run: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"ppg-sitl run: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"ppg-sitl run: {exc}", file=sys.stderr)
        return 1
    print(proc.start_line(), flush=True)
    rc = proc.run()
    c = proc.counts
    logging.getLogger("ppg_sitl.run").info(
        "stopped at t=%.3f s after %d steps in %.3f s wall; deadline misses %d (worst %.1f ms); "
        "received %d, bad %d, other-system %d, rejected inputs %d",
        proc.t, c["steps"], c.get("wall_s", 0.0), c["deadline_misses"], c["late_max_ms"],
        c["received"], c["bad_packets"], c["other_system"], proc.mixer.rejected)
    return rc


def main(argv=None) -> int:
    p = configure_parser(argparse.ArgumentParser(prog="ppg-sitl run"))
    return run_main(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
