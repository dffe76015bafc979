"""The compiled open-loop run (analysis.openloop.simulate) writes what the per-step Python loop wrote.

The reference below is the Python loop openloop.simulate ran before it was compiled (one
``rk4_step`` per physics step, outputs through the array functions); the CSV columns and the
values must agree to round-off, with and without the extensions that act inside the loop.
"""

import dataclasses

import numpy as np
import pytest

from ppg_sitl.analysis import openloop
from ppg_sitl.analysis.linear import canopy_to_payload
from ppg_sitl.analysis.trim import trim_glide
from ppg_sitl.config.vehicle import load_vehicle
from ppg_sitl.model.frames import C_bn, T_pc
from ppg_sitl.model.integrate import rk4_step
from ppg_sitl.model.model import Model
from ppg_sitl.model.packing import G0, L_C, L_P
from ppg_sitl.model.payload import payload_acceleration, payload_kinematics

OLD_COLUMNS = ("t thrust_N delta_left delta_right u_c v_c w_c p_c q_c r_c q_pc r_pc theta_pc psi_pc "
               "phi_c theta_c psi_c x_n y_e z_d phi_p theta_p psi_p acc_x_p acc_y_p acc_z_p "
               "gyro_x_p gyro_y_p gyro_z_p").split()


def thrust_line_loads(X, thrust_N, offset_m, angle_deg) -> np.ndarray:
    """Extra loads (see dynamics ``extra``) of a thrust line offset_m below the payload CG and
    tilted up by angle_deg, beyond the paper's thrust along X_p through the CG."""
    a = np.radians(angle_deg)
    out = np.zeros(12)
    out[6:9] = T_pc(X[8], X[9]) @ np.array([thrust_N * (np.cos(a) - 1.0), 0.0, -thrust_N * np.sin(a)])
    out[10] = offset_m * thrust_N * np.cos(a)
    return out


def reference(model, duration_s, maneuver, output_rate_hz=50.0, alt_msl_m=1000.0):
    ext = model.vehicle.extensions
    wind = np.array([ext.wind_n_m_s, ext.wind_e_m_s, ext.wind_d_m_s], float)
    X = trim_glide(model, alt_msl_m=alt_msl_m).X.copy()
    X[0:3] += C_bn(X[10], X[11], X[12]) @ wind
    env = model.env(alt_msl_m, wind_ned=wind)
    dt = model.dt
    imu_rot = C_bn(*np.radians(ext.imu_misalignment_deg))
    gyro_bias, acc_bias = np.array(ext.gyro_bias_rad_s, float), np.array(ext.acc_bias_m_s2, float)
    extra = model.extra.copy()
    applied = None
    n = int(round(duration_s / dt))
    every = max(1, int(round(1.0 / (output_rate_hz * dt))))
    l_c, l_p = model.P[L_C], model.P[L_P]
    rows = []
    for i in range(n + 1):
        t = i * dt
        u = np.array(openloop.maneuver_inputs(maneuver, t))
        if ext.brake_tau_s > 0 or ext.motor_tau_s > 0:
            applied = u.copy() if applied is None else applied
            for j, tau in ((0, ext.motor_tau_s), (1, ext.brake_tau_s), (2, ext.brake_tau_s)):
                applied[j] = u[j] if tau <= 0 else applied[j] + (u[j] - applied[j]) * (1 - np.exp(-dt / tau))
            u = applied.copy()
        if ext.thrust_offset_m or ext.thrust_angle_deg:
            extra = model.extra + thrust_line_loads(X, u[0], ext.thrust_offset_m,
                                                              ext.thrust_angle_deg)
        if i % every == 0:
            acc = payload_acceleration(X, u, env, model.P, extra, l_c, l_p)
            _, _, C_pn, w_p, _, _ = payload_kinematics(X, l_c, l_p)
            sf = imu_rot @ (C_pn @ (acc - np.array([0.0, 0.0, G0]))) + acc_bias
            w_p = imu_rot @ w_p + gyro_bias
            eul = canopy_to_payload(X[0:13], l_c, l_p)[10:13]
            rows.append(np.concatenate([[t], u, X, eul, sf, w_p]))
        if i < n:
            X = rk4_step(X, u, env, model.P, extra, dt)
    return np.array(rows)


def _close(a, b):
    scale = np.maximum(np.max(np.abs(b), axis=0), 1e-3)
    d = np.abs(a - b) / scale
    d[:, 20:23] = np.abs((a[:, 20:23] - b[:, 20:23] + np.pi) % (2 * np.pi) - np.pi)
    return float(np.max(d))


@pytest.mark.parametrize("maneuver", ["differential-wave", "collective-impulse", "left-step"])
def test_compiled_run_matches_the_python_loop(maneuver):
    model = Model.load()
    names, rows = openloop.simulate(model, 14.0, maneuver)
    assert names == OLD_COLUMNS
    ref = reference(model, 14.0, maneuver)
    assert rows.shape == ref.shape
    assert _close(rows, ref) < 1e-9


