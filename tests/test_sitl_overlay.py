"""`ppg-sitl run --vehicle OVERLAY.yaml` flies every effect a fitted overlay names (issue 7, point 4).

Each run is a real ``ppg-sitl run`` subprocess at ``--speedup max`` with an open-loop stand-in
autopilot (``tests/sitl_step_inputs.py``: a right-brake servo step at 4 s), read back from the tlog
it writes (and its truth CSV).  Same seed, same inputs: a run with an overlay differs from the
nominal run only by the overlay's effect.
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from ppg_sitl.analysis import openloop
from ppg_sitl.config.vehicle import load_vehicle
from ppg_sitl.ident.tlog import read_tlog
from ppg_sitl.model import packing as pk
from ppg_sitl.model.frames import C_bn
from ppg_sitl.model.model import Model
from tests.sitl_step_inputs import STEP_T_S

ROOT = Path(__file__).resolve().parents[1]
DURATION_S = 14.0
SEED = 3
GYRO_BIAS = (0.01, -0.004, 0.006)
ACC_BIAS = (0.3, -0.2, 0.15)
MISALIGN_DEG = (2.0, -1.5, 3.0)
BRAKE_TAU_S = 0.3
K_ROLL, C_ROLL = 1500.0, 10.0

OVERLAYS = {
    "nominal": None,
    "imu": {"extensions": {"gyro_bias_rad_s": list(GYRO_BIAS), "acc_bias_m_s2": list(ACC_BIAS),
                           "imu_misalignment_deg": list(MISALIGN_DEG)}},
    "lag": {"extensions": {"brake_tau_s": BRAKE_TAU_S}},
    "roll": {"extensions": {"k_roll": K_ROLL, "c_roll": C_ROLL}},
    "thrust": {"extensions": {"thrust_offset_m": 0.3, "thrust_angle_deg": 8.0, "motor_tau_s": 0.5}},
    "turb": {"extensions": {"turbulence_sigma_m_s": 1.0, "turbulence_length_m": 30.0}},
    "mass": {"mass": {"payload_kg": 1.3 * load_vehicle("default").mass.payload_kg}},
}


def _overlay(tmp: Path, name: str) -> str:
    data = OVERLAYS[name]
    if data is None:
        return "default"
    p = tmp / f"{name}.yaml"
    p.write_text(yaml.safe_dump({"base": "default", "name": f"default+{name}", **data}))
    return str(p)


def run_sitl(tmp: Path, vehicle: str, tag: str, *extra: str, duration: float = DURATION_S,
             autopilot: str | None = "tests.sitl_step_inputs:create_autopilot", seed: int = SEED):
    """One `ppg-sitl run` subprocess; returns (tlog path, truth CSV path or None)."""
    d = tmp / f"run-{tag}"
    d.mkdir()
    cmd = [sys.executable, "-m", "ppg_sitl.cli", "run", "--vehicle", vehicle, "--speedup", "max",
           "--duration", str(duration), "--seed", str(seed), "--gcs-port", "0", "--api-port", "0",
           "--log-dir", str(d), *extra]
    if autopilot:
        cmd += ["--autopilot", autopilot]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    truth = next(d.glob("*-truth.csv"), None)
    return next(d.glob("*.tlog")), truth


def read_truth(path) -> dict[str, np.ndarray]:
    with open(path) as fh:
        rows = list(csv.reader(fh))
    data = np.array(rows[1:], float)
    return {c: data[:, i] for i, c in enumerate(rows[0])}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("overlay-runs")
    out = {}
    for name in OVERLAYS:
        tlog, truth = run_sitl(tmp, _overlay(tmp, name), name, "--truth-log")
        out[name] = (read_tlog(tlog, load_vehicle("default")), read_truth(truth))
    return out


def _imu(log):
    ok = np.isfinite(log.channels["gyro_x"])
    g = np.column_stack([log.channels[f"gyro_{a}"][ok] for a in "xyz"])
    a = np.column_stack([log.channels[f"acc_{a}"][ok] for a in "xyz"])
    return log.t[ok], g, a


def test_imu_errors_reach_highres_imu(runs):
    """The same flight (IMU errors do not change an open-loop run): HIGHRES_IMU reads the payload
    vectors rotated by the misalignment plus the biases, sample by sample."""
    t0, g0, a0 = _imu(runs["nominal"][0])
    t1, g1, a1 = _imu(runs["imu"][0])
    n = min(len(t0), len(t1))
    assert n > 100 and np.array_equal(t0[:n], t1[:n])  # (HIGHRES_IMU at its default 10 Hz)
    R = C_bn(*np.radians(MISALIGN_DEG))
    # the nominal run's own turn-on biases ride along in g0, a0 (rotated with them): small
    dg = g1[:n] - g0[:n] @ R.T
    da = a1[:n] - a0[:n] @ R.T
    np.testing.assert_allclose(dg.mean(axis=0), GYRO_BIAS, atol=2e-4)
    np.testing.assert_allclose(da.mean(axis=0), ACC_BIAS, atol=0.01)
    assert dg.std(axis=0).max() < 2e-4 and da.std(axis=0).max() < 0.01  # float32 telemetry, no drift
    # the rotation shows: the level-flight specific force (~ -g on z) leaks into x and y
    assert abs(a1[:n, 0].mean() - a0[:n, 0].mean() - ACC_BIAS[0]) > 0.2


def _crossing(t, x, frac):
    """First time after the step at which x has moved frac of the way to its final value."""
    x0 = x[np.searchsorted(t, STEP_T_S) - 1]
    x1 = x[-1]
    i = np.searchsorted(t, STEP_T_S)
    moved = (x[i:] - x0) / (x1 - x0)
    return t[i + int(np.argmax(moved >= frac))]


def test_brake_lag_delays_the_servo_step_by_tau(runs):
    tr0, tr1 = runs["nominal"][1], runs["lag"][1]
    # the deflection the canopy sees: 1 - 1/e of the way a time tau after the slewed servo
    late = (_crossing(tr1["t"], tr1["delta_right"], 1 - math.exp(-1.0))
            - _crossing(tr0["t"], tr0["delta_right"], 1 - math.exp(-1.0)))
    assert late == pytest.approx(BRAKE_TAU_S, rel=0.1)
    # and the vehicle's response (its payload yaw rate, truth at the physics rate) comes later: the
    # least-squares shift of its first 4 s is a little under tau (the lag also rounds the response)
    w = (tr0["t"] > STEP_T_S) & (tr0["t"] < STEP_T_S + 4.0)
    x0, x1 = tr0["omega_p_2"][w] - tr0["omega_p_2"][w][0], tr1["omega_p_2"][w] - tr1["omega_p_2"][w][0]
    dt = float(np.median(np.diff(tr0["t"])))
    lags = np.arange(0, int(1.0 / dt))
    err = [np.sum((x1[k:] - x0[:len(x0) - k]) ** 2) for k in lags]
    assert 0.5 * BRAKE_TAU_S < lags[int(np.argmin(err))] * dt < 1.2 * BRAKE_TAU_S
    # which HIGHRES_IMU shows too: the yaw rate 1 s after the step has reached less of its value
    t0, g0, _ = _imu(runs["nominal"][0])
    t1, g1, _ = _imu(runs["lag"][0])
    i = int(np.searchsorted(t0, STEP_T_S + 0.5))
    assert abs(g1[i, 2] - g1[i - 6, 2]) < 0.85 * abs(g0[i, 2] - g0[i - 6, 2])


def _psd_peak(t, x, lo=0.3, hi=8.0):
    x = x - x.mean()
    dt = float(np.median(np.diff(t)))
    f = np.fft.rfftfreq(len(x), dt)
    p = np.abs(np.fft.rfft(x * np.hanning(len(x)))) ** 2
    band = (f > lo) & (f < hi)
    return f[band][np.argmax(p[band])], p[band].max(), f, p


def test_relative_roll_shows_the_roll_mode_in_the_roll_rate(runs, tmp_path):
    """The SITL steps the 9-DOF model: after the brake step the payload roll rate rings at the roll
    joint's mode, the frequency `ppg-sitl simulate` gives for the same overlay (truth at the physics
    rate), and HIGHRES_IMU (10 Hz, with the sensor noise) shows that ringing well above the rigid
    roll's."""
    names, rows = openloop.simulate(Model.load(_overlay(tmp_path, "roll")), 10.0, "left-step",
                                    output_rate_hz=400.0)
    ws = rows[:, 0] > openloop.START_S
    f_sim, _, _, _ = _psd_peak(rows[ws, 0], rows[ws, names.index("gyro_x_p")], lo=1.5, hi=8.0)
    assert 1.5 < f_sim < 4.5  # above the rigid vehicle's lateral modes, below HIGHRES_IMU's Nyquist
    tr, tr0 = runs["roll"][1], runs["nominal"][1]
    w = tr["t"] > STEP_T_S
    f_run, p_run, _, _ = _psd_peak(tr["t"][w], tr["omega_p_0"][w], lo=1.5, hi=8.0)
    assert f_run == pytest.approx(f_sim, rel=0.1)
    _, p_nom, _, _ = _psd_peak(tr0["t"][w], tr0["omega_p_0"][w], lo=1.5, hi=8.0)
    assert p_run > 100.0 * p_nom
    t, g, _ = _imu(runs["roll"][0])
    t0, g0, _ = _imu(runs["nominal"][0])
    band = (f_sim - 0.5, f_sim + 0.5)
    p1 = _psd_peak(t[t > STEP_T_S], g[t > STEP_T_S, 0], *band)[1]
    p0 = _psd_peak(t0[t0 > STEP_T_S], g0[t0 > STEP_T_S, 0], *band)[1]
    assert p1 > 3.0 * p0
    assert tr["t"][-1] > DURATION_S - 0.1  # flew the whole run (no domain failure)


