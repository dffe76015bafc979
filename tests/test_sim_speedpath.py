"""The compiled simulation step and truth against the plain-Python reference they replaced.

:class:`ppg_sitl.sim.simulation.Simulation` advances actuators, RK4 step, domain and
ground checks in one compiled kernel and builds its :class:`Truth` from one
compiled kernel's flat output.  This module keeps the earlier pure-Python
path (actuator objects stepped one by one, the model functions called from
Python, numpy arrays assembled into the truth) as an independent reference,
flies both through the same scenarios -- actuator failures, battery cut-out,
steady and turbulent wind, gusts, domain failure, touchdown -- and compares
states, actuator read-outs, truth and the touchdown record.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from ppg_sitl.analysis.trim import trim_glide
from ppg_sitl.config.defaults import DEFAULT_HOME
from ppg_sitl.config.vehicle import load_vehicle
from ppg_sitl.model.dynamics import IN, IPHI, IPSI, IPSPC, ITHE, ITHPC
from ppg_sitl.model.frames import C_bn, euler_from_C_bn
from ppg_sitl.model.integrate import rk4_step
from ppg_sitl.model.isa import isa
from ppg_sitl.model.model import Model
from ppg_sitl.model.packing import G0, L_C, L_P
from ppg_sitl.model.payload import domain_code, payload_acceleration, payload_kinematics
from ppg_sitl.sim.atmosphere import WindField
from ppg_sitl.sim.simulation import Simulation
from tests.tolerances import assert_close_to_norm

NO_JIT = os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")
RTOL = 1e-9

# ---------------------------------------------------------------------------
# reference: the plain-Python actuators and simulation step


class _RefServo:
    def __init__(self, b):
        self.max_deflection, self.rate = b.max_deflection, b.rate_per_s
        self.position = self.target = 0.0
        self.stuck = self.broken = False

    def command(self, x):
        self.target = min(max(float(x), 0.0), 1.0) * self.max_deflection

    def step(self, dt):
        if not self.stuck:
            m = self.rate * dt
            self.position += min(max(self.target - self.position, -m), m)
            self.position = min(max(self.position, 0.0), self.max_deflection)
        return 0.0 if self.broken else self.position


class _RefMotor:
    def __init__(self, m):
        self.p = m
        self.throttle = self.spool = self.thrust_N = self.power_W = 0.0
        self.failed, self.powered = False, True
        self.area = math.pi * m.prop_diameter_m**2 / 4.0

    def step(self, dt, v, rho):
        target = 0.0 if (self.failed or not self.powered) else self.throttle
        self.spool = target + (self.spool - target) * math.exp(-dt / self.p.time_constant_s)
        v = max(v, 0.0)
        if self.powered and self.spool > 0.0:
            j = v / (self.spool * self.p.zero_thrust_airspeed_m_s)
            self.thrust_N = self.p.static_thrust_N * self.spool * self.spool * max(0.0, 1.0 - j) * rho / 1.225
        else:
            self.thrust_N = 0.0
        if self.failed or not self.powered or self.thrust_N <= 0.0:
            self.power_W = 0.0
        else:
            vi = 0.5 * (-v + math.sqrt(v * v + 2.0 * self.thrust_N / (rho * self.area)))
            self.power_W = self.thrust_N * (v + vi) / self.p.efficiency
        return self.thrust_N


_SOC = np.array([0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.00])
_OCV = np.array([0.0, 0.20, 0.31, 0.44, 0.48, 0.51, 0.55, 0.60, 0.67, 0.74, 0.84, 1.00])


class _RefBattery:
    def __init__(self, b):
        self.p = b
        self.consumed_mAh = self.current_A = self.power_W = 0.0
        self.failed = False
        self.voltage_V = self.ocv()

    def soc(self):
        return max(0.0, 1.0 - self.consumed_mAh / (self.p.capacity_Ah * 1000.0))

    def ocv(self):
        f = float(np.interp(min(max(self.soc(), 0.0), 1.0), _SOC, _OCV))
        return self.p.cells * (self.p.cell_empty_V + f * (self.p.cell_full_V - self.p.cell_empty_V))

    @property
    def remaining(self):
        return 0.0 if self.failed else self.soc()

    @property
    def can_supply(self):
        return not self.failed and self.soc() > 0.0

    def step(self, dt, power):
        if self.failed:
            self.current_A = self.power_W = 0.0
            self.voltage_V = 0.9 * self.p.cells * self.p.cell_empty_V
            return
        e = self.ocv()
        r = self.p.internal_resistance_ohm
        if not self.can_supply or power == 0.0:
            i = 0.0
        elif r <= 0.0:
            i = power / e
        else:
            disc = e * e - 4.0 * r * power
            i = e / (2.0 * r) if disc <= 0.0 else (e - math.sqrt(disc)) / (2.0 * r)
        self.current_A = i
        self.voltage_V = e - i * r
        self.power_W = self.voltage_V * i
        self.consumed_mAh = min(self.consumed_mAh + i * dt / 3.6, self.p.capacity_Ah * 1000.0)


class _RefActuators:
    def __init__(self, v):
        self.left, self.right = _RefServo(v.brakes), _RefServo(v.brakes)
        self.motor, self.battery = _RefMotor(v.motor), _RefBattery(v.battery)
        self.avionics_W = v.battery.avionics_W

    def command(self, bl, br, th):
        self.left.command(bl)
        self.right.command(br)
        self.motor.throttle = min(max(float(th), 0.0), 1.0)

    def step(self, dt, v, rho):
        dl, dr = self.left.step(dt), self.right.step(dt)
        self.motor.powered = self.battery.can_supply
        thrust = self.motor.step(dt, v, rho)
        self.battery.step(dt, self.motor.power_W + self.avionics_W if self.battery.can_supply else 0.0)
        return dl, dr, thrust


def _quat(C_nb):
    m = C_nb
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q) / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


class RefSimulation:
    """The simulation step and truth as plain Python around the compiled model functions."""

    def __init__(self, vehicle, home=DEFAULT_HOME, start_agl_m=150.0, seed=0, wind=None):
        self.model = Model(vehicle)
        self.dt = 1.0 / vehicle.simulation.physics_rate_hz
        self.home = tuple(float(v) for v in home)
        self.wind = wind if wind is not None else WindField(seed=seed, smoothing_length_m=vehicle.geometry.chord_m)
        self.actuators = _RefActuators(vehicle)
        self.l_c, self.l_p = self.model.P[L_C], self.model.P[L_P]
        self.a_lim = (math.radians(vehicle.aerodynamics.alpha_min_deg),
                      math.radians(vehicle.aerodynamics.alpha_max_deg))
        self.t = 0.0
        trim = trim_glide(self.model, alt_msl_m=self.home[2] + start_agl_m)
        X = trim.X.copy()
        X[IPSI] = math.radians(self.home[3])
        dpos = payload_kinematics(X, self.l_c, self.l_p)[0]
        X[IN:IN + 3] = -dpos
        X[IN + 2] -= start_agl_m
        self.X, self.u = X, trim.u.copy()
        self.env = self.model.env(self.home[2] + start_agl_m)
        # start in the air mass: canopy velocity = trim (air-relative) + the wind at the vehicle
        w = self.wind.value_at(0.0, max(0.0, -X[IN + 2]))
        X[0:3] = trim.X[0:3] + C_bn(X[10], X[11], X[12]) @ w
        self.env[1:4] = w
        self.airspeed = trim.airspeed_m_s
        self.wind_key = None
        self.status, self.code, self.touchdown = "flying", 0, None

    def step(self):
        dt = self.dt
        if self.status != "flying":
            self.actuators.step(dt, 0.0, self.env[0])
            self.t += dt
            return
        X = self.X
        rho = isa(self.home[2] - X[IN + 2])[2]
        wf = self.wind
        key = (wf.speed_m_s, wf.from_deg, wf.vertical_m_s)
        if not (wf.is_steady and key == self.wind_key):
            w, w_rate = wf.sample(self.t, dt, max(0.0, -X[IN + 2]), self.airspeed)
            self.env[1:4] = w
            self.env[4:7] = w_rate
            self.wind_key = key if wf.is_steady else None
        dl, dr, thrust = self.actuators.step(dt, self.airspeed, rho)
        self.u[:] = (thrust, dl, dr)
        self.env[0] = rho
        Xn = rk4_step(X, self.u, self.env, self.model.P, self.model.extra, dt)
        self.t += dt
        code, value = domain_code(Xn, self.env[1:4], self.a_lim[0], self.a_lim[1])
        if code:
            self.status, self.code = "failed", code
            return
        self.airspeed = value
        self.X = Xn
        if Xn[IN + 2] + payload_kinematics(Xn, self.l_c, self.l_p)[0][2] >= 0.0:
            v_p = payload_kinematics(Xn, self.l_c, self.l_p)[1]
            self.touchdown = {"t": self.t, "vertical_m_s": float(v_p[2]),
                              "horizontal_m_s": float(math.hypot(v_p[0], v_p[1]))}
            self.status = "landed"

    def truth(self):
        X = self.X
        dpos, v_p, C_pn, w_p, _, C_cn = payload_kinematics(X, self.l_c, self.l_p)
        pos = X[IN:IN + 3] + dpos
        wind = self.env[1:4].copy()
        if self.status == "flying":
            acc = payload_acceleration(X, self.u, self.env, self.model.P, self.model.extra, self.l_c, self.l_p)
            v_air_c = X[0:3] - C_cn @ wind
        else:
            pos[2] = 0.0
            C_pn = C_bn(0.0, 0.0, euler_from_C_bn(C_pn)[2])
            v_p, acc, w_p = np.zeros(3), np.zeros(3), np.zeros(3)
            v_air_c = -C_cn @ wind
        V = float(np.linalg.norm(v_air_c))
        alt = self.home[2] - pos[2]
        return dict(
            t=self.t, pos_ned=pos, vel_ned=v_p, acc_ned=acc, q_p=_quat(C_pn.T), euler_p=euler_from_C_bn(C_pn),
            omega_p=w_p, specific_force_p=C_pn @ (acc - np.array([0.0, 0.0, G0])), v_air_p=C_pn @ (v_p - wind),
            wind_ned=wind, airspeed_m_s=V,
            alpha_c=math.atan2(v_air_c[2], v_air_c[0]) if V > 1e-6 else 0.0,
            beta_c=math.asin(max(-1.0, min(1.0, v_air_c[1] / V))) if V > 1e-6 else 0.0,
            euler_c=np.array([X[IPHI], X[ITHE], X[IPSI]]), omega_c=X[3:6].copy(), v_c=X[0:3].copy(),
            theta_pc=float(X[ITHPC]), psi_pc=float(X[IPSPC]), alt_msl_m=float(alt),
            rho_kg_m3=float(isa(float(alt))[2]), delta_left=float(self.u[1]), delta_right=float(self.u[2]),
            thrust_N=float(self.u[0]), on_ground=self.status == "landed",
        )


# ---------------------------------------------------------------------------
# scenarios: (Simulation keyword arguments, {step: action on the simulation})

def _chord():
    return load_vehicle("default").geometry.chord_m


def _set(obj, **kw):
    for k, v in kw.items():
        setattr(obj, k, v)


SCENARIOS = {
    "calm": (lambda: {}, {}),
    "right_brake_step": (lambda: {}, {
        400: lambda s: s.actuators.command(0.0, 1.0, 0.0),
        4000: lambda s: s.actuators.command(0.0, 0.0, 0.0)}),
    "throttle_spool": (lambda: {}, {
        400: lambda s: s.actuators.command(0.0, 0.0, 1.0),
        4400: lambda s: s.actuators.command(0.1, 0.0, 0.5)}),
    "stuck_brake": (lambda: {}, {
        0: lambda s: s.actuators.command(0.6, 0.0, 0.0),
        200: lambda s: _set(s.actuators.left, stuck=True),
        400: lambda s: s.actuators.command(0.0, 0.0, 0.0),
        4000: lambda s: _set(s.actuators.left, stuck=False)}),
    "broken_line": (lambda: {}, {
        0: lambda s: s.actuators.command(0.0, 0.8, 0.3),
        800: lambda s: _set(s.actuators.right, broken=True),
        4000: lambda s: _set(s.actuators.right, broken=False)}),
    "motor_failure": (lambda: {}, {
        0: lambda s: s.actuators.command(0.0, 0.0, 1.0),
        2000: lambda s: _set(s.actuators.motor, failed=True),
        6000: lambda s: _set(s.actuators.motor, failed=False)}),
    "battery_empty": (lambda: {}, {
        0: lambda s: (_set(s.actuators.battery, consumed_mAh=40.0 * 1000.0 - 15.0),
                      s.actuators.command(0.0, 0.0, 1.0))}),
    "battery_failure": (lambda: {}, {
        0: lambda s: s.actuators.command(0.0, 0.0, 0.8),
        2000: lambda s: _set(s.actuators.battery, failed=True),
        5000: lambda s: _set(s.actuators.battery, failed=False)}),
    "steady_wind": (lambda: {"wind": WindField(5.0, 0.0, seed=0, smoothing_length_m=_chord())}, {
        3000: lambda s: _set(s.wind, speed_m_s=5.5, from_deg=20.0),
        5000: lambda s: _set(s.wind, vertical_m_s=0.5)}),
    "dryden_gust": (lambda: {"seed": 3, "wind": WindField(4.0, 45.0, 1.0, seed=7, smoothing_length_m=_chord())}, {
        0: lambda s: s.wind.add_gust(3.0, 2.0, (2.0, -1.0, 0.5)),
        1000: lambda s: s.actuators.command(0.3, 0.0, 0.6),
        6000: lambda s: _set(s.wind, turbulence_sigma_m_s=0.0)}),
    "dryden_unsmoothed": (lambda: {"wind": WindField(0.0, 0.0, 0.8, seed=11)}, {}),
    "domain_failure": (lambda: {}, {
        2000: lambda s: _set(s.wind, vertical_m_s=25.0)}),
    # a sharp-edged 5 m/s side wind step after the first step (a wind at start is the air mass the
    # vehicle starts in, so it no longer upsets it): leaves the domain (docs/wind-step.md)
    "crosswind_failure": (lambda: {"wind": WindField(0.0, 270.0, seed=0, smoothing_length_m=_chord())}, {
        1: lambda s: _set(s.wind, speed_m_s=5.0)}),
    "touchdown": (lambda: {"start_agl_m": 20.0}, {
        0: lambda s: s.actuators.command(0.1, 0.2, 0.3)}),
}

ACT_FIELDS = (("left", "position"), ("left", "target"), ("right", "position"), ("right", "target"),
              ("motor", "spool"), ("motor", "thrust_N"), ("motor", "power_W"), ("battery", "consumed_mAh"),
              ("battery", "current_A"), ("battery", "voltage_V"), ("battery", "power_W"),
              ("battery", "remaining"))


def fly(sim, events, n_steps, truth_every):
    """Step ``sim`` n_steps with the events; return (per-step record, truths, status)."""
    rec, truths = [], []
    for k in range(n_steps):
        if k in events:
            events[k](sim)
        sim.step()
        a = sim.actuators
        rec.append(np.concatenate([sim.X, sim.u, sim.env, [sim.t],
                                   [getattr(getattr(a, o), f) for o, f in ACT_FIELDS]]))
        if k % truth_every == 0:
            truths.append(sim.truth())
    return np.array(rec), truths


def _truth_dict(tr):
    return tr if isinstance(tr, dict) else {k: getattr(tr, k) for k in tr.__dataclass_fields__}


def _truth_vec(tr, keys):
    d = _truth_dict(tr)
    return np.concatenate([np.atleast_1d(np.asarray(d[k], dtype=float)) for k in keys])


def _n_steps(name):
    if not NO_JIT:
        return 8000
    return 5000 if name == "touchdown" else 300


@pytest.mark.slow  # 15 scenarios x 8000 steps, each on both paths
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_compiled_step_matches_reference(name):
    v = load_vehicle("default")
    kwargs, events = SCENARIOS[name]
    new = Simulation(v, **kwargs())
    ref = RefSimulation(v, **kwargs())
    n = _n_steps(name)
    rec_new, tr_new = fly(new, events, n, 7)
    rec_ref, tr_ref = fly(ref, events, n, 7)
    scale = np.maximum(np.abs(rec_ref), 1.0)
    err = np.abs(rec_new - rec_ref) / scale
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= RTOL, (name, worst, rec_new[worst], rec_ref[worst])
    assert new.status == ref.status
    if ref.status == "failed":
        assert new.status_text.startswith("simulation left the model's domain")
    assert (new.touchdown is None) == (ref.touchdown is None)
    if ref.touchdown is not None:
        assert new.touchdown["t"] == ref.touchdown["t"]
        for key in ("vertical_m_s", "horizontal_m_s"):
            assert new.touchdown[key] == pytest.approx(ref.touchdown[key], rel=RTOL, abs=RTOL)
    assert len(tr_new) == len(tr_ref)
    da, db = _truth_dict(tr_new[-1]), _truth_dict(tr_ref[-1])
    assert set(da) == set(db)
    for key, want in db.items():  # types and shapes
        got = da[key]
        if isinstance(want, np.ndarray):
            assert isinstance(got, np.ndarray) and got.shape == want.shape, key
        else:
            assert type(got) is type(want), (key, type(got))
    keys = list(db)
    t_new = np.array([_truth_vec(tr, keys) for tr in tr_new])
    t_ref = np.array([_truth_vec(tr, keys) for tr in tr_ref])
    err = np.abs(t_new - t_ref) / np.maximum(np.abs(t_ref), 1.0)
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= RTOL, (name, worst, t_new[worst], t_ref[worst])


@pytest.mark.slow
def test_scenarios_exercise_what_they_claim():
    """The scenarios reach the states they are meant to test (run on the reference)."""
    if NO_JIT:
        pytest.skip("long runs")
    v = load_vehicle("default")
    out = {}
    for name in ("battery_empty", "domain_failure", "touchdown", "stuck_brake", "right_brake_step"):
        kwargs, events = SCENARIOS[name]
        sim = RefSimulation(v, **kwargs())
        rec, _ = fly(sim, events, 8000, 10000)
        out[name] = (sim, rec)
    sim, rec = out["battery_empty"]
    assert sim.actuators.battery.remaining == 0.0 and sim.actuators.motor.thrust_N == 0.0
    assert rec[:, 16].max() > 100.0  # thrust was on before the cut
    assert out["domain_failure"][0].status == "failed"
    assert out["touchdown"][0].status == "landed"
    rec = out["right_brake_step"][1]
    d = np.diff(rec[:, 18])
    assert d.max() == pytest.approx(1.0 / 400.0)  # slew-rate limited
    rec = out["stuck_brake"][1]
    assert rec[3999, 17] == rec[300, 17] > 0.1  # held while stuck


#: Tolerance of the tuple-form kinematics against the array form, in eps * max|component| of the
#: compared vector or matrix (tests/tolerances.py).  The array form multiplies by rotations with
#: ``@`` (a BLAS call, whose rounding depends on the CPU: fused multiply-adds, summation order);
#: the tuple form writes the sums out.  Each output is one rotation stage (a 3-term dot product
#: per component, rows of norm 1) after at most a cross product: <= ~3 ulps of the input's norm
#: per stage, and the input's norm is <= sqrt(3) max|output|, so < 8 ulps of max|output|.
#: Measured here: <= 1.03.  16 leaves a factor 2; a wrong term or angle moves it by >> 1e6.
KIN_ULPS = 16


def test_allocation_free_payload_kinematics_matches_the_array_form():
    from ppg_sitl.model.payload import payload_down, payload_kinematics_t

    v = load_vehicle("default")
    sim = Simulation(v)
    rng = np.random.default_rng(5)
    for _ in range(50):
        X = sim.X + rng.normal(0.0, 0.3, 16)
        r, vp, C_pn, w_p, _, C_cn = payload_kinematics(X, sim._l_c, sim._l_p)
        r_t, vp_t, C_pn_t, w_p_t, C_cn_t = payload_kinematics_t(X, sim._l_c, sim._l_p)
        assert_close_to_norm(r_t, r, KIN_ULPS, "r_ned")
        assert_close_to_norm(vp_t, vp, KIN_ULPS, "v_p_ned")
        assert_close_to_norm(np.reshape(C_pn_t, (3, 3)), C_pn, KIN_ULPS, "C_pn")
        assert_close_to_norm(np.reshape(C_cn_t, (3, 3)), C_cn, KIN_ULPS, "C_cn")
        assert_close_to_norm(w_p_t, w_p, KIN_ULPS, "omega_p")
        assert_close_to_norm([payload_down(X, sim._l_c, sim._l_p)], [X[IN + 2] + r[2]], KIN_ULPS, "down")


def test_truth_from_fields_is_the_dataclass_record():
    from dataclasses import asdict, replace

    from ppg_sitl.sim.truth import Truth

    tr = Simulation(load_vehicle("default")).truth()
    fields = {k: getattr(tr, k) for k in Truth.__dataclass_fields__}
    assert len(vars(tr)) == len(fields)
    same = Truth(**fields)
    assert set(asdict(tr)) == set(asdict(same))
    assert repr(tr) == repr(same)
    assert replace(tr, t=1.0).t == 1.0
    with pytest.raises(AttributeError):  # still frozen
        tr.t = 2.0


def test_bad_power_demand_raises_and_time_stands_still():
    sim = Simulation(load_vehicle("default"))
    sim.step()
    t, X = sim.t, sim.state
    sim.actuators.avionics_W = math.nan
    with pytest.raises(ValueError, match="battery power demand"):
        sim.step()
    assert sim.t == t and sim.steps == 1
    np.testing.assert_array_equal(sim.X, X)


def test_steady_wind_sampled_once_until_it_changes():
    calls = []

    class Counting(WindField):
        def sample(self, *a):
            calls.append(a)
            return super().sample(*a)

    w = Counting(3.0, 0.0)
    sim = Simulation(load_vehicle("default"), wind=w)
    for _ in range(10):
        sim.step()
    assert len(calls) == 1
    assert_close_to_norm(sim.env[1:4], [-3.0, 0.0, 0.0], 4, "wind from 0 deg")  # cos/sin: 1 ulp each
    w.from_deg = 90.0
    sim.step()
    sim.step()
    assert len(calls) == 2
    assert_close_to_norm(sim.env[1:4], [0.0, -3.0, 0.0], 4, "wind from 90 deg")
    w.turbulence_sigma_m_s = 0.5
    for _ in range(3):
        sim.step()
    assert len(calls) == 5
    assert sim.truth().wind_ned[1] != -3.0
