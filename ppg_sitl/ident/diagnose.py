"""``ppg-sitl diagnose``: replay a log, show what is wrong, name the cause, measure the gain.

1. Every gap-free segment is replayed with the nominal model (see :mod:`.replay`).
2. Each effect of the library that the channels present can see is fitted on the
   training part (the first ``TRAIN_FRACTION`` of every segment) and judged on the
   held-out rest.  The cost is the noise-weighted sum of squared residuals, each
   channel's noise estimated from the log itself.
3. Evidence for a candidate (all on held-out data):
   ``score = (J_nominal - J_candidate) / inflation - k ln(n)``, a held-out BIC
   difference with the sample count corrected for the residual's autocorrelation;
   plus parameter significance (some parameter > SIG_MIN sigma from its nominal
   value) and the gain landing in the effect's signature channels (at least
   SIGNATURE_SHARE of it).  A cause is named only when all three hold and no other
   candidate explains the held-out data about equally well (then ``ambiguous``,
   naming those candidates and the absent channel that would separate them, if any).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ppg_sitl.ident import effects as fx
from ppg_sitl.ident import stats
from ppg_sitl.ident.fit import Problem, fit_batch
from ppg_sitl.ident.logs import Log
from ppg_sitl.ident.replay import ANCHORED, KCOL, Replay, fit_initial

TRAIN_FRACTION = 0.6
SCORE_MIN = 30.0
SIG_MIN = 4.0
SIGNATURE_SHARE = 0.5
BAD_RESIDUAL = 1e3
GRID_S = 30.0
#: time blocks of the cluster-robust (sandwich) uncertainty (ppg_sitl.ident.fit): longer than the
#: correlation time of a navigation filter's errors, short enough for several in a training part
BLOCK_S = 6.0
#: inputs rebuilt from samples sparser than the log's rows (a tlog's 4 Hz SERVO_OUTPUT_RAW beside
#: 10 Hz HIGHRES_IMU) are uncertain between the samples: what that uncertainty makes of each
#: channel is part of its noise (_Data._input_noise).  Without it a nominal run's tlog named
#: line_twist (score 1993) that the same flight with 50 Hz servo reports does not
INPUT_NOISE = True
#: channels the initial state of a segment after a gap is fitted in (a steady wind leaves them alone)
IC_CHANNELS = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z", "roll", "pitch", "yaw")


@dataclass
class Candidate:
    name: str
    params: tuple
    x: np.ndarray
    sigma: np.ndarray
    nominal: np.ndarray
    J_train: float = math.inf
    J_held: float = math.inf
    J_held_ch: dict = field(default_factory=dict)
    score: float = -math.inf
    significance: float = 0.0
    signature_share: float = 0.0
    inflation: float = 1.0
    strong: bool = False
    corr: np.ndarray | None = None
    flat: list = field(default_factory=list)
    note: str = ""
    iterations: int = 0
    #: lag parameters fitted below the log's input floor, with their values and sigmas: not
    #: counted for the significance (see _judge)
    unresolved: dict = field(default_factory=dict)
    #: effects seen through a mode the log's inputs do not pass (effect -> (Hz, fidelity))
    unresolved_modes: dict = field(default_factory=dict)

    def summary(self) -> dict:
        return {"name": self.name, "score": float(self.score),
                "held_out_cost": float(self.J_held), "significance": float(self.significance),
                "signature_share": float(self.signature_share), "strong": bool(self.strong),
                "parameters": {p: {"value": float(v), "sigma": float(s)}
                               for p, v, s in zip(self.params, self.x, self.sigma)},
                **({"note": self.note} if self.note else {})}


@dataclass
class Diagnosis:
    cause: str
    candidates: list
    parameters: dict
    gain: dict
    stats_before: dict
    stats_after: dict
    notes: list
    J_nominal: float
    n_held: int
    overlay: str | None = None
    separating: str = ""
    best: Candidate | None = None
    series: dict = field(default_factory=dict)
    twins: list = field(default_factory=list)  #: the candidates an ``ambiguous`` cause names
    #: every named cause, strongest first (``cause`` is the first): combined effects
    causes: list = field(default_factory=list)
    #: the candidates tried on top of the named causes, per added stage (summaries)
    stage2: list = field(default_factory=list)

    def to_json(self) -> dict:
        """The ``--json`` document (non-finite numbers as null, so it stays valid JSON)."""
        return _finite({"cause": self.cause, "candidates": [c.summary() for c in self.candidates],
                        "causes": list(self.causes), "parameters": self.parameters,
                        "gain": self.gain, "overlay": self.overlay,
                        **({"combined_candidates": self.stage2} if self.stage2 else {}),
                        "notes": self.notes,
                        **({"ambiguous_between": self.twins} if self.twins else {}),
                        **({"separating": self.separating} if self.separating else {})})


def _finite(x):
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


class _Data:
    """The segments' replays and their train / held-out row masks."""

    def __init__(self, model, log: Log, window_s: float, sub: int = 1):
        self.model = model
        self.log = log
        self.reps = [Replay(model, log.slice(a, b), window_s=window_s, sub=sub) for a, b in log.segments]
        self.channels = self.reps[0].channels
        self.train, self.held = [], []
        for rp in self.reps:
            cut = int(TRAIN_FRACTION * rp.n)
            m = np.zeros(rp.n, bool)
            m[:cut] = True
            self.train.append(m)
            self.held.append(~m)
        self.nominal = fx.nominal_variant(model, log.brake_rate)
        if INPUT_NOISE:
            self._input_noise(log)
        # a segment after a gap starts mid-flight: fit its initial state (nominal model, first seconds)
        for rp in self.reps[1:]:
            fit_initial(rp, self.nominal, self._weighted_prefix)
        self.nominal_out = [rp.run([self.nominal])[0][0] for rp in self.reps]

    def _input_noise(self, log: Log) -> None:
        """Inputs rebuilt from samples sparser than the rows (``Log.inputs_alt``): the nominal
        replay is run again on the second reconstruction, and the RMS of the difference it makes
        in each channel's residual is added to that channel's noise sigma (in quadrature), as the
        part of the misfit the log's inputs cannot account for.  Kept per segment in
        ``rp.input_sigma``."""
        alt = getattr(log, "inputs_alt", None)
        if alt is None or len(alt) != len(log.t):
            return
        for rp, (a, b) in zip(self.reps, log.segments):
            if getattr(rp, "every", 1) != 1:
                continue
            o = rp.run([self.nominal])[0][0]
            saved = rp.U, getattr(rp, "U_in", None)
            rp.U = np.ascontiguousarray(alt[a:b], dtype=float)
            if saved[1] is not None:
                rp.U_in = rp.U
            try:
                oa = rp.run([self.nominal])[0][0]
            finally:
                rp.U = saved[0]
                if saved[1] is not None:
                    rp.U_in = saved[1]
            d = rp.residual(rp.predict(o, self.nominal)) - rp.residual(rp.predict(oa, self.nominal))
            extra = np.zeros(len(rp.channels))
            for j in range(len(rp.channels)):
                x = d[:, j][np.isfinite(d[:, j])]
                extra[j] = float(np.sqrt(np.mean(x * x))) if len(x) else 0.0
            rp.input_sigma = extra
            rp.sigma = np.sqrt(rp.sigma ** 2 + extra ** 2)

    def _weighted_prefix(self, rp, out_c, stop):
        r = rp.residual(rp.predict(out_c, self.nominal))[:stop] / rp.sigma
        w = np.clip(np.where(np.isfinite(r), r, BAD_RESIDUAL), -BAD_RESIDUAL, BAD_RESIDUAL)
        keep = [j for j, c in enumerate(rp.channels) if c in IC_CHANNELS]
        return w[:, keep].T[rp.mask[:stop, keep].T]

    def residuals(self, outs, variant):
        return [rp.residual(rp.predict(o, variant)) for rp, o in zip(self.reps, outs)]

    def weighted(self, res, part) -> np.ndarray:
        vecs = []
        for rp, r, m in zip(self.reps, res, part):
            w = r[m] / rp.sigma
            ok = rp.mask[m]
            w = np.clip(np.where(np.isfinite(w), w, BAD_RESIDUAL), -BAD_RESIDUAL, BAD_RESIDUAL)
            vecs.append(w.T[ok.T])  # channel by channel (for the autocorrelation)
        return np.concatenate(vecs)

    def channel_ids(self, part) -> np.ndarray:
        """The channel (index) of every element of :meth:`weighted` on ``part``."""
        vecs = []
        for rp, m in zip(self.reps, part):
            ok = rp.mask[m]
            vecs.append(np.broadcast_to(np.arange(ok.shape[1])[None, :], ok.shape).T[ok.T])
        return np.concatenate(vecs)

    def blocks(self, part) -> np.ndarray:
        """The time block (BLOCK_S) of every element of :meth:`weighted` on ``part``."""
        vecs, base = [], 0
        for rp, m in zip(self.reps, part):
            b = np.floor((rp.t[m] - rp.t[0]) / BLOCK_S).astype(int) + base
            base = int(b.max()) + 1 if len(b) else base
            ok = rp.mask[m]
            vecs.append(np.broadcast_to(b[:, None], ok.shape).T[ok.T])
        return np.concatenate(vecs)

    def cost_by_channel(self, res, part) -> dict:
        out = {}
        for j, ch in enumerate(self.channels):
            s = 0.0
            for rp, r, m in zip(self.reps, res, part):
                w = r[m, j] / rp.sigma[j]
                ok = rp.mask[m, j]
                w = np.clip(np.where(np.isfinite(w), w, BAD_RESIDUAL), -BAD_RESIDUAL, BAD_RESIDUAL)[ok]
                s += float(w @ w)
            out[ch] = s
        return out


