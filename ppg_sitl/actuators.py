"""Brake servos, propulsion motor and battery, with failure modes.

All commands are normalised 0..1 (clipped); a NaN or infinite command raises
:class:`ValueError` so a broken controller cannot silently freeze an actuator.
The parameters come from the frozen vehicle sections
:class:`~ppg_sitl.vehicle.Brakes`, :class:`~ppg_sitl.vehicle.Motor` and
:class:`~ppg_sitl.vehicle.Battery`.
"""

from __future__ import annotations

import math

import numpy as np

from .vehicle import Battery, Brakes, Motor, Vehicle

RHO_SEA_LEVEL = 1.225  #: ISA sea-level density, kg/m^3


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


class BrakeServo:
    """One brake-line winch: slew-rate limited, travel 0..max_deflection.

    Deflection is the line pull over the chord (vehicle.py convention).
    Failures: ``stuck = True`` holds the present position whatever the
    command; ``broken = True`` (line broken) gives deflection 0 while the
    winch itself keeps following the command.
    """

    def __init__(self, brakes: Brakes):
        self.params = brakes
        self.position = 0.0  #: winch position, deflection units (pull / chord)
        self.target = 0.0  #: commanded deflection
        self.stuck = False
        self.broken = False

    def command(self, x: float) -> None:
        """Set the normalised command 0..1 (clipped; NaN/inf raise ValueError)."""
        self.target = _check_command("brake", x) * self.params.max_deflection

    @property
    def deflection(self) -> float:
        """Deflection seen by the canopy (0 if the line is broken)."""
        return 0.0 if self.broken else self.position

    def step(self, dt: float) -> float:
        """Advance by ``dt`` s and return the deflection."""
        dt = _check_dt(dt)
        if not self.stuck:
            max_move = self.params.rate_per_s * dt
            err = self.target - self.position
            self.position += min(max(err, -max_move), max_move)
            self.position = min(max(self.position, 0.0), self.params.max_deflection)
        return self.deflection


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

    def __init__(self, motor: Motor):
        self.params = motor
        self.throttle = 0.0  #: commanded throttle 0..1
        self.spool = 0.0  #: rotor speed / full-throttle rotor speed
        self.failed = False
        self.powered = True
        self.thrust_N = 0.0
        self.power_W = 0.0  #: electrical power drawn, W
        self.disk_area_m2 = math.pi * motor.prop_diameter_m**2 / 4.0

    def command(self, throttle: float) -> None:
        self.throttle = _check_command("throttle", throttle)

    def thrust_curve(self, spool: float, airspeed_m_s: float, rho: float) -> float:
        """Thrust (N) at a rotor speed fraction, airspeed (m/s) and density (kg/m^3)."""
        if spool <= 0.0:
            return 0.0
        v = max(airspeed_m_s, 0.0)
        j = v / (spool * self.params.zero_thrust_airspeed_m_s)
        return self.params.static_thrust_N * spool * spool * max(0.0, 1.0 - j) * rho / RHO_SEA_LEVEL

    def electrical_power(self, thrust_N: float, airspeed_m_s: float, rho: float) -> float:
        """Electrical power (W) for a thrust at an airspeed, from momentum theory."""
        if thrust_N <= 0.0:
            return 0.0
        v = max(airspeed_m_s, 0.0)
        vi = 0.5 * (-v + math.sqrt(v * v + 2.0 * thrust_N / (rho * self.disk_area_m2)))
        return thrust_N * (v + vi) / self.params.efficiency

    def step(self, dt: float, airspeed_m_s: float, rho: float) -> float:
        """Advance by ``dt`` s; return thrust along X_p, N."""
        dt = _check_dt(dt)
        target = 0.0 if (self.failed or not self.powered) else self.throttle
        self.spool = target + (self.spool - target) * math.exp(-dt / self.params.time_constant_s)
        if self.powered:
            self.thrust_N = self.thrust_curve(self.spool, airspeed_m_s, rho)
        else:
            self.thrust_N = 0.0
        if self.failed or not self.powered:
            self.power_W = 0.0
        else:
            self.power_W = self.electrical_power(self.thrust_N, airspeed_m_s, rho)
        return self.thrust_N