def run_sitl_with_gcs_rates(tmp: Path, vehicle: str, tag: str, rates_hz: dict, *extra: str,
                            duration: float = DURATION_S,
                            autopilot: str = "tests.sitl_step_inputs:create_autopilot", seed: int = SEED):
    """As :func:`run_sitl`, with a ground station that sets message rates (SET_MESSAGE_INTERVAL, as
    MAVProxy or QGC would) on the held clock (``--start-paused``) before it releases it: the same
    flight as run_sitl's, telemetry at other rates.  rates_hz: {MESSAGE_NAME: Hz}."""
    import os
    import time

    from pymavlink import mavutil

    from ppg_sitl.sitl.mavlink.dialect import mavlink as M
    from ppg_sitl.testing.sitl_vehicle import free_udp_port

    d = tmp / f"run-{tag}"
    d.mkdir()
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    cmd = [sys.executable, "-m", "ppg_sitl.cli", "run", "--vehicle", vehicle, "--speedup", "max",
           "--duration", str(duration), "--seed", str(seed), "--gcs-port", str(port), "--api-port", "0",
           "--log-dir", str(d), "--start-paused", "--autopilot", autopilot, *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                            env=dict(os.environ, MAVLINK20="1"))
    try:
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=300) is not None
        for name, hz in rates_hz.items():
            mid = getattr(M, f"MAVLINK_MSG_ID_{name}")
            for _ in range(30):
                conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 1e6 / hz, 0, 0, 0, 0, 0)
                ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
                if ack is not None and ack.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
                    assert ack.result == M.MAV_RESULT_ACCEPTED
                    break
            else:
                raise AssertionError(f"SET_MESSAGE_INTERVAL {name}: no ACK")
        deadline = time.monotonic() + 60.0
        while proc.poll() is None and time.monotonic() < deadline:  # release the clock
            conn.mav.param_set_send(1, 1, b"SIM_PAUSE", 0.0, M.MAV_PARAM_TYPE_REAL32)
            p = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if p is not None and p.param_id == "SIM_PAUSE" and p.param_value == 0.0:
                break
        while proc.poll() is None and time.monotonic() < deadline + 600.0:
            conn.recv_match(blocking=True, timeout=0.5)  # (drained: the vehicle never blocks on us)
        out = proc.communicate(timeout=60)[0]
        assert proc.returncode == 0, out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        conn.close()
    return next(d.glob("*.tlog")), next(d.glob("*-truth.csv"), None)


