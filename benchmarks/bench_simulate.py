"""``ppg-sitl simulate`` against a JSBSim script, as whole processes, side by side in one run.

Both fly 600 s at 400 Hz and write a CSV row at 50 Hz:

* ours:   ``ppg-sitl simulate --duration 600 --maneuver differential-wave --out x.csv``
  (the 8-DOF model from its trim, 29 columns);
* JSBSim: a Python script driving the paraglider bundled with the ``jsbsim`` package
  (``pip install .[bench]``) with ``fdm.run()``, writing 29 properties per row.

The two are run alternately (``--repeat`` times each) so that the machine's load hits both
alike; the medians of the wall-clock process times are printed with their ratio, and where our
process spends its time (median per part, from the stamps ``simulate`` writes to
$PPG_SITL_TIMES in those same runs): start + imports, kernel load (numba's start-up and the
cached compiled loop), trim, loop (the CSV rows of each block written meanwhile), the last
block's write, exit.
``--before REF`` also runs the ``simulate`` of an older commit in the same alternation (its
``ppg_sitl`` exported with ``git archive`` to a temporary directory, put first on PYTHONPATH,
with its own numba cache there): the before/after figures of one run.
Usage: ``python benchmarks/bench_simulate.py [--repeat 5] [--duration 600] [--before REF]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

JSBSIM_SCRIPT = r'''
import csv, os, sys
import jsbsim
duration, rate, out_hz, out = float(sys.argv[1]), 400.0, 50.0, sys.argv[2]
saved = os.dup(1); null = os.open(os.devnull, os.O_WRONLY); os.dup2(null, 1)
fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
fdm.set_debug_level(0)
fdm.load_model("paraglider")
fdm.set_dt(1.0 / rate)
fdm["ic/h-sl-ft"] = 1000.0 / 0.3048
fdm["ic/u-fps"] = 9.0 / 0.3048
fdm["ic/lat-geod-deg"] = 47.0
fdm["ic/long-gc-deg"] = 8.0
fdm.run_ic()
os.dup2(saved, 1)
props = ["simulation/sim-time-sec", "fcs/left-brake-cmd-norm", "fcs/right-brake-cmd-norm",
         "propulsion/engine/thrust-lbs", "velocities/u-fps", "velocities/v-fps", "velocities/w-fps",
         "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
         "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad", "position/lat-geod-deg",
         "position/long-gc-deg", "position/h-sl-ft", "velocities/vt-fps", "aero/alpha-rad",
         "aero/beta-rad", "accelerations/a-pilot-x-ft_sec2", "accelerations/a-pilot-y-ft_sec2",
         "accelerations/a-pilot-z-ft_sec2", "velocities/v-north-fps", "velocities/v-east-fps",
         "velocities/v-down-fps", "accelerations/pdot-rad_sec2", "accelerations/qdot-rad_sec2",
         "accelerations/rdot-rad_sec2", "atmosphere/rho-slugs_ft3"]
every = int(round(rate / out_hz))
n = int(round(duration * rate))
get = fdm.get_property_value
with open(out, "w", newline="") as fh:
    w = csv.writer(fh)
    w.writerow(props)
    for i in range(n + 1):
        if i % every == 0:
            w.writerow([f"{get(p):.9g}" for p in props])
        if i < n:
            fdm.run()
'''


def _time(cmd, cwd, env=None) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=cwd, check=True, stdout=subprocess.DEVNULL, env=env)
    return time.perf_counter() - t0


PARTS = [("start + imports", "launch", "imported"), ("kernel load", "imported", "kernels"),
         ("trim", "kernels", "trim"), ("loop", "trim", "loop"), ("last write", "loop", "write"),
         ("exit", "write", "end")]


def _time_ours(cmd, cwd, stamps) -> tuple[float, dict]:
    """One timed run of ours, with the wall-clock stamps it writes (and launch / end)."""
    env = dict(os.environ, PPG_SITL_TIMES=str(stamps))
    launch = time.time()
    wall = _time(cmd, cwd, env)
    t = {"launch": launch, "end": time.time(), **json.loads(Path(stamps).read_text())}
    return wall, {name: t[b] - t[a] for name, a, b in PARTS}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--before", help="a git commit of this repository to time beside (the old code)")
    a = ap.parse_args(argv)
    exe = Path(sys.executable)
    ours_cmd = [str(exe.with_name("ppg-sitl")), "simulate", "--duration", f"{a.duration:g}",
                "--maneuver", "differential-wave", "--out", "x.csv"]
    with tempfile.TemporaryDirectory() as d:
        script = Path(d) / "jsb.py"
        script.write_text(JSBSIM_SCRIPT)
        jsb_cmd = [str(exe), str(script), f"{a.duration:g}", "j.csv"]
        old_cmd, old_env = None, None
        if a.before:
            old = Path(d) / "before"
            old.mkdir()
            tar = subprocess.run(["git", "-C", str(Path(__file__).resolve().parents[1]), "archive",
                                  a.before, "ppg_sitl"], check=True, capture_output=True).stdout
            subprocess.run(["tar", "x", "-C", str(old)], input=tar, check=True)
            old_env = dict(os.environ, PYTHONPATH=str(old), XDG_CACHE_HOME=str(old / "cache"))
            old_cmd = [str(exe), "-m", "ppg_sitl.cli", *ours_cmd[1:-1], "b.csv"]
            _time(old_cmd, d, old_env)  # compiles the old kernels into its own cache
        _time(ours_cmd, d)       # warm the numba cache and the file cache, not counted
        _time(jsb_cmd, d)
        ours, jsb, parts, before = [], [], [], []
        for _ in range(a.repeat):
            wall, p = _time_ours(ours_cmd, d, Path(d) / "times.json")
            ours.append(wall)
            parts.append(p)
            jsb.append(_time(jsb_cmd, d))
            if old_cmd:
                before.append(_time(old_cmd, d, old_env))
        same = (not old_cmd) or (Path(d) / "b.csv").read_bytes() == (Path(d) / "x.csv").read_bytes()
        rows_ours = sum(1 for _ in open(Path(d) / "x.csv")) - 1
        rows_jsb = sum(1 for _ in open(Path(d) / "j.csv")) - 1
    mo, mj = statistics.median(ours), statistics.median(jsb)
    print(f"{a.duration:g} s at 400 Hz, CSV at 50 Hz, median of {a.repeat} (wall s per process)")
    print(f"  ppg-sitl simulate differential-wave  {mo:6.2f}   ({rows_ours} rows)  "
          f"runs {' '.join(f'{x:.2f}' for x in ours)}")
    print(f"  JSBSim paraglider script             {mj:6.2f}   ({rows_jsb} rows)  "
          f"runs {' '.join(f'{x:.2f}' for x in jsb)}")
    print(f"  ratio ours / JSBSim: {mo / mj:.2f}")
    if before:
        mb = statistics.median(before)
        print(f"  before ({a.before}): {mb:6.2f}   runs {' '.join(f'{x:.2f}' for x in before)}; "
              f"ratio to JSBSim {mb / mj:.2f}; CSV {'identical' if same else 'DIFFERS'}")
    print("  ours, median per part (s): " + ", ".join(
        f"{name} {statistics.median(p[name] for p in parts):.2f}" for name, _, _ in PARTS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
