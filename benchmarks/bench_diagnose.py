"""Benchmark: ``diagnose`` speed on a 120 s, 100 Hz log, and its false-positive / miss rates.

    .venv/bin/python benchmarks/bench_diagnose.py [--seeds 2] [--duration 60] [--skip-speed]

Prints
  * the wall time of one diagnosis across the whole library of a 120 s log at 100 Hz
    (``synth --hide wind``, rich excitation; in process, kernels compiled beforehand;
    target <= 60 s on the 2-core machine);
  * over a seeded batch (every effect of the library hidden with random parameters,
    ``--seeds`` each, plus as many null logs): the miss rate (hidden effect not named:
    ``none``, ``ambiguous`` or another), the false-positive rate (a cause named on null
    data, or a wrong cause named), the ambiguous rate, and how many recovered parameters
    lie within 3 stated sigma of the truth;
  * the combined causes: the false-positive rate of the second stage (a second cause named on
    top of a single hidden effect) over the same batch, and ``--pairs`` logs with two hidden
    effects (both found, parameters within 3 sigma).
  * ``--tlogs N``: N tlogs of ``ppg-sitl run --param SIM_WIND_SPD=4 --param SIM_WIND_DIR=60``
    (seeds 1..N, 90 s, bundled autopilot) diagnosed across the library: the coverage of the
    stated sigmas of the wind (errors within 1, 2 and 3 sigma), and of the IMU turn-on biases the
    runs drew (their truth CSV) where imu_bias is named beside the wind.
Not a test: no pass/fail; the targets are printed beside the figures.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ppg_sitl.ident import effects as fx  # noqa: E402
from ppg_sitl.ident.diagnose import diagnose  # noqa: E402
from ppg_sitl.ident.synth import synthesize  # noqa: E402
from ppg_sitl.model.model import Model  # noqa: E402


def tlog_coverage(model, n: int, speed: float = 4.0, from_deg: float = 60.0) -> None:
    import math
    import subprocess
    import tempfile

    from ppg_sitl.ident.tlog import read_tlog

    truth = {"wind_n_m_s": -speed * math.cos(math.radians(from_deg)),
             "wind_e_m_s": -speed * math.sin(math.radians(from_deg))}
    import csv

    from ppg_sitl.sitl.logs import IMU_BIAS_COLUMNS

    zs, zb = [], []
    for seed in range(1, n + 1):
        with tempfile.TemporaryDirectory() as d:
            cmd = [sys.executable, "-m", "ppg_sitl.cli", "run", "--speedup", "max", "--duration", "90",
                   "--param", f"SIM_WIND_SPD={speed}", "--param", f"SIM_WIND_DIR={from_deg}",
                   "--seed", str(seed), "--gcs-port", "0", "--api-port", "0", "--log-dir", d,
                   "--truth-log"]
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
            logs = list(Path(d).glob("*.tlog"))
            if r.returncode != 0 or not logs:
                print(f"  tlog seed {seed}: run failed ({r.returncode})")
                continue
            try:
                log = read_tlog(logs[0], model.vehicle)
            except Exception as exc:  # (a run cut short leaves an empty tlog)
                print(f"  tlog seed {seed}: {exc}")
                continue
            with open(next(Path(d).glob("*-truth.csv"))) as f:
                first = next(csv.DictReader(f))
            drawn = {c: float(first[c]) for c in IMU_BIAS_COLUMNS}
        dg = diagnose(model, log)
        if "wind_n_m_s" not in dg.parameters:
            print(f"  tlog seed {seed}: {dg.cause} (no wind)")
            continue
        z = [(dg.parameters[p]["value"] - v) / dg.parameters[p]["sigma"] for p, v in truth.items()]
        zs += z
        wn, we = (dg.parameters[p]["value"] for p in truth)
        bias = ""
        fit = dg.parameters if "gyro_bias_x" in dg.parameters else next(
            (c["parameters"] for st in dg.stage2[:1] for c in st if c.get("name") == "wind+imu_bias"), None)
        if fit is not None:  # (named, or its fit on top of the wind)
            b = [(fit[p]["value"] - v) / fit[p]["sigma"] for p, v in drawn.items()]
            zb += b
            bias = (f"; imu_bias{'' if fit is dg.parameters else ' (not named)'} error/sigma "
                    + " ".join(f"{x:+.1f}" for x in b))
        print(f"  tlog seed {seed}: {'+'.join(dg.causes) or dg.cause}  {math.hypot(wn, we):.3f} m/s from "
              f"{math.degrees(math.atan2(-we, -wn)) % 360.0:.1f} deg; error/sigma n {z[0]:+.2f} e {z[1]:+.2f}"
              f"{bias}", flush=True)
    if zs:
        z = np.abs(zs)
        print(f"tlog wind coverage over {len(z) // 2} logs ({len(z)} components): within 1 sigma "
              f"{np.mean(z <= 1):.2f} (0.68 if honest), 2 sigma {np.mean(z <= 2):.2f} (0.95), "
              f"3 sigma {np.mean(z <= 3):.2f} (0.997)")
    if zb:
        z = np.abs(zb)
        print(f"tlog imu_bias coverage over {len(z) // 6} logs ({len(z)} components, the fit on top of "
              f"the wind against the drawn turn-on biases): within 1 sigma {np.mean(z <= 1):.2f}, 2 sigma {np.mean(z <= 2):.2f}, "
              f"3 sigma {np.mean(z <= 3):.2f}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=2, help="logs per effect in the batch (default 2)")
    ap.add_argument("--duration", type=float, default=60.0, help="s per batch log (default 60)")
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--skip-batch", action="store_true")
    ap.add_argument("--tlogs", type=int, default=0, help="ppg-sitl run wind tlogs to check (default 0)")
    ap.add_argument("--pairs", type=int, default=1, help="logs per pair of hidden effects (default 1)")
    a = ap.parse_args()
    model = Model.load()
    # compile (and warm the caches) on a short log first
    diagnose(model, synthesize(model, "none", duration_s=8.0, seed=0).log, max_iter=1)
    if not a.skip_speed:
        s = synthesize(model, "wind", {"wind_n_m_s": -3.0, "wind_e_m_s": 2.0}, duration_s=120.0, seed=7)
        t0 = time.perf_counter()
        d = diagnose(model, s.log)
        wall = time.perf_counter() - t0
        print(f"diagnose, 120 s log at 100 Hz ({len(s.log.t)} rows, {len(d.candidates)} effects fitted): "
              f"{wall:.1f} s wall (target <= 60 s); cause {d.cause}")
    if a.tlogs:
        tlog_coverage(model, a.tlogs)
    if a.skip_batch:
        return 0
    names = [n for n in fx.LIBRARY if n != "turbulence"] + ["none"]
    rows, miss, fp, amb, within, total_p, fp2 = [], 0, 0, 0, 0, 0, 0
    n_hidden = n_null = 0
    t_all = time.perf_counter()
    for name in names:
        for k in range(a.seeds):
            rng = np.random.default_rng(1000 + 17 * k + len(name))
            vals = fx.get(name).random(model, rng) if name != "none" else {}
            s = synthesize(model, name, vals, duration_s=a.duration, seed=k + 11)
            t0 = time.perf_counter()
            d = diagnose(model, s.log)
            el = time.perf_counter() - t0
            ok_p = ""
            if name == "none":
                n_null += 1
                fp += d.cause != "none"
                amb += d.cause == "ambiguous"
            else:
                n_hidden += 1
                miss += d.cause != name
                fp += d.cause not in ("none", "ambiguous", name)
                fp2 += len(d.causes) > 1
                amb += d.cause == "ambiguous"
                if d.cause == name:
                    z = [abs(d.parameters[p]["value"] - s.truth[p]) / max(d.parameters[p]["sigma"], 1e-12)
                         for p in d.parameters]
                    within += sum(x <= 3.0 for x in z)
                    total_p += len(z)
                    ok_p = f"max |error|/sigma {max(z):.2f}"
            cs = "+".join(d.causes) or d.cause
            rows.append(f"  {name:17s} seed {k}: {cs:30s} {el:5.1f} s  {ok_p}")
            print(rows[-1], flush=True)
    print(f"batch: {n_hidden} hidden-effect logs + {n_null} null logs of {a.duration:g} s, "
          f"{time.perf_counter() - t_all:.0f} s")
    print(f"miss rate {miss / max(n_hidden, 1):.3f}  false-positive rate {fp / max(n_hidden + n_null, 1):.3f}  "
          f"ambiguous {amb}  parameters within 3 sigma {within}/{total_p}")
    print(f"second stage: a second cause named on top of a single hidden effect in {fp2}/{n_hidden} "
          f"logs (false-positive rate {fp2 / max(n_hidden, 1):.3f})")
    pairs = [("wind", "relative_roll"), ("imu_bias", "line_twist"), ("mass_error", "wind"),
             ("actuator_lag", "imu_misalignment")]
    found = pw = pt = 0
    n_pair = 0
    for a_, b_ in pairs:
        for k in range(a.pairs):
            rng = np.random.default_rng(2000 + 31 * k + len(a_) + 7 * len(b_))
            hides = [(a_, fx.get(a_).random(model, rng)), (b_, fx.get(b_).random(model, rng))]
            s = synthesize(model, hides, duration_s=a.duration, seed=k + 41)
            t0 = time.perf_counter()
            d = diagnose(model, s.log)
            el = time.perf_counter() - t0
            n_pair += 1
            ok = set(d.causes) == {a_, b_}
            found += ok
            z = [abs(d.parameters[p]["value"] - v) / max(d.parameters[p]["sigma"], 1e-12)
                 for p, v in s.truth.items() if p in d.parameters]
            pw += sum(x <= 3.0 for x in z)
            pt += len(s.truth)
            print(f"  {a_ + '+' + b_:30s} seed {k}: {'+'.join(d.causes) or d.cause:30s} {el:5.1f} s  "
                  f"max |error|/sigma {max(z) if z else float('nan'):.2f}", flush=True)
    if n_pair:
        print(f"two hidden effects: both named in {found}/{n_pair} logs; parameters within 3 sigma {pw}/{pt}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