def test_relative_roll_from_a_tlog_needs_the_servo_reports_at_the_control_rate(runs, tmp_path):
    """The roll overlay's flight (a brake step exciting the 2.8 Hz roll mode).  At the default
    telemetry rates the inputs, rebuilt from SERVO_OUTPUT_RAW at 4 Hz (below twice the mode),
    cannot carry what drives the mode: relative roll is not found, and the diagnosis says which
    stream at which rate would resolve it.  The same flight (same seed, identical truth) with a
    ground station asking SERVO_OUTPUT_RAW at 50 Hz, HIGHRES_IMU left at its 10 Hz: the replay
    takes five inputs a row, and relative_roll comes out with the overlay's k_roll and c_roll
    (measured 1471 +- 46, 10.2 +- 2.6 against 1500, 10)."""
    from ppg_sitl.ident.diagnose import diagnose

    model = Model.load()
    d0 = diagnose(model, runs["roll"][0], effects=["relative_roll"])
    assert d0.cause == "none"
    note = next(n for n in d0.notes if n.startswith("relative_roll: not resolved by this log"))
    assert "SERVO_OUTPUT_RAW at 4 Hz and HIGHRES_IMU at 10 Hz" in note
    import re

    need = re.search(r"needed: SERVO_OUTPUT_RAW at (\d+) Hz or more", note)
    assert need and 40 <= int(need.group(1)) <= 50  # (the autopilot's control rate gives it)
    tlog, truth = run_sitl_with_gcs_rates(tmp_path, _overlay(tmp_path, "roll"), "roll50",
                                          {"SERVO_OUTPUT_RAW": 50.0}, "--truth-log")
    tr, tr0 = read_truth(truth), runs["roll"][1]
    assert all(np.array_equal(tr[c], tr0[c]) for c in ("t", "omega_p_0", "delta_right"))  # same flight
    log = read_tlog(tlog, load_vehicle("default"))
    # HIGHRES_IMU's samples: the 200 Hz IMU's ticks, at 10 Hz without jitter; five inputs a row
    assert np.allclose(np.diff(log.t), 0.1, rtol=0, atol=1e-9)
    assert log.input_interval_s == pytest.approx(0.02) and log.input_sub == 5
    assert log.inputs_fine.shape == (5 * len(log.t), 3)
    d1 = diagnose(model, log, effects=["relative_roll"])
    print("default rates:", [(c.name, round(c.score, 1), c.x.round(1).tolist()) for c in d0.candidates],
          "\nSERVO_OUTPUT_RAW at 50 Hz:", d1.cause, d1.parameters)
    assert d1.cause == "relative_roll", d1.notes
    for p, want in (("k_roll", K_ROLL), ("c_roll", C_ROLL)):
        est = d1.parameters[p]
        assert abs(est["value"] - want) <= 2.0 * est["sigma"], (p, est, want)
    assert not any(n.startswith("relative_roll:") for n in d1.notes)


