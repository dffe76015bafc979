"""Fill the compiled-kernel cache at image build time, so that a container's first start is fast.

Runs, in this process, every verb that calls a compiled kernel (trim, modes,
simulate, a 2 s ``run --speedup max`` with the bundled autopilot, a 5 s
``synth`` for the identification kernels), then a short headless ``fly``
(its vehicle subprocess loads what was just cached, and matplotlib builds its
font cache).  At the end it lists every compiled function of ``ppg_sitl`` and
``autopilot`` that has no compiled signature in this process (callees compiled
into their callers, or entry points no step reached).  ``--strict``: exit 1
when a step failed.

    python docker/warm_cache.py [--strict]
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def step(name, fn) -> bool:
    t0 = time.monotonic()
    try:
        rc = fn()
    except SystemExit as exc:
        rc = exc.code
    except Exception as exc:  # noqa: BLE001 - reported, the build decides with --strict
        print(f"warm: {name}: FAILED {type(exc).__name__}: {exc}", flush=True)
        return False
    ok = rc in (0, None)
    print(f"warm: {name}: {'ok' if ok else f'exit {rc}'} ({time.monotonic() - t0:.1f} s)", flush=True)
    return ok


def dispatchers():
    """(module.name, dispatcher) for every compiled function in ppg_sitl and autopilot."""
    from numba.core.registry import CPUDispatcher

    out = []
    for pkg_name in ("ppg_sitl", "autopilot"):
        try:
            pkg = importlib.import_module(pkg_name)
        except ImportError:
            continue
        mods = [pkg_name] + [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg_name + ".")]
        for mn in mods:
            try:
                mod = importlib.import_module(mn)
            except Exception:  # noqa: BLE001 - a module that does not import has nothing cached
                continue
            for k, v in vars(mod).items():
                if isinstance(v, CPUDispatcher) and getattr(v, "__module__", mn) == mn:
                    out.append((f"{mn}.{k}", v))
    return out


def main(argv=None) -> int:
    strict = "--strict" in (argv if argv is not None else sys.argv[1:])
    from ppg_sitl.cli import build_parser
    from ppg_sitl.cli import main as cli

    verbs = set(build_parser()._subparsers._group_actions[0].choices)
    tmp = Path(tempfile.mkdtemp(prefix="ppg-warm-"))
    ok = True
    ok &= step("trim", lambda: cli(["trim"]))
    ok &= step("trim --forward-speed 8", lambda: cli(["trim", "--forward-speed", "8"]))
    ok &= step("modes", lambda: cli(["modes"]))
    ok &= step("simulate", lambda: cli(["simulate", "--duration", "2", "--out", str(tmp / "s.csv")]))
    ok &= step("run --speedup max (autopilot)",
               lambda: cli(["run", "--speedup", "max", "--duration", "2", "--gcs-port", "0",
                            "--api-port", "0", "--no-tlog", "--log-dir", str(tmp)]))
    ok &= step("run --speedup max --no-autopilot",
               lambda: cli(["run", "--speedup", "max", "--duration", "1", "--gcs-port", "0",
                            "--api-port", "0", "--no-tlog", "--no-autopilot", "--log-dir", str(tmp)]))
    if "synth" in verbs:  # the identification kernels (replay of model variants)
        ok &= step("synth", lambda: cli(["synth", "--duration", "5", "--out", str(tmp / "synth.csv")]))
    fly = [sys.executable, "-m", "ppg_sitl.cli", "fly", str(ROOT / "missions" / "box.plan"),
           "--timeout", "10", "--report", str(tmp / "fly"), "--quiet"]
    step("fly (subprocess)",  # 1 = not completed in 10 s: fine, the point is the start
         lambda: 0 if subprocess.run(fly, timeout=600, stdout=subprocess.DEVNULL).returncode in (0, 1) else 2)
    # a function called only from other compiled functions is compiled into its callers and has
    # no signature of its own: the list below is those plus any entry point no step called
    cold = [name for name, d in dispatchers() if not d.signatures]
    print(f"warm: cache {os.environ.get('NUMBA_CACHE_DIR', '(numba default)')}")
    if cold:
        print(f"warm: {len(cold)} compiled functions without a signature of their own (callees "
              f"compiled into their callers, or not warmed): {', '.join(sorted(cold))}")
    return 1 if strict and not ok else 0


if __name__ == "__main__":
    sys.exit(main())
