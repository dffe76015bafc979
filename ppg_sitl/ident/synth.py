"""Measured-looking data from the model with one hidden effect: ``ppg-sitl synth``.

The vehicle flies open loop from its steady glide (heading north, 1000 m MSL)
through the paper's manoeuvres (:data:`ppg_sitl.analysis.openloop.MANEUVERS`) or
``rich``, a 40 s cycle of brake doublets, collective pulses, thrust steps and
turns both ways that excites every effect of the library.  The truth is the
compiled replay at 400 Hz; the log is sampled at 100 Hz with sensor noise:
IMU, attitude, airspeed and baro on every row, GPS position and velocity at
5 Hz (other rows empty).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ppg_sitl.analysis.openloop import MANEUVERS, maneuver_inputs
from ppg_sitl.ident import effects as fx
from ppg_sitl.ident.logs import Log, split_segments
from ppg_sitl.ident.replay import KCOL, Replay

RATE_HZ = 100.0
GPS_HZ = 5.0
ALT0_M = 1000.0
NOISE_LEVELS = {"low": 0.3, "default": 1.0, "high": 3.0}
#: 1-sigma white noise per channel at the default level
NOISE = {"gyro": 0.002, "acc": 0.05, "roll": 0.003, "pitch": 0.003, "yaw": 0.005, "north_m": 0.5,
         "east_m": 0.5, "down_m": 0.8, "vn": 0.1, "ve": 0.1, "vd": 0.1, "airspeed": 0.1,
         "baro_alt_m": 0.3}
GPS_CHANNELS = ("north_m", "east_m", "down_m", "vn", "ve", "vd")
ALL_MANOEUVRES = dict(MANEUVERS, rich="40 s cycle: brake doublets, pulses, thrust steps, turns both ways")


def rich_inputs(t: float) -> tuple[float, float, float]:
    """(thrust_N, delta_left, delta_right) of the ``rich`` excitation at time t."""
    c = t % 40.0
    if t < 2.0:
        return 0.0, 0.0, 0.0
    if c < 2.0:
        return 0.0, 0.0, 0.0
    if c < 4.0:
        return 0.0, 0.0, 0.1
    if c < 6.0:
        return 0.0, 0.1, 0.0
    if 9.0 <= c < 10.0:
        return 0.0, 0.15, 0.15
    if 12.0 <= c < 17.0:
        return 200.0, 0.0, 0.0
    if 19.0 <= c < 19.5:
        return 0.0, 0.0, 0.15
    if 21.0 <= c < 21.5:
        return 0.0, 0.15, 0.0
    if 23.0 <= c < 30.0:
        return 300.0, 0.0, 0.08
    if 32.0 <= c < 38.0:
        return 0.0, 0.08, 0.0
    return 0.0, 0.0, 0.0


def manoeuvre_inputs(name: str, t: np.ndarray) -> np.ndarray:
    if name not in ALL_MANOEUVRES:
        raise ValueError(f"unknown manoeuvre {name!r} (known: {', '.join(ALL_MANOEUVRES)})")
    f = rich_inputs if name == "rich" else (lambda x: maneuver_inputs(name, x))
    return np.array([f(float(x)) for x in t])


def gust_history(n: int, dt: float, sigma: float, length: float, rng, airspeed: float = 10.0):
    """First-order (Dryden-like) gusts on each NED axis: sigma, time constant length / airspeed."""
    g = np.zeros((n, 3))
    if sigma <= 0:
        return g
    a = math.exp(-dt * airspeed / length)
    b = sigma * math.sqrt(1.0 - a * a)
    x = rng.standard_normal(3) * sigma
    z = rng.standard_normal((n, 3))
    for i in range(n):
        g[i] = x
        x = a * x + b * z[i]
    return g


@dataclass
class Synth:
    log: Log
    effect: str                #: the hidden effect, or their names joined by "+"
    truth: dict[str, float]    #: every hidden parameter (the library's names are unique)
    clean: np.ndarray  #: noise-free channels (n, C) in log.channels order
    effects: tuple = ()        #: the hidden effects' names


def synthesize(model, hide="none", values: dict | None = None, manoeuvre: str = "rich",
               duration_s: float = 120.0, noise: str = "default", seed: int = 0) -> Synth:
    """A log of the model with the effect ``hide`` (or "none") at the given parameter values;
    ``hide`` may also be a list of (effect, values) pairs (:func:`effects.parse_hides`): all of
    them hidden together (``values`` then unused)."""
    if noise not in NOISE_LEVELS:
        raise ValueError(f"unknown noise level {noise!r} (known: {', '.join(NOISE_LEVELS)})")
    if not (duration_s > 2.0 * 2):
        raise ValueError("duration must be > 4 s")
    rng = np.random.default_rng(seed)
    values = dict(values or {})
    v = fx.nominal_variant(model)
    truth: dict[str, float] = {}
    gust = None
    n = int(round(duration_s * RATE_HZ)) + 1
    t = np.arange(n) / RATE_HZ
    U = manoeuvre_inputs(manoeuvre, t)
    pairs = [(hide, values)] if isinstance(hide, str) else [(h, dict(vv or {})) for h, vv in hide]
    pairs = [(h, vv) for h, vv in pairs if h != "none" or vv]
    for h, vv in pairs:
        if h == "none":
            raise ValueError("--hide none takes no parameters")
        e = fx.get(h)
        x = fx.values_of(e, model, vv)
        truth.update(zip(e.params, map(float, x)))
        e.apply(v, x)
        if h == "turbulence":
            gust = gust_history(n, 1.0 / RATE_HZ, 1.0, truth["length_m"], rng)
    hide = "+".join(h for h, _ in pairs) or "none"
    chans = {c: np.zeros(n) for c in ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z", "roll",
                                      "pitch", "yaw", "north_m", "east_m", "down_m", "vn", "ve", "vd",
                                      "airspeed", "baro_alt_m")}
    # the truth starts from the glide trim: the replay gets no measured attitude or velocity
    imu0 = {c: np.zeros(n) for c in ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z")}
    log = Log(t, U, False, imu0, [(0, n)], "synth", [], 0.0, 1.0 / RATE_HZ, ALT0_M)
    rp = Replay(model, log, window_s=duration_s + 1.0, sub=4)
    rp.gust = gust
    out, ok = rp.run([v])
    if not ok[0]:
        raise RuntimeError(f"the model with {hide} {truth} left its domain: try smaller values")
    o = out[0]
    g = o[:, 0:3] @ v.imu_rot.T + v.gyro_bias
    f = o[:, 3:6] @ v.imu_rot.T + v.acc_bias
    lev = NOISE_LEVELS[noise]
    clean = {}
    for ch in chans:
        j = KCOL[ch]
        if j < 3:
            y = g[:, j]
        elif j < 6:
            y = f[:, j - 3]
        elif ch == "baro_alt_m":
            y = ALT0_M - o[:, 11]
        else:
            y = o[:, j].copy()
        clean[ch] = y
    every = int(round(RATE_HZ / GPS_HZ))
    for ch, y in clean.items():
        key = ch if ch in NOISE else ch[:4] if ch.startswith("gyro") else ch[:3]
        s = NOISE[key] * lev
        z = y + s * rng.standard_normal(n)
        if ch == "yaw":
            z = (z + math.pi) % (2 * math.pi) - math.pi
        if ch in GPS_CHANNELS:
            m = np.full(n, np.nan)
            m[::every] = z[::every]
            z = m
        chans[ch] = z
    log.channels = chans
    log.segments, log.notes, _ = split_segments(t, "synth")
    log.source = f"synth:{hide}"
    return Synth(log, hide, truth, np.column_stack([clean[c] for c in chans]),
                 tuple(h for h, _ in pairs))
