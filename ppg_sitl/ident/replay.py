"""Replay a logged segment through model variants and compare in the measured channels.

Output error: each variant starts from an initial condition estimated from the log
(the variant's own steady glide at the logged initial inputs, turned to the measured
heading and placed at the measured position, with the wind added to the inertial
velocity) and is then driven open loop by the logged inputs.  Open loop, heading and
position drift without bound, so the replay runs in shooting windows
(``window_s``): at the start of every window after the first, each variant's heading
and position are re-anchored on the measured ones (its other states carry on).  All
variants are stepped together in the compiled batch replay.
"""

from __future__ import annotations

import copy
import math
import warnings

import numpy as np

from ppg_sitl.analysis.trim import TrimError, trim_glide
from ppg_sitl.ident.effects import (
    XP_MOTOR_STATIC,
    XP_MOTOR_V0,
    XP_THR_ANGLE,
    XP_THR_OFFSET,
    Variant,
)
from ppg_sitl.ident.logs import CHANNELS, Log
from ppg_sitl.model import packing as pk
from ppg_sitl.model.dynamics import IPSPC, ITHPC
from ppg_sitl.model.frames import C_bn, T_pc
from ppg_sitl.model.payload import payload_kinematics

#: kernel output column of each log channel (baro_alt_m is derived from down)
KCOL = {"gyro_x": 0, "gyro_y": 1, "gyro_z": 2, "acc_x": 3, "acc_y": 4, "acc_z": 5,
        "roll": 6, "pitch": 7, "yaw": 8, "north_m": 9, "east_m": 10, "down_m": 11,
        "vn": 12, "ve": 13, "vd": 14, "airspeed": 15, "baro_alt_m": 11}
ANGLES = ("roll", "pitch", "yaw")
#: channels re-anchored at every shooting window: compared after their window's mean offset
MAX_STEP_S = 0.0101
#: the measured initial velocity replaces the equilibrium one beyond this many standard errors
IC_GATE = 4.0
#: the re-anchoring at a window's start averages the errors over this much of the previous window
ANCHOR_S = 2.0
ANCHORED = ("yaw", "north_m", "east_m", "down_m", "baro_alt_m")
#: floor of each channel's noise estimate (quantisation, e.g. MAVLink's cm/s)
NOISE_FLOOR = {"gyro": 2e-4, "acc": 2e-3, "roll": 5e-4, "pitch": 5e-4, "yaw": 5e-4, "north_m": 0.02,
               "east_m": 0.02, "down_m": 0.02, "vn": 0.01, "ve": 0.01, "vd": 0.01, "airspeed": 0.01,
               "baro_alt_m": 0.02}


def _floor(ch: str) -> float:
    return NOISE_FLOOR.get(ch, NOISE_FLOOR.get(ch[:3] if ch[:3] in ("acc",) else ch[:4], 1e-3))


def noise_sigma(y: np.ndarray, ch: str) -> float:
    """White-noise level of a channel from its second differences (robust, MAD)."""
    v = y[np.isfinite(y)]
    if len(v) < 8:
        return _floor(ch)
    d2 = v[2:] - 2.0 * v[1:-1] + v[:-2]
    if ch == "yaw":
        d2 = (d2 + math.pi) % (2 * math.pi) - math.pi
    s = 1.4826 * float(np.median(np.abs(d2 - np.median(d2)))) / math.sqrt(6.0)
    return max(s, _floor(ch))


def wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Replay:
    """One gap-free segment of a log, ready to be replayed by many variants."""

    def __init__(self, model, log: Log, window_s: float = 30.0, sub: int = 1):
        from ppg_sitl.ident import kernel  # compiled on first use

        self._k = kernel
        self.model = model
        self.log = log
        self.t = log.t
        self.n = len(log.t)
        self.dt = float(log.dt) if log.dt > 0 else float(np.median(np.diff(log.t)))
        self.U = np.ascontiguousarray(log.inputs, dtype=float)
        # inputs finer than the rows (a tlog's servo reports denser than its IMU): `every` input
        # samples per row, each held over its part of the row (one input per row held over the
        # whole row passes a 2.8 Hz mode at 0.87 of its amplitude at 10 Hz rows)
        fine = getattr(log, "inputs_fine", None)
        k = int(getattr(log, "input_sub", 1) or 1)
        if fine is None or k < 2 or len(fine) != k * self.n:
            fine, k = self.U, 1
        self.every = k
        self.U_in = np.ascontiguousarray(fine, dtype=float)
        # RK4 steps of at most MAX_STEP_S (stable and accurate on the model's -121 1/s mode), a
        # whole number of them per input sample
        self.sub = max(1, int(sub), int(math.ceil(self.dt / MAX_STEP_S - 1e-6)))
        self.sub = k * int(math.ceil(self.sub / k))
        self.h = self.dt / self.sub
        self.channels = [c for c in CHANNELS if c in log.channels and np.isfinite(log.channels[c]).any()]
        self.Y = np.column_stack([log.channels[c] for c in self.channels])
        self.mask = np.isfinite(self.Y)
        stated = getattr(log, "noise", {})  # the log's own accuracy (tlog filter outputs)
        self.sigma = np.array([max(noise_sigma(log.channels[c], c), stated.get(c, 0.0))
                               for c in self.channels])
        w = max(1, int(round(window_s / self.dt)))
        self.windows = [(a, min(a + w, self.n)) for a in range(0, self.n, w)]
        if len(self.windows) > 1 and self.windows[-1][1] - self.windows[-1][0] < w // 3:
            a, _ = self.windows.pop()
            self.windows[-1] = (self.windows[-1][0], self.n)
        self.rho_env = model.env(log.alt0_m)
        self._trim_cache: dict = {}
        self.dX0 = None  #: fitted deviation of the initial state from the trim (fit_initial)

    # --- initial condition ----------------------------------------------------------
    def _measured(self, ch, i, span=50):
        if ch not in self.log.channels:
            return None
        v = self.log.channels[ch]
        for j in range(i, min(i + span, self.n)):
            if math.isfinite(v[j]):
                return float(v[j])
        return None

    def _initial_velocity(self, span_s: float = 2.0):
        """(payload ground velocity NED at the first row, its standard error) from straight lines
        through the first span_s of vn, ve, vd; None without all three."""
        if "ic_v" in self._trim_cache:
            return self._trim_cache["ic_v"]
        out = None
        m = min(self.n, max(3, int(round(span_s / self.dt))))
        vals, ses = [], []
        for ch in ("vn", "ve", "vd"):
            y = self.log.channels.get(ch)
            if y is None:
                break
            ok = np.isfinite(y[:m])
            if ok.sum() < 3:
                break
            tt, yy = self.t[:m][ok] - self.t[0], y[:m][ok]
            A = np.column_stack([np.ones_like(tt), tt])
            coef, *_ = np.linalg.lstsq(A, yy, rcond=None)
            dof = max(1, len(yy) - 2)
            s2 = max(float(np.sum((yy - A @ coef) ** 2)) / dof, _floor(ch) ** 2)
            cov = s2 * np.linalg.inv(A.T @ A)
            vals.append(coef[0])
            ses.append(math.sqrt(cov[0, 0]))
        else:
            out = (np.array(vals), float(np.linalg.norm(ses)))
        self._trim_cache["ic_v"] = out
        return out

    def _initial_yaw(self, span_s: float = 1.0):
        """Measured yaw at the first row: a straight line through the first span_s of samples
        (unwrapped), so neither noise nor a steady turn biases it."""
        y = self.log.channels.get("yaw")
        if y is None:
            return None
        m = min(self.n, max(3, int(round(span_s / self.dt))))
        t, v = self.t[:m], y[:m]
        ok = np.isfinite(v)
        if ok.sum() < 3:
            return self._measured("yaw", 0)
        a, b = np.polyfit(t[ok] - t[0], np.unwrap(v[ok]), 1)
        return float(wrap(b))

    def _trim(self, v: Variant):
        key = (v.P.tobytes(), v.xp[XP_THR_OFFSET], v.xp[XP_THR_ANGLE])
        if key in self._trim_cache:
            return self._trim_cache[key]
        m = copy.copy(self.model)
        m.P = v.P.copy()
        m.extra = np.zeros(12)
        brake = float(np.clip(0.5 * (self.U[0, 1] + self.U[0, 2]), 0.0, 1.0))
        F = float(self.U[0, 0])
        X = None
        for _ in range(3 if (self.log.throttle or v.xp[XP_THR_OFFSET] or v.xp[XP_THR_ANGLE]) else 1):
            thrust = F
            if self.log.throttle:
                V = 10.0 if X is None else float(np.linalg.norm(X[0:3]))
                thrust = 0.0
                if F > 0:
                    thrust = (v.xp[XP_MOTOR_STATIC] * F * F * max(0.0, 1.0 - V / (F * v.xp[XP_MOTOR_V0]))
                              * self.rho_env[0] / pk.RHO0)
            try:
                tr = trim_glide(m, brake=brake, thrust_N=thrust, alt_msl_m=self.log.alt0_m,
                                guess=self._guess(brake, thrust))
            except TrimError:
                tr = trim_glide(self.model, brake=brake, thrust_N=thrust, alt_msl_m=self.log.alt0_m)
            X = tr.X.copy()
            if thrust and (v.xp[XP_THR_OFFSET] or v.xp[XP_THR_ANGLE]):
                a = v.xp[XP_THR_ANGLE]
                T = T_pc(X[ITHPC], X[IPSPC])
                m.extra = np.zeros(12)
                m.extra[6:9] = T @ np.array([thrust * (math.cos(a) - 1.0), 0.0, -thrust * math.sin(a)])
                m.extra[10] = v.xp[XP_THR_OFFSET] * thrust * math.cos(a)
        self._trim_cache[key] = (X, thrust)
        return X, thrust

    def _guess(self, brake, thrust):
        """(V, alpha, theta_c, theta_pc) of the nominal trim: the start of every variant's trim."""
        key = ("guess", brake, thrust)
        if key not in self._trim_cache:
            try:
                X = trim_glide(self.model, brake=brake, thrust_N=thrust, alt_msl_m=self.log.alt0_m).X
                self._trim_cache[key] = (float(np.linalg.norm(X[0:3])), math.atan2(X[2], X[0]),
                                         float(X[11]), float(X[8]))
            except TrimError:
                self._trim_cache[key] = (9.5, 0.26, 0.06, -0.08)
        return self._trim_cache[key]

    def initial_state(self, v: Variant, dX=None):
        """Initial (state, actuators) of a variant; ``dX`` (or the segment's fitted :attr:`dX0`)
        is a deviation of the first 12 states from the variant's trim (see :func:`fit_initial`)."""
        X, thrust = self._trim(v)
        X = X.copy()
        dX = self.dX0 if dX is None else dX
        if dX is not None:
            X[0:12] += dX
        yaw = self._initial_yaw()
        if yaw is None:
            vn, ve = self._measured("vn", 0), self._measured("ve", 0)
            yaw = math.atan2(ve, vn) if vn is not None and ve is not None else 0.0
        l_c, l_p = v.P[pk.L_C], v.P[pk.L_P]
        X[12] = 0.0
        yaw_p0 = _payload_yaw(X, l_c, l_p)
        X[12] = wrap(yaw - yaw_p0)
        C = C_bn(X[10], X[11], X[12])
        v_air_ned = C.T @ X[0:3]
        X[0:3] = X[0:3] + C @ v.wind  # (a fitted deviation is air-relative: see fit_initial)
        meas = self._initial_velocity() if dX is None else None
        if meas is not None:
            # a log need not start in equilibrium with the wind (a simulator started from a
            # still-air trim, a gust): where the measured ground velocity is far from this
            # variant's (beyond its standard error) it sets the initial inertial velocity
            v0, se = meas
            r_kin = payload_kinematics(X, l_c, l_p)
            dv = r_kin[1] - C.T @ X[0:3]         # payload minus canopy velocity, NED
            eq = v_air_ned + v.wind + dv         # this variant's equilibrium payload velocity
            d = float(np.linalg.norm(v0 - eq))
            K = 1.0 - math.exp(-0.5 * (d / (IC_GATE * se)) ** 2)
            X[0:3] = C @ (v_air_ned + v.wind + K * (v0 - eq))
        r_ned = payload_kinematics(X, l_c, l_p)[0]
        pos = [self._measured(c, 0) for c in ("north_m", "east_m", "down_m")]
        X[13:16] = [(p if p is not None else 0.0) - r for p, r in zip(pos, r_ned)]
        act = np.array([self.U[0, 1], self.U[0, 2], self.U[0, 0]], float)
        if not self.log.throttle:
            act[2] = thrust
        return X, act

    # --- replay ---------------------------------------------------------------------
    def run(self, variants: list[Variant], stop: int | None = None,
            dX: list | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Kernel outputs (N, n, 16) of each variant along the segment (NaN from row ``stop`` on,
        if given), and ok (N,); ``dX``: each variant's initial deviation (default :attr:`dX0`)."""
        N = len(variants)
        X = np.zeros((N, 18))  # 16: 8-DOF; 18: 9-DOF relative-roll variants (v.roll set)
        ACT = np.empty((N, 3))
        for i, v in enumerate(variants):
            X[i, :16], ACT[i] = self.initial_state(v, None if dX is None else dX[i])
        i9 = np.array([i for i, v in enumerate(variants) if v.roll is not None], int)
        i8 = np.array([i for i, v in enumerate(variants) if v.roll is None], int)
        ENV = np.tile(self.rho_env, (N, 1))
        for i, v in enumerate(variants):
            ENV[i, 1:4] = v.wind
        PP = np.ascontiguousarray([v.P for v in variants])
        if len(i9):
            from ppg_sitl.ident import kernel9
            from ppg_sitl.model.dynamics9 import pack9

            PP9 = np.ascontiguousarray([pack9(variants[i].P, *variants[i].roll) for i in i9])
        XP = np.ascontiguousarray([v.xp for v in variants])
        gust = getattr(self, "gust", None)
        G = gust if gust is not None else np.zeros((self.n, 3))
        k = self.every
        if k > 1:  # (the gust history on the input samples: linear between the rows)
            tf = np.arange(self.n * k) / k
            G = np.column_stack([np.interp(tf, np.arange(self.n), G[:, j]) for j in range(3)])
        out = np.full((N, self.n, 16), np.nan)
        ok = np.ones(N, bool)
        stop = self.n if stop is None else int(stop)
        for wi, (a, b) in enumerate(self.windows):
            if a >= stop:
                break
            b = min(b, stop)
            if wi > 0:
                self._reanchor(X, out, variants, a)
            for idx, k9 in ((i8, False), (i9, True)):
                if not len(idx):
                    continue
                Xs = np.ascontiguousarray(X[idx] if k9 else X[idx, :16])
                As = np.ascontiguousarray(ACT[idx])
                args = (Xs, As, self.U_in[a * k:b * k], bool(self.log.throttle),
                        np.ascontiguousarray(ENV[idx]), np.ascontiguousarray(G[a * k:b * k]),
                        PP9 if k9 else np.ascontiguousarray(PP[idx]),
                        np.ascontiguousarray(XP[idx]), self.h, self.sub // k)
                if k9:
                    o, good = kernel9.replay_batch9(*args, k)
                else:
                    o, good = self._k.replay_batch(*args, False, k)
                X[idx, :Xs.shape[1]] = Xs
                ACT[idx] = As
                out[idx, a:b] = o
                ok[idx] &= good
        return out, ok

    def _reanchor(self, X, out, variants, i):
        """Turn and move each variant by its mean heading and position error over the last
        ANCHOR_S before row i (averaged: a single noisy sample would bias the replay)."""
        a = max(0, i - int(round(ANCHOR_S / self.dt)))
        errs = {}
        for ch in ("yaw", "north_m", "east_m", "down_m"):
            y = self.log.channels.get(ch)
            if y is None or not np.isfinite(y[a:i]).any():
                continue
            e = y[a:i][None, :] - out[:, a:i, KCOL[ch]]
            if ch == "yaw":
                e = wrap(e)
            ok = np.isfinite(y[a:i])
            with warnings.catch_warnings():  # a variant that left the domain has no error: NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                errs[ch] = np.nanmean(e[:, ok], axis=1)
        for c, v in enumerate(variants):
            if not np.all(np.isfinite(X[c])):
                continue
            if "yaw" in errs and np.isfinite(errs["yaw"][c]):
                d = float(errs["yaw"][c])
                # turn heading and air-relative velocity about down by d; the wind stays
                v_ned = C_bn(X[c, 10], X[c, 11], X[c, 12]).T @ X[c, 0:3]
                air = v_ned - v.wind
                cd, sd = math.cos(d), math.sin(d)
                air = np.array([cd * air[0] - sd * air[1], sd * air[0] + cd * air[1], air[2]])
                X[c, 12] = wrap(X[c, 12] + d)
                X[c, 0:3] = C_bn(X[c, 10], X[c, 11], X[c, 12]) @ (air + v.wind)
            for j, ch in enumerate(("north_m", "east_m", "down_m")):
                if ch in errs and np.isfinite(errs[ch][c]):
                    X[c, 13 + j] += float(errs[ch][c])

    # --- comparison -----------------------------------------------------------------
    def predict(self, out_c: np.ndarray, v: Variant) -> np.ndarray:
        """Predicted (n, C) in the log's channels from one variant's kernel outputs."""
        g = out_c[:, 0:3] @ v.imu_rot.T + v.gyro_bias
        f = out_c[:, 3:6] @ v.imu_rot.T + v.acc_bias
        cols = []
        for ch in self.channels:
            j = KCOL[ch]
            if j < 3:
                cols.append(g[:, j])
            elif j < 6:
                cols.append(f[:, j - 3])
            elif ch == "baro_alt_m":
                cols.append(self._baro(out_c[:, 11]))
            else:
                cols.append(out_c[:, j])
        return np.column_stack(cols)

    def _baro(self, down):
        y = self.log.channels["baro_alt_m"]
        pred = np.empty(self.n)
        for a, b in self.windows:
            seg = y[a:b]
            idx = np.nonzero(np.isfinite(seg))[0]
            i0 = idx[0] if len(idx) else 0
            off = (seg[i0] if len(idx) else 0.0) + down[a + i0]
            pred[a:b] = off - down[a:b]
        return pred

    def residual(self, pred: np.ndarray) -> np.ndarray:
        """(n, C) measured minus predicted, NaN where unmeasured; angles wrapped."""
        r = self.Y - pred
        for j, ch in enumerate(self.channels):
            if ch in ANGLES:
                r[:, j] = wrap(r[:, j])
            if ch in ANCHORED:
                # the window's anchor (one noisy sample) is a nuisance offset: estimate it
                for a, b in self.windows:
                    seg = r[a:b, j]
                    ok = np.isfinite(seg)
                    if ok.any():
                        seg[ok] -= seg[ok].mean()
        return r


def _payload_yaw(X, l_c, l_p) -> float:
    C_pn = payload_kinematics(X, l_c, l_p)[2]
    return math.atan2(C_pn[0, 1], C_pn[0, 0])


#: initial-state deviations fitted for a segment that starts mid-flight (after a gap): V_c (3),
#: omega_c (3), q_pc, r_pc, theta_pc, psi_pc, phi_c, theta_c; their typical scales
IC_SCALE = np.array([1.0, 1.0, 1.0, 0.2, 0.2, 0.2, 0.3, 0.5, 0.1, 0.2, 0.2, 0.1])
IC_FIT_S = 8.0


def fit_initial(rp: Replay, variant: Variant, weighted, max_iter: int = 8) -> np.ndarray:
    """Fit the segment's initial deviation from the trim with the nominal model on its first
    IC_FIT_S (``weighted(rp, out) -> residual vector`` on those rows, in channels a steady wind
    does not change: IMU and attitude, so the deviation is air-relative); stored in ``rp.dX0``."""
    from ppg_sitl.ident.fit import Problem, fit_batch

    stop = min(rp.n, int(round(IC_FIT_S / rp.dt)))
    p = Problem("initial", np.zeros(12), -10 * IC_SCALE, 10 * IC_SCALE, 1e-4 * IC_SCALE, np.zeros(12),
                IC_SCALE)

    def evaluate(points):
        out, _ = rp.run([variant] * len(points), stop=stop, dX=[x for _, x in points])
        return [weighted(rp, o, stop) for o in out]

    fit_batch([p], evaluate, max_iter=max_iter)
    rp.dX0 = p.x
    return p.x