def test_thrust_line_and_motor_lag_change_the_powered_flight(tmp_path):
    """A throttle from the start: the thrust line's up-tilt and offset pitch the payload, the
    motor lag slows the spool-up (truth thrust)."""
    def fly(name):
        tlog, truth = run_sitl(tmp_path, _overlay(tmp_path, name), name, "--truth-log", duration=8.0,
                               autopilot="tests.sitl_step_inputs:create_powered")
        return read_tlog(tlog), read_truth(truth)

    (l0, tr0), (l1, tr1) = fly("nominal"), fly("thrust")
    i0 = np.searchsorted(tr0["t"], 0.5)
    assert tr1["thrust_N"][i0] < 0.8 * tr0["thrust_N"][i0]  # spool tau 0.5 s longer
    # the thrust line 0.3 m below the payload CG pitches the payload nose-up against its pendulum
    # stiffness: d theta_pc = offset F cos(angle) / (m_p g l_p + k_m) once settled (the up-tilted
    # part acts along the line through the joint: no moment there)
    ext = load_vehicle(_overlay(tmp_path, "thrust")).extensions
    P = Model.load("default").P
    late = tr1["t"] > 5.0
    F = tr1["thrust_N"][late].mean()
    want = ext.thrust_offset_m * F * math.cos(math.radians(ext.thrust_angle_deg)) / (
        P[pk.M_P] * P[pk.GRAV] * P[pk.L_P] + P[pk.K_M])
    got = tr1["theta_pc"][late].mean() - tr0["theta_pc"][tr0["t"] > 5.0].mean()
    assert got == pytest.approx(want, rel=0.15)
    # which the tlog's ATTITUDE shows as a nose-up payload pitch
    p0 = np.nanmean(l0.channels["pitch"][l0.t > 5.0])
    p1 = np.nanmean(l1.channels["pitch"][l1.t > 5.0])
    assert p1 - p0 > 0.5 * want