def _variant(data: _Data, effect, x) -> fx.Variant:
    v = data.nominal.copy()
    effect.apply(v, np.asarray(x, float))
    return v


def _fixed_out(data: _Data, effect):
    """Kernel outputs of an effect that does not simulate: the nominal replay, or (a stack on
    top of fitted effects that do) that of its fixed base."""
    out = getattr(effect, "base_out", None)
    return data.nominal_out if out is None else out


class _Stack:
    """Effects applied together (combined causes): ``fixed`` [(effect, x)] first, held at fitted
    values, then the ``free`` effects, whose parameters are concatenated in that order.  It has
    the :class:`~ppg_sitl.ident.effects.Effect` interface the fit and the judgement use;
    ``base_out`` (the fixed effects' kernel outputs per segment) replaces the replay when no
    free effect changes the dynamics."""

    def __init__(self, free, fixed=(), base_out=None):
        self.free, self.fixed = list(free), [(e, np.asarray(x, float)) for e, x in fixed]
        self.effects = [e for e, _ in self.fixed] + self.free
        self.name = "+".join(e.name for e in self.effects)
        self.params = tuple(q for e in self.free for q in e.params)
        self.sizes = [len(e.params) for e in self.free]
        self.simulate = any(e.simulate for e in self.free)
        self.base_out = base_out if self.fixed else None
        self.signature = tuple(dict.fromkeys(c for e in self.free for c in e.signature))
        self.stochastic = False

    def _cat(self, what, model):
        return np.concatenate([np.asarray(getattr(e, what)(model), float) for e in self.free])

    def nominal(self, model):
        return self._cat("nominal", model)

    def prior_scale(self, model):
        return self._cat("prior_scale", model)

    def step(self, model):
        return self._cat("step", model)

    def resolution(self, model):
        return self._cat("resolution", model)

    def bounds(self, model):
        b = [e.bounds(model) for e in self.free]
        return np.concatenate([lo for lo, _ in b]), np.concatenate([hi for _, hi in b])

    def grid(self, model) -> list:
        """The free effect's own grid plus the given start points (one free effect only)."""
        if len(self.free) != 1:
            return []
        return list(self.free[0].grid(model)) + list(getattr(self, "extra_starts", []))

    def split(self, x) -> list:
        """The free effects' parameter vectors."""
        out, k = [], 0
        for n in self.sizes:
            out.append(np.asarray(x[k:k + n], float))
            k += n
        return out

    def apply(self, v, x):
        for e, xf in self.fixed:
            e.apply(v, xf)
        for e, xe in zip(self.free, self.split(np.asarray(x, float))):
            e.apply(v, xe)


