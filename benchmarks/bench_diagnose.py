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
    lie within 3 stated sigma of the truth.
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


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=2, help="logs per effect in the batch (default 2)")
    ap.add_argument("--duration", type=float, default=60.0, help="s per batch log (default 60)")
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--skip-batch", action="store_true")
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
    if a.skip_batch:
        return 0
    names = [n for n in fx.LIBRARY if n != "turbulence"] + ["none"]
    rows, miss, fp, amb, within, total_p = [], 0, 0, 0, 0, 0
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
                amb += d.cause == "ambiguous"
                if d.cause == name:
                    z = [abs(d.parameters[p]["value"] - s.truth[p]) / max(d.parameters[p]["sigma"], 1e-12)
                         for p in d.parameters]
                    within += sum(x <= 3.0 for x in z)
                    total_p += len(z)
                    ok_p = f"max |error|/sigma {max(z):.2f}"
            rows.append(f"  {name:17s} seed {k}: {d.cause:17s} {el:5.1f} s  {ok_p}")
            print(rows[-1], flush=True)
    print(f"batch: {n_hidden} hidden-effect logs + {n_null} null logs of {a.duration:g} s, "
          f"{time.perf_counter() - t_all:.0f} s")
    print(f"miss rate {miss / max(n_hidden, 1):.3f}  false-positive rate {fp / max(n_hidden + n_null, 1):.3f}  "
          f"ambiguous {amb}  parameters within 3 sigma {within}/{total_p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
