"""Command line: argument parsing only; each verb calls one function.

    ppg-sitl run        the SITL vehicle over MAVLink (see ppg_sitl/cli_run.py)
    ppg-sitl fly        fly a mission headless and report (ppg_sitl/fly, docs/fly.md)
    ppg-sitl trim       steady glide, or powered level flight with --airspeed / --forward-speed
    ppg-sitl modes      eigenvalues and matrices beside the paper's
    ppg-sitl simulate   open-loop manoeuvre or input CSV -> CSV (+ PNG)
    ppg-sitl calibrate  re-fit the default vehicle to the paper
    ppg-sitl synth      measured-looking log with a hidden effect (ppg_sitl/ident)
    ppg-sitl diagnose   log -> replay -> residuals -> cause -> overlay + report (ppg_sitl/ident)
    ppg-sitl vehicles   list the bundled vehicles
    ppg-sitl gains      design the bundled autopilot's I-PD gains (autopilot/gains.py)

Bad numbers, files or names give a one-line error and exit code 2: every verb's
options go through the converters of :mod:`ppg_sitl.sitl.cli_args` (finite, in range),
and a verb raises :class:`CliError` for what only shows once they are parsed.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
from pathlib import Path

import numpy as np

from ppg_sitl.sitl import cli_args as ca
from ppg_sitl.sitl.cli_args import CliError

__all__ = ["CliError", "build_parser", "main"]


def _finite(kind=float, positive=False, nonneg=False, hi=None):
    """A finite number (> 0 with ``positive``, >= 0 with ``nonneg``, <= ``hi``)."""
    return ca.number(kind, lo=0 if positive or nonneg else None, hi=hi, lo_open=positive)


def _model(name):
    from ppg_sitl.config.schema import SchemaError
    from ppg_sitl.model.model import Model

    try:
        return Model.load(name)
    except SchemaError as exc:
        raise CliError(str(exc)) from None


#: the longest open-loop run of `simulate` (s)
SIMULATE_MAX_S = 3600.0


# --- trim --------------------------------------------------------------------
def cmd_trim(args) -> int:
    from ppg_sitl.analysis.trim import (
        TrimError,
        trim_forward_speed,
        trim_glide,
        trim_level,
        trim_turn,
    )

    model = _model(args.vehicle)
    if args.airspeed is not None and getattr(args, "forward_speed", None) is not None:
        raise CliError("give --airspeed or --forward-speed, not both")
    try:
        if getattr(args, "forward_speed", None) is not None:
            tr = trim_forward_speed(model, args.forward_speed, alt_msl_m=args.alt)
        elif args.airspeed is not None:
            tr = trim_level(model, args.airspeed, alt_msl_m=args.alt)
        elif args.delta_r is not None:
            tr = trim_turn(model, args.delta_r, alt_msl_m=args.alt)
        else:
            tr = trim_glide(model, alt_msl_m=args.alt)
    except TrimError as exc:
        raise CliError(str(exc)) from None
    s = tr.summary()
    s["forward_speed_m_s"] = float(tr.X[0])  # canopy body-axis u_c
    if args.json:
        print(json.dumps(s, indent=2))
    else:
        level = args.airspeed is not None or getattr(args, "forward_speed", None) is not None
        kind = ("level flight" if level else
                "steady turn" if args.delta_r is not None else "steady glide")
        print(f"{model.vehicle.name}: {kind} at {args.alt:g} m MSL")
        for k, v in s.items():
            print(f"  {k:18s} {v: .6g}")
    return 0


# --- modes -------------------------------------------------------------------
def modes_report(model) -> dict:
    """Eigenvalues beside Table 1 and the normalised matrix differences from Appendix 2."""
    from scipy.optimize import linear_sum_assignment

    from ppg_sitl.analysis.linear import linearise, modes, split, split_T, state_transform
    from ppg_sitl.analysis.paper import matrices, table1
    from ppg_sitl.analysis.trim import trim_glide

    tr = trim_glide(model)
    A, B = linearise(model, tr.X, tr.u)
    lon, lat = split(A, B)
    Tl, Tt = split_T(state_transform(model, tr.X))
    ref = matrices()
    ours = {"A_long": lon.A, "B_long": lon.B, "T_long": Tl, "A_lat": lat.A, "B_lat": lat.B, "T_lat": Tt}
    err = {k: float(np.linalg.norm(ours[k] - ref[k]) / np.linalg.norm(ref[k])) for k in ours}
    ms = modes(lon, lat)
    pub = table1()
    out = []
    for blk in ("longitudinal", "lateral"):
        mine = [m for m in ms if m.block == blk]
        theirs = [p for p in pub if p["block"] == blk]
        cost = np.array([[abs(m.eigenvalue - p["eigenvalue"]) / max(abs(p["eigenvalue"]), 1e-3)
                          + (0 if m.name == p["name"] else 0.5) for p in theirs] for m in mine])
        ri, ci = linear_sum_assignment(cost)
        match = dict(zip(ri, ci))
        for i, m in enumerate(mine):
            row = {"name": m.name, "block": blk, "real": m.eigenvalue.real, "imag": m.eigenvalue.imag,
                   "wn": m.wn, "zeta": m.zeta}
            if i in match:
                p = theirs[match[i]]
                row["paper"] = {"name": p["name"], "real": p["eigenvalue"].real,
                                "imag": p["eigenvalue"].imag, "wn": p["wn"], "zeta": p["zeta"]}
            out.append(row)
    return {"trim": tr.summary(), "modes": out, "matrix_error": err,
            "matrices": {k: v.tolist() for k, v in ours.items()}}


def cmd_modes(args) -> int:
    rep = modes_report(_model(args.vehicle))
    if args.json:
        print(json.dumps({"modes": rep["modes"], "matrix_error": rep["matrix_error"], "trim": rep["trim"]},
                         indent=2))
        return 0
    print(f"{'block':13s} {'mode':18s} {'eigenvalue':>22s} {'wn':>8s} {'zeta':>7s}   |  paper")
    for m in rep["modes"]:
        ev = f"{m['real']:.4g} {'+' if m['imag'] >= 0 else '-'} {abs(m['imag']):.4g}i"
        p = m.get("paper")
        ps = ""
        if p:
            pev = f"{p['real']:.4g} {'+' if p['imag'] >= 0 else '-'} {abs(p['imag']):.4g}i"
            ps = f"{pev:>18s} {p['wn']:8.4g} {p['zeta']:7.3g}"
        print(f"{m['block']:13s} {m['name']:18s} {ev:>22s} {m['wn']:8.4g} {m['zeta']:7.3g}   | {ps}")
    print("\nnormalised difference from Appendix 2, ||M - M_paper||_F / ||M_paper||_F:")
    for k, v in rep["matrix_error"].items():
        print(f"  {k:7s} {v:.4f}")
    if args.matrices:
        np.set_printoptions(precision=5, suppress=True, linewidth=140)
        for k, v in rep["matrices"].items():
            print(f"\n{k} =\n{np.array(v)}")
    return 0


# --- simulate ------------------------------------------------------------------
def cmd_simulate(args) -> int:
    import time

    from ppg_sitl.analysis import openloop

    model = _model(args.vehicle)
    imported = time.time()
    inputs = None
    if args.input:
        try:
            inputs = openloop.read_input_csv(args.input)
        except ValueError as exc:
            raise CliError(str(exc)) from None
    elif args.maneuver not in openloop.MANEUVERS:
        raise CliError(f"unknown manoeuvre {args.maneuver!r} (known: {', '.join(openloop.MANEUVERS)})")
    try:
        names, rows = openloop.simulate_to_csv(args.out, model, args.duration, args.maneuver, inputs,
                                               output_rate_hz=args.rate, alt_msl_m=args.alt)
    except RuntimeError as exc:
        raise CliError(str(exc)) from None
    if os.environ.get("PPG_SITL_TIMES"):  # the stamps benchmarks/bench_simulate.py reads
        Path(os.environ["PPG_SITL_TIMES"]).write_text(json.dumps({"imported": imported,
                                                                  **openloop.TIMES}))
    print(f"wrote {args.out} ({len(rows)} rows, {len(names)} columns)")
    if args.plot:
        openloop.plot(args.plot, names, rows, title=f"{model.vehicle.name}: "
                      f"{'input ' + args.input if args.input else args.maneuver}")
        print(f"wrote {args.plot}")
    return 0


# --- calibrate -----------------------------------------------------------------
def cmd_calibrate(args) -> int:
    from ppg_sitl.analysis.calibrate import calibrate
    from ppg_sitl.config.schema import SchemaError
    from ppg_sitl.config.vehicle import VEHICLE_DIR, dump_vehicle, load_vehicle

    try:
        initial = load_vehicle(args.initial)
    except SchemaError as exc:
        raise CliError(str(exc)) from None
    quiet = args.json
    veh, report = calibrate(initial, max_nfev=args.max_nfev, robust=not args.single_start,
                            progress=None if quiet else (lambda m: print(f"  {m}", flush=True)))
    veh = veh.replace(name=args.name, description=(
        "Manned paraglider of Ochi & Watanabe (2011), calibrated to the published trim, Table 1 and "
        "Appendix 2 by `ppg-sitl calibrate`"))
    out = Path(args.out) if args.out else VEHICLE_DIR / f"{args.name}.yaml"
    dump_vehicle(veh, out, header=f"# written by `ppg-sitl calibrate` from {Path(args.initial).name}")
    if args.json:
        print(json.dumps({"out": str(out), **report}, indent=2, default=str))
        return 0
    from ppg_sitl.analysis.calibrate import format_identifiability

    for st in report["stages"]:
        print(f"stage eigen_tol={st['eigen_tol']} prior_weight={st['prior_weight']:g}: "
              f"cost {st['cost']:.6g} after {st['nfev']} evaluations")
    if "start" in report:
        print(f"best start: {report['start']} (stage-0 costs: "
              + ", ".join(f"{k} {v:.4g}" for k, v in report["screened"].items()) + ")")
    q = report["fit"]
    print("relative error vs the paper: " + ", ".join(f"{k} {100 * q[k]:.3g} %" for k in
                                                       ("A_long", "B_long", "A_lat", "B_lat")))
    print(format_identifiability(report["identifiability"]))
    print(f"wrote {out}")
    return 0


def cmd_vehicles(args) -> int:
    from ppg_sitl.config.vehicle import list_vehicles

    for name in list_vehicles():
        print(name)
    return 0


def cmd_mode_map(args) -> int:
    from ppg_sitl.sitl.mavlink.modes import (
        bundled_modes,
        mavproxy_mode_map,
        write_mavproxy_mode_map,
    )

    modes = bundled_modes()
    if args.print:
        print(json.dumps({str(args.mav_type): mavproxy_mode_map(modes)}, indent=2))
        return 0
    try:
        path = write_mavproxy_mode_map(modes, args.mav_type, args.file)
    except (ValueError, OSError) as exc:
        raise CliError(str(exc)) from None
    print(f"wrote the MAV_TYPE {args.mav_type} modes ({', '.join(m.name for m in modes)}) to {path}")
    return 0


# --- gains -------------------------------------------------------------------
def cmd_gains(args) -> int:
    """Design the bundled autopilot's I-PD gains from the eq. 54 payload model (autopilot/gains.py)."""
    from autopilot.gains import design_gains, fit_forward_speed
    from ppg_sitl.analysis.trim import TrimError

    model = _model(args.vehicle)
    try:
        g = design_gains(model, forward_speed_m_s=args.forward_speed, alt_msl_m=args.alt)
        fit = fit_forward_speed(model, alt_msl_m=args.alt)
    except TrimError as exc:
        raise CliError(str(exc)) from None
    params = g.to_params()
    params.update({k: v for k, v in fit.items() if k.startswith("EK_")})
    info = g.info
    if args.json:
        design = {k: v for k, v in info.items() if not k.startswith("poles")}
        for k in ("poles_longitudinal", "poles_lateral"):
            design[k] = [[c.real, c.imag] for c in info[k]]
        design["forward_speed_fit_max_error_m_s"] = fit["max_error_m_s"]
        print(json.dumps({"vehicle": model.vehicle.name, "params": params, "design": design}, indent=2))
        return 0
    tr = info["trim"]
    print(f"{model.vehicle.name}: I-PD gains at level flight u_c = {args.forward_speed:g} m/s, {args.alt:g} m MSL "
          f"(airspeed {tr['airspeed_m_s']:.4g} m/s, thrust {tr['thrust_N']:.4g} N)")
    for k, v in params.items():
        print(f"  {k:16s} {v: .6g}")
    for k in ("poles_longitudinal", "poles_lateral"):
        slow = sorted(info[k], key=lambda c: c.real, reverse=True)[:4]
        print(f"  {k}: " + ", ".join(f"{c.real:.3f}{c.imag:+.3f}j" for c in slow) + " ...")
    ym, lm = info["relative_yaw_mode"], info["lateral_margins"]
    pm, gm = lm["phase_margin_deg"], lm["gain_margin_db"]
    print(f"  relative-yaw mode {ym['rad_s']:.3f} rad/s, zeta {ym['zeta']:.3f} (notched); heading loop at the "
          f"brake command: phase margin {pm if pm is None else round(pm, 1)} deg at {lm['gain_crossover_rad_s'] or 0:.3g}"
          f" rad/s, gain margin {'none' if gm is None else f'{gm:.1f} dB'}")
    for name, m in info.get("longitudinal_margins", {}).items():
        pm, gm = m["phase_margin_deg"], m["gain_margin_db"]
        print(f"  {name} loop at its command: phase margin {pm if pm is None else round(pm, 1)} deg at "
              f"{m['gain_crossover_rad_s'] or 0:.3g} rad/s, gain margin {'none' if gm is None else f'{gm:.1f} dB'}")
    return 0


