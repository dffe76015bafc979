"""Benchmark: cost of the bundled autopilot's ``Estimator.update`` + ``Controller.update``.

    .venv/bin/python benchmarks/bench_autopilot.py [--seconds 60] [--rate 50]

Records the sensor samples of a ``--seconds`` flight (the paper scenario: steady glide, then the
loops hold altitude, u_c = 8 m/s and a 90 deg turn), then replays them through a fresh
estimator + controller and times each update pair (kernels loaded beforehand).  Prints the
mean, median and 99th percentile per update, the estimator and controller separately, the
per-sample best of ``--repeat`` replays (the cost without preemption on a loaded machine), the
Python reference loop time of this machine and the peer ratio (the update in reference loops: to
compare across loaded / idle machines).
Target: <= 30 us mean at the control rate.  Also runs with NUMBA_DISABLE_JIT=1 (then slow).
Not a test: no pass/fail.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autopilot.control import Controller, Setpoint, wrap_pi  # noqa: E402
from autopilot.estimator import Estimator  # noqa: E402
from autopilot.gains import Gains  # noqa: E402
from ppg_sitl.config.vehicle import load_vehicle  # noqa: E402
from ppg_sitl.sim.simulation import Simulation  # noqa: E402


def record(seconds: float, rate: float):
    """Fly the scenario once (estimator + controller in the loop) and keep the samples."""
    sim = Simulation(load_vehicle("default"), start_agl_m=200.0, seed=1)
    est = Estimator(None, origin=sim.home[:3])
    ctl = Controller(Gains.default())
    every = int(round(1.0 / (rate * sim.dt)))
    samples = []
    gps = None
    sp = None
    k = 0
    while sim.t < seconds:
        tr = sim.truth()
        g = sim.sensors.gps(tr)
        if g is not None:
            gps = g
        if k % every == 0:
            imu = sim.sensors.imu(tr)
            samples.append((sim.t, imu, gps))
            nav = est.update(sim.t, imu, gps)
            if sim.t >= 10.0:
                if sp is None:
                    sp = Setpoint(nav.alt_msl_m, 8.0, wrap_pi(nav.yaw + math.pi / 2))
                cmd = ctl.update(1.0 / rate, nav, sp)
                sim.actuators.command(cmd.brake_left, cmd.brake_right, cmd.throttle)
        sim.step()
        k += 1
    return samples


def replay(samples, rate: float):
    est = Estimator(None, origin=None)
    ctl = Controller(Gains.default())
    sp = None
    t_est, t_ctl, t_cpu = [], [], []
    clock = time.perf_counter
    tcpu = time.thread_time
    for t, imu, gps in samples:
        c0 = tcpu()
        t0 = clock()
        nav = est.update(t, imu, gps)
        t1 = clock()
        if est.initialised:
            if sp is None:
                sp = Setpoint(nav.alt_msl_m, 8.0, wrap_pi(nav.yaw + math.pi / 2))
            ctl.update(1.0 / rate, nav, sp)
        t2 = clock()
        t_cpu.append(tcpu() - c0)
        t_est.append(t1 - t0)
        t_ctl.append(t2 - t1)
    replay.cpu_us = np.array(t_cpu) * 1e6  # the thread's CPU time per update pair
    return np.array(t_est) * 1e6, np.array(t_ctl) * 1e6


def python_reference_us() -> float:
    t0 = time.perf_counter()
    for _ in range(20000):
        sum(range(30))
    return (time.perf_counter() - t0) / 20000 * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=50.0, help="control rate, Hz (default 50)")
    ap.add_argument("--repeat", type=int, default=3, help="replays (the best per sample is printed too)")
    args = ap.parse_args()
    samples = record(args.seconds, args.rate)
    replay(samples[:200], args.rate)  # warm-up (kernels loaded, caches)
    runs, cpus = [], []
    for _ in range(args.repeat):
        runs.append(replay(samples, args.rate))
        cpus.append(replay.cpu_us)
    te, tc = runs[0]
    tot = te + tc
    # per-sample best of the repeats: what an update costs when the core is not taken away
    best = np.min([a + b for a, b in runs], axis=0)
    jit = "off (NUMBA_DISABLE_JIT=1)" if os.environ.get("NUMBA_DISABLE_JIT") == "1" else "on"
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    print(f"autopilot update at {args.rate:g} Hz over {len(samples)} samples, numba {jit}, "
          f"{os.cpu_count()} CPUs, load {load:.1f}")
    print(f"  estimator + controller: mean {tot.mean():.1f} us, median {np.median(tot):.1f} us, "
          f"p99 {np.percentile(tot, 99):.1f} us   (target <= 30 us mean)")
    print(f"  estimator: mean {te.mean():.1f} us; controller: mean {tc.mean():.1f} us")
    cpu = np.min(cpus, axis=0)
    print(f"  thread CPU time (best of {args.repeat}): mean {cpu.mean():.1f} us, median {np.median(cpu):.1f} us "
          f"(not counting the time the core was taken away)")
    print(f"  per-sample best of {args.repeat} replays: mean {best.mean():.1f} us, median {np.median(best):.1f} us")
    ref = python_reference_us()
    print(f"  python reference loop (sum(range(30))): {ref:.2f} us (~0.6 us on an idle 3 GHz core)")
    # the peer ratio: the update's cost in reference loops timed alongside it, which cancels most of
    # the machine's speed and load; times 0.6 us is the estimate for an idle 3 GHz core
    ratio = float(np.median(best)) / ref
    print(f"  peer ratio (best-of-N median / reference loop): {ratio:.1f}  "
          f"(idle-core estimate {ratio * 0.6:.1f} us)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
