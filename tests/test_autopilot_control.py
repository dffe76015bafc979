"""The bundled autopilot's I-PD loops (autopilot/control.py) on the paper's Fig. 9 scenario, with
the estimator in the loop (the controller sees only NavState).

Targets (issue 8): from the steady glide, hold the altitude, u_c = 8 m/s and turn 90 deg:
undershoot <= 2.4 m; final thrust within 5 % of `trim --forward-speed 8` at that altitude;
heading within 2 deg and u_c within 0.2 m/s after 30 s (the largest error from the 30 s point to
the end of the 45 s run).  Measured (seeds 1, 2, at 1ef3177): heading within 0.46 / 0.18 deg, u_c
within 0.088 / 0.094 m/s, undershoot 2.00 / 2.00 m, thrust -1.7 / -0.4 % of the trim (201.5 /
204.0 N against 204.9 N; before the notched heading loop and the redesigned speed loop: 0.71 /
0.28 deg, 0.114 / 0.117 m/s, 1.58 / 1.62 m, within 0.5 %).  With 3 m/s of steady wind the
run is the same to the last digit (the loops fly through the air: heading, air-relative u_c,
barometric altitude; the vehicle starts in the air mass).  With 3 m/s + moderate turbulence the
bounds are reported and checked with a margin (below).

Heading step: the 90 deg turn runs 4.6 deg past the new heading and is within 2 deg after 22.9 s
(seed 1; seed 2 4.5 deg, 23.5 s; 7.5 deg before the notched heading design; 22.8 deg with the
linear model's turn-rate feed-forward, AP_HDG_RFF 0.98; now 0.86 from the steady-turn trims).

Loiter (fly_loiter_scenario: the interop tests' mission, 60 m circle): every point of the turn
after 25 s within 10 % of the radius; measured calm seeds 1, 2: 58.8-60.9 / 58.5-61.4 m at 1ef3177 (was
49.7-66.2 m before the tangent capture, the smoothed feed-forward and the turn-trimming heading
integrator); 4 m/s of steady wind: 55.5-63.9 / 55.6-66.9 m (7.5 / 11.5 %; seeds 1-6 over two
turns 7.5-9.4 % before the capture line's alignment rule; checked within 15 %, was 20 % at
55.5-69.5 / 56.2-66.9 m before the notched heading design: the downwind half turns at ~17 deg/s and the heading loop still runs ~10 deg
ahead of it there); 4 m/s + moderate turbulence: 29-38 % (not checked: the wind the guidance
does not know, ~2 m/s RMS, times the vector field's 7.2 s, see docs/guidance.md).
"""

from __future__ import annotations

import math

import pytest

from autopilot.control import Controller, Setpoint, wrap_pi
from autopilot.gains import Gains
from autopilot.nav import NavState
from ppg_sitl.analysis.trim import trim_forward_speed
from ppg_sitl.model.model import Model
from tests.autopilot_scenarios import (
    MODERATE_SIGMA_W,
    circle_figures,
    fly_loiter_scenario,
    fly_paper_scenario,
)


def _nav(**kw) -> NavState:
    n = NavState(alt_msl_m=100.0, forward_speed_m_s=8.0, airspeed_m_s=8.4, yaw=0.0)
    for k, v in kw.items():
        setattr(n, k, v)
    return n


@pytest.fixture(scope="module")
def calm_run():
    return fly_paper_scenario()


@pytest.mark.slow
def test_paper_scenario_calm(calm_run):
    m, rows = calm_run
    print(m)
    assert m["status"] == "flying"
    trim = trim_forward_speed(Model.load("default"), 8.0, alt_msl_m=m["alt_msl_m"])
    assert m["altitude_undershoot_m"] <= 2.4
    assert abs(m["final_thrust_N"] / trim.thrust_N - 1.0) <= 0.05
    assert m["max_altitude_error_after_30s_m"] <= 1.0
    assert m["rms_speed_error_after_30s_m_s"] <= 0.1
    assert m["rms_heading_error_after_30s_deg"] <= 1.0


@pytest.mark.slow
def test_paper_scenario_calm_heading_and_speed_targets(calm_run):
    m, rows = calm_run
    assert m["max_heading_error_after_30s_deg"] <= 2.0
    assert m["max_speed_error_after_30s_m_s"] <= 0.2