def cmd_params(args) -> int:
    from ppg_sitl.sitl.process import SitlConfig, VehicleProcess

    cfg = SitlConfig(vehicle=args.vehicle, gcs=None, api=("127.0.0.1", 0), tlog=False,
                     autopilot=None if args.no_autopilot else "bundled")
    try:
        proc = VehicleProcess(cfg)
    except (ValueError, OSError) as exc:
        raise CliError(str(exc)) from None
    try:
        store = proc.params
        rows = [store.definition(n) for n in store.names()]
        if args.markdown:
            print("| name | default | range | unit | meaning |\n|---|---|---|---|---|")
            for d in rows:
                print(f"| `{d.name}` | {d.default:g} | {d.min:g} .. {d.max:g} | {d.unit} | {d.doc} |")
        else:
            for d in rows:
                print(f"{d.name:<16} {d.default:>10g}  [{d.min:g}, {d.max:g}] {d.unit:<6} {d.doc}")
    finally:
        proc.close()
    return 0


# --- synth / diagnose (issue 7: the model against measured data) -------------------
def cmd_synth(args) -> int:
    from ppg_sitl.ident import effects as fx
    from ppg_sitl.ident.logs import write_csv
    from ppg_sitl.ident.synth import synthesize

    model = _model(args.vehicle)
    try:
        hides = fx.parse_hides(args.hide)
        for name, _ in hides:
            if name != "none":
                fx.get(name)
        s = synthesize(model, hides, manoeuvre=args.manoeuvre, duration_s=args.duration,
                       noise=args.noise, seed=args.seed)
    except (ValueError, RuntimeError) as exc:
        raise CliError(str(exc)) from None
    write_csv(args.out, s.log.t, s.log.inputs, s.log.channels)
    hidden = ", ".join(f"{k}={v:.6g}" for k, v in s.truth.items())
    print(f"wrote {args.out} ({len(s.log.t)} rows; hidden: {s.effect}{(' ' + hidden) if hidden else ''})")
    return 0


