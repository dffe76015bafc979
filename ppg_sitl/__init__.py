"""ppg-sitl: software-in-the-loop UAV powered paraglider.

The Ochi & Watanabe (2011) 8-degree-of-freedom two-body model, stepped in real
time or lock-step and spoken over MAVLink 2.
"""

import hashlib
import os
import shutil
import sys
from pathlib import Path

__version__ = "0.1.0"


def _numba_cache_dir() -> None:
    """Point numba's on-disk cache at a directory named after the compiled sources.

    numba's cache notices an edit to a function's own file only, so a kernel
    that calls functions of another module (physics_step calls the actuators,
    the RK4 calls the dynamics) could be loaded stale after that module
    changed.  Keyed by a hash of every module that uses numba, an edit anywhere
    compiles afresh.  The directory is ~/.cache/ppg-sitl/numba-HASH (or
    $XDG_CACHE_HOME); the three newest are kept.  A NUMBA_CACHE_DIR set by the
    user wins; an unwritable home leaves numba's default (__pycache__).
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    h = hashlib.sha256()
    root = Path(__file__).parent
    for f in sorted(root.rglob("*.py")):
        data = f.read_bytes()
        if b"numba" in data:
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + data)
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ppg-sitl"
    d = base / f"numba-{h.hexdigest()[:16]}"
    try:
        d.mkdir(parents=True, exist_ok=True)
        os.utime(d)
    except OSError:
        return
    os.environ["NUMBA_CACHE_DIR"] = str(d)
    if "numba" in sys.modules:  # imported before us: its config has already read the environment
        from numba.core import config

        config.CACHE_DIR = str(d)
    old = sorted((p for p in base.glob("numba-*") if p != d), key=lambda p: p.stat().st_mtime)
    for p in old[:-2]:
        shutil.rmtree(p, ignore_errors=True)


_numba_cache_dir()