@pytest.mark.slow
def test_paper_scenario_heading_step_overshoot(calm_run):
    m, rows = calm_run
    overshoot = float(rows[:, 2].max())  # heading error (deg) past the new heading, turning +90
    print("overshoot", overshoot)
    assert overshoot <= 12.0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_loiter_held_within_ten_percent_calm(seed):
    r = 60.0
    t_reached, rows = fly_loiter_scenario(seed=seed, radius_m=r, after_s=25.0 + 2 * 2 * math.pi * r / 8.0)
    assert t_reached is not None
    mean, lo, hi = circle_figures(t_reached, rows, r, turns=2.0)
    print(seed, mean, lo, hi)
    assert abs(mean - r) <= 0.03 * r
    assert abs(lo - r) <= 0.1 * r and abs(hi - r) <= 0.1 * r


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_loiter_in_steady_wind(seed):
    r = 60.0
    t_reached, rows = fly_loiter_scenario(wind_m_s=4.0, seed=seed, radius_m=r,
                                          after_s=25.0 + 2 * math.pi * r / 8.0)
    assert t_reached is not None
    mean, lo, hi = circle_figures(t_reached, rows, r)
    print(seed, mean, lo, hi)
    assert abs(lo - r) <= 0.15 * r and abs(hi - r) <= 0.15 * r


@pytest.mark.slow
def test_paper_scenario_steady_wind():
    # the loops fly through the air (heading, air-relative u_c) and the estimator takes the wind out
    # of the GPS: 3 m/s of steady wind changes nothing that matters
    m, rows = fly_paper_scenario(wind_m_s=3.0)
    assert m["altitude_undershoot_m"] <= 2.4
    assert m["max_heading_error_after_30s_deg"] <= 2.0
    assert m["max_speed_error_after_30s_m_s"] <= 0.2


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 5, 7])
def test_paper_scenario_wind_and_turbulence_bounds(seed):
    # 3 m/s + moderate turbulence (sigma_w 1.54 m/s, MIL-F-8785C, vertical scale = height).  Measured
    # after 30 s (seeds 3 / 5 / 7, at 1ef3177): heading max 13.7 / 7.3 / 6.9 deg, RMS 6.4 / 3.5 /
    # 2.8 deg; u_c max 1.01 / 0.76 / 0.85 m/s, RMS 0.49 / 0.42 / 0.35 m/s (the old gains: 13.5 /
    # 6.9 / 8.1, 6.3 / 3.7 / 3.4 deg; 1.15 / 0.54 / 0.37, 0.39 / 0.27 / 0.13 m/s).  The gusts move
    # the canopy faster than brakes at 0.3 s can follow; seed 3 brings a downdraft the motor cannot
    # out-climb (-2.5 m/s over 20 s, full throttle, ~49 m lost; u_c is then traded for climb).
    # Bounds: 1.5x the worst seed of the old gains (1.46x / 1.48x / 1.68x / 1.22x the worst seed
    # now).
    m, rows = fly_paper_scenario(wind_m_s=3.0, turbulence=MODERATE_SIGMA_W, seed=seed)
    print(m)  # the error bounds in wind (reported)
    assert m["status"] == "flying"
    assert m["max_heading_error_after_30s_deg"] <= 20.0
    assert m["rms_heading_error_after_30s_deg"] <= 9.5
    assert m["max_speed_error_after_30s_m_s"] <= 1.7
    assert m["rms_speed_error_after_30s_m_s"] <= 0.6


def test_outputs_saturate_and_source():
    c = Controller(Gains.default())
    cmd = c.update(0.02, _nav(), Setpoint(100.0, 8.0, 0.0))
    assert cmd.source == "autopilot"
    for _ in range(2000):  # far below the set point, far too slow, heading error beyond the clip
        cmd = c.update(0.02, _nav(alt_msl_m=0.0, forward_speed_m_s=20.0), Setpoint(100.0, 8.0, 3.0))
        assert 0.0 <= cmd.throttle <= 1.0
        assert 0.0 <= cmd.brake_left <= 1.0 and 0.0 <= cmd.brake_right <= 1.0
    assert cmd.throttle == 1.0
    # anti-windup: the integrators stop when their actuators saturate
    i_alt, i_spd = c.i_alt, c.i_spd
    for _ in range(100):
        c.update(0.02, _nav(alt_msl_m=0.0, forward_speed_m_s=20.0), Setpoint(100.0, 8.0, 3.0))
    assert c.i_alt == i_alt and c.i_spd == i_spd


def test_throttle_disabled_and_reset():
    c = Controller(Gains.default())
    cmd = c.update(0.02, _nav(alt_msl_m=50.0), Setpoint(100.0, 8.0, 0.0, throttle_enabled=False))
    assert cmd.throttle == 0.0 and c.i_alt == 0.0
    c.update(0.02, _nav(alt_msl_m=50.0), Setpoint(100.0, 8.0, 0.0))
    assert c.i_alt > 0.0
    c.reset()
    assert c.i_alt == c.i_spd == c.i_hdg == 0.0


