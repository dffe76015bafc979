"""A vehicle starts in the air mass, and a steady-wind change blends in (issue 9, section 6).

* The dynamics are Galilean: in a steady uniform wind the air-relative motion is that
  of still air, only the ground velocity changes by the wind.
* A Simulation made with a wind, or given one before its first step (start parameters),
  starts trimmed relative to the air: ground velocity = trim + wind, no transient.
* WindField.change_steady blends from the wind of the moment to the new one, wind and
  rate continuous; a ramp of 0 is the sharp-edged step.
* Ten seeds of 4 m/s wind with sigma 1 m/s turbulence fly 120 s from the start.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ppg_sitl.config.vehicle import load_vehicle
from ppg_sitl.model.dynamics import derivatives
from ppg_sitl.model.frames import C_bn
from ppg_sitl.model.model import Model
from ppg_sitl.sim.atmosphere import WindField
from ppg_sitl.sim.simulation import Simulation


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("default")


def _scaled_close(a, b, ulps=1e3):
    """|a - b| within ``ulps`` round-offs of the larger vector's norm."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(np.linalg.norm(a), np.linalg.norm(b))
    assert np.linalg.norm(a - b) <= ulps * np.finfo(float).eps * scale, (a, b)


def test_steady_wind_is_galilean():
    model = Model.load()
    rng = np.random.default_rng(3)
    for _ in range(20):
        X = np.zeros(16)
        X[0:3] = [rng.uniform(8, 12), rng.normal(0, 1), rng.uniform(1, 4)]
        X[3:6] = rng.normal(0, 0.3, 3)
        X[6:8] = rng.normal(0, 0.5, 2)
        X[8:13] = rng.normal(0, 0.3, 5)
        u = np.array([rng.uniform(0, 150), rng.uniform(0, 0.4), rng.uniform(0, 0.4)])
        W = rng.normal(0, 5, 3)
        still = derivatives(X, u, model.env(800.0), model.P, model.extra)
        W_c = C_bn(X[10], X[11], X[12]) @ W
        Xw = X.copy()
        Xw[0:3] += W_c                                  # same air-relative velocity
        windy = derivatives(Xw, u, model.env(800.0, W), model.P, model.extra)
        # V_c = V_r + W_c in the rotating canopy frame: d(W_c)/dt = -omega_c x W_c
        _scaled_close(windy[0:3], still[0:3] - np.cross(X[3:6], W_c))
        _scaled_close(windy[3:13], still[3:13])
        _scaled_close(windy[13:16], still[13:16] + W)


def _ground_velocity_after(sim, n):
    for _ in range(n):
        sim.step()
    return sim.truth()


def test_simulation_starts_in_the_air_mass(vehicle):
    calm = Simulation(vehicle, start_agl_m=1000.0)
    wind = WindField(speed_m_s=6.0, from_deg=60.0, vertical_m_s=0.5)
    windy = Simulation(vehicle, start_agl_m=1000.0, wind=wind)
    W = wind.steady_ned()
    t0c, t0w = calm.truth(), windy.truth()
    assert t0w.airspeed_m_s == pytest.approx(t0c.airspeed_m_s, rel=1e-12)
    _scaled_close(t0w.vel_ned, t0c.vel_ned + W, ulps=1e4)
    # no transient: after 20 s the air-relative flight is that of still air (a horizontal wind:
    # a vertical one changes the height, so the density, and the airspeed with it)
    wind = WindField(speed_m_s=6.0, from_deg=60.0)
    windy = Simulation(vehicle, start_agl_m=1000.0, wind=wind)
    W = wind.steady_ned()
    n = int(20.0 / calm.dt)
    tc, tw = _ground_velocity_after(calm, n), _ground_velocity_after(windy, n)
    assert windy.status == "flying"
    assert tw.airspeed_m_s == pytest.approx(tc.airspeed_m_s, rel=1e-9)
    np.testing.assert_allclose(tw.vel_ned, tc.vel_ned + W, rtol=0, atol=1e-8 * np.linalg.norm(W))
    assert np.linalg.norm(tw.omega_c - tc.omega_c) <= 1e-9


