"""Gain design (autopilot/gains.py), `ppg-sitl gains` and `ppg-sitl trim --forward-speed`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from autopilot.gains import Gains, design_gains, fit_forward_speed
from autopilot.params import CONTROL_DEFS, control_defaults, param_defs
from ppg_sitl.analysis.trim import TrimError, forward_speed, trim_forward_speed, trim_level
from ppg_sitl.cli import main
from ppg_sitl.model.model import Model


@pytest.fixture(scope="module")
def model():
    return Model.load("default")


def test_trim_forward_speed_8(model):
    tr = trim_forward_speed(model, 8.0)
    # issue 8: level flight at u_c = 8 m/s is airspeed 8.39 m/s and ~200.4 N in the model
    assert forward_speed(tr) == pytest.approx(8.0, rel=1e-9)
    assert tr.airspeed_m_s == pytest.approx(8.3907, abs=5e-4)
    assert tr.thrust_N == pytest.approx(200.4, abs=0.1)
    # the same state as trim --airspeed at that airspeed
    same = trim_level(model, tr.airspeed_m_s)
    assert same.thrust_N == pytest.approx(tr.thrust_N, rel=1e-6)
    assert math.cos(math.radians(tr.alpha_deg)) * tr.airspeed_m_s == pytest.approx(8.0, rel=1e-9)


def test_trim_forward_speed_refuses_nonsense(model):
    with pytest.raises(TrimError):
        trim_forward_speed(model, -1.0)
    with pytest.raises(TrimError):
        trim_forward_speed(model, 30.0)  # faster than the unbraked canopy flies


def test_cli_trim_forward_speed(capsys):
    assert main(["trim", "--forward-speed", "8", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["forward_speed_m_s"] == pytest.approx(8.0, rel=1e-9)
    assert d["airspeed_m_s"] == pytest.approx(8.3907, abs=5e-4)
    assert main(["trim", "--forward-speed", "8", "--alt", "200"]) == 0
    assert "level flight at 200 m MSL" in capsys.readouterr().out


def test_gains_params_round_trip():
    g = Gains.default()
    p = g.to_params()
    assert set(p) == {d.name for d in CONTROL_DEFS}
    assert Gains.from_params(p).to_params() == p
    assert Gains.from_params({"AP_ALT_KP": 1.5}).alt_kp == 1.5
    names = [d.name for d in param_defs()]
    assert len(names) == len(set(names)) and all(len(n) <= 16 for n in names)


def test_forward_speed_fit(model):
    fit = fit_forward_speed(model)
    assert fit["max_error_m_s"] < 0.05
    d = {d.name: d.default for d in param_defs()}
    for k in ("EK_UC_K0", "EK_UC_K1"):
        assert d[k] == pytest.approx(fit[k], rel=1e-3)


@pytest.mark.slow
def test_design_reproduces_the_default_parameters(model):
    g = design_gains(model)
    designed = g.to_params()
    defaults = control_defaults()
    for k, v in designed.items():
        assert v == pytest.approx(defaults[k], rel=2e-3, abs=1e-9), k
    # closed loop stable with the prescribed margin, at the design point
    for key in ("poles_longitudinal", "poles_lateral"):
        assert max(c.real for c in g.info[key]) < -0.05
    # signs: thrust climbs, brake slows, right brake turns right; the heading loop's rate and roll
    # terms damp (positive), its notch sits on the relative-yaw mode, and the loop has margins
    assert g.alt_ki > 0 and g.spd_ki < 0 and g.hdg_ki > 0
    assert min(g.hdg_kp, g.hdg_kd, g.hdg_roll_damper, g.hdg_roll_gain) > 0
    ym = g.info["relative_yaw_mode"]
    assert g.hdg_notch_rad_s == pytest.approx(ym["rad_s"], rel=1e-9) and ym["zeta"] < 0.05
    assert 4.5 < ym["rad_s"] < 5.5  # 1.25 s (paper Table 1: relative yawing 5.03 rad/s)
    lm = g.info["lateral_margins"]
    assert lm["phase_margin_deg"] >= 40.0 and lm["gain_margin_db"] is None  # no phase crossover
    # the relative-yaw pair keeps at least its open-loop damping under the notched loop
    pair = max(g.info["poles_lateral"], key=lambda c: -abs(c - complex(*ym["eigenvalue"])))
    assert pair.real <= ym["eigenvalue"][0] + 1e-9
    assert g.thrust_ff_N == pytest.approx(200.4, abs=0.1)
    # the speed loop is designed on what it flies: the controller's u_c low-pass and the estimator's
    # u_c; it has margins and no fast lightly damped mode (was 6.5 rad/s, unstable: the 1.07 Hz ring)
    from autopilot.control import SPD_U_TAU_S
    assert g.info["weights"]["speed_filter_s"] == SPD_U_TAU_S and g.info["weights"]["measured_speed"]
    sm = g.info["longitudinal_margins"]["speed"]
    assert sm["phase_margin_deg"] >= 45.0 and sm["gain_margin_db"] is None
    assert g.info["longitudinal_margins"]["altitude"]["phase_margin_deg"] > 5.0
    assert all(-c.real > 0.3 * abs(c) for c in g.info["poles_longitudinal"] if abs(c.imag) > 3.0)


@pytest.mark.slow
def test_cli_gains_json(capsys):
    assert main(["gains", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["vehicle"] == "default"
    p = d["params"]
    assert p["AP_THR_FF"] == pytest.approx(200.4, abs=0.1)
    assert np.isfinite(list(p.values())).all()
    assert d["design"]["trim"]["airspeed_m_s"] == pytest.approx(8.3907, abs=5e-4)