def _evaluate_factory(data: _Data, effs, part):
    """Weighted residuals on ``part`` (the training rows: a prefix of every segment)."""
    stops = [int(np.nonzero(m)[0][-1]) + 1 if m.any() else 0 for m in part]

    def evaluate(points):
        res_all = [None] * len(points)
        sim_idx = [i for i, (pi, _) in enumerate(points) if effs[pi].simulate]
        variants = [_variant(data, effs[pi], x) for pi, x in points]
        outs_by_seg = []
        if sim_idx:
            for rp, stop in zip(data.reps, stops):
                o, _ = rp.run([variants[i] for i in sim_idx], stop=stop)
                outs_by_seg.append(o)
        pos = {i: k for k, i in enumerate(sim_idx)}
        for i in range(len(points)):
            if i in pos:
                outs = [o[pos[i]] for o in outs_by_seg]
            else:
                outs = _fixed_out(data, effs[points[i][0]])
            res = data.residuals(outs, variants[i])
            res_all[i] = data.weighted(res, part)
        return res_all
    # (for the uncertainty of coloured residuals: ppg_sitl.ident.fit)
    evaluate.blocks, evaluate.channels = data.blocks(part), data.channel_ids(part)
    return evaluate


TURB_CHANNELS = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z", "roll", "pitch", "airspeed")
TURB_LENGTHS_M = (25.0, 50.0, 100.0, 200.0)
TURB_EXCESS = 1.5     #: nominal held-out cost per sample above which turbulence is considered
TURB_Z_OWN = 3.0      #: a fitted gust sigma this many stated sigma from the vehicle's own is its own
TURB_MISFIT = 0.6     #: largest spread (std of log ratio over channels) of a matching variance pattern


def _turbulence(data: _Data, res0, excess_cost: float) -> Candidate | None:
    """Compare the nominal residual's excess variance per channel with the variance a unit gust
    field of each length scale leaves (simulated, two realisations); the best match gives
    sigma (the square root of the median ratio) and the length."""
    from ppg_sitl.ident.synth import gust_history

    chans = [c for c in TURB_CHANNELS if c in data.channels]
    ex = {}
    for c in chans:
        j = data.channels.index(c)
        r = np.concatenate([rr[:, j] for rr in res0])
        r = r[np.isfinite(r)]
        s2 = float(np.mean([rp.sigma[j] for rp in data.reps])) ** 2
        ex[c] = float(np.var(r)) - s2
    use = [c for c in chans if ex[c] > 0.5 * (np.mean([rp.sigma[data.channels.index(c)] for rp in data.reps]) ** 2)]
    if len(use) < 3:
        return None
    unit = data.nominal.copy()
    unit.xp[fx.XP_GUST] = 1.0
    best = None
    for L in TURB_LENGTHS_M:
        V = {c: [] for c in use}
        for seed in (1, 2):
            for rp, o0 in zip(data.reps, data.nominal_out):
                rp.gust = gust_history(rp.n, rp.dt, 1.0, L, np.random.default_rng(seed))
                o = rp.run([unit])[0][0]
                rp.gust = None
                d = rp.predict(o, unit) - rp.predict(o0, unit)
                for c in use:
                    x = d[:, rp.channels.index(c)]
                    V[c].append(float(np.nanvar(x)))
        ratio = np.array([ex[c] / max(np.mean(V[c]), 1e-30) for c in use])
        misfit = float(np.std(np.log(np.maximum(ratio, 1e-30))))
        if best is None or misfit < best[0]:
            best = (misfit, L, float(np.median(ratio)))
    misfit, L, s2 = best
    sigma = math.sqrt(max(s2, 0.0))
    T = float(sum(rp.t[-1] - rp.t[0] for rp in data.reps))
    n_eff = max(1.0, T / (2.0 * L / 9.0))
    sig_sigma = sigma * 0.5 * math.sqrt(2.0 / n_eff) + 0.5 * sigma * misfit / math.sqrt(len(use))
    e = fx.get("turbulence")
    c = Candidate("turbulence", e.params, np.array([sigma, L]), np.array([sig_sigma, L]),
                  e.nominal(data.model), score=0.0, significance=sigma / max(sig_sigma, 1e-12),
                  signature_share=1.0)
    c.strong = misfit < TURB_MISFIT and c.significance > 2.0
    c.score = float(excess_cost) if c.strong else 0.0
    c.note = f"variance pattern over {len(use)} channels, spread {misfit:.2f} (log ratio)"
    return c


def _plot_predictions(data: _Data, outs, variant, res) -> list:
    """Predictions on every row (also between GPS samples), with the anchored channels'
    window offsets as the comparison estimated them."""
    preds = []
    for rp, o, r in zip(data.reps, outs, res):
        p = rp.predict(o, variant)
        fit = rp.Y - r
        for j, ch in enumerate(rp.channels):
            if ch not in ANCHORED:
                continue
            for a, b in rp.windows:
                d = fit[a:b, j] - p[a:b, j]
                ok = np.isfinite(d)
                if ok.any():
                    off = float(np.mean(d[ok]))
                    p[a:b, j] += off
        preds.append(p)
    return preds


def _global_stage(problems, effs, model, evaluate, bar, keep: int = 1) -> None:
    """Coarse grid over each effect's parameters (one batch, on the first GRID_S of the training
    rows); the best points seed the fits."""
    pts, owner = [], []
    for pi, e in enumerate(effs):
        for x in e.grid(model):
            pts.append((pi, np.asarray(x, float)))
            owner.append(pi)
    if not pts:
        return
    res = evaluate(pts)
    for pi, p in enumerate(problems):
        cs = sorted(((float(r @ r), k) for k, (o, r) in enumerate(zip(owner, res)) if o == pi))
        best = [pts[k][1] for _, k in cs[:keep]]
        if best:
            p.x0 = best[0]
            p.starts = best[1:]
            p.grid_cost = cs[0][0]
    if bar is not None:
        bar.update(1)