def test_heading_turns_the_right_way_and_wraps():
    g = Gains.default()
    for target, sign in ((0.5, 1.0), (-0.5, -1.0), (math.pi - 0.1, 1.0)):
        c = Controller(g)
        psi = -math.pi + 0.1 if target > 3 else 0.0  # across the +-pi seam: 0.2 rad to the right
        tgt = wrap_pi(psi + 0.2) if target > 3 else target
        for _ in range(200):
            cmd = c.update(0.02, _nav(yaw=psi), Setpoint(100.0, 8.0, tgt))
        # right turn = more right brake
        assert sign * (cmd.brake_right - cmd.brake_left) > 0.0


def test_trim_thrust_feedforward_gives_trim_throttle():
    g = Gains.default()
    c = Controller(g)
    cmd = c.update(0.02, _nav(airspeed_m_s=8.39, alt_msl_m=0.0, alt_rate_m_s=0.0), Setpoint(0.0, 8.0, 0.0))
    # the motor curve at that throttle gives the feed-forward thrust
    assert c._thrust(cmd.throttle, 8.39, 1.225) == pytest.approx(g.thrust_ff_N, rel=1e-9)


def test_brake_difference_notch():
    """The notch on the brake difference (AP_HDG_NOTCH, at the relative-yaw mode): unit gain far from
    it, none at it, no transient when it engages on a steady command."""
    g = Gains.default()
    assert g.hdg_notch_rad_s > 0.0
    dt = 0.02
    amp = {}
    for w in (0.1, 1.0, g.hdg_notch_rad_s, 50.0):
        c = Controller(g)
        y = [c._notch(0.05 + 0.01 * math.sin(w * k * dt), dt) for k in range(6000)]
        late = y[3000:]
        amp[w] = (max(late) - min(late)) / 2.0 / 0.01
        assert sum(late) / len(late) == pytest.approx(0.05, rel=0.02)  # unit DC gain (the window
        # holds no whole number of the slowest periods: the sine leaves up to ~1e-3 in the mean)
    assert amp[0.1] == pytest.approx(1.0, abs=0.01) and amp[50.0] == pytest.approx(1.0, abs=0.02)
    assert amp[g.hdg_notch_rad_s] < 1e-3
    c = Controller(g)
    assert all(c._notch(0.03, dt) == pytest.approx(0.03, rel=1e-12) for _ in range(100))
    # 0 turns it off: the command passes unchanged
    off = Controller(Gains.from_params({"AP_HDG_NOTCH": 0.0}))
    on = Controller(g)
    nav, sp = _nav(yaw=0.1), Setpoint(100.0, 8.0, 0.3)
    a = [off.update(dt, nav, sp) for _ in range(5)][-1]
    b = [on.update(dt, nav, sp) for _ in range(5)][-1]
    assert a.brake_right - a.brake_left != b.brake_right - b.brake_left


def test_compiled_update_matches_interpreted():
    """The compiled update (autopilot/control_kernel.py) gives the bits of its own Python source run
    interpreted (what NUMBA_DISABLE_JIT=1 runs): random navigation, set points, time steps, resets."""
    import random

    import numpy as np

    from autopilot import control_kernel as K

    rng = random.Random(3)
    c = Controller(Gains.default())
    st, g = np.zeros(K.N_STATE), c._g
    out_c, out_i = np.zeros(3), np.zeros(3)
    st_i = st.copy()
    py = getattr(K.update, "py_func", K.update)
    for k in range(400):
        if k % 150 == 149:
            st[:] = st_i[:] = 0.0
        args = (rng.choice([0.02, 0.0, rng.uniform(-0.01, 0.3)]), rng.uniform(-50.0, 300.0),
                rng.uniform(-2.0, 20.0), rng.uniform(-4.0, 4.0), rng.gauss(0.0, 0.5),
                rng.gauss(0.0, 0.5), rng.uniform(-1.0, 20.0), rng.gauss(0.0, 2.0),
                rng.gauss(0.0, 0.3), rng.uniform(0.0, 300.0), rng.uniform(0.0, 15.0),
                rng.uniform(-4.0, 4.0), rng.random() > 0.1, rng.choice([0.0, rng.gauss(0.0, 0.2)]),
                rng.random() > 0.2)
        K.update(st, g, out_c, *args)
        py(st_i, g, out_i, *args)
        assert out_c.tolist() == out_i.tolist() and st.tolist() == st_i.tolist()
