"""Flight logs for the diagnosis: the CSV format, MAVLink tlogs, validation and segments.

CSV header (names kept as documented; order free)::

    time_s, brake_left, brake_right, thrust_N | throttle,
    gyro_x, gyro_y, gyro_z (rad/s, payload FRD), acc_x, acc_y, acc_z (specific force, m/s^2)
    optional: roll, pitch, yaw (payload, rad); north_m, east_m, down_m; vn, ve, vd (m/s,
    ground-relative NED); airspeed (m/s); baro_alt_m

Brake deflections are in the model's unit (line pull / chord); ``throttle`` (0..1) goes
through the vehicle's motor model, ``thrust_N`` is applied as is.  An optional column may
be empty on rows where its sensor had no sample (GPS at 5 Hz beside a 100 Hz IMU); the
inputs and the IMU need a value on every row.

A bad log raises :class:`LogError` with one message naming the problem and the line (CSV)
or message (tlog).  A gap in time splits the log into :attr:`Log.segments`; nothing is
interpolated across it.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

INPUTS = ("brake_left", "brake_right")
THRUST_COLUMNS = ("thrust_N", "throttle")
IMU = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z")
OPTIONAL = ("roll", "pitch", "yaw", "north_m", "east_m", "down_m", "vn", "ve", "vd", "airspeed",
            "baro_alt_m")
CHANNELS = IMU + OPTIONAL
REQUIRED = ("time_s",) + INPUTS + IMU

#: `ppg-sitl simulate` output columns -> log columns
SIMULATE_NAMES = {"t": "time_s", "thrust_N": "thrust_N", "delta_left": "brake_left",
                  "delta_right": "brake_right", "gyro_x_p": "gyro_x", "gyro_y_p": "gyro_y",
                  "gyro_z_p": "gyro_z", "acc_x_p": "acc_x", "acc_y_p": "acc_y", "acc_z_p": "acc_z",
                  "phi_p": "roll", "theta_p": "pitch", "psi_p": "yaw"}
#: a step in time longer than this many median sample intervals (and 0.2 s) is a gap
GAP_FACTOR = 5.0
GAP_MIN_S = 0.2
#: segments shorter than this are dropped (too short to replay)
MIN_SEGMENT_S = 2.0


class LogError(ValueError):
    """A log that cannot be used: the message names the problem and where."""


@dataclass
class Log:
    """A validated log: a common time base, the inputs and the measured channels (NaN: none)."""

    t: np.ndarray                      #: (n,) s, increasing
    inputs: np.ndarray                 #: (n, 3) [thrust_N or throttle, brake_left, brake_right]
    #: (set after construction; whole-log rows, :meth:`slice` leaves it out) a second, as plausible
    #: reconstruction of inputs rebuilt from samples sparser than the rows (a tlog: the nearest
    #: SERVO_OUTPUT_RAW report where ``inputs`` interpolates): the diagnosis's measure of what the
    #: samples leave unknown.  Against 50 Hz reports of one flight, the nearest-minus-linear RMS is
    #: the linear one's own error within 30 % (right brake 12.7 / 13.3 us, throttle 8.7 / 6.2 us)
    inputs_alt = None
    throttle: bool                     #: inputs[:, 0] is a throttle (0..1) rather than thrust (N)
    channels: dict[str, np.ndarray]    #: name -> (n,), NaN where that sensor had no sample
    segments: list[tuple[int, int]]    #: [start, stop) row ranges without gaps
    source: str = "<log>"
    notes: list[str] = field(default_factory=list)
    brake_rate: float = 0.0            #: servo slew rate when the inputs are commands (tlog), 1/s
    dt: float = 0.0                    #: median sample interval, s
    alt0_m: float = 1000.0             #: altitude MSL at the start (air density), m
    #: stated noise per channel from the log's own accuracy reports (tlog filter outputs): the
    #: replay's noise sigma is at least this (a filter's slow errors are not white, so the
    #: second-difference estimate alone understates them)
    noise: dict[str, float] = field(default_factory=dict)
    #: median interval of the input samples the rows were rebuilt from (a tlog: SERVO_OUTPUT_RAW's
    #: reports), s; 0: the log has its inputs on every row.  A lag shorter than this is not
    #: resolved by the log (see :meth:`input_floor_s`)
    input_interval_s: float = 0.0
    #: what the inputs were rebuilt from (named in the diagnosis's notes), e.g. "SERVO_OUTPUT_RAW"
    input_source: str = ""
    #: (n x input_sub, 3) inputs finer than the rows, or None: input_sub samples per row, each
    #: held over its 1/input_sub of the row (a tlog whose servo reports are denser than its IMU
    #: rows); :attr:`inputs` stays the one-per-row form
    inputs_fine: np.ndarray | None = None
    input_sub: int = 1
    #: the IMU message the rows are (a tlog: HIGHRES_IMU, SCALED_IMU or RAW_IMU), for the notes
    imu_source: str = ""

    def input_floor_s(self) -> float:
        """The shortest input lag this log resolves: the interval of its input samples (the row
        interval when every row has its own)."""
        return max(float(self.input_interval_s), float(self.dt))

    def present(self) -> list[str]:
        """Channels with at least one sample."""
        return [c for c, v in self.channels.items() if np.isfinite(v).any()]

    def slice(self, a: int, b: int) -> Log:
        return Log(self.t[a:b].copy(), self.inputs[a:b].copy(), self.throttle,
                   {c: v[a:b].copy() for c, v in self.channels.items()}, [(0, b - a)],
                   self.source, list(self.notes), self.brake_rate, self.dt, self.alt0_m,
                   dict(self.noise), self.input_interval_s, self.input_source,
                   None if self.inputs_fine is None else
                   self.inputs_fine[a * self.input_sub:b * self.input_sub].copy(), self.input_sub,
                   self.imu_source)


# --- validation -----------------------------------------------------------------------
def _check_units(src: str, t, channels, line_of) -> None:
    for c in ("gyro_x", "gyro_y", "gyro_z"):
        v = channels[c]
        i = int(np.nanargmax(np.abs(v)))
        if abs(v[i]) > 20.0:
            raise LogError(f"{src}: {c} reaches {v[i]:.4g} at {line_of(i)}: that is degrees/s, "
                           "the log needs rad/s")
    for c in ("roll", "pitch", "yaw"):
        v = channels.get(c)
        if v is None or not np.isfinite(v).any():
            continue
        i = int(np.nanargmax(np.abs(v)))
        if abs(v[i]) > 2.0 * math.pi + 0.1:
            raise LogError(f"{src}: {c} reaches {v[i]:.4g} at {line_of(i)}: that is degrees, "
                           "the log needs radians")
    a = np.sqrt(channels["acc_x"] ** 2 + channels["acc_y"] ** 2 + channels["acc_z"] ** 2)
    med = float(np.median(a))
    if 0.3 < med < 3.0:
        i = int(np.argmin(np.abs(a - med)))
        raise LogError(f"{src}: the specific force acc_x..acc_z has a median magnitude of {med:.3g} "
                       f"(e.g. {line_of(i)}): that is g, the log needs m/s^2 (~9.8 in flight)")
    if med < 0.3 or med > 100.0:
        raise LogError(f"{src}: the specific force acc_x..acc_z has a median magnitude of {med:.3g}: "
                       "not m/s^2 (a glide reads ~9.8)")


def split_segments(t: np.ndarray, src: str = "<log>", line_of=None) -> tuple[list, list, float]:
    """([start, stop) ranges between gaps, notes, median dt)."""
    line_of = line_of or (lambda i: f"row {i}")
    dts = np.diff(t)
    dt = float(np.median(dts)) if len(dts) else 0.0
    limit = max(GAP_FACTOR * dt, GAP_MIN_S)
    cuts = np.nonzero(dts > limit)[0]
    notes, segs, a = [], [], 0
    for c in cuts:
        notes.append(f"{src}: gap of {dts[c]:.3g} s after {line_of(int(c))} (t = {t[c]:.3f} s): "
                     "the log is split there (not interpolated)")
        segs.append((a, int(c) + 1))
        a = int(c) + 1
    segs.append((a, len(t)))
    kept = []
    for a, b in segs:
        if t[b - 1] - t[a] < MIN_SEGMENT_S:
            notes.append(f"{src}: segment {line_of(a)}..{line_of(b - 1)} is shorter than "
                         f"{MIN_SEGMENT_S:g} s: not used")
        else:
            kept.append((a, b))
    if not kept:
        raise LogError(f"{src}: no stretch of the log without gaps is {MIN_SEGMENT_S:g} s long")
    return kept, notes, dt


def validate(t, inputs, throttle, channels, src, line_of) -> Log:
    """Check a log's arrays (see the module doc) and split it at its gaps."""
    if len(t) < 3:
        raise LogError(f"{src}: only {len(t)} rows: too short to replay")
    d = np.diff(t)
    bad = np.nonzero(d <= 0)[0]
    if len(bad):
        i = int(bad[0]) + 1
        raise LogError(f"{src}: time_s is not increasing at {line_of(i)}: {t[i]:.6g} s follows "
                       f"{t[i - 1]:.6g} s")
    names = ("thrust_N" if not throttle else "throttle",) + INPUTS
    for j, name in enumerate(names):
        bad = np.nonzero(~np.isfinite(inputs[:, j]))[0]
        if len(bad):
            raise LogError(f"{src}: {name} is empty or NaN at {line_of(int(bad[0]))}: inputs need a "
                           "value on every row")
    for c in IMU:
        bad = np.nonzero(~np.isfinite(channels[c]))[0]
        if len(bad):
            raise LogError(f"{src}: {c} is empty or NaN at {line_of(int(bad[0]))}: the IMU needs a "
                           "value on every row")
    for c, v in channels.items():
        bad = np.nonzero(np.isinf(v))[0]
        if len(bad):
            raise LogError(f"{src}: {c} is infinite at {line_of(int(bad[0]))}")
    neg = np.nonzero(inputs[:, 1:3] < 0)[0]
    if len(neg):
        raise LogError(f"{src}: a brake deflection is negative at {line_of(int(neg[0]))} "
                       "(deflection = line pull / chord >= 0)")
    if throttle:
        out = np.nonzero((inputs[:, 0] < 0) | (inputs[:, 0] > 1))[0]
        if len(out):
            raise LogError(f"{src}: throttle outside 0..1 at {line_of(int(out[0]))}")
    _check_units(src, t, channels, line_of)
    segs, notes, dt = split_segments(t, src, line_of)
    return Log(t, inputs, throttle, channels, segs, src, notes, 0.0, dt)


