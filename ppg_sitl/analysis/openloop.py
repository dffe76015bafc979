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
from pathlib import Path

import numpy as np

from ppg_sitl.analysis.linear import canopy_to_payload
from ppg_sitl.analysis.trim import trim_glide
from ppg_sitl.model.frames import C_bn, T_pc
from ppg_sitl.model.integrate import rk4_step
from ppg_sitl.model.model import Model
from ppg_sitl.model.packing import G0, L_C, L_P
from ppg_sitl.model.payload import payload_acceleration, payload_kinematics

AMPLITUDE = 0.1   # brake deflection of the built-in manoeuvres
START_S = 2.0

MANEUVERS = {
    "collective-impulse": "both brakes 0.1 for 0.5 s at t = 2 s (Fig. 3)",
    "differential-impulse": "right brake 0.1 for 0.5 s at t = 2 s (Fig. 4)",
    "differential-wave": "right 0.1 for 2 s, left 0.1 for 2 s, three periods from t = 2 s (Fig. 5)",
    "left-step": "left brake 0.1 from t = 2 s",
    "none": "no input: the trim itself",
}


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


def simulate(model: Model, duration_s: float, maneuver: str = "differential-impulse", inputs=None,
             output_rate_hz: float = 50.0, alt_msl_m: float = 1000.0):
    """Run open loop from the steady glide. Returns (column names, rows array)."""
    ext = model.vehicle.extensions
    wind = np.array([ext.wind_n_m_s, ext.wind_e_m_s, ext.wind_d_m_s], float)
    trim = trim_glide(model, alt_msl_m=alt_msl_m)
    X = trim.X.copy()
    X[0:3] += C_bn(X[10], X[11], X[12]) @ wind  # the glide is air-relative; the state is inertial
    env = model.env(alt_msl_m, wind_ned=wind)
    dt = model.dt
    imu_rot = C_bn(*np.radians(ext.imu_misalignment_deg))
    gyro_bias, acc_bias = np.array(ext.gyro_bias_rad_s, float), np.array(ext.acc_bias_m_s2, float)
    extra = model.extra.copy()
    applied = None  # inputs after the extensions' first-order lags
    n = int(round(duration_s / dt))
    every = max(1, int(round(1.0 / (output_rate_hz * dt))))
    l_c, l_p = model.P[L_C], model.P[L_P]
    names = (["t", "thrust_N", "delta_left", "delta_right", "u_c", "v_c", "w_c", "p_c", "q_c", "r_c",
              "q_pc", "r_pc", "theta_pc", "psi_pc", "phi_c", "theta_c", "psi_c", "x_n", "y_e", "z_d",
              "phi_p", "theta_p", "psi_p", "acc_x_p", "acc_y_p", "acc_z_p", "gyro_x_p", "gyro_y_p",
              "gyro_z_p"])
    rows = []

    def u_at(t):
        if inputs is None:
            return np.array(maneuver_inputs(maneuver, t))
        i = max(0, int(np.searchsorted(inputs[:, 0], t, side="right")) - 1)
        return inputs[i, 1:4].copy()

    for i in range(n + 1):
        t = i * dt
        u = u_at(t)
        if ext.brake_tau_s > 0 or ext.motor_tau_s > 0:
            applied = u.copy() if applied is None else applied
            for j, tau in ((0, ext.motor_tau_s), (1, ext.brake_tau_s), (2, ext.brake_tau_s)):
                applied[j] = u[j] if tau <= 0 else applied[j] + (u[j] - applied[j]) * (1 - np.exp(-dt / tau))
            u = applied.copy()
        if ext.thrust_offset_m or ext.thrust_angle_deg:
            extra = model.extra + _thrust_line_loads(X, u[0], ext.thrust_offset_m, ext.thrust_angle_deg)
        if i % every == 0:
            acc = payload_acceleration(X, u, env, model.P, extra, l_c, l_p)
            _, _, C_pn, w_p, _, _ = payload_kinematics(X, l_c, l_p)
            sf = imu_rot @ (C_pn @ (acc - np.array([0.0, 0.0, G0]))) + acc_bias
            w_p = imu_rot @ w_p + gyro_bias
            eul = canopy_to_payload(X[0:13], l_c, l_p)[10:13]
            rows.append(np.concatenate([[t], u, X, eul, sf, w_p]))
        if i < n:
            X = rk4_step(X, u, env, model.P, extra, dt)
            if not np.all(np.isfinite(X)):
                raise RuntimeError(f"simulation left the model's domain at t = {t:.2f} s")
    return names, np.array(rows)


def _thrust_line_loads(X, thrust_N, offset_m, angle_deg) -> np.ndarray:
    """Extra loads (see dynamics ``extra``) of a thrust line offset_m below the payload CG and
    tilted up by angle_deg, beyond the paper's thrust along X_p through the CG."""
    a = np.radians(angle_deg)
    out = np.zeros(12)
    out[6:9] = T_pc(X[8], X[9]) @ np.array([thrust_N * (np.cos(a) - 1.0), 0.0, -thrust_N * np.sin(a)])
    out[10] = offset_m * thrust_N * np.cos(a)
    return out


def write_csv(path: str | Path, names, rows) -> None:
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for r in rows:
            w.writerow([f"{v:.9g}" for v in r])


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

