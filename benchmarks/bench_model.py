"""How fast does the model fly?  Simulated seconds per wall-clock second, against JSBSim.

Flies 600 s from a glide trim at 1000 m at the default physics rate
(``vehicle.simulation.physics_rate_hz``):

1. stepped from Python one RK4 step at a time, as the SITL loop does, with
   :class:`ppg_sitl.model.integrate.Stepper` (no allocation per step) and with the
   plain :func:`~ppg_sitl.model.integrate.rk4_step` call;
2. in one compiled loop, :func:`~ppg_sitl.model.integrate.rk4_advance`;
3. the JSBSim paraglider shipped with the ``jsbsim`` package (a 6-DOF rigid
   body) at the same rate, stepped from Python with ``fdm.run()``;

and a batch of N vehicles with :func:`~ppg_sitl.model.integrate.rk4_batch`
(N = 1, 100, 10000).  Prints the figures and the ratio ours / JSBSim.

    python benchmarks/bench_model.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
import tracemalloc

import numpy as np

from ppg_sitl.model.dynamics import derivatives
from ppg_sitl.model.integrate import Stepper, rk4_advance, rk4_batch, rk4_step
from ppg_sitl.model.model import Model

SIM_S = 600.0
ALT_M = 1000.0
V0_M_S = 9.5
# the trim-ish glide state of the original default vehicle, if ppg_sitl.analysis.trim is not there
FALLBACK_X = np.array([9.21, 0, 2.49, 0, 0, 0, 0, 0, -0.0843, 0, 0, 0.0602, 0, 0, 0, 0])


def peak_rss_mb() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1024.0 if sys.platform != "darwin" else r / 2**20


def start_state(model: Model):
    try:
        from ppg_sitl.analysis.trim import trim_glide

        t = trim_glide(model, alt_msl_m=ALT_M)
        return t.X.copy(), np.asarray(t.u, float), f"trim_glide (V = {t.airspeed_m_s:.2f} m/s)"
    except (ImportError, AttributeError, TypeError) as e:  # pragma: no cover - trim not available
        return FALLBACK_X.copy(), np.zeros(3), f"fixed state (no trim: {e})"


def per_call_us(fn, n):
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def bench_jsbsim(h: float, n_steps: int):
    import jsbsim

    root = jsbsim.get_default_root_dir()
    # JSBSim prints a banner on stdout while it starts; keep our table clean
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        fdm = jsbsim.FGFDMExec(root)
        fdm.set_debug_level(0)
        fdm.load_model("paraglider")
        fdm.set_dt(h)
        fdm["ic/h-sl-ft"] = ALT_M / 0.3048
        fdm["ic/u-fps"] = V0_M_S / 0.3048
        fdm["ic/theta-deg"] = 0.0
        fdm["ic/psi-true-deg"] = 0.0
        fdm["ic/lat-geod-deg"] = 47.0
        fdm["ic/long-gc-deg"] = 8.0
        fdm.run_ic()
        fdm.run()
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(devnull)
        os.close(saved)
    t_start = fdm["simulation/sim-time-sec"]
    run = fdm.run
    t0 = time.perf_counter()
    for _ in range(n_steps):
        run()
    wall = time.perf_counter() - t0
    sim = fdm["simulation/sim-time-sec"] - t_start
    alt = fdm["position/h-sl-ft"] * 0.3048
    vt = fdm["velocities/vt-fps"] * 0.3048
    return wall, sim, alt, vt, jsbsim.__version__


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="60 s of flight and smaller batches")
    args = ap.parse_args(argv)
    sim_s = 60.0 if args.quick else SIM_S

    model = Model.load()
    rate = model.vehicle.simulation.physics_rate_hz
    h = 1.0 / rate
    n = int(round(sim_s * rate))
    env = model.env(ALT_M)
    P, extra = model.P, model.extra
    X0, u, how = start_state(model)
    X0[15] = -ALT_M  # position down, NED

    # compile (or load the cache) outside the timings
    t0 = time.perf_counter()
    derivatives(X0, u, env, P, extra)
    rk4_step(X0, u, env, P, extra, h)
    rk4_advance(X0, u, env, P, extra, h, 2)
    Stepper(P, X0, h, extra).step(u, env)
    rk4_batch(np.tile(X0, (2, 1)), np.tile(u, (2, 1)), np.tile(env, (2, 1)), np.tile(P, (2, 1)), h, 2)
    t_compile = time.perf_counter() - t0

    print("ppg-sitl model benchmark")
    print(f"  start: {how}, {ALT_M:.0f} m, rho = {env[0]:.4f} kg/m^3")
    print(f"  physics rate {rate:.0f} Hz (h = {h * 1e3:.2f} ms), {sim_s:.0f} s of flight = {n} steps")
    import numba

    print(f"  compile / cache load {t_compile:.2f} s, {os.cpu_count()} CPUs, "
          f"numba {numba.__version__}: {numba.get_num_threads()} threads ({numba.threading_layer()}), "
          f"load average {os.getloadavg()[0]:.1f}")
    print()
    print("per call, from Python:")
    print(f"  derivatives          {per_call_us(lambda: derivatives(X0, u, env, P, extra), 20000):7.2f} us")
    print(f"  rk4_step             {per_call_us(lambda: rk4_step(X0, u, env, P, extra, h), 20000):7.2f} us")
    s = Stepper(P, X0, h, extra)
    print(f"  Stepper.step         {per_call_us(lambda: s.step(u, env), 20000):7.2f} us")
    print()

    rows = []

    # 1a. Python-stepped, Stepper
    s = Stepper(P, X0, h, extra)
    step = s.step
    t0 = time.perf_counter()
    for _ in range(n):
        step(u, env)
    wall = time.perf_counter() - t0
    rows.append(("ours, Python loop, Stepper.step", wall, s.X.copy()))

    # 1b. Python-stepped, rk4_step (allocates the new state)
    X = X0.copy()
    t0 = time.perf_counter()
    for _ in range(n):
        X = rk4_step(X, u, env, P, extra, h)
    wall = time.perf_counter() - t0
    rows.append(("ours, Python loop, rk4_step", wall, X))

    # 2. one compiled loop
    t0 = time.perf_counter()
    Xc = rk4_advance(X0, u, env, P, extra, h, n)
    wall = time.perf_counter() - t0
    rows.append(("ours, compiled loop, rk4_advance", wall, Xc))
    assert np.allclose(Xc, rows[0][2], rtol=1e-9, atol=1e-9), "compiled and Python loops disagree"

    # 3. JSBSim
    j_wall, j_sim, j_alt, j_vt, j_ver = bench_jsbsim(h, n)
    j_rate = j_sim / j_wall

    print(f"{sim_s:.0f} s of flight at {rate:.0f} Hz              wall s   us/step   sim s / wall s   vs JSBSim")
    for name, wall, _ in rows:
        r = sim_s / wall
        print(f"  {name:36s} {wall:7.2f}  {wall / n * 1e6:8.2f}  {r:14.0f}   {r / j_rate:8.2f}")
    print(f"  {'JSBSim ' + j_ver + ' paraglider, fdm.run()':36s} {j_wall:7.2f}  {j_wall / n * 1e6:8.2f}"
          f"  {j_rate:14.0f}   {1.0:8.2f}")
    Xf = rows[0][2]
    V = np.linalg.norm(Xf[0:3])
    print(f"  end state, ours:   altitude {-Xf[15]:7.1f} m, airspeed {V:5.2f} m/s, "
          f"{np.hypot(Xf[13], Xf[14]):7.1f} m flown (no ground in the bare model)")
    print(f"  end state, JSBSim: altitude {j_alt:7.1f} m, airspeed {j_vt:5.2f} m/s "
          f"(sim time advanced {j_sim:.1f} s)")
    print(f"  ratio ours / JSBSim (Python-stepped, Stepper): {sim_s / rows[0][1] / j_rate:.2f}")
    print()

    # 4. batches
    print("batch, rk4_batch (parallel over vehicles)    steps   wall s   vehicle-steps/s   "
          "vehicle sim s / wall s   peak traced MB")
    budget = 2.0e5 if args.quick else 1.0e6  # vehicle-steps per batch size
    tracemalloc.start()  # only here: it slows every Python allocation down
    for N in (1, 100, 10000):
        steps = max(10, int(budget // N))
        XB = np.tile(X0, (N, 1))
        UB = np.tile(u, (N, 1))
        EB = np.tile(env, (N, 1))
        PB = np.tile(P, (N, 1))
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        t0 = time.perf_counter()
        out = rk4_batch(XB, UB, EB, PB, h, steps)
        wall = time.perf_counter() - t0
        peak = (tracemalloc.get_traced_memory()[1] - base) / 1e6
        assert np.allclose(out[-1], out[0])
        vs = N * steps / wall
        print(f"  N = {N:6d}                                {steps:7d}  {wall:7.2f}  {vs:16.3e}   "
              f"{vs * h:22.0f}   {peak:10.2f}")
        del XB, UB, EB, PB, out
    print("  (traced = numpy arrays in and out; the compiled code's scratch arrays are per call, "
          "a few kB)")
    print()
    print(f"peak resident set size of the process: {peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
