"""Benchmark: a ~10-minute survey flown headless by ``fly`` (default telemetry), end to end.

    .venv/bin/python benchmarks/bench_fly.py [--mission missions/survey.plan] [--repeat 1]

Prints, for the same simulated time:
  * fly end to end: wall time from the call to the report (vehicle start, upload, arm,
    AUTO, flight, shutdown: what the speed target is about, >= 100x real time "upload
    included"), the part up to the upload's end, and from the vehicle's first packet; the CPU
    time of the vehicle process and of the client (on a loaded machine the wall clock is
    mostly waiting for a core: the CPU seconds are what the flight costs);
  * peers measured in this run: ``run --speedup max --no-autopilot`` and ``run --speedup
    max`` with the autopilot (no client), each for the flight's simulated time (their own
    "stopped at t=... in ... s wall" figures: loop only, start-up excluded);
  * the autopilot's ``update`` in AUTO on the survey, in process: mean / p99 microseconds at
    its control rate (target <= 30 us mean), on the wall clock and in the thread's CPU time (on
    a loaded machine the wall-clock mean is mostly the calls that lost the core: the CPU-time
    mean is the cost of the update itself).
Not a test: no pass/fail; targets are printed beside the figures.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def loadavg() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


def run_peer(sim_s: float, autopilot: bool) -> float:
    """Loop wall seconds of `ppg-sitl run --speedup max` for sim_s (from its exit line)."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "ppg_sitl.cli", "run", "--speedup", "max", "--duration",
               f"{sim_s:.3f}", "--gcs-port", "0", "--api-port", "0", "--no-tlog", "--log-dir", d]
        if not autopilot:
            cmd.append("--no-autopilot")
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    m = re.search(r"stopped at t=([\d.]+) s after \d+ steps in ([\d.]+) s wall", r.stdout + r.stderr)
    if not m:
        raise RuntimeError(f"no exit line from run: {(r.stdout + r.stderr)[-500:]}")
    return float(m.group(2))


def autopilot_update_us(mission: Path, sim_s: float) -> tuple[float, float, int, float, float] | None:
    """Mean and p99 of the autopilot's update() (us) in AUTO on ``mission``, in process, the number
    of calls, and the mean and median of its thread CPU time (us)."""
    try:
        import autopilot  # noqa: F401
    except ImportError:
        return None
    from ppg_sitl.fly.missionfile import load_mission
    from ppg_sitl.sitl.mavlink.missions import MissionItem
    from ppg_sitl.sitl.process import SitlConfig, VehicleProcess

    m = load_mission(mission)
    cfg = SitlConfig(gcs=None, api=("127.0.0.1", 0), tlog=False, speedup=math.inf, duration_s=sim_s)
    p = VehicleProcess(cfg)
    ap = p.autopilot
    if ap is None:
        p.close()
        return None
    p.missions.replace(0, [MissionItem(it.seq, it.frame, it.command, it.current, it.autocontinue,
                                       it.param1, it.param2, it.param3, it.param4,
                                       int(round(it.lat_deg * 1e7)), int(round(it.lon_deg * 1e7)),
                                       it.alt_m) for it in m.items])
    auto = next((md for md in p.modes.modes if md.name in ("AUTO", "MISSION")), None)
    if auto is not None:
        p.modes.request(auto)
    times: list[float] = []
    cpu: list[float] = []
    inner = ap.update
    perf = time.perf_counter
    tcpu = time.thread_time

    def timed(*a):
        c0 = tcpu()
        t0 = perf()
        r = inner(*a)
        times.append(perf() - t0)
        cpu.append(tcpu() - c0)
        return r

    ap.update = timed
    p.run()
    if not times:
        return None
    times = times[50:] or times  # the first calls (the estimator's start)
    cpu = cpu[50:] or cpu
    times.sort()
    return (statistics.fmean(times) * 1e6, times[int(0.99 * (len(times) - 1))] * 1e6, len(times),
            statistics.fmean(cpu) * 1e6, statistics.median(cpu) * 1e6)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(ROOT / "missions" / "survey.plan"))
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)
    from ppg_sitl.fly import fly

    print(f"bench_fly: {args.mission}; {os.cpu_count()} CPUs, load {loadavg()}")
    best = None
    best_call = 0.0
    for k in range(args.repeat):
        first: list[float] = []

        def progress(line, first=first):
            if not first and line.startswith("uploaded"):
                first.append(time.monotonic())

        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        c0 = time.process_time()
        t0 = time.monotonic()
        rep = fly(args.mission, progress=progress, plots=False)
        total = time.monotonic() - t0
        client_cpu = time.process_time() - c0
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        vehicle_cpu = (ru1.ru_utime + ru1.ru_stime) - (ru0.ru_utime + ru0.ru_stime)
        flight = rep.flight_wall_s
        ready = f"{first[0] - t0:.2f} s to the upload's end, " if first else ""
        print(f"  fly #{k + 1}: {'completed' if rep.completed else 'NOT completed: ' + rep.end_reason}, "
              f"{rep.waypoints_reached}/{rep.waypoints_total} waypoints, {rep.sim_time_s:.1f} s simulated; "
              f"wall {total:.2f} s from the call (x{rep.sim_time_s / total:.1f}; {ready}"
              f"{flight:.2f} s from the vehicle's first packet, x{rep.speedup_achieved:.1f}); "
              f"CPU vehicle {vehicle_cpu:.2f} s, client {client_cpu:.2f} s")
        if best is None or rep.sim_time_s / total > best_call:
            best, best_call = rep, rep.sim_time_s / total
    sim_s = best.sim_time_s
    peers = {}
    for label, with_ap in (("run --speedup max --no-autopilot", False),
                           ("run --speedup max (autopilot, no client)", True)):
        try:
            w = run_peer(sim_s, autopilot=with_ap)
        except Exception as exc:  # noqa: BLE001 - a benchmark reports, it does not stop
            print(f"  peer {label}: failed: {str(exc)[-300:]}")
            continue
        peers[with_ap] = sim_s / w
        print(f"  peer {label}, {sim_s:.0f} s simulated: {w:.2f} s wall loop (x{sim_s / w:.1f}); "
              f"fly / this peer: {best.speedup_achieved / (sim_s / w):.2f}")
    print(f"  target: fly >= 100x real time end to end (from the call, upload included) -> "
          f"{'met' if best_call >= 100 else 'NOT met'} (x{best_call:.1f}; "
          f"x{best.speedup_achieved:.1f} from the first packet)")
    try:
        u = autopilot_update_us(Path(args.mission), min(sim_s, 300.0))
    except Exception as exc:  # noqa: BLE001
        print(f"  autopilot update: failed: {type(exc).__name__}: {exc}")
        u = False
    if u is None:
        print("  autopilot update: no bundled autopilot")
    elif u:
        mean, p99, n, cpu_mean, cpu_median = u
        print(f"  autopilot update in AUTO: wall mean {mean:.1f} us, p99 {p99:.1f} us over {n} calls; "
              f"CPU time mean {cpu_mean:.1f} us, median {cpu_median:.1f} us "
              f"(target <= 30 us mean -> wall {'met' if mean <= 30 else 'NOT met'}, "
              f"CPU {'met' if cpu_mean <= 30 else 'NOT met'})")
    print(f"  load after: {loadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
