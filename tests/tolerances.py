"""Round-off tolerances scaled to the magnitude compared.

Two computations of the same vector that differ only in rounding (one CPU
fuses a multiply-add that another does not, a BLAS kernel sums in another
order or width) agree to a few units in the last place *of the vector's
largest component*, not of each component: a near-zero component of a 0.48 G
field vector carries the absolute error of the terms that cancelled to give
it, ~1e-17, which is many of its own ulps.  So the check is

    max_i |a_i - b_i| <= k * eps * max_i |b_i|        (eps = 2.2e-16)

with k counted from the operations (see each caller).  A real change (another
random number, a lost term, another formula) moves the result by far more
than k ulps of its norm, and fails.
"""

from __future__ import annotations

import numpy as np

EPS = float(np.finfo(np.float64).eps)


def norm_scaled_error(a, b) -> float:
    """max|a - b| in units of eps * max|b| (inf if b is all zero and a differs, 0 if equal)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    assert a.shape == b.shape, (a.shape, b.shape)
    diff = float(np.max(np.abs(a - b))) if a.size else 0.0
    if diff == 0.0:
        return 0.0
    scale = EPS * float(np.max(np.abs(b)))
    return diff / scale if scale > 0.0 else float("inf")


def assert_close_to_norm(a, b, k: float, what: str = "") -> None:
    """Assert max|a - b| <= k * eps * max|b| (a few ulps of b's largest component).

    Non-finite entries of ``b`` must be matched exactly by ``a`` (NaN by NaN, inf by inf).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    assert np.all(np.isfinite(a) == np.isfinite(b)), f"{what}: finiteness differs: {a!r} vs {b!r}"
    fin = np.isfinite(b)
    assert np.array_equal(a[~fin], b[~fin], equal_nan=True), f"{what}: non-finite entries differ: {a!r} vs {b!r}"
    err = norm_scaled_error(a[fin], b[fin])
    assert err <= k, f"{what}: {a!r} vs {b!r}: max difference {err:.3g} eps*max|ref| > {k}"
