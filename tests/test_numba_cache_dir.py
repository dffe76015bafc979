"""numba's cache directory follows the numba-using sources, and a user's NUMBA_CACHE_DIR wins."""

from __future__ import annotations

import os
import subprocess
import sys

CODE = "import os, ppg_sitl; print(os.environ['NUMBA_CACHE_DIR'])"


def _cache_dir(env):
    base = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    r = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=60,
                       env={**base, **env}, check=True)
    return r.stdout.strip()


def test_cache_dir_is_keyed_and_pruned(tmp_path):
    d = _cache_dir({"XDG_CACHE_HOME": str(tmp_path)})
    assert d.startswith(str(tmp_path / "ppg-sitl" / "numba-")) and os.path.isdir(d)
    assert _cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == d  # same sources, same directory
    base = tmp_path / "ppg-sitl"
    for i in range(5):  # directories of older sources
        old = base / f"numba-old{i}"
        old.mkdir()
        os.utime(old, (1e9 + i, 1e9 + i))
    assert _cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == d
    left = sorted(p.name for p in base.iterdir())
    assert left == sorted([os.path.basename(d), "numba-old3", "numba-old4"])


def test_user_cache_dir_wins(tmp_path):
    mine = str(tmp_path / "mine")
    assert _cache_dir({"NUMBA_CACHE_DIR": mine, "XDG_CACHE_HOME": str(tmp_path)}) == mine