def _series_stats(data: _Data, res, part) -> dict:
    """Per-channel statistics over the rows of ``part`` (segments concatenated)."""
    out = {}
    fs = 1.0 / data.reps[0].dt
    for j, ch in enumerate(data.channels):
        ys, yh = [], []
        for rp, r, m in zip(data.reps, res, part):
            y = rp.Y[m, j]
            ys.append(y)
            yh.append(y - r[m, j])
        y, yhat = np.concatenate(ys), np.concatenate(yh)
        inputs = None
        if len(data.reps) == 1:
            U = data.reps[0].U[part[0]]
            inputs = {"delta_e": U[:, 1] + U[:, 2], "delta_r": U[:, 2] - U[:, 1], "thrust": U[:, 0]}
        out[ch] = stats.channel_stats(y, yhat, fs, inputs)
    return out


def _separating_channel(data: _Data, a: Candidate, b: Candidate, effs_by_name) -> str:
    """The absent channel in which the two fitted candidates differ most (relative to noise)."""
    absent = [c for c in KCOL if c not in data.channels and c != "baro_alt_m"]
    if not absent:
        return ""
    outs = []
    for c in (a, b):
        e = effs_by_name[c.name]
        v = _variant(data, e, c.x)
        o = data.reps[0].run([v])[0][0] if e.simulate else data.nominal_out[0]
        outs.append(o)
    from ppg_sitl.ident.synth import NOISE

    best, name = 0.0, ""
    for ch in absent:
        j = KCOL[ch]
        d = outs[0][:, j] - outs[1][:, j]
        if ch in ("north_m", "east_m", "down_m"):
            d = d - d[0]
        key = ch if ch in NOISE else ch[:4] if ch.startswith("gyro") else ch[:3]
        z = float(np.sqrt(np.nanmean(d * d))) / NOISE.get(key, 1.0)
        if z > best:
            best, name = z, ch
    return name if best > 3.0 else ""


def _judge(data: _Data, model, effs, problems, ref_ch: dict, k_ln: float, new_k: int | None = None):
    """Held-out evidence for each fitted effect (or :class:`_Stack`) against the reference costs
    ``ref_ch`` (per channel: the nominal model's, or the causes already named).  ``new_k``: only
    the last new_k parameters (an effect added to named causes) count for the significance and
    the information criterion's penalty.  Returns (candidates, {name: (residuals, outputs)})."""
    J_ref = sum(ref_ch.values())
    variants = [_variant(data, e, p.x) for e, p in zip(effs, problems)]
    sim_idx = [i for i, e in enumerate(effs) if e.simulate]
    outs_seg = [rp.run([variants[i] for i in sim_idx])[0] if sim_idx else None for rp in data.reps]
    cands, res_by = [], {}
    for i, (e, p) in enumerate(zip(effs, problems)):
        outs = ([o[sim_idx.index(i)] for o in outs_seg] if e.simulate else _fixed_out(data, e))
        res = data.residuals(outs, variants[i])
        res_by[e.name] = (res, outs)
        Jc = data.cost_by_channel(res, data.held)
        Jh = sum(Jc.values())
        w = data.weighted(res, data.held)
        # samples per independent sample of the misfit: a residual at (or below) the noise level
        # counts every sample, whatever the colour of what little is left
        infl = 1.0 + (stats.inflation(w) - 1.0) * max(0.0, 1.0 - len(w) / max(float(w @ w), 1e-300))
        gain_ch = {ch: ref_ch[ch] - Jc[ch] for ch in ref_ch}
        pos = sum(max(g, 0.0) for g in gain_ch.values())
        share = (sum(max(gain_ch[ch], 0.0) for ch in e.signature if ch in gain_ch) / pos) if pos > 0 else 0.0
        nom = e.nominal(model)
        sg = np.sqrt(p.sigma ** 2 + e.resolution(model) ** 2)
        z = np.abs(p.x - nom) / np.maximum(sg, 1e-300)
        # the identifiability floor of the lags: a lag change shorter than the interval of the
        # log's input samples is not resolved (the commands between the samples are not in the
        # log; rebuilt between 4 Hz servo reports, nominal flights fitted brake lags of 0.06-0.09
        # s that 50 Hz reports of the same flights put at 0): it is not significant
        unresolved_modes = {}
        floor = data.log.input_floor_s()
        lag = np.array([q in fx.LAG_PARAMS for q in e.params]) & (np.abs(p.x - nom) < floor)
        unresolved = {q: (float(p.x[j]), float(sg[j])) for j, q in enumerate(e.params)
                      if lag[j] and z[j] > SIG_MIN}
        z = np.where(lag, 0.0, z)
        # the same floor for a mode: an effect seen through a mode the log's input samples pass at
        # less than MODE_FIDELITY of its amplitude is not resolved (the fit would bend its
        # parameters to make up for the inputs' loss)
        for off, fe, xe in _free_parts(e, p.x):
            if fe.name in MODE_FLOOR_EFFECTS:
                f_hz, fid = _mode_fidelity(data, model, fe, xe)
                if fid < MODE_FIDELITY:
                    sl = slice(off, off + len(xe))
                    if np.max(z[sl]) > SIG_MIN:
                        unresolved_modes[fe.name] = (f_hz, fid)
                    z[sl] = 0.0
        k = len(p.x) if new_k is None else new_k
        z = z[len(z) - k:]
        sig = float(np.max(z)) if len(z) else 0.0
        c = Candidate(e.name, e.params, p.x, sg, nom, p.cost, Jh, Jc,
                      (J_ref - Jh) / infl - k * k_ln, sig, share, infl, corr=p.corr, flat=p.flat)
        c.iterations = p.iterations
        c.strong = c.score > SCORE_MIN and c.significance > SIG_MIN and c.signature_share >= SIGNATURE_SHARE
        if p.flat:
            c.note = f"{len(p.flat)} flat direction(s) in the parameters"
        if unresolved and c.score > SCORE_MIN:
            c.unresolved = unresolved
            c.note = (c.note + "; " if c.note else "") + _floor_note(data.log, unresolved)
        if unresolved_modes and c.score > SCORE_MIN:
            c.unresolved_modes = unresolved_modes
            c.note = (c.note + "; " if c.note else "") + _mode_note(data.log, unresolved_modes)
        cands.append(c)
    return cands, res_by


