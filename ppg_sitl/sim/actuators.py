"""Brake servos, propulsion motor and battery, with failure modes.

All commands are normalised 0..1 (clipped); a NaN or infinite command raises
:class:`ValueError` so a broken controller cannot silently freeze an actuator.
The parameters come from the frozen vehicle sections
:class:`~ppg_sitl.config.vehicle.Brakes`, :class:`~ppg_sitl.config.vehicle.Motor` and
:class:`~ppg_sitl.config.vehicle.Battery`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ppg_sitl.config.vehicle import Battery, Brakes, Motor, Vehicle
from ppg_sitl.model.isa import RHO0_KG_M3 as RHO_SEA_LEVEL  # noqa: E402

# --- state and parameter vectors ------------------------------------------------
# The actuators' state lives in one float64 vector and their parameters in
# another, so the compiled simulation step (:mod:`ppg_sitl.sim.kernel`)
# advances them in place; the Python objects below are views onto these
# vectors (their attributes are properties reading and writing the slots).
# Offsets inside each component's block:
SV_POS, SV_TARGET, SV_STUCK, SV_BROKEN = 0, 1, 2, 3  #: servo state
SM_THROTTLE, SM_SPOOL, SM_FAILED, SM_POWERED, SM_THRUST, SM_POWER = 0, 1, 2, 3, 4, 5  #: motor state
SB_CONSUMED, SB_CURRENT, SB_POWER, SB_FAILED, SB_VOLTAGE = 0, 1, 2, 3, 4  #: battery state
PV_MAX, PV_RATE = 0, 1  #: servo parameters
PM_STATIC, PM_V0, PM_TAU, PM_AREA, PM_EFF = 0, 1, 2, 3, 4  #: motor parameters
PB_CELLS, PB_CAP_AH, PB_FULL, PB_EMPTY, PB_R, PB_AVIONICS = 0, 1, 2, 3, 4, 5  #: battery parameters
N_SERVO, N_MOTOR, N_BATTERY = 4, 6, 5
NP_SERVO, NP_MOTOR, NP_BATTERY = 2, 5, 6
# blocks of the combined vectors of :class:`Actuators`
S_LEFT, S_RIGHT, S_MOTOR, S_BATTERY = 0, 4, 8, 14
N_ACT_STATE = 19
P_LEFT, P_RIGHT, P_MOTOR, P_BATTERY = 0, 2, 4, 9
N_ACT_PARAMS = 15


def _check_command(name: str, x: float) -> float:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"{name} command must be finite, got {x}")
    return min(max(x, 0.0), 1.0)


def _check_dt(dt: float) -> float:
    dt = float(dt)
    if not (dt >= 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt must be finite and >= 0, got {dt}")
    return dt


def _check_power(power_W: float) -> float:
    power_W = float(power_W)
    if not (power_W >= 0.0 and math.isfinite(power_W)):
        raise ValueError(f"battery power demand must be finite and >= 0, got {power_W}")
    return power_W


def _slot(k: int, doc: str) -> property:
    """A float attribute stored at ``self._s[self._i + k]``."""

    def get(self):
        return self._s.item(self._i + k)

    def put(self, value):
        self._s[self._i + k] = value

    return property(get, put, doc=doc)


def _flag(k: int, doc: str) -> property:
    """A bool attribute stored as 0.0 / 1.0 at ``self._s[self._i + k]``."""

    def get(self):
        return self._s.item(self._i + k) != 0.0

    def put(self, value):
        self._s[self._i + k] = 1.0 if value else 0.0

    return property(get, put, doc=doc)


def _storage(state, i, n_state, pvec, j, n_params):
    if state is None:
        return np.zeros(n_state), 0, np.zeros(n_params), 0
    return state, i, pvec, j


# --- compiled component steps (shared by the objects and the simulation kernel) ------


@njit(cache=True)
def servo_step(s, i, p, j, dt):
    """Advance the servo in block s[i:], parameters p[j:], by dt; return the deflection."""
    if s[i + SV_STUCK] == 0.0:
        max_move = p[j + PV_RATE] * dt
        err = s[i + SV_TARGET] - s[i + SV_POS]
        pos = s[i + SV_POS] + min(max(err, -max_move), max_move)
        s[i + SV_POS] = min(max(pos, 0.0), p[j + PV_MAX])
    return 0.0 if s[i + SV_BROKEN] != 0.0 else s[i + SV_POS]


@njit(cache=True)
def thrust_curve(p, j, spool, airspeed_m_s, rho):
    """Motor thrust (N) at a rotor speed fraction, airspeed and density; parameters p[j:]."""
    if spool <= 0.0:
        return 0.0
    v = max(airspeed_m_s, 0.0)
    jr = v / (spool * p[j + PM_V0])
    return p[j + PM_STATIC] * spool * spool * max(0.0, 1.0 - jr) * rho / RHO_SEA_LEVEL


@njit(cache=True)
def electrical_power(p, j, thrust_N, airspeed_m_s, rho):
    """Motor electrical power (W) for a thrust at an airspeed, momentum theory; parameters p[j:]."""
    if thrust_N <= 0.0:
        return 0.0
    v = max(airspeed_m_s, 0.0)
    vi = 0.5 * (-v + math.sqrt(v * v + 2.0 * thrust_N / (rho * p[j + PM_AREA])))
    return thrust_N * (v + vi) / p[j + PM_EFF]


@njit(cache=True)
def motor_step(s, i, p, j, dt, airspeed_m_s, rho):
    """Advance the motor in block s[i:] by dt; return the thrust, N."""
    off = s[i + SM_FAILED] != 0.0 or s[i + SM_POWERED] == 0.0
    target = 0.0 if off else s[i + SM_THROTTLE]
    spool = target + (s[i + SM_SPOOL] - target) * math.exp(-dt / p[j + PM_TAU])
    s[i + SM_SPOOL] = spool
    thrust = thrust_curve(p, j, spool, airspeed_m_s, rho) if s[i + SM_POWERED] != 0.0 else 0.0
    s[i + SM_THRUST] = thrust
    s[i + SM_POWER] = 0.0 if off else electrical_power(p, j, thrust, airspeed_m_s, rho)
    return thrust


# Open-circuit voltage of a lithium-polymer cell vs state of charge, normalised
# (V - V_empty) / (V_full - V_empty); shape of a typical LiPo discharge curve
# (3.3 V empty, 3.7 V at 20 %, 3.8 V at 50 %, 4.2 V full).
_SOC = np.array([0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.00])
_OCV = np.array([0.0, 0.20, 0.31, 0.44, 0.48, 0.51, 0.55, 0.60, 0.67, 0.74, 0.84, 1.00])


@njit(cache=True)
def _ocv_fraction(x):
    """Piecewise-linear (V - V_empty)/(V_full - V_empty) at a state of charge x in 0..1 (as np.interp)."""
    n = _SOC.shape[0]
    if x <= _SOC[0]:
        return _OCV[0]
    if x >= _SOC[n - 1]:
        return _OCV[n - 1]
    k = 0
    while _SOC[k + 1] <= x:
        k += 1
    slope = (_OCV[k + 1] - _OCV[k]) / (_SOC[k + 1] - _SOC[k])
    return slope * (x - _SOC[k]) + _OCV[k]


@njit(cache=True)
def battery_soc(s, i, p, j):
    return max(0.0, 1.0 - s[i + SB_CONSUMED] / (p[j + PB_CAP_AH] * 1000.0))


@njit(cache=True)
def battery_ocv(p, j, soc):
    """Pack open-circuit voltage (V) at a state of charge; parameters p[j:]."""
    f = _ocv_fraction(min(max(soc, 0.0), 1.0))
    return p[j + PB_CELLS] * (p[j + PB_EMPTY] + f * (p[j + PB_FULL] - p[j + PB_EMPTY]))


@njit(cache=True)
def battery_can_supply(s, i, p, j):
    return s[i + SB_FAILED] == 0.0 and battery_soc(s, i, p, j) > 0.0


@njit(cache=True)
def battery_step(s, i, p, j, dt, power_W):
    """Draw power_W (W, >= 0) for dt s from the battery in block s[i:]."""
    if s[i + SB_FAILED] != 0.0:
        s[i + SB_CURRENT] = 0.0
        s[i + SB_POWER] = 0.0
        s[i + SB_VOLTAGE] = 0.9 * p[j + PB_CELLS] * p[j + PB_EMPTY]
        return
    e = battery_ocv(p, j, battery_soc(s, i, p, j))
    r = p[j + PB_R]
    if not battery_can_supply(s, i, p, j) or power_W == 0.0:
        cur = 0.0
    elif r <= 0.0:
        cur = power_W / e
    else:
        disc = e * e - 4.0 * r * power_W
        cur = e / (2.0 * r) if disc <= 0.0 else (e - math.sqrt(disc)) / (2.0 * r)
    s[i + SB_CURRENT] = cur
    v = e - cur * r
    s[i + SB_VOLTAGE] = v
    s[i + SB_POWER] = v * cur
    cap_mAh = p[j + PB_CAP_AH] * 1000.0
    s[i + SB_CONSUMED] = min(s[i + SB_CONSUMED] + cur * dt / 3.6, cap_mAh)


@njit(cache=True)
def actuators_step(s, p, dt, airspeed_m_s, rho, u):
    """Advance all actuators (combined vectors of :class:`Actuators`) by dt.

    Writes u = [thrust, delta_left, delta_right]; returns False (battery not
    stepped) if the power demand came out negative or not finite.
    """
    dl = servo_step(s, S_LEFT, p, P_LEFT, dt)
    dr = servo_step(s, S_RIGHT, p, P_RIGHT, dt)
    supply = battery_can_supply(s, S_BATTERY, p, P_BATTERY)
    s[S_MOTOR + SM_POWERED] = 1.0 if supply else 0.0
    thrust = motor_step(s, S_MOTOR, p, P_MOTOR, dt, airspeed_m_s, rho)
    u[0] = thrust
    u[1] = dl
    u[2] = dr
    demand = s[S_MOTOR + SM_POWER] + p[P_BATTERY + PB_AVIONICS] if supply else 0.0
    if not (demand >= 0.0 and math.isfinite(demand)):
        return False
    battery_step(s, S_BATTERY, p, P_BATTERY, dt, demand)
    return True


class BrakeServo:
    """One brake-line winch: slew-rate limited, travel 0..max_deflection.

    Deflection is the line pull over the chord (vehicle.py convention).
    Failures: ``stuck = True`` holds the present position whatever the
    command; ``broken = True`` (line broken) gives deflection 0 while the
    winch itself keeps following the command.

    The state lives in ``state[base:base + 4]`` and the parameters in
    ``pvec[pbase:pbase + 2]`` (own arrays unless given, see :class:`Actuators`).
    """

    position = _slot(SV_POS, "winch position, deflection units (pull / chord)")
    target = _slot(SV_TARGET, "commanded deflection")
    stuck = _flag(SV_STUCK, "the servo holds its position")
    broken = _flag(SV_BROKEN, "the line is broken: no deflection reaches the canopy")

    def __init__(self, brakes: Brakes, state=None, base=0, pvec=None, pbase=0):
        self._s, self._i, self._p, self._j = _storage(state, base, N_SERVO, pvec, pbase, NP_SERVO)
        self.params = brakes
        self.position = 0.0
        self.target = 0.0
        self.stuck = False
        self.broken = False

    @property
    def params(self) -> Brakes:
        return self._params

    @params.setter
    def params(self, brakes: Brakes) -> None:
        self._params = brakes
        self._p[self._j + PV_MAX] = brakes.max_deflection
        self._p[self._j + PV_RATE] = brakes.rate_per_s

    def command(self, x: float) -> None:
        """Set the normalised command 0..1 (clipped; NaN/inf raise ValueError)."""
        self.target = _check_command("brake", x) * self._params.max_deflection

    @property
    def deflection(self) -> float:
        """Deflection seen by the canopy (0 if the line is broken)."""
        return 0.0 if self.broken else self.position

    def step(self, dt: float) -> float:
        """Advance by ``dt`` s and return the deflection."""
        return float(servo_step(self._s, self._i, self._p, self._j, _check_dt(dt)))


class MotorModel:
    """Propulsion motor and fixed-pitch propeller.

    State ``spool`` is the rotor speed over full-throttle speed, n/n_max; it
    follows the throttle with a first-order lag ``time_constant_s``
    (discretised exactly: 63.2 % of a step after one time constant).

    Thrust: a fixed-pitch propeller's thrust coefficient falls roughly linearly
    with advance ratio J = V/(nD), C_T = C_T0 (1 - J/J0) (e.g. McCormick,
    *Aerodynamics, Aeronautics and Flight Mechanics*, ch. 6), so

        T = T_static * spool^2 * max(0, 1 - V / (spool * V_0)) * rho / 1.225

    with V_0 = ``zero_thrust_airspeed_m_s`` the zero-thrust airspeed at full
    rpm (at full throttle this is the linear decay T_s (1 - V/V_0)).
    Windmilling (negative) thrust is not modelled.

    Electrical power from actuator-disk momentum theory: T = 2 rho A v_i (V + v_i)
    gives the induced velocity v_i, P_shaft = T (V + v_i), P_el = P_shaft /
    efficiency.  (Momentum theory is the ideal; real propellers need roughly
    1/0.75 more, fold that into ``efficiency`` if wanted.)

    ``failed = True``: the motor stops driving; the rotor spins down with the
    same time constant and thrust decays to 0.  ``powered = False`` (no
    battery): no thrust and no power at once.
    """

    throttle = _slot(SM_THROTTLE, "commanded throttle 0..1")
    spool = _slot(SM_SPOOL, "rotor speed / full-throttle rotor speed")
    failed = _flag(SM_FAILED, "the motor gives no drive")
    powered = _flag(SM_POWERED, "the battery supplies the motor")
    thrust_N = _slot(SM_THRUST, "thrust of the last step, N")
    power_W = _slot(SM_POWER, "electrical power drawn, W")

    def __init__(self, motor: Motor, state=None, base=0, pvec=None, pbase=0):
        self._s, self._i, self._p, self._j = _storage(state, base, N_MOTOR, pvec, pbase, NP_MOTOR)
        self.params = motor
        self.throttle = 0.0
        self.spool = 0.0
        self.failed = False
        self.powered = True
        self.thrust_N = 0.0
        self.power_W = 0.0

    @property
    def params(self) -> Motor:
        return self._params

    @params.setter
    def params(self, motor: Motor) -> None:
        self._params = motor
        p, j = self._p, self._j
        p[j + PM_STATIC] = motor.static_thrust_N
        p[j + PM_V0] = motor.zero_thrust_airspeed_m_s
        p[j + PM_TAU] = motor.time_constant_s
        p[j + PM_AREA] = math.pi * motor.prop_diameter_m**2 / 4.0
        p[j + PM_EFF] = motor.efficiency

    @property
    def disk_area_m2(self) -> float:
        """Propeller disk area, m^2."""
        return self._p.item(self._j + PM_AREA)

    def command(self, throttle: float) -> None:
        self.throttle = _check_command("throttle", throttle)

    def thrust_curve(self, spool: float, airspeed_m_s: float, rho: float) -> float:
        """Thrust (N) at a rotor speed fraction, airspeed (m/s) and density (kg/m^3)."""
        return float(thrust_curve(self._p, self._j, float(spool), float(airspeed_m_s), float(rho)))

    def electrical_power(self, thrust_N: float, airspeed_m_s: float, rho: float) -> float:
        """Electrical power (W) for a thrust at an airspeed, from momentum theory."""
        return float(electrical_power(self._p, self._j, float(thrust_N), float(airspeed_m_s), float(rho)))

    def step(self, dt: float, airspeed_m_s: float, rho: float) -> float:
        """Advance by ``dt`` s; return thrust along X_p, N."""
        return float(motor_step(self._s, self._i, self._p, self._j, _check_dt(dt), float(airspeed_m_s),
                                float(rho)))


class BatteryModel:
    """Battery pack: open-circuit voltage vs state of charge, series resistance.

    Terminal voltage V = OCV(soc) - I R; the current for a demanded power
    solves V I = P, i.e. R I^2 - E I + P = 0, I = (E - sqrt(E^2 - 4 R P)) / (2R).
    A demand above the pack's maximum E^2/(4R) is capped there.  Charge is
    counted in mAh; ``remaining`` = 1 - consumed / capacity.

    ``failed = True``: voltage collapses to 0.9 * cells * cell_empty_V, the pack
    delivers nothing and ``remaining`` reads 0.
    """

    consumed_mAh = _slot(SB_CONSUMED, "charge drawn, mAh")
    current_A = _slot(SB_CURRENT, "current of the last step, A")
    power_W = _slot(SB_POWER, "power actually delivered in the last step, W")
    failed = _flag(SB_FAILED, "the pack has failed")
    voltage_V = _slot(SB_VOLTAGE, "terminal voltage, V")

    def __init__(self, battery: Battery, state=None, base=0, pvec=None, pbase=0):
        self._s, self._i, self._p, self._j = _storage(state, base, N_BATTERY, pvec, pbase, NP_BATTERY)
        self.params = battery
        self.consumed_mAh = 0.0
        self.current_A = 0.0
        self.power_W = 0.0
        self.failed = False
        self.voltage_V = self.open_circuit_voltage()

    @property
    def params(self) -> Battery:
        return self._params

    @params.setter
    def params(self, battery: Battery) -> None:
        self._params = battery
        p, j = self._p, self._j
        p[j + PB_CELLS] = battery.cells
        p[j + PB_CAP_AH] = battery.capacity_Ah
        p[j + PB_FULL] = battery.cell_full_V
        p[j + PB_EMPTY] = battery.cell_empty_V
        p[j + PB_R] = battery.internal_resistance_ohm
        p[j + PB_AVIONICS] = battery.avionics_W

    def open_circuit_voltage(self, soc: float | None = None) -> float:
        """Pack open-circuit voltage (V) at a state of charge (default: present)."""
        s = self._soc() if soc is None else float(soc)
        return float(battery_ocv(self._p, self._j, s))

    def _soc(self) -> float:
        return float(battery_soc(self._s, self._i, self._p, self._j))

    @property
    def remaining(self) -> float:
        """Remaining charge fraction 0..1 (0 when failed)."""
        return 0.0 if self.failed else self._soc()

    @property
    def cell_voltage_V(self) -> float:
        return self.voltage_V / self._params.cells

    @property
    def can_supply(self) -> bool:
        """The pack can deliver power (not failed, not empty)."""
        return bool(battery_can_supply(self._s, self._i, self._p, self._j))

    def step(self, dt: float, power_W: float) -> None:
        """Draw ``power_W`` (W, >= 0) for ``dt`` s."""
        dt = _check_dt(dt)
        battery_step(self._s, self._i, self._p, self._j, dt, _check_power(power_W))


class Actuators:
    """Left/right brake servos, motor and battery of one vehicle.

    ``step`` order: brakes, then the motor (powered only if the battery could
    supply at the start of the step), then the battery drains the motor's
    electrical power plus ``battery.avionics_W``.

    All four share one state vector :attr:`state` and one parameter vector
    :attr:`pvec` (layout: the ``S_*``/``P_*`` constants of this module), which
    the compiled simulation step advances in place.
    """

    def __init__(self, vehicle: Vehicle):
        self.state = np.zeros(N_ACT_STATE)
        self.pvec = np.zeros(N_ACT_PARAMS)
        s, p = self.state, self.pvec
        self.left = BrakeServo(vehicle.brakes, s, S_LEFT, p, P_LEFT)
        self.right = BrakeServo(vehicle.brakes, s, S_RIGHT, p, P_RIGHT)
        self.motor = MotorModel(vehicle.motor, s, S_MOTOR, p, P_MOTOR)
        self.battery = BatteryModel(vehicle.battery, s, S_BATTERY, p, P_BATTERY)
        self._u = np.zeros(3)

    @property
    def avionics_W(self) -> float:
        """Avionics load drawn from the battery, W."""
        return self.pvec.item(P_BATTERY + PB_AVIONICS)

    @avionics_W.setter
    def avionics_W(self, watts: float) -> None:
        self.pvec[P_BATTERY + PB_AVIONICS] = watts

    def command(self, brake_left: float, brake_right: float, throttle: float) -> None:
        """Normalised commands 0..1; all three are checked before any is applied."""
        bl = _check_command("brake_left", brake_left)
        br = _check_command("brake_right", brake_right)
        th = _check_command("throttle", throttle)
        self.left.command(bl)
        self.right.command(br)
        self.motor.command(th)

    def step(self, dt: float, airspeed_m_s: float, rho: float) -> tuple[float, float, float]:
        """Advance by ``dt`` s; return (delta_left, delta_right, thrust N)."""
        u = self._u
        if not actuators_step(self.state, self.pvec, _check_dt(dt), float(airspeed_m_s), float(rho), u):
            self.raise_bad_demand()
        return u.item(1), u.item(2), u.item(0)

    def raise_bad_demand(self):
        """Raise the ValueError for a power demand the battery refused (NaN or negative)."""
        _check_power(self.motor.power_W + self.avionics_W)
        raise ValueError("battery power demand must be finite and >= 0")
