"""Brake servos, motor and battery against their defining physics."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from ppg_sitl.config.vehicle import Battery, Brakes, Motor
from ppg_sitl.sim.actuators import Actuators, BatteryModel, BrakeServo, MotorModel


def test_brake_slew_rate_and_travel():
    s = BrakeServo(Brakes(max_deflection=0.3, rate_per_s=0.5))
    s.command(1.0)
    assert s.step(0.2) == pytest.approx(0.1)  # 0.5/s * 0.2 s
    assert s.step(0.2) == pytest.approx(0.2)
    assert s.step(1.0) == pytest.approx(0.3)  # travel limit
    s.command(5.0)  # clipped to 1
    assert s.step(1.0) == pytest.approx(0.3)
    s.command(-3.0)  # clipped to 0: never negative
    for _ in range(20):
        d = s.step(0.1)
        assert d >= 0.0
    assert d == 0.0
    s.command(0.5)
    for _ in range(100):
        s.step(0.01)
    assert s.deflection == pytest.approx(0.15)


def test_brake_rejects_nan_and_inf():
    s = BrakeServo(Brakes())
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError):
            s.command(bad)


def test_brake_stuck_and_broken():
    s = BrakeServo(Brakes(max_deflection=0.25, rate_per_s=1.0))
    s.command(1.0)
    s.step(0.1)
    s.stuck = True
    s.command(0.0)
    for _ in range(10):
        assert s.step(0.1) == pytest.approx(0.1)
    s.stuck = False
    s.command(1.0)
    s.step(0.05)
    s.broken = True
    assert s.step(0.1) == 0.0
    assert s.deflection == 0.0
    s.broken = False  # winch kept moving while the line was broken
    assert s.step(0.0) == pytest.approx(0.25)


def test_motor_spool_time_constant():
    m = MotorModel(Motor(time_constant_s=0.4))
    m.command(1.0)
    dt = 0.001
    for _ in range(400):
        m.step(dt, 0.0, 1.225)
    assert m.spool == pytest.approx(1 - math.exp(-1), abs=1e-9)
    for _ in range(4000):
        m.step(dt, 0.0, 1.225)
    assert m.thrust_N == pytest.approx(m.params.static_thrust_N * (1 - math.exp(-11)) ** 2, rel=1e-9)
    # the exact discretisation does not depend on the step size
    m2 = MotorModel(Motor(time_constant_s=0.4))
    m2.command(1.0)
    m2.step(0.4, 0.0, 1.225)
    assert m2.spool == pytest.approx(1 - math.exp(-1), abs=1e-12)


def _spun_up(motor, throttle=1.0):
    m = MotorModel(motor)
    m.command(throttle)
    m.step(100.0, 0.0, 1.225)
    return m


def test_thrust_falls_with_airspeed_and_density():
    m = _spun_up(Motor(static_thrust_N=400.0, zero_thrust_airspeed_m_s=25.0))
    t = [m.step(0.0, v, 1.225) for v in (0.0, 5.0, 10.0, 20.0, 25.0, 30.0)]
    assert t[0] == pytest.approx(400.0)
    assert np.all(np.diff(t[:5]) < 0)
    assert t[2] == pytest.approx(400.0 * (1 - 10 / 25))
    assert t[4] == 0.0 and t[5] == 0.0
    assert m.step(0.0, 0.0, 1.0) == pytest.approx(400.0 / 1.225)
    # half throttle: quarter static thrust, zero-thrust speed halved
    h = _spun_up(Motor(static_thrust_N=400.0, zero_thrust_airspeed_m_s=25.0), 0.5)
    assert h.step(0.0, 0.0, 1.225) == pytest.approx(100.0)
    assert h.step(0.0, 12.5, 1.225) == 0.0


def test_motor_power_from_momentum_theory():
    motor = Motor(static_thrust_N=400.0, prop_diameter_m=1.25, efficiency=0.8)
    m = _spun_up(motor)
    a = math.pi * 1.25**2 / 4
    # static: P_ideal = T^1.5 / sqrt(2 rho A)
    m.step(0.0, 0.0, 1.225)
    assert m.power_W == pytest.approx(400.0**1.5 / math.sqrt(2 * 1.225 * a) / 0.8, rel=1e-9)
    # in flight: check T = 2 rho A v_i (V + v_i) with the implied v_i
    v = 10.0
    t = m.step(0.0, v, 1.225)
    vi = m.power_W * 0.8 / t - v
    assert 2 * 1.225 * a * vi * (v + vi) == pytest.approx(t, rel=1e-9)


def test_motor_failure_decays_thrust():
    m = _spun_up(Motor(time_constant_s=0.3))
    m.failed = True
    t1 = m.step(0.3, 0.0, 1.225)
    assert t1 == pytest.approx(400.0 * math.exp(-1) ** 2, rel=1e-9)
    assert m.power_W == 0.0
    m.step(10.0, 0.0, 1.225)
    assert m.thrust_N < 1e-6


def test_motor_rejects_nan():
    with pytest.raises(ValueError):
        MotorModel(Motor()).command(math.nan)


def test_battery_full_voltage_and_energy_balance():
    bat = Battery(cells=12, capacity_Ah=10.0, cell_full_V=4.2, cell_empty_V=3.3, internal_resistance_ohm=0.0)
    b = BatteryModel(bat)
    assert b.voltage_V == pytest.approx(12 * 4.2)
    assert b.cell_voltage_V == pytest.approx(4.2)
    # energy stored = Q * mean OCV over the discharge; drain at constant power
    socs = np.linspace(0, 1, 20001)
    e_stored = 10.0 * 3600 * np.trapezoid([b.open_circuit_voltage(s) for s in socs], socs)
    p, dt, t = 5000.0, 0.5, 0.0
    while b.remaining > 0:
        b.step(dt, p)
        assert b.voltage_V * b.current_A == pytest.approx(p, rel=1e-12)
        t += dt
    assert t == pytest.approx(e_stored / p, rel=2e-3)
    assert b.consumed_mAh == pytest.approx(10000.0)
    assert b.voltage_V == pytest.approx(12 * 3.3, rel=0.01)


def test_battery_current_consistent_with_internal_resistance():
    b = BatteryModel(Battery(cells=12, capacity_Ah=40.0, internal_resistance_ohm=0.05))
    b.step(1.0, 3000.0)
    e = 12 * 4.2
    assert b.voltage_V * b.current_A == pytest.approx(3000.0, rel=1e-12)
    assert b.voltage_V == pytest.approx(e - b.current_A * 0.05, rel=1e-12)
    assert b.current_A > 3000.0 / e
    assert b.consumed_mAh == pytest.approx(b.current_A / 3.6, rel=1e-12)
    # beyond the maximum power E^2/4R the current is capped at E/2R
    b2 = BatteryModel(Battery(cells=1, internal_resistance_ohm=1.0))
    b2.step(0.1, 100.0)
    assert b2.current_A == pytest.approx(4.2 / 2)


def test_battery_failure():
    b = BatteryModel(Battery(cells=6))
    b.failed = True
    b.step(0.1, 100.0)
    assert b.voltage_V == pytest.approx(6 * 3.3 * 0.9)
    assert b.remaining == 0.0 and b.current_A == 0.0


def _vehicle(**battery):
    return SimpleNamespace(brakes=Brakes(), motor=Motor(), battery=Battery(**battery))


def test_actuators_compose_and_validate():
    a = Actuators(_vehicle())
    a.command(1.0, 0.5, 1.0)
    dl, dr, t = a.step(0.1, 0.0, 1.225)
    assert dl == pytest.approx(0.1) and dr == pytest.approx(0.1)
    for _ in range(100):
        dl, dr, t = a.step(0.05, 0.0, 1.225)
    assert dl == pytest.approx(0.25) and dr == pytest.approx(0.125)
    assert t == pytest.approx(400.0, rel=1e-6)
    assert a.battery.power_W == pytest.approx(a.motor.power_W + 10.0, rel=1e-9)
    with pytest.raises(ValueError):
        a.command(0.0, math.nan, 0.0)
    # nothing applied from the rejected command
    assert a.right.target == pytest.approx(0.125)


def test_actuators_no_thrust_on_empty_or_failed_battery():
    a = Actuators(_vehicle(capacity_Ah=0.01))
    a.command(0, 0, 1.0)
    for _ in range(200):
        a.step(0.05, 0.0, 1.225)
    assert a.battery.remaining == 0.0
    _, _, t = a.step(0.05, 0.0, 1.225)
    assert t == 0.0
    b = Actuators(_vehicle())
    b.command(0, 0, 1.0)
    b.step(1.0, 0.0, 1.225)
    b.battery.failed = True
    b.step(0.01, 0.0, 1.225)
    assert b.step(0.01, 0.0, 1.225)[2] == 0.0


def test_open_circuit_curve_is_np_interp_exactly():
    from ppg_sitl.sim.actuators import _OCV, _SOC, _ocv_fraction

    x = np.concatenate([np.random.default_rng(1).random(2000), _SOC, [0.0, 1.0, 0.05 + 1e-17]])
    assert all(_ocv_fraction(v) == np.interp(v, _SOC, _OCV) for v in x)


def test_actuator_objects_are_views_of_the_shared_vectors():
    from ppg_sitl.sim import actuators as A

    a = Actuators(_vehicle())
    a.left.stuck = True
    a.right.broken = 1
    a.motor.failed = True
    a.battery.consumed_mAh = 123.0
    s = a.state
    assert s[A.S_LEFT + A.SV_STUCK] == 1.0 and s[A.S_RIGHT + A.SV_BROKEN] == 1.0
    assert s[A.S_MOTOR + A.SM_FAILED] == 1.0 and s[A.S_BATTERY + A.SB_CONSUMED] == 123.0
    assert a.left.stuck is True and a.right.broken is True and a.left.broken is False
    s[A.S_RIGHT + A.SV_POS] = 0.2
    assert a.right.position == 0.2 and isinstance(a.right.position, float)
    a.motor.failed = False
    a.command(0.0, 0.0, 1.0)
    a.step(1.0, 0.0, 1.225)
    assert a.motor.spool == s[A.S_MOTOR + A.SM_SPOOL] > 0.9
    assert a.battery.consumed_mAh > 123.0
    # parameters follow a replaced params section; avionics load is a setting too
    a.motor.params = Motor(static_thrust_N=200.0)
    assert a.motor.thrust_curve(1.0, 0.0, 1.225) == pytest.approx(200.0)
    a.avionics_W = 0.0
    a.command(0.0, 0.0, 0.0)
    a.motor.spool = 0.0
    a.step(0.1, 0.0, 1.225)
    assert a.battery.power_W == 0.0


def test_standalone_components_do_not_share_state():
    b = Brakes()
    s1, s2 = BrakeServo(b), BrakeServo(b)
    s1.command(1.0)
    s1.step(0.1)
    assert s1.position > 0.0 and s2.position == 0.0 and s2.target == 0.0


def test_bad_power_demand_raises_before_the_battery_moves():
    a = Actuators(_vehicle())
    a.step(0.1, 0.0, 1.225)
    consumed = a.battery.consumed_mAh
    a.avionics_W = math.nan
    with pytest.raises(ValueError, match="battery power demand"):
        a.step(0.1, 0.0, 1.225)
    assert a.battery.consumed_mAh == consumed
    a.avionics_W = -50.0
    with pytest.raises(ValueError, match="battery power demand"):
        a.step(0.1, 0.0, 1.225)
    b = BatteryModel(Battery())
    with pytest.raises(ValueError):
        b.step(0.1, -1.0)
    with pytest.raises(ValueError):
        b.step(math.inf, 1.0)
