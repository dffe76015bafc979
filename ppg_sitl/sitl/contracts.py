"""What the vehicle process expects of the pieces plugged into it, as ``typing.Protocol``s.

:class:`AutopilotSlot`
    The autopilot: ``update(t, imu, gps, inbox) -> ActuatorCommand | None``, called at its
    ``control_rate_hz`` with the latest sensor samples (the sensors are sampled at their own
    rates, :mod:`ppg_sitl.sitl.sensing`; GPS is the latest fix: compare ``time_usec`` for a new
    one) and the messages received for the vehicle since the last call.  None: the RC / servo
    inputs pass through (MANUAL).  The optional members are in :data:`AUTOPILOT_OPTIONAL`; the
    process asks :func:`has` before it uses one.
:class:`SimulatedVehicle`
    The simulation as the process sees it: ``dt``, ``step()``, ``truth()``, ``home``,
    ``status`` / ``status_text`` / ``touchdown``, ``sensors`` (:class:`Sensors`, with the
    :class:`SensorErrors` settings), ``actuators`` (:class:`ActuatorsView`: commands and the
    failure flags), ``wind`` (:class:`WindControl`).  Both
    :class:`ppg_sitl.sim.simulation.Simulation` and the stand-in
    :class:`ppg_sitl.testing.fakesim.FakeSimulation` satisfy it.

The protocols are structural (``runtime_checkable`` for the members' presence only): nothing
has to inherit from them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class AutopilotSlot(Protocol):
    """The required part of the autopilot slot."""

    def update(self, t: float, imu: Any, gps: Any, inbox: list) -> Any:
        """The actuator command (``ActuatorCommand``) at process time ``t``, or None."""


class AutopilotOptional(Protocol):
    """The optional members of the autopilot slot (each may be missing)."""

    control_rate_hz: float  #: default 50 Hz
    armed: bool  #: reported in HEARTBEAT (default: the process's own, disarmed)
    modes: Sequence  #: FlightModes; with custom_mode and set_mode the autopilot owns the modes
    custom_mode: int

    def set_mode(self, mode) -> bool: ...

    def attach(self, process) -> None:
        """Called once the process is built (its params, missions, modes, send, event exist)."""

    def handle_command(self, cmd) -> int | None:
        """A MAV_RESULT for a command the process does not serve (None: unsupported)."""

    def param_defs(self) -> list:
        """Its parameters (``ParamDef``), in the vehicle's table from the start."""

    def on_failsafe(self, kind: str, active: bool) -> None:
        """``"gcs"``: the ground-station link was lost (True) or regained (False)."""

    def nav_controller_output(self) -> Any:
        """A NAV_CONTROLLER_OUTPUT message, or None."""

    nav: Any  #: its navigation estimate (autopilot.nav.NavState) or None: reported instead of the truth
    fence_breached: bool  #: clears the GEOFENCE health bit in SYS_STATUS


#: the names of AutopilotOptional's members
AUTOPILOT_OPTIONAL = ("control_rate_hz", "armed", "modes", "custom_mode", "set_mode", "attach",
                      "handle_command", "param_defs", "on_failsafe", "nav_controller_output", "nav",
                      "fence_breached")


def has(obj, name: str) -> bool:
    """Whether the slot ``obj`` (None: no autopilot) provides the optional member ``name``."""
    return obj is not None and getattr(obj, name, None) is not None


def owns_modes(obj) -> bool:
    """The autopilot owns the flight modes (modes + set_mode); otherwise the vehicle is MANUAL only."""
    return has(obj, "modes") and callable(getattr(obj, "set_mode", None))


@runtime_checkable
class Sensors(Protocol):
    """The sensor suite: samples from a truth record, noise drawn from its own stream."""

    gps_enabled: bool
    gps_rate_hz: float  #: fixes a second (SIM_GPS_RATE sets it)

    def imu(self, truth, noise=None) -> Any: ...

    def gps(self, truth) -> Any:
        """Buffer ``truth``; a fix when one is due, else None."""

    def draw_imu_noise(self) -> Any:
        """The noise of the next IMU sample (the schedule draws it at every IMU tick)."""


class SensorErrors(Protocol):
    """The sensor error settings the SIM_* parameters write (read at every sample).  A stand-in
    may lack some: the parameter then warns once and has no effect (vehicle_params)."""

    accel_noise_m_s2: float
    gyro_noise_rad_s: float
    mag_noise_gauss: float
    baro_noise_pa: float
    diff_pressure_noise_pa: float
    temperature_noise_K: float
    gps_eph_m: float
    gps_epv_m: float
    gps_vel_noise_m_s: float
    gps_latency_s: float
    gps_fix_type: int
    gps_satellites: int
    accel_bias: Any  #: 3-vector, changed in place
    gyro_bias: Any


class ActuatorsView(Protocol):
    """Commanded in 0..1 (ValueError otherwise); its parts carry the failure flags the parameters
    set (``motor.failed``, ``left.stuck`` / ``broken``, ``battery.failed`` ...)."""

    left: Any
    right: Any
    motor: Any
    battery: Any

    def command(self, brake_left: float, brake_right: float, throttle: float) -> None: ...


class WindControl(Protocol):
    """The narrow wind interface the parameters use (SIM_WIND_*, SIM_GUST_*)."""

    speed_m_s: float
    from_deg: float
    vertical_m_s: float
    turbulence_sigma_m_s: float

    def add_gust(self, t_start: float, duration_s: float, peak_ned) -> None: ...

    def change_steady(self, t_s: float, ramp_s: float, speed_m_s: float | None = None,
                      from_deg: float | None = None, vertical_m_s: float | None = None) -> None: ...


@runtime_checkable
class SimulatedVehicle(Protocol):
    """The simulation as the vehicle process drives it."""

    dt: float
    t: float
    home: tuple
    status: str  #: "flying", "landed" or "failed"
    status_text: str
    touchdown: dict | None
    sensors: Sensors
    actuators: ActuatorsView
    wind: WindControl

    def step(self) -> None: ...

    def truth(self) -> Any:
        """The present :class:`~ppg_sitl.sim.truth.Truth`."""