def cmd_diagnose(args) -> int:
    from ppg_sitl.ident.diagnose import diagnose
    from ppg_sitl.ident.logs import LogError, read_log
    from ppg_sitl.ident.overlay import write_overlay
    from ppg_sitl.ident.report import text_summary, write_report

    model = _model(args.vehicle)
    try:
        log = read_log(args.log, model.vehicle)
    except LogError as exc:
        raise CliError(str(exc)) from None
    effects = args.effects.split(",") if args.effects else None
    try:
        d = diagnose(model, log, effects=effects, window_s=args.window, progress=not args.no_progress)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    # a fitted cause (the turbulence has no replayed fit, d.best, but its statistics are the values)
    if d.cause not in ("none", "ambiguous") and d.parameters:
        out = Path(args.overlay) if args.overlay else (
            Path(args.report) / "overlay.yaml" if args.report else Path(Path(args.log).stem + "-overlay.yaml"))
        out.parent.mkdir(parents=True, exist_ok=True)
        try:
            write_overlay(out, args.vehicle, model.vehicle, d.causes or [d.cause],
                          {k: v["value"] for k, v in d.parameters.items()},
                          {k: v["sigma"] for k, v in d.parameters.items()}, source=Path(args.log).name)
            d.overlay = str(out)
        except ValueError as exc:
            d.notes.append(str(exc))
    if args.report:
        write_report(d, args.report, source=Path(args.log).name)
    if args.json:
        print(json.dumps(d.to_json(), indent=2))
    else:
        print(text_summary(d))
        if args.report:
            print(f"report: {Path(args.report) / 'report.md'}")
    return 0