# Open-circuit voltage of a lithium-polymer cell vs state of charge, normalised
# (V - V_empty) / (V_full - V_empty); shape of a typical LiPo discharge curve
# (3.3 V empty, 3.7 V at 20 %, 3.8 V at 50 %, 4.2 V full).
_SOC = np.array([0.0, 0.05, 0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 1.00])
_OCV = np.array([0.0, 0.20, 0.31, 0.44, 0.48, 0.51, 0.55, 0.60, 0.67, 0.74, 0.84, 1.00])


class BatteryModel:
    """Battery pack: open-circuit voltage vs state of charge, series resistance.

    Terminal voltage V = OCV(soc) - I R; the current for a demanded power
    solves V I = P, i.e. R I^2 - E I + P = 0, I = (E - sqrt(E^2 - 4 R P)) / (2R).
    A demand above the pack's maximum E^2/(4R) is capped there.  Charge is
    counted in mAh; ``remaining`` = 1 - consumed / capacity.

    ``failed = True``: voltage collapses to 0.9 * cells * cell_empty_V, the pack
    delivers nothing and ``remaining`` reads 0.
    """

    def __init__(self, battery: Battery):
        self.params = battery
        self.consumed_mAh = 0.0
        self.current_A = 0.0
        self.power_W = 0.0  #: power actually delivered in the last step, W
        self.failed = False
        self.voltage_V = self.open_circuit_voltage()

    def open_circuit_voltage(self, soc: float | None = None) -> float:
        """Pack open-circuit voltage (V) at a state of charge (default: present)."""
        p = self.params
        s = self._soc() if soc is None else soc
        f = float(np.interp(min(max(s, 0.0), 1.0), _SOC, _OCV))
        return p.cells * (p.cell_empty_V + f * (p.cell_full_V - p.cell_empty_V))

    def _soc(self) -> float:
        return max(0.0, 1.0 - self.consumed_mAh / (self.params.capacity_Ah * 1000.0))

    @property
    def remaining(self) -> float:
        """Remaining charge fraction 0..1 (0 when failed)."""
        return 0.0 if self.failed else self._soc()

    @property
    def cell_voltage_V(self) -> float:
        return self.voltage_V / self.params.cells

    @property
    def can_supply(self) -> bool:
        """The pack can deliver power (not failed, not empty)."""
        return not self.failed and self._soc() > 0.0

    def step(self, dt: float, power_W: float) -> None:
        """Draw ``power_W`` (W, >= 0) for ``dt`` s."""
        dt = _check_dt(dt)
        power_W = float(power_W)
        if not (power_W >= 0.0 and math.isfinite(power_W)):
            raise ValueError(f"battery power demand must be finite and >= 0, got {power_W}")
        if self.failed:
            self.current_A = 0.0
            self.power_W = 0.0
            self.voltage_V = 0.9 * self.params.cells * self.params.cell_empty_V
            return
        e = self.open_circuit_voltage()
        r = self.params.internal_resistance_ohm
        if not self.can_supply or power_W == 0.0:
            i = 0.0
        elif r <= 0.0:
            i = power_W / e
        else:
            disc = e * e - 4.0 * r * power_W
            i = e / (2.0 * r) if disc <= 0.0 else (e - math.sqrt(disc)) / (2.0 * r)
        self.current_A = i
        self.voltage_V = e - i * r
        self.power_W = self.voltage_V * i
        cap_mAh = self.params.capacity_Ah * 1000.0
        self.consumed_mAh = min(self.consumed_mAh + i * dt / 3.6, cap_mAh)


class Actuators:
    """Left/right brake servos, motor and battery of one vehicle.

    ``step`` order: brakes, then the motor (powered only if the battery could
    supply at the start of the step), then the battery drains the motor's
    electrical power plus ``battery.avionics_W``.
    """

    def __init__(self, vehicle: Vehicle):
        self.left = BrakeServo(vehicle.brakes)
        self.right = BrakeServo(vehicle.brakes)
        self.motor = MotorModel(vehicle.motor)
        self.battery = BatteryModel(vehicle.battery)
        self.avionics_W = vehicle.battery.avionics_W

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
        dl = self.left.step(dt)
        dr = self.right.step(dt)
        self.motor.powered = self.battery.can_supply
        thrust = self.motor.step(dt, airspeed_m_s, rho)
        demand = self.motor.power_W + self.avionics_W if self.battery.can_supply else 0.0
        self.battery.step(dt, demand)
        return dl, dr, thrust
