"""Skip a test module whose optional client package is missing (fail instead when CI is set)."""

from __future__ import annotations

import importlib.util
import os

import pytest


def require_module(module: str, package: str) -> None:
    """Skip the calling module if ``module`` is not importable; under CI that is a failure."""
    if importlib.util.find_spec(module) is not None:
        return
    if os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no"):
        pytest.fail(f"{package} is not installed, and CI is set (pip install -e '.[test]')",
                    pytrace=False)
    pytest.skip(f"{package} is not installed (CI unset: skipped locally)", allow_module_level=True)
