"""ppg-sitl: software-in-the-loop UAV powered paraglider.

The Ochi & Watanabe (2011) 8-degree-of-freedom two-body model, stepped in real
time or lock-step and spoken over MAVLink 2.
"""

import hashlib
import os
import re
import shutil
import sys
import time
from pathlib import Path

__version__ = "0.1.0"

#: the packages whose compiled functions get a per-module cache key (ppg_sitl and the bundled
#: autopilot, installed side by side)
_PACKAGES = ("ppg_sitl", "autopilot")
_ROOT = Path(__file__).resolve().parent.parent
_KEEP = 3  #: cache directories kept per module (the newest)
_LOCATOR = "ppg_sitl._NumbaModuleLocator"


def cache_root() -> Path:
    """~/.cache/ppg-sitl (or under $XDG_CACHE_HOME): the project's on-disk caches (compiled
    kernels in numba/, solved trims in trim/)."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ppg-sitl"


def _cache_base() -> Path:
    return cache_root() / "numba"


def _module_of(path: Path) -> str | None:
    """The dotted name of a source file of one of _PACKAGES (None: not ours)."""
    try:
        rel = path.resolve().relative_to(_ROOT)
    except ValueError:
        return None
    if rel.suffix != ".py" or rel.parts[0] not in _PACKAGES:
        return None
    parts = list(rel.with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _file_of(module: str) -> Path | None:
    base = _ROOT.joinpath(*module.split("."))
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


_import_memo: dict[str, set[str]] = {}
_FROM = re.compile(r"^[ \t]*from[ \t]+([.\w]+)[ \t]+import[ \t]+", re.M)
_IMPORT = re.compile(r"^[ \t]*import[ \t]+([^\n]*)", re.M)


def _imported(module: str, path: Path) -> set[str]:
    """The modules of _PACKAGES that ``path`` imports (every import statement, also inside a
    function; ``from a import b`` counts a, and a.b when that is a module).  A text scan, not a
    parse (a parse of the closure costs ~0.1 s at every start): a line of a docstring that reads
    like an import only adds a dependency."""
    got = _import_memo.get(module)
    if got is not None:
        return got
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return set()
    pkg = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for m in _IMPORT.finditer(text):
        for a in m.group(1).split("#")[0].split(","):
            a = a.split()
            if a:
                out.add(a[0])
    for m in _FROM.finditer(text):
        base = m.group(1)
        level = len(base) - len(base.lstrip("."))
        if level:
            up = pkg.split(".")
            up = up[:len(up) - (level - 1)] if level > 1 else up
            base = ".".join(up + ([base[level:]] if base[level:] else []))
        names = []
        paren = text.startswith("(", m.end())
        for line in text[m.end():].split("\n"):  # the names, up to the closing parenthesis
            code = line.split("#")[0]
            names += code.replace("(", " ").replace(")", " ").split(",")
            if not paren or ")" in code:
                break
        out.add(base)
        for a in names:
            a = a.split()
            if a and _file_of(f"{base}.{a[0]}") is not None:
                out.add(f"{base}.{a[0]}")
    _import_memo[module] = got = {m for m in out if m.split(".")[0] in _PACKAGES}
    return got


def module_cache_key(module: str) -> str:
    """Hash of the sources a compiled function of ``module`` may depend on: the module and,
    transitively, every module of _PACKAGES it imports (their compiled functions are compiled
    into its own, their constants frozen into its code).  The package root (this file: the
    cache set-up only) is left out."""
    seen: dict[str, Path] = {}
    todo = [module]
    while todo:
        m = todo.pop()
        if m in seen or m == "ppg_sitl":
            continue
        f = _file_of(m)
        if f is None:
            continue
        seen[m] = f
        todo.extend(_imported(m, f))
    h = hashlib.sha256()
    for m in sorted(seen):
        h.update(m.encode() + b"\0" + seen[m].read_bytes() + b"\0")
    return h.hexdigest()[:16]


_dirs: dict[str, str] = {}
LEGACY_MAX_AGE_S = 7 * 86400.0


def _prune_legacy() -> None:
    """Remove the single-key directories of before (~/.cache/ppg-sitl/numba-HASH, one for all
    modules) not used for LEGACY_MAX_AGE_S (an older checkout still touches its own)."""
    try:
        old = [q for q in _cache_base().parent.glob("numba-*")
               if time.time() - q.stat().st_mtime > LEGACY_MAX_AGE_S]
    except OSError:
        return
    for q in old:
        shutil.rmtree(q, ignore_errors=True)


def module_cache_dir(module: str) -> str:
    """~/.cache/ppg-sitl/numba/MODULE/KEY (or under $XDG_CACHE_HOME): where the compiled functions
    of ``module`` are cached.  An edit recompiles the modules that import the edited one, and only
    those; the _KEEP newest directories of each module are kept (one per source version)."""
    d = _dirs.get(module)
    if d is not None:
        return d
    if not _dirs:
        _prune_legacy()
    top = _cache_base() / module
    p = top / module_cache_key(module)
    p.mkdir(parents=True, exist_ok=True)
    os.utime(p)
    try:  # (another process may be pruning too)
        old = sorted((q for q in top.iterdir() if q != p), key=lambda q: q.stat().st_mtime)
    except OSError:
        old = []
    for q in old[:max(0, len(old) - (_KEEP - 1))]:
        shutil.rmtree(q, ignore_errors=True)
    _dirs[module] = d = str(p)
    return d


def _make_locator():
    """numba's cache locator for our modules (built when numba first asks for it, so that importing
    ppg_sitl does not import numba): a function of one of _PACKAGES is cached in its module's
    directory (:func:`module_cache_dir`); any other function, or an unwritable cache, falls
    through to numba's own locators."""
    from numba.core import caching

    class _NumbaModuleLocator(caching.UserProvidedCacheLocator):
        def __init__(self, py_func, py_file, cache_dir):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = cache_dir

        @classmethod
        def from_function(cls, py_func, py_file):
            module = _module_of(Path(py_file)) if os.path.exists(py_file) else None
            if module is None:
                return None
            try:
                self = cls(py_func, py_file, module_cache_dir(module))
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    return _NumbaModuleLocator


def __getattr__(name):
    if name == "_NumbaModuleLocator":
        cls = _make_locator()
        globals()[name] = cls
        return cls
    raise AttributeError(f"module 'ppg_sitl' has no attribute {name!r}")


def _numba_cache_setup() -> None:
    """Point numba's on-disk cache at per-module directories keyed by the sources each depends on.

    numba's cache notices an edit to a function's own file only, so a kernel that calls
    functions of another module (physics_step calls the actuators, the RK4 calls the dynamics)
    could be loaded stale after that module changed.  Each module's compiled functions are
    cached under a hash of the module and of everything it imports from ppg_sitl / autopilot
    (:func:`module_cache_key`): an edit recompiles what depends on it, not everything.
    A NUMBA_CACHE_DIR (or NUMBA_CACHE_LOCATOR_CLASSES) set by the user wins; an unwritable home
    leaves numba's default (__pycache__).
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    if os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES", _LOCATOR).split(",")[0] != _LOCATOR:
        return
    classes = ",".join([_LOCATOR, "InTreeCacheLocator", "UserWideCacheLocator",
                        "IPythonCacheLocator", "ZipCacheLocator"])
    os.environ["NUMBA_CACHE_LOCATOR_CLASSES"] = classes
    if "numba" in sys.modules:  # imported before us: its config has already read the environment
        from numba.core import config

        config.CACHE_LOCATOR_CLASSES = classes


_numba_cache_setup()