#: effects whose parameters are judged against the input fidelity at their mode (relative_roll
#: has its own note, _roll_mode_note)
MODE_FLOOR_EFFECTS = ("line_twist",)


def _free_parts(e, x):
    """(offset, effect, its parameters) of each free effect of ``e`` (a stack or one effect)."""
    free = getattr(e, "free", None) or [e]
    out, off = [], 0
    for fe in free:
        n = len(fe.params)
        out.append((off, fe, np.asarray(x[off:off + n], float)))
        off += n
    return out


def _mode_fidelity(data: _Data, model, effect, x) -> tuple[float, float]:
    """(mode Hz, the fidelity the log's inputs pass it at: :func:`input_fidelity`) of an effect
    with a ``mode_hz`` at parameters ``x``, about the first segment's glide trim."""
    key = (effect.name, tuple(np.round(np.asarray(x, float), 12)))
    cache = data.__dict__.setdefault("_modes", {})
    if key not in cache:
        log, rp = data.log, data.reps[0]
        X, thrust = rp._trim(data.nominal)
        u = np.array([thrust, rp.U[0, 1], rp.U[0, 2]], float)
        try:
            f = effect.mode_hz(model, x, X, u, rp.rho_env)
        except Exception:  # pragma: no cover - a singular linearisation: no floor
            cache[key] = (0.0, 1.0)
            return cache[key]
        row_hz = 1.0 / log.dt if log.dt > 0 else math.inf
        in_hz = 1.0 / log.input_interval_s if log.input_interval_s > 0 else math.inf
        cache[key] = (f, input_fidelity(f, row_hz, in_hz))
    return cache[key]


def _mode_note(log: Log, modes: dict) -> str:
    src = log.input_source or "the inputs"
    parts = []
    for name, (f, fid) in modes.items():
        need = next((r for r in range(1, 1001) if input_fidelity(f, 1.0 / log.dt if log.dt > 0 else math.inf,
                                                                   r) >= MODE_FIDELITY), None)
        how = (f"; {src} at {need} Hz or more would resolve it (SET_MESSAGE_INTERVAL)"
               if need is not None and log.input_interval_s > 0 else "")
        parts.append(f"{name} acts through a {f:.2g} Hz mode that the log's inputs ({src} at "
                     f"{1.0 / max(log.input_floor_s(), 1e-9):.3g} Hz) pass at {fid:.2f} of its amplitude "
                     f"({MODE_FIDELITY:g} needed): not resolved by this log{how}")
    return "; ".join(parts)


def _floor_note(log: Log, unresolved: dict) -> str:
    """What a lag below the log's input floor is, and the input rate that would resolve it."""
    floor = log.input_floor_s()
    src = log.input_source or "the inputs"
    lags = ", ".join(f"{q} {v:.3g} +- {s:.2g} s" for q, (v, s) in unresolved.items())
    shortest = max(min(abs(v) for v, _ in unresolved.values()), 1e-3)
    hz = math.ceil(2.0 / shortest)
    how = (f"{src} at {hz} Hz or more (SET_MESSAGE_INTERVAL; at the autopilot's control rate it holds "
           "every command)" if log.input_source == "SERVO_OUTPUT_RAW" else f"inputs logged at {hz} Hz or more")
    return (f"{lags}: shorter than the interval of the input samples ({src} every {floor:.3g} s, "
            f"{1.0 / floor:.3g} Hz), not resolved by this log; {how} would resolve it")


def _problem(e, model, x0=None, starts=()) -> Problem:
    nom = np.asarray(e.nominal(model), float)
    lo, hi = e.bounds(model)
    x0 = nom.copy() if x0 is None else np.clip(np.asarray(x0, float), lo, hi)
    return Problem(e.name, x0, lo, hi, e.step(model), nom.copy(), e.prior_scale(model),
                   starts=[np.asarray(x, float) for x in starts])


#: at most this many causes are named together
MAX_CAUSES = 3
#: LM iterations of an effect fitted on top of named causes (it starts from its own stage-1 fit)
STAGE2_ITER = 8