def test_turbulence_shakes_the_vehicle(runs):
    """Before the brake step (steady glide): the turbulence shows in HIGHRES_IMU and the airspeed."""
    t0, g0, _ = _imu(runs["nominal"][0])
    t1, g1, _ = _imu(runs["turb"][0])
    assert g1[t1 < STEP_T_S, 0].std() > 3.0 * g0[t0 < STEP_T_S, 0].std()
    tr0, tr1 = runs["nominal"][1], runs["turb"][1]
    v0 = tr0["airspeed_m_s"][tr0["t"] < STEP_T_S]
    v1 = tr1["airspeed_m_s"][tr1["t"] < STEP_T_S]
    assert v1.std() > 0.2 * 1.0 > 20.0 * v0.std()  # (sigma 1 m/s; the canopy goes with part of a gust)


def test_payload_mass_reaches_the_run(runs):
    """Vehicle parameters (mass_error; line_twist and apparent_mass alike) are part of the model the
    run packs: a 30 % heavier payload glides faster and sinks faster."""
    v0 = -np.mean(runs["nominal"][1]["vel_ned_2"][:1000])
    v1 = -np.mean(runs["mass"][1]["vel_ned_2"][:1000])
    assert v1 < v0 < 0 and 1.05 < v1 / v0 < math.sqrt(1.3)  # (the canopy's mass is unchanged)


def test_vehicle_parameter_overlays_reach_the_simulation(tmp_path):
    from ppg_sitl.ident.overlay import write_overlay
    from ppg_sitl.sim.simulation import Simulation

    base = load_vehicle("default")
    for effect, values, slot, want in (
            ("line_twist", {"k": 0.2, "c": 2.0}, pk.K_YAW, 0.2),
            ("apparent_mass", {"scale": 1.5}, pk.A_AM, 1.5 * Model(base).P[pk.A_AM]),
            ("mass_error", {"payload_mass_kg": 99.0, "payload_inertia_scale": 1.0}, pk.M_P, 99.0)):
        p = write_overlay(tmp_path / f"{effect}.yaml", "default", base, effect, values)
        sim = Simulation(load_vehicle(p))
        assert sim.P[slot] == pytest.approx(want, rel=1e-12)


