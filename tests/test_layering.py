"""The package layering of docs/design.md, read from the import statements (ast, no imports run).

Inside ``ppg_sitl`` a sub-package may import only itself and the layers below it::

    config < model < analysis < sim < {ident, sitl} < fly < testing < cli

``ident`` and ``sitl`` are siblings: neither imports the other.  Every import counts,
also one inside a function: a lazy import is still a dependency.

The bundled ``autopilot`` is a separate program that talks to the vehicle through
sensor samples and MAVLink messages: at module level it imports from ``ppg_sitl``
only the shared types listed in :data:`AUTOPILOT_SHARED` (and the package root, for
the numba cache set-up).  Offline gain design may use ``ppg_sitl.analysis`` and
``ppg_sitl.model`` inside functions.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "ppg_sitl"

RANK = {"config": 0, "model": 1, "analysis": 2, "sim": 3, "ident": 4, "sitl": 4, "fly": 5,
        "testing": 6, "cli": 7}

#: what the autopilot may import at module level: the MAVLink dialect and the message-level types
#: it shares with the vehicle (actuator command, parameter definition, mode numbers)
AUTOPILOT_SHARED = {
    "ppg_sitl",
    "ppg_sitl.sitl.mavlink.dialect",
    "ppg_sitl.sitl.mavlink.inputs",
    "ppg_sitl.sitl.mavlink.mission_item",
    "ppg_sitl.sitl.mavlink.param_protocol",
    "ppg_sitl.sitl.mavlink.modes",
}
AUTOPILOT_FORBIDDEN_AT_MODULE_LEVEL = ("ppg_sitl.sim", "ppg_sitl.model", "ppg_sitl.sitl", "ppg_sitl.ident",
                                       "ppg_sitl.fly", "ppg_sitl.testing")


def _imports(tree: ast.AST, in_function: bool = False):
    """(module name, line, at module level) of every absolute import in a parsed tree; module
    level is anything not inside a function body (class bodies and if / try run at import)."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno, not in_function
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module, node.lineno, not in_function
        inner = in_function or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        yield from _imports(node, inner)


def _layer(path: Path) -> str:
    rel = path.relative_to(PKG)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def test_every_sub_package_has_a_layer():
    subs = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    mods = {p.stem for p in PKG.glob("*.py") if p.stem != "__init__"}
    assert subs | mods <= set(RANK), sorted((subs | mods) - set(RANK))


def test_no_layer_imports_a_higher_one():
    bad = []
    for f in sorted(PKG.rglob("*.py")):
        if f.name == "__init__.py" and f.parent == PKG:
            continue
        src = _layer(f)
        for mod, line, _ in _imports(ast.parse(f.read_text(), str(f))):
            parts = mod.split(".")
            if parts[0] != "ppg_sitl" or len(parts) < 2 or parts[1] == src:
                continue
            dst = parts[1]
            if dst not in RANK:
                continue
            if RANK[dst] > RANK[src] or (RANK[dst] == RANK[src] and dst != src):
                bad.append(f"{f.relative_to(ROOT)}:{line}: {src} imports {mod}")
    assert not bad, "\n".join(bad)


def test_package_root_imports_no_layer():
    for mod, line, _ in _imports(ast.parse((PKG / "__init__.py").read_text())):
        assert not mod.startswith("ppg_sitl."), f"ppg_sitl/__init__.py:{line} imports {mod}"


def test_autopilot_imports_only_shared_types_at_module_level():
    bad = []
    for f in sorted((ROOT / "autopilot").rglob("*.py")):
        for mod, line, top in _imports(ast.parse(f.read_text(), str(f))):
            if not top or not mod.startswith("ppg_sitl"):
                continue
            if mod in AUTOPILOT_SHARED:
                continue
            if mod.startswith(AUTOPILOT_FORBIDDEN_AT_MODULE_LEVEL) or mod.startswith("ppg_sitl."):
                bad.append(f"{f.relative_to(ROOT)}:{line}: imports {mod} at module level")
    assert not bad, "\n".join(bad)


def test_the_checker_sees_a_violation(tmp_path):
    """The scanner itself: a lazy upward import and a module-level one are both found."""
    src = ("import math\nfrom ppg_sitl.sitl.process import X\n"
           "def f():\n    from ppg_sitl.sim import simulation\n")
    found = {(m, top) for m, _, top in _imports(ast.parse(src))}
    assert ("ppg_sitl.sitl.process", True) in found
    assert ("ppg_sitl.sim", False) in found