def _combine(data: _Data, model, effs, problems, best: Candidate, best_effect, best_res, k_ln: float,
             max_iter: int, first):
    """Forward selection on top of the named cause: every other effect is fitted with the causes
    so far held at their values (starting from its own stand-alone fit) and judged on the
    held-out data against them, by the same rules (held-out information criterion with only the
    added parameters penalised, their significance, the gain in the added effect's signature
    channels).  The strongest that passes, with no other explaining the rest about equally
    well, is refitted jointly with the causes and kept if it still passes; then the next.
    Returns (joint candidate, its stack, the stage summaries, (residuals, outputs))."""
    chosen, x_chosen = [best_effect], np.asarray(best.x, float)
    stack = _Stack([best_effect])
    cand, (res, outs) = best, best_res
    stage1_x = {e.name: p.x for e, p in zip(effs, problems)}
    summaries = []
    while len(chosen) < MAX_CAUSES:
        rest = [e for e in effs if e not in chosen]
        if not rest:
            break
        ref_ch = cand.J_held_ch
        fixed = list(zip(chosen, stack.split(x_chosen)))
        tries = [_Stack([e], fixed=fixed, base_out=outs) for e in rest]
        for t, e in zip(tries, rest):
            t.extra_starts = [stage1_x[e.name]]
        probs = [_problem(t, model, stage1_x[e.name]) for t, e in zip(tries, rest)]
        # the grid and the stand-alone fit on the first GRID_S: the best seeds each fit
        ev_first = _evaluate_factory(data, tries, first)
        _global_stage(probs, tries, model, ev_first, None)
        # screening: an effect with a grid that gains less than SCORE_MIN there over the causes
        # so far (the same rows) is not fitted (effects without a grid start from the nominal:
        # always fitted; they are the cheap sensor effects and the wind)
        (r_base,) = ev_first([(0, tries[0].nominal(model))])
        J_first = float(r_base @ r_base)
        keep = [i for i, (t, p) in enumerate(zip(tries, probs))
                if not t.free[0].grid(model) or J_first - getattr(p, "grid_cost", J_first) > SCORE_MIN]
        tries, probs, rest = [tries[i] for i in keep], [probs[i] for i in keep], [rest[i] for i in keep]
        if not tries:
            break
        fit_batch(probs, _evaluate_factory(data, tries, data.train), max_iter=min(max_iter, STAGE2_ITER),
                  inflation=stats.inflation)
        c2, _ = _judge(data, model, tries, probs, ref_ch, k_ln)
        c2.sort(key=lambda c: -c.score)
        summaries.append([{**c.summary(), "on_top_of": "+".join(e.name for e in chosen)} for c in c2])
        top = c2[0] if c2 and c2[0].strong else None
        if top is None:
            break
        twins = [c for c in c2[1:] if c.score > SCORE_MIN and (c.J_held - top.J_held)
                 / max(c.inflation, top.inflation) < SCORE_MIN + k_ln * (len(c.x) + len(top.x))]
        if twins:
            break  # the rest is explained about equally well by two effects: name neither
        add = rest[[t.name for t in tries].index(top.name)]
        joint = _Stack(chosen + [add])
        joint.signature = add.signature  # (the gain over the causes so far must land in its channels)
        jp = _problem(joint, model, np.concatenate([x_chosen, top.x]))
        fit_batch([jp], _evaluate_factory(data, [joint], data.train), max_iter=max_iter,
                  inflation=stats.inflation)
        (jc,), jres = _judge(data, model, [joint], [jp], ref_ch, k_ln, new_k=len(add.params))
        # (the joint gain need not land in the added effect's channels: refitted together, the
        # causes before it shed the bias it left in them; the conditional fit showed where it acts)
        if not (jc.score > SCORE_MIN and jc.significance > SIG_MIN):
            summaries[-1][0]["note"] = (f"not kept: the joint fit does not hold it (score {jc.score:.4g}, "
                                        f"significance {jc.significance:.3g}, signature "
                                        f"{jc.signature_share:.2f})")
            break
        chosen.append(add)
        stack, x_chosen = _Stack(list(chosen)), np.asarray(jc.x, float)
        cand, (res, outs) = jc, jres[joint.name]
    # backward check: a cause named early (on the strength of what a later one explains better)
    # must still earn its place on top of the others, refitted without it
    while len(chosen) > 1:
        xs = dict(zip([e.name for e in chosen], stack.split(x_chosen)))
        drops = [[e for e in chosen if e is not d] for d in chosen]
        stacks = [_Stack(o) for o in drops]
        probs = [_problem(st, model, np.concatenate([xs[e.name] for e in o])) for st, o in zip(stacks, drops)]
        fit_batch(probs, _evaluate_factory(data, stacks, data.train), max_iter=min(max_iter, STAGE2_ITER),
                  inflation=stats.inflation)
        cs, rb = _judge(data, model, stacks, probs, cand.J_held_ch, k_ln)
        worst = None
        for d, c in zip(chosen, cs):
            k = len(d.params)
            ev = (c.J_held - cand.J_held) / max(c.inflation, cand.inflation, 1.0) - k * k_ln
            if ev <= SCORE_MIN and (worst is None or ev < worst[0]):
                worst = (ev, d, c)
        if worst is None:
            break
        ev, d, c = worst
        summaries.append([{"name": d.name, "dropped": True, "evidence_on_top_of_the_others": float(ev)}])
        i = chosen.index(d)
        chosen = chosen[:i] + chosen[i + 1:]
        stack, x_chosen = _Stack(list(chosen)), np.asarray(c.x, float)
        cand, (res, outs) = c, rb[c.name]
    return cand, stack, summaries, (res, outs)


#: the least fidelity of the replayed inputs at a mode of the dynamics for the log to resolve it
#: (:func:`input_fidelity`).  Measured (relative_roll k_roll 1500, c_roll 10, the mode at 2.84 Hz;
#: ``ppg-sitl run`` of that overlay, the bundled autopilot flying 60 s, seed 2, one flight at every
#: rate), SERVO_OUTPUT_RAW / HIGHRES_IMU at: 4 / 10 Hz (the defaults; fidelity 0) and 4 / 50 Hz (0):
#: not found; 20 / 20 Hz (0.87): a wrong minimum; 16 / 16 (0.81), 50 / 10 (0.86), 20 / 10 (0.79):
#: k_roll 2.6-2.8 sigma low; 50 / 20 Hz (0.95): k_roll 1482 +- 29, c_roll 9.5 +- 1.6; 50 / 50 Hz
#: (0.98): 1483 +- 16, 10.0 +- 0.9 (seeds 1 and 4: 1494 +- 18, 1493 +- 19)
MODE_FIDELITY = 0.95


def input_fidelity(f_hz: float, hold_hz: float, input_hz: float) -> float:
    """Amplitude, relative to the flown one, of an input sinusoid at f_hz as the replay applies it:
    rebuilt by linear interpolation between input samples at input_hz (at worst midway between
    two: cos(pi f / input_hz)) and held constant hold_hz times a second (the rows, or with
    :attr:`~ppg_sitl.ident.logs.Log.inputs_fine` their parts; the held staircase's fundamental:
    sinc(f / hold_hz)); 0 at or beyond either Nyquist frequency (the samples cannot carry it)."""
    if f_hz <= 0.0:
        return 1.0
    if 2.0 * f_hz >= min(hold_hz, input_hz):
        return 0.0
    return float(np.sinc(f_hz / hold_hz) * math.cos(math.pi * f_hz / input_hz))


def _hold_hz(row_hz: float, input_hz: float) -> float:
    """How often a tlog's replay changes its input (ppg_sitl.ident.tlog: several inputs a row when
    the input samples are at least 1.5 times denser than the rows)."""
    from ppg_sitl.ident.tlog import SUBSAMPLE_MAX

    if not math.isfinite(input_hz) or input_hz < 1.5 * row_hz:
        return row_hz
    return row_hz * min(round(input_hz / row_hz), SUBSAMPLE_MAX)


#: the IMU rows must sample a mode at least this many times a period for the replay to compare it
IMU_SAMPLES_PER_MODE = 2.5


