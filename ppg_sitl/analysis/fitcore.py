"""The fitting core shared by ``ppg-sitl calibrate`` and ``ppg-sitl diagnose``.

Two pieces, both independent of what is fitted:

* :func:`fit_robust`: a non-linear least-squares fit that does not depend on where it starts.
  It runs a *continuation* (a sequence of stages, each a residual function: e.g. strong
  priors first, relaxed step by step, then the data's full weight) from each of several
  *starts* (the caller's first guess, the priors themselves, perturbations of them), screens
  the starts after the first stage, carries the best few through the remaining stages and
  keeps the lowest final cost.  Deterministic: the same inputs give the same result.
* :func:`identifiability`: from the Jacobian at the solution, each parameter's standard
  deviation, the correlation matrix, the strongest correlations and the flat directions
  (eigenvectors of J^T J whose eigenvalue is a tiny fraction of the largest: combinations the
  data cannot see, held only by the priors).

``ppg_sitl.ident.fit`` (the batched Levenberg-Marquardt of the diagnosis) reports its
uncertainty through :func:`identifiability` too.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

FLAT_RCOND = 1e-8     #: an eigenvalue of J^T J below this fraction of the largest is flat
CORR_REPORT = 0.9     #: correlations at least this strong are listed


@dataclass
class Identifiability:
    names: list
    sigma: np.ndarray
    corr: np.ndarray
    cov: np.ndarray
    eigenvalues: np.ndarray            #: of the data part J^T J, ascending
    flat: list = field(default_factory=list)      #: [(relative eigenvalue, {name: component})]
    strong_correlations: list = field(default_factory=list)  #: [(name_i, name_j, rho)]
    weak: list = field(default_factory=list)  #: names whose data-only sigma exceeds the prior's
    flat_vectors: list = field(default_factory=list)  #: the flat directions as unit vectors

    def to_json(self) -> dict:
        return {"parameters": {n: {"sigma": float(s)} for n, s in zip(self.names, self.sigma)},
                "flat_directions": [{"relative_eigenvalue": float(w), "direction": d}
                                    for w, d in self.flat],
                "correlations": [{"a": a, "b": b, "rho": float(r)}
                                 for a, b, r in self.strong_correlations],
                "weak": list(self.weak),
                # (capped at 1e16: below that the smallest eigenvalue is round-off)
                "condition": float(self.eigenvalues[-1]
                                   / max(self.eigenvalues[0], 1e-16 * self.eigenvalues[-1], 1e-300))}


def identifiability(J, r, names: Sequence[str], prior_weight=None, inflation: float = 1.0,
                    flat_rcond: float = FLAT_RCOND, s2: float | None = None) -> Identifiability:
    """Uncertainty and identifiability at a least-squares solution.

    ``J`` (m, k) is the Jacobian of the data residuals ``r`` (m,) (without prior rows);
    ``prior_weight`` (k,) the weights of the prior rows (x - prior) * w, if any.  The
    covariance is s^2 (J^T J + diag(w^2))^-1 with s^2 the reduced chi-square of ``r`` (or the
    given ``s2``), times ``inflation`` (e.g. samples per independent sample).
    """
    J = np.asarray(J, float)
    r = np.asarray(r, float)
    k = J.shape[1]
    names = list(names)
    W = np.zeros(k) if prior_weight is None else np.asarray(prior_weight, float)
    JtJ = J.T @ J
    A = JtJ + np.diag(W ** 2)
    dof = max(1, len(r) - k)
    if s2 is None:
        s2 = max(float(r @ r) / dof, 1e-12)
    try:
        cov = np.linalg.inv(A) * s2 * inflation
    except np.linalg.LinAlgError:
        cov = np.full((k, k), np.inf)
    sigma = np.sqrt(np.abs(np.diag(cov)))
    d = np.where(sigma > 0, sigma, 1.0)
    corr = cov / np.outer(d, d)
    w, V = np.linalg.eigh(JtJ)
    wmax = max(float(w.max()), 1e-300)
    flat, flat_vectors = [], []
    for i in range(k):
        if w[i] < flat_rcond * wmax:
            v = V[:, i]
            flat_vectors.append(v)
            big = np.argsort(-np.abs(v))[:4]
            flat.append((float(w[i] / wmax), {names[j]: float(v[j]) for j in big if abs(v[j]) > 0.1}))
    strong = []
    for i in range(k):
        for j in range(i + 1, k):
            if abs(corr[i, j]) >= CORR_REPORT:
                strong.append((names[i], names[j], float(corr[i, j])))
    strong.sort(key=lambda t: -abs(t[2]))
    weak = []
    if prior_weight is not None:
        diag = np.diag(JtJ)
        weak = [n for n, dj, wj in zip(names, diag, W) if wj > 0 and dj < wj * wj]
    return Identifiability(names, sigma, corr, cov, w, flat, strong, weak, flat_vectors)


@dataclass
class RobustFit:
    x: np.ndarray
    cost: float
    start: int                      #: index of the start that won
    stages: list                    #: per stage of the winner: {"cost", "nfev", "message"}
    screened: list                  #: cost of every start after the first stage
    result: object = None           #: the last stage's scipy OptimizeResult


def fit_robust(stages: Sequence[Callable], starts: Sequence[np.ndarray], keep: int = 2,
               lsq: Callable | None = None, progress: Callable | None = None, **kw) -> RobustFit:
    """Minimise the last of ``stages`` (residual functions) by continuation from every start.

    Every start is fitted on stage 0; the ``keep`` lowest are carried through the other
    stages, each stage starting where the previous ended; the lowest final cost wins.
    ``kw`` goes to :func:`scipy.optimize.least_squares` (``lsq`` replaces it in tests).
    """
    if lsq is None:
        from scipy.optimize import least_squares as lsq
    first = []
    for i, x0 in enumerate(starts):
        sol = lsq(stages[0], np.asarray(x0, float), **kw)
        first.append((float(sol.cost), i, sol))
        if progress:
            progress(f"start {i}: stage 0 cost {sol.cost:.4g}")
    first.sort(key=lambda t: t[0])
    best = None
    for c0, i, sol in first[:max(1, keep)]:
        hist = [{"cost": c0, "nfev": int(sol.nfev), "message": sol.message}]
        for si, fun in enumerate(stages[1:], 1):
            sol = lsq(fun, sol.x, **kw)
            hist.append({"cost": float(sol.cost), "nfev": int(sol.nfev), "message": sol.message})
            if progress:
                progress(f"start {i}: stage {si} cost {sol.cost:.4g}")
        if best is None or sol.cost < best.cost:
            best = RobustFit(sol.x, float(sol.cost), i, hist, [], sol)
    best.screened = [c for c, _, _ in sorted(first, key=lambda t: t[1])]
    return best