@pytest.mark.slow
def test_round_trip_synth_diagnose_overlay_run_diagnose(tmp_path):
    """synth an IMU bias -> diagnose names it and writes the overlay -> `run --vehicle overlay` (the
    bundled autopilot flying, 90 s) -> diagnose of that tlog finds the same biases again (plus the
    run's own turn-on draw, which the seed fixes)."""
    import json

    from ppg_sitl.sim.sensors import SensorSuite

    gyro, acc = (0.012, -0.006, 0.008), (0.25, -0.2, 0.3)
    hide = ",".join([f"gyro_bias_{a}={v}" for a, v in zip("xyz", gyro)]
                    + [f"acc_bias_{a}={v}" for a, v in zip("xyz", acc)])

    def cli(*args):
        r = subprocess.run([sys.executable, "-m", "ppg_sitl.cli", *map(str, args)], capture_output=True,
                           text=True, timeout=1200, cwd=ROOT)
        assert r.returncode == 0, r.stdout + r.stderr
        return r.stdout

    cli("synth", "--hide", f"imu_bias:{hide}", "--duration", 60, "--seed", 4, "--out", tmp_path / "s.csv")
    overlay = tmp_path / "overlay.yaml"
    d1 = json.loads(cli("diagnose", tmp_path / "s.csv", "--json", "--no-progress", "--overlay", overlay))
    assert d1["cause"] == "imu_bias" and d1["overlay"] == str(overlay)
    fitted = load_vehicle(overlay).extensions
    np.testing.assert_allclose(fitted.gyro_bias_rad_s, gyro, atol=3e-4)
    tlog, _ = run_sitl(tmp_path, str(overlay), "overlay", duration=90.0, autopilot=None, seed=2)
    d2 = json.loads(cli("diagnose", tlog, "--json", "--no-progress", "--overlay", tmp_path / "o2.yaml"))
    cand = next(c for c in d2["candidates"] if c["name"] == "imu_bias")
    on = SensorSuite(load_vehicle("default").sensors, 0.0, 0.0, 0.0, seed=2)  # the run's turn-on draw
    want_g = np.add(fitted.gyro_bias_rad_s, on.gyro_bias)
    want_a = np.add(fitted.acc_bias_m_s2, on.accel_bias)
    got_g = [cand["parameters"][f"gyro_bias_{a}"]["value"] for a in "xyz"]
    got_a = [cand["parameters"][f"acc_bias_{a}"]["value"] for a in "xyz"]
    np.testing.assert_allclose(got_g, want_g, atol=1.5e-3)  # (the closed-loop tlog replays less well)
    np.testing.assert_allclose(got_a, want_a, atol=0.03)


_EVERY_EFFECT = {"k_roll": K_ROLL, "c_roll": C_ROLL, "brake_tau_s": BRAKE_TAU_S, "motor_tau_s": 0.4,
                 "thrust_offset_m": 0.2, "thrust_angle_deg": 5.0}

_STEPS = """
import dataclasses, json, sys
import numpy as np
from ppg_sitl.config.vehicle import load_vehicle
from ppg_sitl.sim.simulation import Simulation
v = load_vehicle("default")
sim = Simulation(v.replace(extensions=dataclasses.replace(v.extensions, **json.loads(sys.argv[1]))))
sim.actuators.command(0.0, 0.6, 0.5)
for _ in range(200):
    sim.step()
tr = sim.truth()
print(json.dumps([*sim.state.tolist(), *tr.omega_p.tolist(), *tr.acc_ned.tolist(), tr.thrust_N]))
"""


def test_the_extended_step_is_the_same_without_jit():
    """The 9-DOF stepper with lags and thrust line, compiled and under NUMBA_DISABLE_JIT=1."""
    import json
    import os

    out = []
    for jit in ("0", "1"):
        r = subprocess.run([sys.executable, "-c", _STEPS, json.dumps(_EVERY_EFFECT)], capture_output=True,
                           text=True, timeout=900, cwd=ROOT, env=dict(os.environ, NUMBA_DISABLE_JIT=jit))
        assert r.returncode == 0, r.stderr
        out.append(np.array(json.loads(r.stdout)))
    assert len(out[0]) == 18 + 7
    np.testing.assert_allclose(out[1], out[0], rtol=1e-9, atol=1e-9 * np.abs(out[0]).max())


def test_overlay_turbulence_length_gives_isotropic_dryden_with_that_scale():
    """extensions.turbulence_length_m: all three Dryden filters on that length, intensity sigma on
    every axis (no height law); u's autocorrelation is exp(-V tau / L)."""
    from ppg_sitl.sim.atmosphere import WindField

    sigma, L, V, dt = 1.0, 30.0, 10.0, 0.05
    wf = WindField(turbulence_sigma_m_s=sigma, seed=7)
    wf.turbulence_length_m = L
    n = 40000
    w = np.array([wf.sample(i * dt, dt, 20.0, V)[0] for i in range(n)])
    np.testing.assert_allclose(w.std(axis=0), sigma, rtol=0.15)
    u = w[:, 0] - w[:, 0].mean()
    k = int(round(L / V / dt))
    r = float(np.mean(u[:-k] * u[k:]) / np.mean(u * u))
    assert r == pytest.approx(math.exp(-1.0), abs=0.08)