def _roll_mode_note(data: _Data, model, cands, show) -> str:
    """When the roll joint's mode lies beyond what the log's input samples or IMU rows resolve: a
    note naming the streams and the rate that would (empty otherwise).  In closed loop the
    autopilot's brake commands excite that mode, and commands between two input samples are not
    in the log, so a relative roll the log cannot resolve is no evidence of its absence."""
    c = next((c for c in cands if c.name == "relative_roll"), None)
    if c is None:
        return ""
    e, log, rp = fx.get("relative_roll"), data.log, data.reps[0]
    named = show is not None and "k_roll" in show.params
    if named:
        x = dict(zip(show.params, show.x))
        ks, cr = (float(x["k_roll"]),), float(x["c_roll"])
    else:
        ks, cr = e.TYPICAL_K, 0.0
    X, thrust = rp._trim(data.nominal)
    u = np.array([thrust, rp.U[0, 1], rp.U[0, 2]], float)
    try:
        f = [e.mode_hz(model, k, cr, X, u, rp.rho_env) for k in ks]
    except Exception:  # pragma: no cover - a singular linearisation: say nothing
        return ""
    fm = max(f)
    row_hz = 1.0 / log.dt if log.dt > 0 else math.inf
    sampled = getattr(log, "input_interval_s", 0.0) > 0  # (else the log has its inputs on every row)
    in_hz = 1.0 / log.input_interval_s if sampled else math.inf
    hold = row_hz * max(1, int(getattr(log, "input_sub", 1) or 1))
    fid = input_fidelity(fm, hold, in_hz)
    imu_ok = row_hz >= IMU_SAMPLES_PER_MODE * fm
    if fid >= MODE_FIDELITY and imu_ok:
        return ""
    src = getattr(log, "input_source", "") or "the input samples"
    imu = getattr(log, "imu_source", "") or "the log's rows"
    want = []
    rows = row_hz if imu_ok else float(math.ceil(IMU_SAMPLES_PER_MODE * fm))
    if not imu_ok:
        want.append(f"{imu} at {rows:.0f} Hz or more")
    if sampled:  # the input samples, the IMU rows as they are (or as just asked)
        need = next((r for r in range(1, 1001)
                     if input_fidelity(fm, _hold_hz(rows, r), r) >= MODE_FIDELITY), None)
        if need is not None and fid < MODE_FIDELITY:
            want.insert(0, f"{src} at {need} Hz or more")
    elif fid < MODE_FIDELITY:
        need = next((r for r in range(1, 1001) if input_fidelity(fm, r, math.inf) >= MODE_FIDELITY), 0)
        want = [f"{imu} (with the inputs) at {need} Hz or more"]
    mode = (f"{f[0]:.2g} Hz at the fitted k_roll {ks[0]:.4g} N m/rad" if named else
            f"{min(f):.2g}-{fm:.2g} Hz for k_roll {ks[0]:.4g}-{ks[-1]:.4g} N m/rad")
    have = (f"{src} at {in_hz:.3g} Hz and " if sampled else "") + f"{imu} at {row_hz:.3g} Hz"
    how = (" (SET_MESSAGE_INTERVAL; SERVO_OUTPUT_RAW at the control rate holds every command)"
           if src == "SERVO_OUTPUT_RAW" else "")
    head = ("named, but its values may be biased" if named else
            "not resolved by this log, so its absence is not shown")
    return (f"relative_roll: {head}: the roll joint's mode ({mode}) reaches the replay at "
            f"{fid:.2f} of its amplitude from {have} (closed-loop brake commands excite it; the "
            f"replay interpolates between input samples and holds each input until the next), "
            f"{MODE_FIDELITY:g} needed: {' and '.join(want)}{how} would resolve it")


