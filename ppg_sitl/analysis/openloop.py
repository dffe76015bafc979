"""Open-loop runs from a trim: the paper's brake manoeuvres (section 4.1) or inputs from a CSV.

The flight tests of section 4.1 pulled the control lines in five patterns;
we reproduce four of them as brake-deflection histories (deflection = pull /
chord), applied directly to the model as in the paper's simulation (no
actuator lag).  The output carries the canopy states and what an IMU on the
payload reads: specific force and angular rate in the payload frame (the
paper compares these with flight data in Figs. 3-5).
"""

from __future__ import annotations

import csv
import io
import math
import time
from pathlib import Path

import numpy as np

from ppg_sitl.analysis import csvfmt
from ppg_sitl.analysis.trim import trim_glide
from ppg_sitl.model import dynamics9 as d9
from ppg_sitl.model import loop
from ppg_sitl.model.dynamics import N_STATE
from ppg_sitl.model.frames import C_bn
from ppg_sitl.model.model import Model

AMPLITUDE = 0.1   # brake deflection of the built-in manoeuvres
START_S = 2.0

MANEUVERS = {
    "collective-impulse": "both brakes 0.1 for 0.5 s at t = 2 s (Fig. 3)",
    "differential-impulse": "right brake 0.1 for 0.5 s at t = 2 s (Fig. 4)",
    "differential-wave": "right 0.1 for 2 s, left 0.1 for 2 s, three periods from t = 2 s (Fig. 5)",
    "left-step": "left brake 0.1 from t = 2 s",
    "none": "no input: the trim itself",
}


def maneuver_input_array(name: str, t: np.ndarray) -> np.ndarray:
    """:func:`maneuver_inputs` at every time of ``t`` at once, (len(t), 3)."""
    t = np.asarray(t, float)
    a, s = AMPLITUDE, START_S
    U = np.zeros((len(t), 3))
    if name == "collective-impulse":
        on = (s <= t) & (t < s + 0.5)
        U[:, 1] = a * on
        U[:, 2] = a * on
    elif name == "differential-impulse":
        U[:, 2] = a * ((s <= t) & (t < s + 0.5))
    elif name == "differential-wave":
        inside = (s <= t) & (t < s + 12.0)
        right = ((t - s) % 4.0) < 2.0
        U[:, 1] = np.where(inside & ~right, a, 0.0)
        U[:, 2] = np.where(inside & right, a, 0.0)
    elif name == "left-step":
        U[:, 1] = a * (t >= s)
    elif name != "none":
        raise ValueError(f"unknown manoeuvre {name!r} (known: {', '.join(MANEUVERS)})")
    return U


def maneuver_inputs(name: str, t: float) -> tuple[float, float, float]:
    """(thrust_N, delta_left, delta_right) of a built-in manoeuvre at time t."""
    a, s = AMPLITUDE, START_S
    if name == "collective-impulse":
        on = s <= t < s + 0.5
        return 0.0, a * on, a * on
    if name == "differential-impulse":
        return 0.0, 0.0, a * (s <= t < s + 0.5)
    if name == "differential-wave":
        if s <= t < s + 12.0:
            right = ((t - s) % 4.0) < 2.0
            return 0.0, 0.0 if right else a, a if right else 0.0
        return 0.0, 0.0, 0.0
    if name == "left-step":
        return 0.0, a * (t >= s), 0.0
    if name == "none":
        return 0.0, 0.0, 0.0
    raise ValueError(f"unknown manoeuvre {name!r} (known: {', '.join(MANEUVERS)})")


def read_input_csv(path: str | Path):
    """Inputs from a CSV with columns t, thrust_N, delta_left, delta_right (held between rows)."""
    path = Path(path)
    try:
        with path.open() as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise ValueError(f"{path}: {exc.strerror}") from None
    need = ("t", "thrust_N", "delta_left", "delta_right")
    if not rows or any(k not in rows[0] for k in need):
        raise ValueError(f"{path}: needs the columns {', '.join(need)}")
    try:
        data = np.array([[float(r[k]) for k in need] for r in rows])
    except (TypeError, ValueError):
        raise ValueError(f"{path}: every value must be a number") from None
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{path}: NaN or infinite values")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError(f"{path}: t must increase")
    if np.any(data[:, 2:4] < 0):
        raise ValueError(f"{path}: brake deflections must be >= 0")
    return data


COLUMNS = ["t", "thrust_N", "delta_left", "delta_right", "u_c", "v_c", "w_c", "p_c", "q_c", "r_c",
           "q_pc", "r_pc", "theta_pc", "psi_pc", "phi_c", "theta_c", "psi_c", "x_n", "y_e", "z_d",
           "phi_p", "theta_p", "psi_p", "acc_x_p", "acc_y_p", "acc_z_p", "gyro_x_p", "gyro_y_p",
           "gyro_z_p"]
