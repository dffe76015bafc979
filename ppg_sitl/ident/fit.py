"""The fitting core: batched Levenberg-Marquardt with finite-difference Jacobians.

Many small problems (one per candidate effect, a few parameters each) are fitted
together: every iteration gathers each active problem's current point and its
forward perturbations into one list and hands it to ``evaluate`` at once, so a
batched model replay computes all Jacobians in one call.  A weak prior row per
parameter ((x - x_prior) / (PRIOR_WEIGHT * prior_scale)) keeps flat directions
bounded without pulling identifiable parameters.

Robust to the start: each problem may carry several starts (``starts``); they are
fitted side by side and the lowest final cost is kept.  Uncertainty: the
covariance s^2 (J^T J)^-1 with s^2 the reduced chi-square, inflated by the
residual's autocorrelation (samples per independent sample); correlations and the
flat directions (eigenvectors of J^T J with relative eigenvalue below FLAT_RCOND)
are reported.

Coloured residuals: a residual vector mixes white channels (the IMU) with slowly wandering
ones (GPS or a navigation filter's estimates, a model error that drifts); one
autocorrelation over all of them counts the white ones and understates the uncertainty of
parameters that only the coloured channels see.  When ``evaluate`` carries ``blocks`` (the
time block, BLOCK_S long, of every residual element), a cluster-robust sandwich is formed
as well: bread (J^T J + W^2)^-1, meat the sum over blocks of (sum of J_i r_i)(...)^T times
B / (B - 1); every parameter's sigma is the larger of the two (the correlations stay those
of the classic estimate).  When it carries ``channels`` (the channel of every element), each
parameter's classic variance is also inflated by the autocorrelation of the channels that
inform it (each channel's samples per independent sample, weighted by that channel's share of
the parameter's J^T J diagonal), rather than by the pooled one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ppg_sitl.analysis.fitcore import FLAT_RCOND, identifiability

PRIOR_WEIGHT = 10.0


def channel_inflation(J, r, channels, inflation: Callable, pooled: float) -> np.ndarray:
    """Per parameter: the autocorrelation inflation of the channels that inform it, relative to
    the pooled one already in the classic covariance (at least 1)."""
    channels = np.asarray(channels)
    if len(channels) != len(r):
        return np.ones(J.shape[1])
    d = J * J
    tot = np.maximum(d.sum(axis=0), 1e-300)
    f = np.zeros(J.shape[1])
    for c in np.unique(channels):
        m = channels == c
        f += d[m].sum(axis=0) / tot * float(inflation(r[m]))
    return np.maximum(1.0, f / max(pooled, 1e-12))


def sandwich_sigma(J, r, blocks, prior_weight) -> np.ndarray | None:
    """Cluster-robust (time blocks) standard deviations at a least-squares solution; None with
    fewer than 3 blocks."""
    blocks = np.asarray(blocks)
    ids, inv = np.unique(blocks, return_inverse=True)
    B = len(ids)
    if B < 3 or len(inv) != len(r):
        return None
    g = J * np.asarray(r, float)[:, None]
    S = np.zeros((B, J.shape[1]))
    np.add.at(S, inv, g)
    meat = S.T @ S * (B / (B - 1.0))
    A = J.T @ J + np.diag(np.asarray(prior_weight, float) ** 2)
    try:
        Ai = np.linalg.inv(A)
    except np.linalg.LinAlgError:
        return None
    return np.sqrt(np.abs(np.diag(Ai @ meat @ Ai)))


@dataclass
class Problem:
    name: str
    x0: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    step: np.ndarray
    prior: np.ndarray
    prior_scale: np.ndarray
    starts: list = field(default_factory=list)
    # results
    x: np.ndarray = None
    cost: float = np.inf
    cov: np.ndarray = None
    sigma: np.ndarray = None
    corr: np.ndarray = None
    flat: list = field(default_factory=list)
    iterations: int = 0
    dof: int = 0
    sigma_classic: np.ndarray = None  #: the classic sigma where the block sandwich replaced it


def _prior_rows(p: Problem, x):
    return (x - p.prior) / (PRIOR_WEIGHT * p.prior_scale)


def fit_batch(problems: list[Problem], evaluate: Callable, max_iter: int = 10, tol: float = 1e-4,
              progress=None, inflation: Callable | None = None) -> list[Problem]:
    """Fit all problems; ``evaluate([(problem_index, x), ...]) -> [weighted residual vector]``."""
    tracks = []  # one per (problem, start)
    for pi, p in enumerate(problems):
        for s in [p.x0] + list(p.starts):
            tracks.append({"pi": pi, "x": np.clip(np.asarray(s, float), p.lo, p.hi), "lam": 1e-3,
                           "cost": np.inf, "J": None, "r": None, "trial": None, "done": False, "it": 0})
    for it in range(max_iter + 1):
        active = [t for t in tracks if not t["done"]]
        if not active:
            break
        pts, owner = [], []
        for t in active:
            p = problems[t["pi"]]
            x = t["trial"] if t["trial"] is not None else t["x"]
            pts.append((t["pi"], x))
            owner.append((t, -1, x))
            if it < max_iter:
                for j in range(len(x)):
                    h = p.step[j] if x[j] + p.step[j] <= p.hi[j] else -p.step[j]
                    xj = x.copy()
                    xj[j] += h
                    pts.append((t["pi"], xj))
                    owner.append((t, j, h))
        res = evaluate(pts)
        base = {}
        for (t, j, _h), r in zip(owner, res):
            if j < 0:
                base[id(t)] = r
        for t in active:
            p = problems[t["pi"]]
            x = t["trial"] if t["trial"] is not None else t["x"]
            r = base[id(t)]
            c = float(r @ r) + float(np.sum(_prior_rows(p, x) ** 2))
            if c <= t["cost"] or t["J"] is None:
                rel = (t["cost"] - c) / max(c, 1e-30) if np.isfinite(t["cost"]) else np.inf
                t["x"], t["cost"], t["r"] = x, c, r
                t["lam"] = max(t["lam"] / 3.0, 1e-9)
                cols = [(rr - r) / h for (tt, j, h), rr in zip(owner, res) if tt is t and j >= 0]
                if cols:  # (the last iteration evaluates no perturbations: keep the previous J)
                    t["J"] = np.column_stack(cols)
                if rel < tol and t["it"] > 0:
                    t["done"] = True
            else:
                t["lam"] *= 10.0
                if t["lam"] > 1e8:
                    t["done"] = True
            t["it"] += 1
            if it == max_iter or t["J"] is None:
                t["done"] = True
                continue
            J, r0, x0 = t["J"], t["r"], t["x"]
            Wp = 1.0 / (PRIOR_WEIGHT * p.prior_scale)
            A = J.T @ J + np.diag(Wp ** 2)
            g = J.T @ r0 + Wp * _prior_rows(p, x0)
            D = np.diag(np.maximum(np.diag(A), 1e-30))
            try:
                dx = -np.linalg.solve(A + t["lam"] * D, g)
            except np.linalg.LinAlgError:
                t["done"] = True
                continue
            t["trial"] = np.clip(x0 + dx, p.lo, p.hi)
            if np.all(np.abs(t["trial"] - x0) <= 1e-9 * (np.abs(x0) + p.step)):
                t["done"] = True
        if progress is not None:
            progress(len(pts))
    for pi, p in enumerate(problems):
        best = min((t for t in tracks if t["pi"] == pi), key=lambda t: t["cost"])
        p.x, p.cost, p.iterations = best["x"], best["cost"], best["it"]
        J, r = best["J"], best["r"]
        k = len(p.x)
        p.dof = max(1, len(r) - k)
        if J is None:
            p.cov = np.full((k, k), np.nan)
            p.sigma = np.sqrt(np.abs(np.diag(p.cov)))
            p.corr = p.cov.copy()
        else:
            # the shared core (ppg_sitl.analysis.fitcore, also used by calibrate)
            Wp = 1.0 / (PRIOR_WEIGHT * p.prior_scale)
            infl = inflation(r) if inflation is not None else 1.0
            idf = identifiability(J, r, [str(i) for i in range(k)], prior_weight=Wp,
                                  inflation=infl, flat_rcond=FLAT_RCOND)
            p.cov, p.sigma, p.corr, p.flat = idf.cov, idf.sigma, idf.corr, idf.flat_vectors
            chans = getattr(evaluate, "channels", None)
            if chans is not None and inflation is not None:
                p.sigma_classic = p.sigma
                p.sigma = p.sigma * np.sqrt(channel_inflation(J, r, chans, inflation, infl))
                p.cov = p.corr * np.outer(p.sigma, p.sigma)
            blocks = getattr(evaluate, "blocks", None)
            if blocks is not None:
                ss = sandwich_sigma(J, r, blocks, Wp)
                if ss is not None and np.all(np.isfinite(ss)):
                    p.sigma = np.maximum(p.sigma, ss)
                    p.cov = p.corr * np.outer(p.sigma, p.sigma)
    return problems