def diagnose(model, log: Log, effects: list[str] | None = None, window_s: float = 30.0,
             max_iter: int = 12, progress: bool = False, sub: int = 1) -> Diagnosis:
    notes = list(log.notes)
    data = _Data(model, log, window_s, sub)
    present = data.channels
    res0 = data.residuals(data.nominal_out, data.nominal)
    J0_ch = data.cost_by_channel(res0, data.held)
    J0 = sum(J0_ch.values())
    n_held = int(sum(int(rp.mask[m].sum()) for rp, m in zip(data.reps, data.held)))
    effs = []
    for name in effects or list(fx.LIBRARY):
        e = fx.get(name)
        if getattr(e, "stochastic", False):
            continue
        if not e.visible(present):
            need = " or ".join("+".join(s) for s in e.needs)
            notes.append(f"{name}: not identifiable from the channels present (needs {need})")
            continue
        effs.append(e)
    problems = [_problem(e, model) for e in effs]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=max_iter + 1, desc="fitting", unit="it", leave=False)
    evaluate = _evaluate_factory(data, effs, data.train)
    first = [m & (np.arange(len(m)) < int(GRID_S / rp.dt)) for m, rp in zip(data.train, data.reps)]
    _global_stage(problems, effs, model, _evaluate_factory(data, effs, first), bar)
    fit_batch(problems, evaluate, max_iter=max_iter,
              progress=(lambda n: bar.update(1)) if bar is not None else None,
              inflation=stats.inflation)
    if bar is not None:
        bar.close()
    # judge on held-out data
    k_ln = math.log(max(n_held, 2))
    cands, res_by = _judge(data, model, effs, problems, J0_ch, k_ln)
    cands.sort(key=lambda c: -c.score)
    cause, separating, twin_names, combo = "none", "", [], None
    # (a candidate the log cannot resolve -- its lags below the input floor, its mode beyond what
    # the inputs pass -- is not named, and still stands in the way of one ranked below it: setting
    # it aside named mass_error's inertia scale, which acts through the same relative-yaw mode, on
    # two nominal bias-off run tlogs, seeds 1 and 3)
    best = cands[0] if cands and cands[0].strong else None
    if cands and not cands[0].strong and cands[0].score > SCORE_MIN:
        c = cands[0]
        why = [w for w, bad in (("no parameter is significant" + (" (its lags are below the log's input "
                                 "floor)" if c.unresolved else "") + (" (its mode is beyond what the log's "
                                 "inputs pass)" if c.unresolved_modes else ""), c.significance <= SIG_MIN),
                                ("the gain is not in its signature channels",
                                 c.signature_share < SIGNATURE_SHARE)) if bad]
        notes.append(f"best candidate {c.name}: not named, {' and '.join(why)}")
    for c in cands:  # a lag the data would show with denser input samples: say which would
        if c.unresolved and c.score > SCORE_MIN and c.signature_share >= SIGNATURE_SHARE:
            notes.append(f"{c.name}: {_floor_note(log, c.unresolved)}")
        if c.unresolved_modes and c.score > SCORE_MIN and c.signature_share >= SIGNATURE_SHARE:
            notes.append(_mode_note(log, c.unresolved_modes))
    if best is not None:
        # as good: the held-out cost difference is not significant (BIC scale, autocorrelation-corrected)
        twins = [c for c in cands if c is not best and c.score > SCORE_MIN
                 and (c.J_held - best.J_held) / max(c.inflation, best.inflation)
                 < SCORE_MIN + k_ln * (len(c.x) + len(best.x))]
        combo = None
        if twins:
            # two effects that are both present each explain part of the data: then one earns its
            # place on top of the other (forward selection), which look-alikes do not
            by_name = {e.name: e for e in effs}
            combo = _combine(data, model, effs, problems, best, by_name[best.name], res_by[best.name],
                             k_ln, max_iter, first)
            if not {c.name for c in twins} & {e.name for e in combo[1].effects}:
                combo = None
        if twins and combo is None:
            cause = "ambiguous"
            twin_names = [best.name] + [c.name for c in twins]
            names = ", ".join([best.name] + [c.name for c in twins])
            by_name = {e.name: e for e in effs}
            sep = [_separating_channel(data, best, c, by_name) for c in twins]
            sep = [s for s in sep if s]
            if sep:
                separating = (f"{names} explain the held-out data equally well with the channels present; "
                              f"the channel {sep[0]} would separate them")
            else:
                separating = (f"{names} explain the held-out data equally well; no channel of the log "
                              "format separates them with these inputs: a richer excitation would")
            notes.append(separating)
        else:
            cause = best.name
    elif J0 > n_held * 1.5 and cands and cands[0].score > SCORE_MIN:
        notes.append(f"a discrepancy remains (held-out cost {J0 / max(n_held, 1):.3g} per sample, 1 for noise) "
                     f"that no effect explains with strong evidence (best: {cands[0].name})")
    elif J0 > n_held * 1.5:
        notes.append(f"a discrepancy remains (held-out cost {J0 / max(n_held, 1):.3g} per sample, 1 for "
                     "noise) that no effect of the library explains")
    turb = None
    want_turb = effects is None or "turbulence" in effects
    if best is None and want_turb and J0 > TURB_EXCESS * n_held:
        turb = _turbulence(data, res0, J0 - n_held)
        if turb is not None:
            cands.insert(0, turb)
            own = model.vehicle.extensions.turbulence_sigma_m_s  # (the replay leaves its gusts out)
            if turb.strong and own > 0.0 and abs(turb.x[0] - own) <= TURB_Z_OWN * turb.sigma[0]:
                turb.strong, turb.score = False, 0.0
                notes = [n for n in notes if not n.startswith(("best candidate", "a discrepancy remains"))]
                notes.append(f"the residual's gusts (sigma {turb.x[0]:.3g} +- {turb.sigma[0]:.2g} m/s) are "
                             f"the vehicle's own turbulence ({own:.3g} m/s in its extensions)")
            if turb.strong:
                cause = "turbulence"
                notes = [n for n in notes if not n.startswith(("best candidate", "a discrepancy remains"))]
                notes.append("turbulence is judged statistically: the residual variance per channel matches "
                             "that of a random gust field (a random field cannot be replayed sample by sample)")
    show, show_effect, causes, stage2 = None, None, [], []
    if cause not in ("none", "ambiguous", "turbulence") and best is not None:
        by_name = {e.name: e for e in effs}
        if combo is None:
            combo = _combine(data, model, effs, problems, best, by_name[best.name], res_by[best.name],
                             k_ln, max_iter, first)
        show, show_effect, stage2, more = combo
        res_by[show.name] = more
        causes = [e.name for e in show_effect.effects]
        cause = causes[0]  # (the backward check may have dropped the first named)
        if len(causes) > 1:
            notes.append(f"combined causes: {' + '.join(causes)} (each added effect earned its place on "
                         "the held-out data on top of those before it; fitted jointly)")
    if effects is None or "relative_roll" in effects:
        roll_note = _roll_mode_note(data, model, cands, show)
        if roll_note:
            notes.append(roll_note)
    stats_before = _series_stats(data, res0, data.held)
    stats_after, gain, params = {}, {}, {}
    series = {"t": [rp.t for rp in data.reps], "Y": [rp.Y for rp in data.reps], "channels": present,
              "nominal": _plot_predictions(data, data.nominal_out, data.nominal, res0),
              "held": data.held}
    if show is not None:
        res1, outs1 = res_by[show.name]
        stats_after = _series_stats(data, res1, data.held)
        series["extended"] = _plot_predictions(data, outs1, _variant(data, show_effect, show.x), res1)
        for ch in present:
            b, a = stats_before.get(ch, {}), stats_after.get(ch, {})
            if not b:
                continue
            j = present.index(ch)
            s2 = float(np.mean([rp.sigma[j] for rp in data.reps])) ** 2
            den = b["rms"] ** 2 - s2
            frac = (b["rms"] ** 2 - a["rms"] ** 2) / den if den > 0 else 0.0
            gain[ch] = {"rms_before": b["rms"], "rms_after": a["rms"],
                        "fraction_explained": float(np.clip(frac, -1.0, 1.0)),
                        "theil_before": b["theil"]["U"], "theil_after": a["theil"]["U"],
                        "whiteness_p_before": b["whiteness_p"], "whiteness_p_after": a["whiteness_p"]}
        params = {p: {"value": float(v), "sigma": float(s)} for p, v, s in zip(show.params, show.x, show.sigma)}
    if cause == "turbulence":
        params = {p: {"value": float(v), "sigma": float(sg)} for p, v, sg in zip(turb.params, turb.x, turb.sigma)}
    if cause == "turbulence":
        causes = ["turbulence"]
    return Diagnosis(cause, cands, params, gain, stats_before, stats_after, notes, J0, n_held,
                     separating=separating, best=show, series=series, twins=twin_names,
                     causes=causes, stage2=stage2)
