"""Residual statistics per channel: what the model gets wrong, and whether it is only noise.

* RMS and bias of the residual (measured - predicted);
* Theil's inequality coefficient U = rms(y - yh) / (rms(y) + rms(yh)) with its split of the
  mean square error into bias, variance and covariance proportions (they sum to 1);
* whiteness: the Ljung-Box statistic over the first ``LB_LAGS`` lags and its p-value (a
  white residual has p well above 0.01), and the normalised sum of autocorrelations (the
  variance inflation used to count independent samples);
* the residual spectrum (Welch) with its unexplained peaks (bins standing far above the
  spectrum's running median);
* the residual-input cross-correlation (largest |rho| over lags 0..2 s, and its lag).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal
from scipy.stats import chi2

LB_LAGS = 20
PEAK_FACTOR = 8.0


def _acf(x: np.ndarray, nlag: int) -> np.ndarray:
    x = x - x.mean()
    d = float(x @ x)
    if d <= 0:
        return np.zeros(nlag + 1)
    n = len(x)
    m = 1 << int(math.ceil(math.log2(2 * n)))
    f = np.fft.rfft(x, m)
    ac = np.fft.irfft(f * np.conj(f), m)[: nlag + 1]
    return ac / d


def ljung_box(x: np.ndarray, lags: int = LB_LAGS) -> tuple[float, float]:
    n = len(x)
    if n <= lags + 2:
        return float("nan"), float("nan")
    r = _acf(x, lags)[1:]
    q = n * (n + 2) * float(np.sum(r * r / (n - np.arange(1, lags + 1))))
    return q, float(chi2.sf(q, lags))


def inflation(x: np.ndarray, lags: int = 50) -> float:
    """1 + 2 sum of the autocorrelations (Bartlett-tapered): samples per independent sample."""
    n = len(x)
    if n < 10:
        return 1.0
    lags = min(lags, n // 4)
    r = _acf(x, lags)[1:]
    w = 1.0 - np.arange(1, lags + 1) / (lags + 1)
    return float(max(1.0, 1.0 + 2.0 * np.sum(w * r)))


def theil(y: np.ndarray, yh: np.ndarray) -> dict:
    e = y - yh
    mse = float(np.mean(e * e))
    den = math.sqrt(float(np.mean(y * y))) + math.sqrt(float(np.mean(yh * yh)))
    U = math.sqrt(mse) / den if den > 0 else float("nan")
    if mse <= 0:
        return {"U": U, "bias": 0.0, "variance": 0.0, "covariance": 0.0}
    sy, sh = float(np.std(y)), float(np.std(yh))
    rho = float(np.corrcoef(y, yh)[0, 1]) if sy > 0 and sh > 0 else 0.0
    um = (float(np.mean(y)) - float(np.mean(yh))) ** 2 / mse
    us = (sy - sh) ** 2 / mse
    uc = 2.0 * (1.0 - rho) * sy * sh / mse
    return {"U": U, "bias": um, "variance": us, "covariance": uc}


def spectrum(x: np.ndarray, fs: float):
    """(frequencies, PSD, peaks [(f, ratio)]) of a residual sampled at fs."""
    n = len(x)
    nper = int(min(n, max(64, 2 ** int(math.log2(max(n // 8, 64))))))
    f, P = signal.welch(x - x.mean(), fs=fs, nperseg=nper)
    peaks = []
    if len(P) > 9:
        med = signal.medfilt(P, 9)
        med = np.maximum(med, 1e-30)
        ratio = P / med
        idx, _ = signal.find_peaks(ratio, height=PEAK_FACTOR)
        peaks = sorted(((float(f[i]), float(ratio[i])) for i in idx if f[i] > 0),
                       key=lambda p: -p[1])[:5]
    return f, P, peaks


def cross_correlation(r: np.ndarray, u: np.ndarray, fs: float, max_lag_s: float = 2.0):
    """(largest |rho|, its lag in s) between a residual and an input (both gap-free)."""
    if np.std(u) == 0 or np.std(r) == 0:
        return 0.0, 0.0
    a = (r - r.mean()) / np.std(r)
    b = (u - u.mean()) / np.std(u)
    n = len(a)
    best, lag = 0.0, 0
    for k in range(0, min(int(max_lag_s * fs), n // 2) + 1, max(1, int(fs / 20))):
        c = float(a[k:] @ b[: n - k]) / (n - k)
        if abs(c) > abs(best):
            best, lag = c, k
    return best, lag / fs


def channel_stats(y, yh, fs, inputs=None) -> dict:
    """All statistics of one channel (rows where it was measured)."""
    ok = np.isfinite(y) & np.isfinite(yh)
    y, yh = y[ok], yh[ok]
    if len(y) < 4:
        return {}
    e = y - yh
    q, p = ljung_box(e)
    out = {"n": int(len(e)), "rms": float(math.sqrt(np.mean(e * e))), "bias": float(np.mean(e)),
           "theil": theil(y, yh), "ljung_box": q, "whiteness_p": p, "inflation": inflation(e)}
    fs_ch = fs * len(y) / max(len(ok), 1)
    f, P, peaks = spectrum(e, fs_ch)
    out["peaks_hz"] = peaks
    if inputs is not None and ok.all():
        xc = {}
        for name, u in inputs.items():
            c, lag = cross_correlation(e, u, fs)
            xc[name] = {"rho": c, "lag_s": lag}
        out["input_xcorr"] = xc
    return out