# --- CSV ---------------------------------------------------------------------------------
def read_csv(path: str | Path) -> Log:
    path = Path(path)
    src = path.name
    try:
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            rows = list(reader)
    except OSError as exc:
        raise LogError(f"{path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise LogError(f"{src}: not a text CSV (a tlog needs the .tlog suffix)") from None
    if not header:
        raise LogError(f"{src}: empty file")
    header = [h.strip() for h in header]
    from_simulate = "t" in header and "gyro_x_p" in header and "time_s" not in header
    if from_simulate:  # a `ppg-sitl simulate` CSV: its payload IMU and attitude under the log's names
        header = [SIMULATE_NAMES.get(h, "sim:" + h) for h in header]
    col = {h: i for i, h in enumerate(header)}
    missing = [c for c in REQUIRED if c not in col]
    thr = [c for c in THRUST_COLUMNS if c in col]
    if not thr:
        missing.append("thrust_N or throttle")
    if missing:
        raise LogError(f"{src}: missing column(s) {', '.join(missing)} (the header needs "
                       f"time_s, brake_left, brake_right, thrust_N or throttle, {', '.join(IMU)})")
    if len(thr) == 2:
        raise LogError(f"{src}: give thrust_N or throttle, not both")
    unknown = [h for h in header if h not in col or h not in REQUIRED + THRUST_COLUMNS + OPTIONAL]
    throttle = thr[0] == "throttle"
    names = ["time_s", thr[0], *INPUTS, *IMU] + [c for c in OPTIONAL if c in col]
    data = np.full((len(rows), len(names)), np.nan)
    idx = [col[c] for c in names]
    for r, row in enumerate(rows):
        for j, ci in enumerate(idx):
            cell = row[ci].strip() if ci < len(row) else ""
            if cell == "":
                continue
            try:
                v = float(cell)
            except ValueError:
                raise LogError(f"{src}: line {r + 2}, column {names[j]}: not a number: {cell!r}") from None
            if math.isnan(v):
                raise LogError(f"{src}: line {r + 2}, column {names[j]}: NaN (leave the cell empty "
                               "where a sensor had no sample)")
            data[r, j] = v
    if np.isnan(data[:, 0]).any():
        r = int(np.nonzero(np.isnan(data[:, 0]))[0][0])
        raise LogError(f"{src}: line {r + 2}: time_s is empty")
    t = data[:, 0]
    inputs = data[:, [1, 2, 3]]
    channels = {c: data[:, names.index(c)] for c in CHANNELS if c in names}
    log = validate(t, inputs, throttle, channels, src, lambda i: f"line {i + 2}")
    if from_simulate:
        log.notes.append(f"{src}: read as a ppg-sitl simulate CSV (payload IMU and attitude; its "
                         "canopy states are not measurements)")
    elif unknown:
        log.notes.append(f"{src}: ignored column(s) {', '.join(unknown)}")
    return log


def write_csv(path: str | Path, t, inputs, channels: dict, throttle: bool = False) -> None:
    """Write a log in the CSV format (NaN -> empty cell)."""
    names = ["time_s", "throttle" if throttle else "thrust_N", *INPUTS]
    cols = [t, inputs[:, 0], inputs[:, 1], inputs[:, 2]]
    for c in CHANNELS:
        if c in channels:
            names.append(c)
            cols.append(channels[c])
    M = np.column_stack(cols)
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in M:
            w.writerow(["" if not math.isfinite(v) else f"{v:.9g}" for v in row])


def read_log(path: str | Path, vehicle=None) -> Log:
    """A CSV or a tlog (by suffix ``.tlog``), validated."""
    p = Path(path)
    if p.suffix.lower() in (".tlog", ".bin_tlog"):
        from ppg_sitl.ident.tlog import read_tlog

        return read_tlog(p, vehicle)
    return read_csv(p)
