"""numba's cache: one directory per module, keyed by the sources the module depends on (an edit
recompiles what imports the edited module, nothing else), pruned; a user's NUMBA_CACHE_DIR wins."""

from __future__ import annotations

import os
import subprocess
import sys

import ppg_sitl

ISA = "ppg_sitl.model.isa"


def _run(code, env):
    base = {k: v for k, v in os.environ.items()
            if k not in ("NUMBA_CACHE_DIR", "NUMBA_CACHE_LOCATOR_CLASSES", "NUMBA_DISABLE_JIT")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**base, **env}, check=True)
    return r.stdout.strip()


def test_compiled_functions_are_cached_per_module(tmp_path):
    code = (f"import ppg_sitl, {ISA} as I; I.isa(1000.0); "
            f"print(ppg_sitl.module_cache_dir({ISA!r}))")
    d = _run(code, {"XDG_CACHE_HOME": str(tmp_path)})
    top = tmp_path / "ppg-sitl" / "numba" / ISA
    assert os.path.dirname(d) == str(top)
    assert any(f.endswith(".nbi") for f in os.listdir(d))  # the kernel went to its module's directory
    assert _run(code, {"XDG_CACHE_HOME": str(tmp_path)}) == d  # same sources, same directory


def test_old_directories_are_pruned(tmp_path):
    top = tmp_path / "ppg-sitl" / "numba" / ISA
    for i in range(5):  # directories of older sources
        old = top / f"old{i}"
        old.mkdir(parents=True)
        os.utime(old, (1e9 + i, 1e9 + i))
    d = _run(f"import ppg_sitl; print(ppg_sitl.module_cache_dir({ISA!r}))",
             {"XDG_CACHE_HOME": str(tmp_path)})
    left = sorted(p.name for p in top.iterdir())
    assert len(left) == ppg_sitl._KEEP
    assert left == sorted([os.path.basename(d), "old3", "old4"])


def test_an_edit_changes_the_key_of_its_dependents_only(tmp_path, monkeypatch):
    pkg = tmp_path / "pkgx"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("import numba\nK = 1.0\n")
    (pkg / "b.py").write_text("from pkgx.a import K  # noqa\n")
    (pkg / "sub" / "c.py").write_text("from pkgx import (  # noqa (a comment)\n    b,\n)\n")
    (pkg / "sub" / "d.py").write_text("from .. import a as _a\n")  # relative
    (pkg / "e.py").write_text("import numpy\n")
    monkeypatch.setattr(ppg_sitl, "_ROOT", tmp_path)
    monkeypatch.setattr(ppg_sitl, "_PACKAGES", ("pkgx",))
    mods = ["pkgx.a", "pkgx.b", "pkgx.sub.c", "pkgx.sub.d", "pkgx.e"]

    def keys():
        ppg_sitl._import_memo.clear()
        return {m: ppg_sitl.module_cache_key(m) for m in mods}

    before = keys()
    assert before == keys()
    (pkg / "a.py").write_text("import numba\nK = 2.0\n")
    after = keys()
    changed = sorted(m for m in mods if before[m] != after[m])
    assert changed == ["pkgx.a", "pkgx.b", "pkgx.sub.c", "pkgx.sub.d"]
    (pkg / "e.py").write_text("import numpy as np\n")
    again = keys()
    assert sorted(m for m in mods if again[m] != after[m]) == ["pkgx.e"]
    assert ppg_sitl._module_of(pkg / "sub" / "c.py") == "pkgx.sub.c"
    assert ppg_sitl._module_of(tmp_path / "elsewhere.py") is None


def test_user_cache_dir_wins(tmp_path):
    mine = str(tmp_path / "mine")
    code = (f"import os, ppg_sitl, {ISA} as I; I.isa(1000.0); "
            "print(os.environ.get('NUMBA_CACHE_LOCATOR_CLASSES', 'none'))")
    assert _run(code, {"NUMBA_CACHE_DIR": mine, "XDG_CACHE_HOME": str(tmp_path)}) == "none"
    assert not (tmp_path / "ppg-sitl").exists()
    assert any(f.endswith(".nbi") for _, _, fs in os.walk(mine) for f in fs)


def test_unused_directories_of_the_single_key_layout_are_removed(tmp_path):
    base = tmp_path / "ppg-sitl"
    stale, recent = base / "numba-0123456789abcdef", base / "numba-fedcba9876543210"
    for d in (stale, recent):
        d.mkdir(parents=True)
    old = 1e9  # 2001
    os.utime(stale, (old, old))
    _run(f"import ppg_sitl; ppg_sitl.module_cache_dir({ISA!r})", {"XDG_CACHE_HOME": str(tmp_path)})
    assert not stale.exists() and recent.exists()
