"""The diagnosis report: Markdown with PNG plots, and the one-screen text summary."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ppg_sitl.ident import stats


def _fmt(x, nd=4):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{nd}g}"


def text_summary(d) -> str:
    lines = [f"cause: {d.cause}" + (f" (combined causes: {' + '.join(d.causes)})" if len(d.causes) > 1 else "")]
    if d.parameters:
        for k, v in d.parameters.items():
            lines.append(f"  {k:24s} {v['value']: .5g} +- {v['sigma']:.2g}")
    lines.append("candidates (held-out evidence):")
    for c in d.candidates:
        lines.append(f"  {c.name:18s} score {c.score:12.4g}  significance {c.significance:8.3g}  "
                     f"signature {c.signature_share:4.2f}{'  strong' if c.strong else ''}")
    if d.gain:
        lines.append("held-out gain per channel: rms before -> after (fraction explained)")
        for ch, g in d.gain.items():
            lines.append(f"  {ch:11s} {g['rms_before']:10.4g} -> {g['rms_after']:10.4g} "
                         f"({g['fraction_explained']:+.2f})")
    for n in d.notes:
        lines.append(f"note: {n}")
    if d.overlay:
        lines.append(f"overlay: {d.overlay}")
    return "\n".join(lines)


def _plot_series(path, d, channels):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = d.series
    fig, axes = plt.subplots(len(channels), 1, figsize=(10, 2.0 * len(channels) + 1), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, ch in zip(axes, channels):
        j = s["channels"].index(ch)
        for k, t in enumerate(s["t"]):
            y = s["Y"][k][:, j]
            ok = np.isfinite(y)
            ax.plot(t[ok], y[ok], ".", ms=1.5, color="0.5", label="measured" if k == 0 else None)
            ax.plot(t, s["nominal"][k][:, j], "-", lw=0.9, color="C0", label="nominal" if k == 0 else None)
            if "extended" in s:
                ax.plot(t, s["extended"][k][:, j], "-", lw=0.9, color="C3",
                        label="extended" if k == 0 else None)
            h = np.nonzero(s["held"][k])[0]
            if len(h):
                ax.axvspan(t[h[0]], t[h[-1]], color="0.93", zorder=-1)
        ax.set_ylabel(ch, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t (s)  (shaded: held-out)")
    fig.tight_layout()
    fig.savefig(path, dpi=85)
    plt.close(fig)


def _plot_spectra(path, d, channels):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = d.series
    fig, axes = plt.subplots(len(channels), 1, figsize=(8, 1.8 * len(channels) + 1), sharex=True)
    axes = np.atleast_1d(axes)
    t0 = s["t"][0]
    fs = 1.0 / float(np.median(np.diff(t0)))
    for ax, ch in zip(axes, channels):
        j = s["channels"].index(ch)
        m = s["held"][0]
        y = s["Y"][0][m, j]
        for key, col in (("nominal", "C0"), ("extended", "C3")):
            if key not in s:
                continue
            r = y - s[key][0][m, j]
            ok = np.isfinite(r)
            if ok.sum() < 64:
                continue
            f, P, _ = stats.spectrum(r[ok], fs * ok.mean())
            ax.semilogy(f[1:], P[1:], color=col, lw=0.9, label=f"residual, {key}")
        ax.set_ylabel(ch, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("frequency (Hz)")
    fig.tight_layout()
    fig.savefig(path, dpi=85)
    plt.close(fig)


def write_report(d, out_dir: str | Path, source: str = "") -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    chans = d.series["channels"]
    fast = [c for c in ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_z") if c in chans]
    slow = [c for c in ("airspeed", "vn", "ve", "yaw") if c in chans]
    _plot_series(out / "responses.png", d, fast + slow)
    _plot_spectra(out / "spectra.png", d, fast)
    L = [f"# Diagnosis{(' of ' + source) if source else ''}", "",
         f"**Cause: `{d.cause}`**" + (f" (combined causes: {', '.join(f'`{c}`' for c in d.causes)})"
                                      if len(d.causes) > 1 else ""), ""]
    if d.parameters:
        L += ["| parameter | value | 1 sigma |", "|---|---|---|"]
        L += [f"| {k} | {_fmt(v['value'], 6)} | {_fmt(v['sigma'], 2)} |" for k, v in d.parameters.items()]
        L.append("")
    if d.overlay:
        L += [f"Overlay: `{d.overlay}` (fly it with `ppg-sitl simulate --vehicle {d.overlay}`)", ""]
    for n in d.notes:
        L.append(f"- {n}")
    L += ["", "## Candidates (held-out evidence)", "",
          "| effect | score | held-out cost | significance | signature share | strong |",
          "|---|---|---|---|---|---|"]
    for c in d.candidates:
        L.append(f"| {c.name} | {_fmt(c.score)} | {_fmt(c.J_held)} | {_fmt(c.significance, 3)} | "
                 f"{c.signature_share:.2f} | {'yes' if c.strong else ''} |")
    L += ["", f"Nominal held-out cost {d.J_nominal:.5g} over {d.n_held} samples (noise alone: about "
          f"{d.n_held}).", "", "## Residuals of the nominal model (held-out)", "",
          "| channel | RMS | bias | Theil U | U bias/var/cov | Ljung-Box p | peaks (Hz) |",
          "|---|---|---|---|---|---|---|"]
    for ch, s in d.stats_before.items():
        if not s:
            continue
        th = s["theil"]
        peaks = ", ".join(f"{f:.2f}" for f, _ in s.get("peaks_hz", [])[:3])
        L.append(f"| {ch} | {_fmt(s['rms'])} | {_fmt(s['bias'])} | {_fmt(th['U'], 3)} | "
                 f"{th['bias']:.2f}/{th['variance']:.2f}/{th['covariance']:.2f} | "
                 f"{_fmt(s['whiteness_p'], 2)} | {peaks} |")
    xc = [(ch, s["input_xcorr"]) for ch, s in d.stats_before.items() if s and "input_xcorr" in s]
    if xc:
        L += ["", "Residual-input cross-correlation (largest |rho| over lags 0..2 s):", "",
              "| channel | delta_e | delta_r | thrust |", "|---|---|---|---|"]
        for ch, x in xc:
            L.append(f"| {ch} | " + " | ".join(f"{x[k]['rho']:+.2f} @ {x[k]['lag_s']:.2f} s"
                                                 for k in ("delta_e", "delta_r", "thrust")) + " |")
    if d.gain:
        L += ["", "## Gain of the extended model (held-out)", "",
              "| channel | RMS before | RMS after | fraction explained | Theil before | Theil after | "
              "whiteness p before | after |", "|---|---|---|---|---|---|---|---|"]
        for ch, g in d.gain.items():
            L.append(f"| {ch} | {_fmt(g['rms_before'])} | {_fmt(g['rms_after'])} | "
                     f"{g['fraction_explained']:+.3f} | {_fmt(g['theil_before'], 3)} | "
                     f"{_fmt(g['theil_after'], 3)} | {_fmt(g['whiteness_p_before'], 2)} | "
                     f"{_fmt(g['whiteness_p_after'], 2)} |")
    L += ["", "![measured, nominal and extended responses](responses.png)", "",
          "![residual spectra before and after](spectra.png)", ""]
    p = out / "report.md"
    p.write_text("\n".join(L))
    return p


