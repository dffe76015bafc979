"""Vehicle description: YAML files in SI units, validated into a frozen :class:`Vehicle`.

A vehicle file has one mapping per section below.  Every key is checked on
load: an unknown key, a missing value, a wrong type or a value out of bounds
raises :class:`~ppg_sitl.config.schema.SchemaError` naming the file and the key, e.g.
``default.yaml: mass.canopy_kg: -6.4 kg is below the minimum 0 kg``.

Symbols follow Ochi & Watanabe (2011): ``l_c`` (canopy CG to the joint
midpoint O_m along Z_c), ``l_p`` (O_m to the payload CG along Z_p), ``b_p``
(distance between the joints O_mR and O_mL), ``k, c`` (relative-yaw spring per
newton of line tension, and damper, eq. 28), ``k_m, c_m`` (relative-pitch
spring and damper at the joints, eq. 19).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import yaml

from ppg_sitl.config.schema import SchemaError, build, param, to_mapping

VEHICLE_DIR = Path(__file__).parent / "vehicles"


@dataclass(frozen=True, kw_only=True)
class Geometry:
    span_m: float = param(unit="m", gt=0, doc="canopy span b (flat projection used by the paper)")
    chord_m: float = param(unit="m", gt=0, doc="canopy mean chord c")
    thickness_ratio: float = param(0.15, min=0.01, max=0.5, doc="airfoil thickness / chord, t*")
    arc_height_m: float = param(1.5, unit="m", min=0, doc="height of the canopy arc (anhedral), a")
    l_c_m: float = param(unit="m", gt=0, doc="canopy CG to joint midpoint O_m along Z_c, l_c (eq. 1)")
    l_p_m: float = param(unit="m", min=0, doc="O_m to payload CG along Z_p, l_p (eq. 1)")
    b_p_m: float = param(unit="m", gt=0, doc="distance between the two joints, b_p (eq. 18)")

    @property
    def area_m2(self) -> float:
        return self.span_m * self.chord_m

    @property
    def aspect_ratio(self) -> float:
        return self.span_m / self.chord_m


@dataclass(frozen=True, kw_only=True)
class Inertia:
    xx: float = param(unit="kg m^2", gt=0)
    yy: float = param(unit="kg m^2", gt=0)
    zz: float = param(unit="kg m^2", gt=0)
    xz: float = param(0.0, unit="kg m^2", doc="product of inertia -int(x z dm)")

    def matrix(self):
        import numpy as np

        return np.array([[self.xx, 0.0, -self.xz], [0.0, self.yy, 0.0], [-self.xz, 0.0, self.zz]])

    def __post_validate__(self, source: str, path: str) -> None:
        if self.xz**2 >= self.xx * self.zz:
            raise SchemaError(f"{source}: {path}.xz: inertia tensor is not positive definite")


@dataclass(frozen=True, kw_only=True)
class Mass:
    canopy_kg: float = param(unit="kg", gt=0, doc="canopy structural mass m_c")
    payload_kg: float = param(unit="kg", gt=0, doc="payload mass m_p (pilot or fuselage, motor)")
    canopy_inertia: Inertia = param(doc="J_c about the canopy CG in the canopy frame, enclosed air included")
    payload_inertia: Inertia = param(doc="J_p about the payload CG in the payload frame")
    enclosed_air_volume_m3: float = param(unit="m^3", min=0, doc="air enclosed in the canopy; A00 = rho * volume")


@dataclass(frozen=True, kw_only=True)
class ApparentMass:
    """Apparent (added) mass of the canopy, eq. (9)-(10), (23).

    ``lissaman_brown``: the diagonal terms of Lissaman & Brown (1993) from span,
    chord, thickness and arc height, each multiplied by its scale factor.
    Values scale with the local air density.
    """

    model: str = param("lissaman_brown", doc="'lissaman_brown' or 'none'")
    scale_translation: tuple[float, float, float] = param([1.0, 1.0, 1.0], min=0, doc="factors on A, B, C")
    scale_rotation: tuple[float, float, float] = param([1.0, 1.0, 1.0], min=0, doc="factors on I_A, I_B, I_C")

    def __post_validate__(self, source: str, path: str) -> None:
        if self.model not in ("lissaman_brown", "none"):
            raise SchemaError(f"{source}: {path}.model: unknown apparent-mass model {self.model!r}")


@dataclass(frozen=True, kw_only=True)
class Aerodynamics:
    """Canopy stability-derivative model and payload drag (see ppg_sitl/aero.py).

    Angles in radians; rates made non-dimensional with b/2V (lateral) or c/2V
    (longitudinal); brake inputs are delta_e = delta_R + delta_L and
    delta_r = delta_R - delta_L, each deflection the line pull over the chord.
    """

    C_L0: float = param()
    C_L_alpha: float = param(unit="1/rad")
    C_L_alphadot: float = param(0.0, doc="lift per alpha_dot*c/2V, the A_alphad term of eq. (8)")
    C_L_q: float = param(0.0)
    C_L_de: float = param(0.0)
    C_D0: float = param(min=0)
    C_D_alpha2: float = param(0.0, unit="1/rad^2")
    C_D_de: float = param(0.0)
    C_Y_beta: float = param(0.0, unit="1/rad")
    C_Y_p: float = param(0.0)
    C_Y_r: float = param(0.0)
    C_Y_dr: float = param(0.0)
    C_l_beta: float = param(0.0, unit="1/rad")
    C_l_p: float = param(0.0)
    C_l_r: float = param(0.0)
    C_l_dr: float = param(0.0)
    C_m0: float = param(0.0)
    C_m_alpha: float = param(0.0, unit="1/rad")
    C_m_q: float = param(0.0)
    C_m_de: float = param(0.0)
    C_n_beta: float = param(0.0, unit="1/rad")
    C_n_p: float = param(0.0)
    C_n_r: float = param(0.0)
    C_n_dr: float = param(0.0)
    payload_drag_area_m2: float = param(unit="m^2", min=0, doc="payload C_D * S")
    alpha_min_deg: float = param(-5.0, unit="deg", doc="below this the canopy front collapses (model domain)")
    alpha_max_deg: float = param(40.0, unit="deg", doc="above this the canopy stalls (model domain)")


@dataclass(frozen=True, kw_only=True)
class Joints:
    k: float = param(min=0, unit="m/rad", doc="relative-yaw spring per newton of F_cTZ, eq. (28)")
    c: float = param(min=0, unit="N m s/rad", doc="relative-yaw damper, eq. (28)")
    k_m: float = param(min=0, unit="N m/rad", doc="relative-pitch spring at the joints, eq. (19)")
    c_m: float = param(min=0, unit="N m s/rad", doc="relative-pitch damper at the joints, eq. (19)")


@dataclass(frozen=True, kw_only=True)
class Brakes:
    max_deflection: float = param(0.25, gt=0, max=1.5, doc="deflection (pull/chord) at full command")
    rate_per_s: float = param(1.0, gt=0, doc="servo slew rate in deflection units per second")


@dataclass(frozen=True, kw_only=True)
class Motor:
    static_thrust_N: float = param(400.0, min=0, unit="N", doc="thrust at full throttle and zero airspeed")
    zero_thrust_airspeed_m_s: float = param(25.0, gt=0, unit="m/s", doc="airspeed at which thrust falls to zero")
    time_constant_s: float = param(0.3, gt=0, unit="s", doc="spool-up first-order lag")
    prop_diameter_m: float = param(1.25, gt=0, unit="m")
    efficiency: float = param(0.7, gt=0, max=1, doc="electrical to shaft power")


@dataclass(frozen=True, kw_only=True)
class Battery:
    cells: int = param(12, gt=0)
    capacity_Ah: float = param(40.0, gt=0, unit="A h")
    cell_full_V: float = param(4.2, gt=0, unit="V")
    cell_empty_V: float = param(3.3, gt=0, unit="V")
    internal_resistance_ohm: float = param(0.02, min=0, unit="ohm")
    avionics_W: float = param(10.0, min=0, unit="W")


@dataclass(frozen=True, kw_only=True)
class Sensors:
    imu_rate_hz: float = param(200.0, gt=0, unit="Hz")
    accel_noise_m_s2: float = param(0.05, min=0, unit="m/s^2")
    accel_bias_m_s2: float = param(0.05, min=0, unit="m/s^2", doc="1-sigma turn-on bias")
    gyro_noise_rad_s: float = param(0.002, min=0, unit="rad/s")
    gyro_bias_rad_s: float = param(0.001, min=0, unit="rad/s", doc="1-sigma turn-on bias")
    mag_noise_gauss: float = param(0.002, min=0, unit="gauss")
    mag_field_gauss: float = param(0.48, gt=0, unit="gauss")
    mag_declination_deg: float = param(0.0, unit="deg")
    mag_inclination_deg: float = param(50.0, unit="deg")
    baro_noise_pa: float = param(2.0, min=0, unit="Pa")
    diff_pressure_noise_pa: float = param(0.5, min=0, unit="Pa")
    temperature_noise_K: float = param(0.05, min=0, unit="K")
    gps_rate_hz: float = param(5.0, gt=0, unit="Hz")
    gps_latency_s: float = param(0.1, min=0, unit="s")
    gps_fix_type: int = param(3, min=0, max=6)
    gps_satellites: int = param(12, min=0, max=64)
    gps_eph_m: float = param(1.2, min=0, unit="m", doc="horizontal 1-sigma position error")
    gps_epv_m: float = param(2.0, min=0, unit="m", doc="vertical 1-sigma position error")
    gps_vel_noise_m_s: float = param(0.1, min=0, unit="m/s")


@dataclass(frozen=True, kw_only=True)
class SimulationSettings:
    """The ``simulation`` section of a vehicle file (not :class:`ppg_sitl.sim.simulation.Simulation`)."""

    physics_rate_hz: float = param(400.0, min=50, max=10000, unit="Hz", doc="fixed RK4 step rate")


@dataclass(frozen=True, kw_only=True)
class Extensions:
    """Effects beyond the paper's model, fitted by ``ppg-sitl diagnose`` (all zero: the paper's model).

    Flown by ``ppg-sitl simulate`` and ``ppg-sitl run``: the wind, the input lags, the thrust
    line and the relative-roll joint change the dynamics; the IMU errors change the payload IMU
    (``simulate``'s IMU columns, ``run``'s sensor model, which the autopilot and HIGHRES_IMU
    see).  The turbulence is flown by ``run`` only (``simulate`` is deterministic).
    """

    wind_n_m_s: float = param(0.0, unit="m/s", doc="steady wind, velocity of the air, north")
    wind_e_m_s: float = param(0.0, unit="m/s", doc="steady wind, east")
    wind_d_m_s: float = param(0.0, unit="m/s", doc="steady wind, down")
    brake_tau_s: float = param(0.0, min=0, unit="s", doc="first-order lag of the brake deflections")
    motor_tau_s: float = param(0.0, min=0, unit="s", doc="first-order lag of the thrust")
    thrust_offset_m: float = param(0.0, unit="m", doc="thrust line below the payload CG")
    thrust_angle_deg: float = param(0.0, unit="deg", doc="thrust line tilted up from X_p")
    gyro_bias_rad_s: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="rad/s")
    acc_bias_m_s2: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="m/s^2")
    imu_misalignment_deg: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), unit="deg", doc="IMU axes rotated from the payload axes (roll, pitch, yaw)")
    k_roll: float = param(0.0, min=0, unit="N m/rad",
                          doc="canopy-payload relative-roll spring (0: rigid roll, the 8-DOF model; "
                              "> 0: the 9-DOF model of ppg_sitl.model.dynamics9)")
    c_roll: float = param(0.0, min=0, unit="N m s/rad", doc="relative-roll damper (with k_roll)")
    turbulence_sigma_m_s: float = param(0.0, min=0, unit="m/s",
                                        doc="turbulence intensity, per axis (ppg-sitl run's Dryden field)")
    turbulence_length_m: float = param(0.0, min=0, unit="m",
                                       doc="turbulence scale length (0: the MIL-F-8785C lengths by height)")

    def active(self) -> bool:
        flat = []
        for v in dataclasses.astuple(self):
            flat.extend(v if isinstance(v, (list, tuple)) else [v])
        return any(float(x) != 0.0 for x in flat)


@dataclass(frozen=True, kw_only=True)
class Vehicle:
    name: str = param()
    description: str = param("")
    geometry: Geometry = param()
    mass: Mass = param()
    apparent_mass: ApparentMass = param()
    aerodynamics: Aerodynamics = param()
    joints: Joints = param()
    brakes: Brakes = param(Brakes())
    motor: Motor = param(Motor())
    battery: Battery = param(Battery())
    sensors: Sensors = param(Sensors())
    simulation: SimulationSettings = param(SimulationSettings())
    extensions: Extensions = param(Extensions())

    def replace(self, **sections) -> Vehicle:
        return dataclasses.replace(self, **sections)


def list_vehicles() -> list[str]:
    """Names of the vehicles bundled with the package."""
    return sorted(p.stem for p in VEHICLE_DIR.glob("*.yaml"))


def resolve_vehicle_path(name_or_file: str | Path) -> Path:
    """A bundled vehicle's name (``default``) or a path to a YAML file."""
    p = Path(name_or_file)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise SchemaError(f"{p}: vehicle file not found")
        return p
    bundled = VEHICLE_DIR / f"{name_or_file}.yaml"
    if not bundled.is_file():
        raise SchemaError(
            f"unknown vehicle {str(name_or_file)!r} (bundled: {', '.join(list_vehicles())}; or give a .yaml path)"
        )
    return bundled


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _load_mapping(path: Path, seen: tuple = ()) -> dict:
    """A vehicle file's mapping; an overlay (``base: NAME_OR_FILE``) is merged onto its base."""
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise SchemaError(f"{path.name}: not valid YAML: {exc}") from None
    if not isinstance(data, dict) or "base" not in data:
        return data
    data = dict(data)
    base = str(data.pop("base"))
    rel = path.parent / base
    bpath = resolve_vehicle_path(rel if rel.suffix in (".yaml", ".yml") and rel.is_file() else base)
    if bpath.resolve() in seen:
        raise SchemaError(f"{path.name}: base: {base} includes itself")
    return _merge(_load_mapping(bpath, seen + (path.resolve(),)), data)


def load_vehicle(name_or_file: str | Path = "default") -> Vehicle:
    """Load and validate a vehicle by bundled name or file path (an overlay: onto its ``base:``)."""
    path = resolve_vehicle_path(name_or_file)
    return build(Vehicle, _load_mapping(path), source=path.name)


def vehicle_from_mapping(data: dict, source: str = "<mapping>") -> Vehicle:
    return build(Vehicle, data, source=source)


def dump_vehicle(vehicle: Vehicle, path: str | Path, header: str = "") -> None:
    """Write a vehicle as YAML (the inverse of :func:`load_vehicle`)."""
    data = to_mapping(vehicle)
    if not vehicle.extensions.active():
        data.pop("extensions", None)
    text = yaml.safe_dump(data, sort_keys=False, width=100)
    Path(path).write_text((header + "\n" if header else "") + text)
