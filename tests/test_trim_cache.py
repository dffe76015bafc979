"""The vehicle's start trim from the on-disk cache (trim_glide(cache=True)): the solve's very bits,
re-solved when the entry is missing, unreadable or for another request."""

from __future__ import annotations

import numpy as np

from ppg_sitl.analysis import trim as T
from ppg_sitl.model.model import Model


def test_cached_glide_trim_is_the_solve_bit_for_bit(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    m = Model.load("default")
    solved = T.trim_glide(m, alt_msl_m=638.0)
    first = T.trim_glide(m, alt_msl_m=638.0, cache=True)  # solves, writes
    files = list((tmp_path / "ppg-sitl" / "trim").glob("glide-*.json"))
    assert len(files) == 1

    def no_solve(*a, **k):
        raise AssertionError("solved although cached")

    monkeypatch.setattr(T, "least_squares", no_solve)
    again = T.trim_glide(m, alt_msl_m=638.0, cache=True)  # read back
    for tr in (first, again):
        assert np.array_equal(tr.X, solved.X) and np.array_equal(tr.u, solved.u)
        assert tr.summary() == solved.summary()
    monkeypatch.undo()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    files[0].write_text("{not json")  # unreadable: solved again, rewritten
    assert np.array_equal(T.trim_glide(m, alt_msl_m=638.0, cache=True).X, solved.X)
    other = T.trim_glide(m, alt_msl_m=900.0, cache=True)  # another altitude: its own entry
    assert not np.array_equal(other.X, solved.X)
    assert len(list(files[0].parent.glob("glide-*.json"))) == 2
