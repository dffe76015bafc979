"""``ppg-sitl run``: start the SITL vehicle process.

Wire into ppg_sitl/cli.py with::

    from ppg_sitl.sitl.cli_run import add_run_parser, run_main
    add_run_parser(subparsers)          # adds "run" with set_defaults(func=run_main)

Standalone: ``python -m ppg_sitl.sitl.cli_run [options]``.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

from ppg_sitl.sitl import cli_args as ca
from ppg_sitl.sitl.cli_args import CliError

#: most simultaneous instances (system ids 1..251)
MAX_INSTANCE = 250
#: set to 1 in a vehicle's environment: the process ends with os._exit once its logs are closed
FAST_EXIT_ENV = "PPG_SITL_FAST_EXIT"


def configure_parser(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    from ppg_sitl.sitl.process import API_PORT_BASE, DEFAULT_HOME, GCS_PORT

    h = ",".join(f"{v:g}" for v in DEFAULT_HOME)
    p.add_argument("--vehicle", default="default", help="bundled vehicle name or a YAML file (default: default)")
    p.add_argument("--home", type=ca.home, default=DEFAULT_HOME,
                   help=f"home LAT,LON,GROUND_ALT_MSL,HEADING; the vehicle starts --start-agl above it "
                        f"in trimmed flight on that heading (default {h})")
    p.add_argument("--start-agl", type=ca.positive(ca.ALT_MAX_M - ca.ALT_MIN_M, "start height"), default=150.0,
                   help="start height above home, m, > 0 (default 150)")
    p.add_argument("--instance", "-I", type=ca.number(int, 0, MAX_INSTANCE, what="instance"), default=0,
                   help=f"instance N (0..{MAX_INSTANCE}): system id N+1, API port {API_PORT_BASE}+N (default 0)")
    p.add_argument("--speedup", type=ca.speedup, default=1.0,
                   help="N x real time, or 'max' for lock-step as fast as possible")
    p.add_argument("--seed", type=ca.seed, default=0, help="random seed >= 0 (turbulence, sensor noise)")
    p.add_argument("--gcs-port", type=ca.port, default=GCS_PORT,
                   help=f"ground-station port on 127.0.0.1 (default {GCS_PORT}; 0 = none)")
    p.add_argument("--api-port", type=ca.port, default=None,
                   help=f"API/MAVSDK port on 127.0.0.1 (default {API_PORT_BASE}+instance; 0 = none)")
    p.add_argument("--out", type=ca.hostport, action="append", default=[], metavar="HOST:PORT",
                   help="additional UDP endpoint (repeatable)")
    p.add_argument("--log-dir", default=".", help="directory for the .tlog and truth CSV (default: cwd)")
    p.add_argument("--no-tlog", action="store_true", help="do not write a telemetry log")
    p.add_argument("--truth-log", action="store_true", help="write the true state as CSV at the physics rate")
    p.add_argument("--no-autopilot", action="store_true",
                   help="no bundled autopilot: actuators from RC, servo outputs or HIL_ACTUATOR_CONTROLS")
    p.add_argument("--disarmed", action="store_true",
                   help="start disarmed: gliding with the motor off until armed (default: armed, LOITER)")
    p.add_argument("--start-paused", action="store_true",
                   help="start with the simulated clock at t=0 until parameter SIM_PAUSE is set to 0 "
                        "(PARAM_SET): the links, parameters, missions and commands are served meanwhile")
    p.add_argument("--autopilot", default="bundled", type=_autopilot_spec,
                   help="autopilot factory MODULE:CALLABLE (default: bundled)")
    p.add_argument("--mav-type", type=ca.byte, default=28, help="HEARTBEAT type (default 28, MAV_TYPE_PARAFOIL)")
    p.add_argument("--duration", type=ca.duration, default=None,
                   help=f"stop after this many simulated seconds (> 0, <= {ca.DURATION_MAX_S:g})")
    p.add_argument("--signing-key", default=None, metavar="KEY",
                   help="MAVLink 2 signing: 64 hex digits or a passphrase (SHA-256, as MAVProxy's "
                        "'signing setup'); default $PPG_SITL_SIGNING_KEY, else no signing")
    p.add_argument("--signing-allow-unsigned", action="store_true",
                   help="with a signing key, still accept unsigned packets")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", type=ca.param,
                   help="set a parameter at start (repeatable), e.g. --param SIM_WIND_SPD=5")
    p.add_argument("--sim", default="model", type=_sim_spec, help=argparse.SUPPRESS)  # or "MODULE:FACTORY"
    p.add_argument("--verbose", "-v", action="store_true")
    return p


def _autopilot_spec(text: str) -> str:
    return text if text == "bundled" else ca.factory_spec(text)


def _sim_spec(text: str) -> str:
    return text if text == "model" else ca.factory_spec(text)


def add_run_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("run", help="start the SITL vehicle (MAVLink 2 over UDP)",
                              description="Start the SITL vehicle: MAVLink 2 to 127.0.0.1:14550 (GCS) "
                                          "and 127.0.0.1:14540+N (API).")
    configure_parser(p)
    p.set_defaults(func=run_main)
    return p


def config_from_args(args):
    """The SitlConfig of parsed arguments; CliError for a combination that cannot work."""
    from ppg_sitl.sitl.process import SitlConfig

    if args.home[2] + args.start_agl > ca.ALT_MAX_M:
        raise CliError(f"--home elevation {args.home[2]:g} m + --start-agl {args.start_agl:g} m is above "
                       f"the modelled atmosphere ({ca.ALT_MAX_M:g} m MSL)")
    if not args.no_tlog or args.truth_log:
        if not os.path.isdir(args.log_dir):
            raise CliError(f"--log-dir {args.log_dir!r} is not a directory")
        if not os.access(args.log_dir, os.W_OK | os.X_OK):
            raise CliError(f"--log-dir {args.log_dir!r} is not writable")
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

        try:
            cfg.signing_key = key_from_text(key)
        except ValueError as exc:
            raise CliError(f"--signing-key: {exc}") from None
        cfg.signing_allow_unsigned = args.signing_allow_unsigned
    cfg.params = dict(args.param)
    if getattr(args, "start_paused", False):
        cfg.params["SIM_PAUSE"] = 1.0
    if args.api_port == 0:
        cfg.api = ("127.0.0.1", 0)  # marker: no API endpoint
    return cfg


def run_main(args) -> int:
    """The ``run`` verb; a user error raises CliError (one line, exit code 2)."""
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from ppg_sitl.config.schema import SchemaError
    from ppg_sitl.sim.simulation import UnsupportedVehicle
    from ppg_sitl.sitl.process import SitlConfigError, VehicleProcess

    cfg = config_from_args(args)
    try:
        proc = VehicleProcess(cfg)
    except (SchemaError, SitlConfigError, UnsupportedVehicle) as exc:
        raise CliError(str(exc)) from None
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
    if os.environ.get(FAST_EXIT_ENV) == "1":
        # a vehicle process started by fly (the variable is set for that child only): its logs
        # are closed, so end here rather than tear the interpreter down (numba, numpy: 60-250 ms
        # the caller waits for)
        ca.exit_now(rc)
    return rc


def main(argv=None) -> int:
    p = configure_parser(ca.Parser(prog="ppg-sitl run"))
    return ca.main_exit(run_main, p.parse_args(argv), "run")


if __name__ == "__main__":
    sys.exit(main())