def test_extensions_inside_the_loop_match():
    veh = load_vehicle("default")
    ext = dataclasses.replace(veh.extensions, brake_tau_s=0.3, motor_tau_s=0.5, thrust_offset_m=0.2,
                              thrust_angle_deg=6.0, wind_n_m_s=-3.0, gyro_bias_rad_s=(0.01, 0.0, -0.01),
                              acc_bias_m_s2=(0.1, 0.0, 0.0), imu_misalignment_deg=(1.0, -2.0, 3.0))
    model = Model(dataclasses.replace(veh, extensions=ext))
    names, rows = openloop.simulate(model, 8.0, "differential-impulse", output_rate_hz=25.0)
    ref = reference(model, 8.0, "differential-impulse", output_rate_hz=25.0)
    assert _close(rows, ref) < 1e-9


def test_csv_text_is_unchanged(tmp_path):
    """write_csv writes what csv.writer with 9 significant digits wrote."""
    import csv

    model = Model.load()
    names, rows = openloop.simulate(model, 3.0, "differential-impulse")
    rows[1, 5] = 1e-12
    rows[2, 6] = -0.0
    new = tmp_path / "new.csv"
    old = tmp_path / "old.csv"
    openloop.write_csv(new, names, rows)
    with old.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for r in rows:
            w.writerow([f"{v:.9g}" for v in r])
    assert new.read_bytes() == old.read_bytes()


def test_maneuver_array_is_the_scalar_function():
    t = np.arange(0, 20.0, 0.0025)
    for name in openloop.MANEUVERS:
        U = openloop.maneuver_input_array(name, t)
        ref = np.array([openloop.maneuver_inputs(name, float(x)) for x in t])
        np.testing.assert_array_equal(U, ref)


def test_relative_roll_vehicle_flies_the_9dof_model():
    veh = load_vehicle("default")
    model = Model(dataclasses.replace(veh, extensions=dataclasses.replace(
        veh.extensions, k_roll=1500.0, c_roll=20.0)))
    names, rows = openloop.simulate(model, 8.0, "differential-impulse")
    assert names[-2:] == ["p_pc", "phi_pc"]
    ref = reference(Model(veh), 8.0, "differential-impulse")
    # the roll joint moves the payload roll rate, and the run stays near the 8-DOF one
    assert np.max(np.abs(rows[:, names.index("phi_pc")])) > 1e-4
    d = np.max(np.abs(rows[:, 26] - ref[:, 26]))
    assert 1e-4 < d < 2.0 * np.max(np.abs(ref[:, 26])) + 0.05


def test_streamed_csv_is_the_written_csv(tmp_path, monkeypatch):
    """simulate_to_csv (blocks written while the next one runs) writes write_csv's bytes."""
    monkeypatch.setattr(openloop, "CHUNK_STEPS", 300)  # many blocks, not a multiple of the output
    model = Model.load()
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    names, rows = openloop.simulate_to_csv(a, model, 6.0, "differential-wave")
    monkeypatch.setattr(openloop, "CHUNK_STEPS", 10 ** 9)
    names2, rows2 = openloop.simulate(model, 6.0, "differential-wave")
    openloop.write_csv(b, names2, rows2)
    assert a.read_bytes() == b.read_bytes()
    np.testing.assert_array_equal(rows, rows2)


def test_compiled_formatter_writes_pythons_bytes():
    """csvfmt.csv_bytes is "%.9g" per value at every magnitude, with the rows it cannot round
    for certain (ties, NaN, infinities, subnormals) from Python's formatter."""
    from ppg_sitl.analysis import csvfmt

    rng = np.random.default_rng(3)
    p = 10.0 ** np.arange(-25, 26)
    special = [0.0, -0.0, 0.5, 1.5, 2.5, 1e-4, 9.999999995e-5, 99999999.5, 123456789.5, 999999999.5,
               1e9, 1e16, 1e22, 1e23, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
               np.nan, np.inf, -np.inf, 0.1, 0.3]
    vals = np.concatenate([
        10.0 ** rng.uniform(-300, 300, 20000) * rng.choice([-1.0, 1.0], 20000),
        rng.normal(0.0, 10.0, 20000), np.round(rng.normal(0.0, 100.0, 5000), 4),
        np.arange(5000) * 0.0025, special,
        np.nextafter(p, 0.0), p, np.nextafter(p, np.inf), p * (1.0 - 5e-10), p * (1.0 + 5e-10)])
    rows = np.resize(vals, (len(vals) // 8 + 1) * 8).reshape(-1, 8)
    want = "".join(",".join(f"{v:.9g}" for v in r) + "\r\n" for r in rows.tolist()).encode()
    assert csvfmt.csv_bytes(rows) == want