#: appended when the vehicle has a relative-roll joint (extensions k_roll > 0: the 9-DOF model)
COLUMNS9 = ["p_pc", "phi_pc"]


def simulate(model: Model, duration_s: float, maneuver: str = "differential-impulse", inputs=None,
             output_rate_hz: float = 50.0, alt_msl_m: float = 1000.0, sink=None):
    """Run open loop from the steady glide. Returns (column names, rows array).

    ``sink(names, rows_block, lines)``, if given, receives the rows block by block as they
    are computed, with their CSV lines (bytes, :func:`ppg_sitl.analysis.csvfmt.csv_bytes`,
    formatted in the worker thread; the first call has no rows and b""):
    :func:`simulate_to_csv` writes them meanwhile.

    The inputs of every physics step are built first (vectorised); the steps, the actuator
    lags, the thrust-line loads and the output records then run in the compiled loop shared
    with the identification replay (:func:`ppg_sitl.model.loop.run_inputs`).  A vehicle whose
    extensions give a relative-roll joint (``k_roll`` > 0) flies the 9-DOF model of
    :mod:`ppg_sitl.model.dynamics9`.
    """
    _stamp("start")
    ext = model.vehicle.extensions
    wind = np.array([ext.wind_n_m_s, ext.wind_e_m_s, ext.wind_d_m_s], float)
    env = model.env(alt_msl_m, wind_ned=wind)  # the first compiled call: numba's own start-up
    dt = model.dt
    n = int(round(duration_s / dt))
    every = max(1, int(round(1.0 / (output_rate_hz * dt))))
    t = np.arange(n + 1) * dt
    if inputs is None:
        U = maneuver_input_array(maneuver, t)
    else:
        idx = np.maximum(0, np.searchsorted(inputs[:, 0], t, side="right") - 1)
        U = np.ascontiguousarray(inputs[idx, 1:4], dtype=float)
    k_roll = float(getattr(ext, "k_roll", 0.0) or 0.0)
    nine = k_roll > 0.0
    P = d9.pack9(model.P, k_roll, float(getattr(ext, "c_roll", 0.0) or 0.0)) if nine else model.P
    nx = d9.N_STATE9 if nine else N_STATE
    xp = np.zeros(loop.N_XP)
    xp[loop.XP_BRAKE_TAU] = ext.brake_tau_s
    xp[loop.XP_MOTOR_TAU] = ext.motor_tau_s
    xp[loop.XP_THR_OFFSET] = ext.thrust_offset_m
    xp[loop.XP_THR_ANGLE] = math.radians(ext.thrust_angle_deg)
    imu_rot = C_bn(*np.radians(ext.imu_misalignment_deg))
    bias = np.concatenate([np.array(ext.acc_bias_m_s2, float), np.array(ext.gyro_bias_rad_s, float)])
    n_rows = n // every + 1
    names = COLUMNS + (COLUMNS9 if nine else [])
    rows = np.empty((n_rows, len(names)))
    rec = np.empty((n_rows, 3 + nx + loop.N_CH))  # the loop's records: u, X, channels
    t_rows = t[::every]
    P = np.ascontiguousarray(P)
    base = np.ascontiguousarray(model.extra, float)
    act = np.array([U[0, 1], U[0, 2], U[0, 0]])  # the lagged inputs start at the first ones
    # no sample (i0 = i1): loads the cached compiled loop now, so that its time shows apart
    loop.run_inputs(np.zeros(nx), act.copy(), U, False, env, NO_GUST, P, xp, base, dt, 1, every, n,
                    0, 0, nine, True, rec)
    if sink is not None:
        csvfmt.csv_bytes(np.zeros((1, len(names))))  # and the row formatter
    _stamp("kernels")
    trim = trim_glide(model, alt_msl_m=alt_msl_m, cache=True)  # cached: the solve's bits, no scipy
    X = trim.X.copy()
    X[0:3] += C_bn(X[10], X[11], X[12]) @ wind  # the glide is air-relative; the state is inertial
    X0 = d9.state9(X) if nine else X
    _stamp("trim")
    # in blocks of whole output intervals; while the compiled loop and formatter (no GIL) run
    # block k + 1 in a worker thread, ``sink`` (the CSV writer) writes block k
    block = every * max(1, CHUNK_STEPS // every)
    spans = [(a, min(a + block, n + 1)) for a in range(0, n + 1, block)]

    def run(a, b):
        code = loop.run_inputs(X0, act, U, False, env, NO_GUST, P, xp, base, dt, 1, every, n,
                               a, b, nine, True, rec)
        if code >= 0:
            raise RuntimeError(f"simulation left the model's domain at t = {t[code]:.2f} s")
        r0, r1 = (a + every - 1) // every, (b + every - 1) // every
        _rows(rec[r0:r1], t_rows[r0:r1], imu_rot, bias, nine, rows[r0:r1])
        if b == n + 1:
            _stamp("loop")
        return r0, r1, (csvfmt.csv_bytes(rows[r0:r1]) if sink is not None else b"")

    if sink is None:
        for a, b in spans:
            run(a, b)
        _stamp("write")
        return names, rows
    from concurrent.futures import ThreadPoolExecutor

    sink(names, rows[:0], b"")
    with ThreadPoolExecutor(1) as pool:
        fut = pool.submit(run, *spans[0])
        for k in range(len(spans)):
            r0, r1, lines = fut.result()
            if k + 1 < len(spans):
                fut = pool.submit(run, *spans[k + 1])
            sink(names, rows[r0:r1], lines)
    _stamp("write")
    return names, rows


CHUNK_STEPS = 16384  #: physics steps per block of simulate's compiled loop
NO_GUST = np.zeros((0, 3))
#: wall-clock stamps (time.time()) of the last :func:`simulate`: start, kernels (numba started,
#: the compiled loop loaded), trim, loop (the last block computed), write (the last rows written);
#: ``ppg-sitl simulate`` dumps them to $PPG_SITL_TIMES for benchmarks/bench_simulate.py
TIMES: dict[str, float] = {}


def _stamp(name: str) -> None:
    TIMES[name] = time.time()


def _rows(rec, t, imu_rot, bias, nine, rows) -> None:
    """Output rows from the loop's records (u, X, channels): t, u, the state, payload Euler
    angles, and the specific force and angular rate an IMU turned by ``imu_rot`` reads."""
    nx = d9.N_STATE9 if nine else N_STATE
    ch = rec[:, 3 + nx:]
    rows[:, 0] = t
    rows[:, 1:20] = rec[:, 0:19]  # u (3), X[0:16]
    rows[:, 20:23] = ch[:, 6:9]
    for j in range(3):
        rows[:, 23 + j] = (imu_rot[j, 0] * ch[:, 3] + imu_rot[j, 1] * ch[:, 4]
                           + imu_rot[j, 2] * ch[:, 5]) + bias[j]
        rows[:, 26 + j] = (imu_rot[j, 0] * ch[:, 0] + imu_rot[j, 1] * ch[:, 1]
                           + imu_rot[j, 2] * ch[:, 2]) + bias[3 + j]
    if nine:
        rows[:, 29] = rec[:, 3 + d9.IPPC]
        rows[:, 30] = rec[:, 3 + d9.IPHPC]


def simulate_to_csv(path: str | Path, model: Model, duration_s: float, *args, **kwargs):
    """:func:`simulate` writing :func:`write_csv`'s file while it runs. Returns (names, rows)."""
    path = Path(path)
    with path.open("wb") as fh:
        def sink(names, block, lines):
            fh.write(_header(names) if not len(block) else lines)

        try:
            return simulate(model, duration_s, *args, sink=sink, **kwargs)
        except BaseException:
            fh.close()
            path.unlink(missing_ok=True)
            raise


def _header(names) -> bytes:
    out = io.StringIO()
    csv.writer(out).writerow(names)
    return out.getvalue().encode()


def write_csv(path: str | Path, names, rows) -> None:
    """The rows as CSV, 9 significant digits (what csv.writer with f"{v:.9g}" writes, CRLF)."""
    rows = np.asarray(rows, float)
    with Path(path).open("wb") as fh:
        fh.write(_header(names))
        if len(rows):
            fh.write(csvfmt.csv_bytes(rows.reshape(len(rows), -1)))


def plot(path: str | Path, names, rows, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    col = {n: i for i, n in enumerate(names)}
    t = rows[:, 0]
    fig, ax = plt.subplots(4, 2, figsize=(11, 9), sharex=True)
    panels = [
        ("delta_left", "delta_right", "brake deflection"),
        ("acc_x_p", None, "payload a_x (m/s^2)"),
        ("acc_y_p", None, "payload a_y (m/s^2)"),
        ("acc_z_p", None, "payload a_z (m/s^2)"),
        ("gyro_x_p", None, "payload roll rate (rad/s)"),
        ("gyro_y_p", None, "payload pitch rate (rad/s)"),
        ("gyro_z_p", None, "payload yaw rate (rad/s)"),
        ("theta_pc", "psi_pc", "relative pitch, yaw (rad)"),
    ]
    for a, (c1, c2, lab) in zip(ax.T.ravel(), panels):
        a.plot(t, rows[:, col[c1]], label=c1)
        if c2:
            a.plot(t, rows[:, col[c2]], label=c2)
            a.legend(fontsize=7)
        a.set_ylabel(lab, fontsize=8)
        a.grid(True, alpha=0.3)
    for a in ax[-1]:
        a.set_xlabel("t (s)")
    fig.suptitle(title or "ppg-sitl open-loop response")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)

