"""SITL vehicle speed benchmark.

1. ``--speedup max`` with the full default telemetry set and a pymavlink
   client connected: simulated seconds per wall second (target >= 100).
2. Real-time (``--speedup 1``): share of physics steps within 2 ms of their
   deadline (target >= 99.9 %).

Both against the real model and, for reference, the kinematic stand-in
(``--sim fake``), which isolates the cost of the MAVLink side.

    /work/venv/bin/python benchmarks/bench_sitl.py [--sim-seconds 30] [--rt-seconds 20]
"""

from __future__ import annotations

import argparse
import os
import re
import time

from ppg_sitl.testing.sitl_vehicle import SitlVehicle

RESULT = re.compile(r"stopped at t=([\d.]+) s after (\d+) steps in ([\d.]+) s wall; deadline misses (\d+) "
                    r"\(worst ([\d.]+) ms\)")


def _peak_rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _drive(v: SitlVehicle, wall_limit: float) -> tuple[int, float]:
    """Read everything the vehicle sends (a real client's load); returns (messages, peak RSS MB)."""
    n = 0
    rss = float("nan")
    deadline = time.monotonic() + wall_limit
    while v.alive() and time.monotonic() < deadline:
        m = v.conn.recv_match(blocking=True, timeout=0.2)
        if m is not None:
            n += 1
            if n % 2000 == 0:
                rss = _peak_rss_mb(v.proc.pid)
    return n, rss


def _result(out: str):
    m = RESULT.search(out)
    if not m:
        raise RuntimeError("no result line in the vehicle's output:\n" + out[-2000:])
    t, steps, wall, misses, worst = m.groups()
    return float(t), int(steps), float(wall), int(misses), float(worst)


def bench_max(sim: str, sim_seconds: float):
    v = SitlVehicle("--speedup", "max", "--duration", str(sim_seconds), "--start-agl", "2000", sim=sim)
    msgs, rss = _drive(v, 600)
    t, steps, wall, _, _ = _result(v.stop())
    return t / wall, steps / wall, msgs / wall, rss


def bench_rt(sim: str, seconds: float):
    v = SitlVehicle("--speedup", "1", "--duration", str(seconds), sim=sim)
    _drive(v, seconds + 30)  # the client load matters, not the count
    t, steps, wall, misses, worst = _result(v.stop())
    return 100.0 * (1 - misses / max(1, steps)), misses, steps, worst


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim-seconds", type=float, default=30.0)
    ap.add_argument("--rt-seconds", type=float, default=20.0)
    ap.add_argument("--sims", default="model,fake")
    a = ap.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start")
    speed = {}
    for sim in a.sims.split(","):
        x, sps, mps, rss = bench_max(sim, a.sim_seconds)
        speed[sim] = x
        print(f"[{sim:5s}] speedup max: {x:7.1f}x real time ({sps:8.0f} steps/s, client got {mps:6.0f} msg/s, "
              f"peak RSS {rss:.0f} MB)  target >= 100x: {'PASS' if x >= 100 else 'FAIL'}")
        pct, misses, steps, worst = bench_rt(sim, a.rt_seconds)
        print(f"[{sim:5s}] real time  : {pct:7.3f} % of {steps} steps within 2 ms ({misses} late, worst "
              f"{worst:.1f} ms)  target >= 99.9 %: {'PASS' if pct >= 99.9 else 'FAIL'}")
    if "model" in speed and "fake" in speed:
        print(f"peer ratio: the 8-DOF model runs at {speed['model'] / speed['fake']:.2f} of the speed of the "
              "kinematic stand-in in the same process and client (1.00 = the model costs nothing)")


if __name__ == "__main__":
    main()