def test_wind_set_before_the_first_step_is_the_start_air_mass(vehicle):
    """What `--param SIM_WIND_SPD=...` does: the change comes after construction, at t = 0."""
    built = Simulation(vehicle, start_agl_m=500.0, wind=WindField(speed_m_s=4.0, from_deg=200.0))
    late = Simulation(vehicle, start_agl_m=500.0)
    late.wind.change_steady(0.0, 0.0, speed_m_s=4.0, from_deg=200.0)
    calm = Simulation(vehicle, start_agl_m=500.0)
    for _ in range(400):
        built.step()
        late.step()
        calm.step()
    np.testing.assert_array_equal(built.state, late.state)
    assert late.truth().airspeed_m_s == pytest.approx(calm.truth().airspeed_m_s, rel=1e-9)


def test_change_steady_blends_in():
    wf = WindField(speed_m_s=2.0, from_deg=0.0)
    before = wf.steady_ned()
    wf.change_steady(10.0, 8.0, speed_m_s=6.0, from_deg=90.0)
    after = wf.steady_ned()
    assert not wf.is_steady and wf.ramping
    dt = 0.01
    ts = np.arange(10.0, 18.0 + 5 * dt, dt)
    vals, rates = [], []
    for t in ts:
        w, r = wf.sample(t, dt, 500.0, 10.0)
        vals.append(w)
        rates.append(r)
    vals, rates = np.array(vals), np.array(rates)
    _scaled_close(vals[0], before, ulps=8)
    _scaled_close(vals[-1], after, ulps=8)
    assert wf.is_steady and not wf.ramping
    # continuous, with the rate the derivative of the wind (central differences)
    assert np.abs(np.diff(vals, axis=0)).max() <= 6.0 * math.pi / 16.0 * dt * 1.01
    num = (vals[2:] - vals[:-2]) / (2 * dt)
    assert np.abs(num - rates[1:-1]).max() <= 1e-3 * np.abs(rates).max()
    assert np.abs(rates[0]).max() == 0.0 and np.abs(rates[-1]).max() == 0.0
    # halfway: halfway between the two vectors
    i = int(round(4.0 / dt))
    _scaled_close(vals[i], 0.5 * (before + after), ulps=1e6)


def test_change_steady_without_ramp_is_a_step():
    wf = WindField()
    wf.change_steady(3.0, 0.0, speed_m_s=5.0, from_deg=270.0)
    assert wf.is_steady
    w, r = wf.sample(3.0, 0.01, 500.0, 10.0)
    np.testing.assert_allclose(w, [0.0, 5.0, 0.0], atol=1e-12)
    assert not np.any(r)
    with pytest.raises(ValueError):
        wf.change_steady(3.0, -1.0, speed_m_s=1.0)


def test_in_flight_parameter_change_ramps(vehicle):
    """SIM_WIND_SPD in flight goes through change_steady with SIM_WIND_RAMP; at start at once."""
    from types import SimpleNamespace
    from unittest.mock import MagicMock

    from ppg_sitl.sitl.mavlink.vehicle_params import build_param_defs

    sim = Simulation(vehicle, start_agl_m=500.0)
    # the process as the table sees it; only the wind entries are exercised here
    p = SimpleNamespace(vehicle=vehicle, sim=sim, params={"SIM_WIND_RAMP": 12.0}, mixer=MagicMock(),
                        gcs_link=MagicMock(), mav_type=1, set_gps_rate=lambda *a: None,
                        event=lambda *a: None)
    defs = {d.name: d for d in build_param_defs(p)}
    assert defs["SIM_WIND_RAMP"].default > 0.0
    defs["SIM_WIND_SPD"].apply(3.0)          # t = 0: the start air mass, no ramp
    assert sim.wind.is_steady
    for _ in range(40):
        sim.step()
    defs["SIM_WIND_SPD"].apply(6.0)          # in flight: blended over SIM_WIND_RAMP
    assert sim.wind.ramping
    assert sim.wind._ramp[1] == 12.0


@pytest.mark.slow
def test_ten_seeds_of_4_m_s_with_turbulence_fly_120_s(vehicle):
    """What `ppg-sitl run --seed S --param SIM_WIND_SPD=4 --param SIM_WIND_DIR=60
    --param SIM_WIND_TURB=1` sets up (seed 21 stopped at 11 s before the start in the air mass)."""
    failed = []
    for seed in range(20, 30):
        sim = Simulation(vehicle, start_agl_m=1000.0, seed=seed)
        sim.wind.change_steady(0.0, 0.0, speed_m_s=4.0, from_deg=60.0)
        sim.wind.turbulence_sigma_m_s = 1.0
        n = int(round(120.0 / sim.dt))
        for _ in range(n):
            sim.step()
            if sim.status != "flying":
                failed.append((seed, round(sim.t, 2), sim.status_text))
                break
    assert not failed, failed