def _add_simulate_parser(sub) -> None:
    s = sub.add_parser("simulate", help="open-loop run from the glide trim")
    s.add_argument("--vehicle", default="default")
    s.add_argument("--maneuver", default="differential-impulse",
                   help="collective-impulse, differential-impulse, differential-wave, left-step, none")
    s.add_argument("--input", help="CSV with columns t, thrust_N, delta_left, delta_right")
    s.add_argument("--duration", type=ca.positive(SIMULATE_MAX_S, "duration"), default=20.0,
                   help=f"s, <= {SIMULATE_MAX_S:g} (default 20)")
    s.add_argument("--rate", type=ca.positive(1000.0, "rate"), default=50.0, help="output rate, Hz (default 50)")
    s.add_argument("--alt", type=ca.altitude, default=1000.0, help="altitude MSL, m (default 1000)")
    s.add_argument("--out", default="simulate.csv")
    s.add_argument("--plot", help="write a PNG of the response")
    s.set_defaults(func=cmd_simulate)


def _top_parser():
    p = ca.Parser(prog="ppg-sitl", description="UAV powered paraglider SITL (Ochi & Watanabe 2011)")
    return p, p.add_subparsers(dest="verb", required=True)


def build_parser() -> argparse.ArgumentParser:
    from ppg_sitl.config.vehicle import VEHICLE_DIR

    p, sub = _top_parser()

    try:
        from ppg_sitl.sitl.cli_run import add_run_parser
        add_run_parser(sub)
    except ImportError:  # pragma: no cover - the run verb is optional while it is being built
        pass

    from ppg_sitl.fly.cli import add_fly_parser

    add_fly_parser(sub)

    t = sub.add_parser("trim", help="steady glide (default), level flight (--airspeed) or turn (--delta-r)")
    t.add_argument("--vehicle", default="default")
    t.add_argument("--airspeed", type=_finite(positive=True, hi=100.0),
                   help="powered level flight at this airspeed, m/s")
    t.add_argument("--forward-speed", type=_finite(positive=True, hi=100.0),
                   help="powered level flight at this canopy body-axis velocity u_c, m/s (solves the airspeed)")
    t.add_argument("--delta-r", type=ca.number(float, -1.0, 1.0, what="differential brake"),
                   help="steady turn with this differential brake, -1..1")
    t.add_argument("--alt", type=ca.altitude, default=0.0, help="altitude MSL, m (default 0)")
    t.add_argument("--json", action="store_true")
    t.set_defaults(func=cmd_trim)

    m = sub.add_parser("modes", help="eigenvalues and matrices beside the paper's")
    m.add_argument("--vehicle", default="default")
    m.add_argument("--json", action="store_true")
    m.add_argument("--matrices", action="store_true", help="also print A, B, T")
    m.set_defaults(func=cmd_modes)

    _add_simulate_parser(sub)

    c = sub.add_parser("calibrate", help="fit the default vehicle to the paper's figures")
    c.add_argument("--initial", default=str(VEHICLE_DIR / "default.yaml"),
                   help="starting vehicle (default: refine the bundled default; "
                        "vehicles/calibration/default_initial.yaml holds the geometry-based first guesses)")
    c.add_argument("--name", default="default")
    c.add_argument("--out", help="output YAML (default: the package's vehicles/NAME.yaml)")
    c.add_argument("--max-nfev", type=ca.number(int, 1, 10**6, what="evaluations"), default=1500)
    c.add_argument("--single-start", action="store_true",
                   help="one fit from --initial (the old path) instead of the robust continuation "
                        "from the file's values and the priors")
    c.add_argument("--json", action="store_true",
                   help="print the stages, fit quality and identifiability as JSON")
    c.set_defaults(func=cmd_calibrate)

    sy = sub.add_parser("synth", help="measured-looking log of the model with one hidden effect")
    sy.add_argument("--hide", default="none",
                    help="EFFECT[:PARAM=VALUE,...][,EFFECT2[:...]] (several effects hidden together) "
                         "or none (default none)")
    sy.add_argument("--manoeuvre", "--maneuver", default="rich",
                    help="rich (default), collective-impulse, differential-impulse, differential-wave, "
                         "left-step, none")
    sy.add_argument("--duration", type=_finite(positive=True), default=120.0, help="s (default 120)")
    sy.add_argument("--noise", default="default", choices=("low", "default", "high"))
    sy.add_argument("--seed", type=int, default=0)
    sy.add_argument("--vehicle", default="default")
    sy.add_argument("--out", required=True, help="log CSV to write")
    sy.set_defaults(func=cmd_synth)

    dg = sub.add_parser("diagnose", help="replay a log, name what the model gets wrong, fit the extension")
    dg.add_argument("log", help="CSV log (documented header) or .tlog")
    dg.add_argument("--vehicle", default="default")
    dg.add_argument("--json", action="store_true")
    dg.add_argument("--report", help="directory for report.md and its PNGs")
    dg.add_argument("--overlay", help="overlay YAML to write (default: REPORT/overlay.yaml or LOG-overlay.yaml)")
    dg.add_argument("--effects", help="comma-separated subset of the library (default: all)")
    dg.add_argument("--window", type=_finite(positive=True), default=30.0,
                    help="shooting window, s (default 30)")
    dg.add_argument("--no-progress", action="store_true", help="no progress bar")
    dg.set_defaults(func=cmd_diagnose)

    v = sub.add_parser("vehicles", help="list the bundled vehicles")
    v.set_defaults(func=cmd_vehicles)

    pp = sub.add_parser("params", help="the vehicle's MAVLink parameters: defaults, ranges, units")
    pp.add_argument("--vehicle", default="default")
    pp.add_argument("--markdown", action="store_true")
    pp.add_argument("--no-autopilot", action="store_true", help="without the bundled autopilot's parameters")
    pp.set_defaults(func=cmd_params)

    gn = sub.add_parser("gains", help="design the bundled autopilot's I-PD gains from the linear model (eq. 54)")
    gn.add_argument("--vehicle", default="default")
    gn.add_argument("--forward-speed", type=_finite(positive=True), default=8.0,
                    help="design point: level flight at this canopy u_c, m/s (default 8)")
    gn.add_argument("--alt", type=_finite(), default=0.0, help="design altitude MSL, m (default 0)")
    gn.add_argument("--json", action="store_true")
    gn.set_defaults(func=cmd_gains)

    mm = sub.add_parser("mode-map", help="teach MAVProxy/pymavlink the vehicle's mode names "
                                         "(merges ~/.pymavlink/custom_mode_map.json)")
    mm.add_argument("--mav-type", type=ca.byte, default=28, help="HEARTBEAT type the vehicle uses (default 28)")
    mm.add_argument("--file", help="the table to write (default ~/.pymavlink/custom_mode_map.json)")
    mm.add_argument("--print", action="store_true", help="print the entry instead of writing it")
    mm.set_defaults(func=cmd_mode_map)
    return p


def main(argv=None) -> int:
    entry = argv is None  # the process's own command line (console script, python -m)
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["simulate"]:
        # that verb's parser alone: the others' (run's imports the SITL process modules) cost
        # `simulate`, a benchmarked whole process (issue 7), 0.05-0.1 s of its start
        parser, sub = _top_parser()
        _add_simulate_parser(sub)
    else:
        parser = build_parser()
    args = parser.parse_args(argv)
    if entry and args.verb == "simulate":
        # a short process ending in os._exit: no cyclic garbage worth collecting, and numba's
        # start-up allocates enough to run the collector many times (~0.05 s of CPU)
        gc.disable()
    rc = ca.main_exit(args.func, args, args.verb)
    if entry and args.verb == "simulate":
        # its files are closed: end without tearing the interpreter down (numba, numpy:
        # 0.1-0.4 s of a benchmarked whole process)
        ca.exit_now(rc)
    return rc


if __name__ == "__main__":
    sys.exit(main())
