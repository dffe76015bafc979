"""The fitted extension as a vehicle overlay: ``base:`` plus the changed keys.

``ppg-sitl simulate --vehicle OVERLAY.yaml`` and ``ppg-sitl run --vehicle OVERLAY.yaml`` load
it onto its base (:func:`ppg_sitl.config.vehicle.load_vehicle`) and fly every effect (``run``:
:class:`ppg_sitl.sim.simulation.Simulation`; ``simulate`` leaves out the turbulence).  Effects the vehicle sections
already describe change those keys (payload mass and inertia, line spring and
damper, apparent-mass factors); the others go to its ``extensions`` section.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import yaml

from ppg_sitl.config.vehicle import VEHICLE_DIR, resolve_vehicle_path
from ppg_sitl.ident.effects import K_ROLL_RIGID, apply_extensions, extension_values

__all__ = ["EXTENSION_EFFECTS", "apply_extensions", "base_reference", "extension_values",
           "overlay_mapping", "write_overlay"]


def overlay_mapping(vehicle, effect: str, values: dict[str, float]) -> dict:
    """The keys an overlay changes for one fitted effect (``values``: parameter -> value).

    The extension effects' parameters are changes on top of the vehicle's own ``extensions``
    (:func:`ppg_sitl.ident.effects.nominal_variant` replays those), so the keys written are the
    vehicle's values plus the fitted ones (a vehicle without extensions: the fitted values);
    misalignment angles add (exact about one axis, to first order otherwise)."""
    v = values
    x = vehicle.extensions
    if effect == "wind":
        return {"extensions": {"wind_n_m_s": x.wind_n_m_s + v["wind_n_m_s"],
                               "wind_e_m_s": x.wind_e_m_s + v["wind_e_m_s"],
                               "wind_d_m_s": x.wind_d_m_s + v["wind_d_m_s"]}}
    if effect == "turbulence":  # (the replay leaves the vehicle's gusts out: absolute values)
        return {"extensions": {"turbulence_sigma_m_s": max(v["sigma_m_s"], 0.0),
                               "turbulence_length_m": max(v["length_m"], 0.0)}}
    if effect == "actuator_lag":
        # (a fitted change may shorten the vehicle's own lag, down to none)
        return {"extensions": {"brake_tau_s": max(x.brake_tau_s + v["brake_tau_s"], 0.0),
                               "motor_tau_s": max(x.motor_tau_s + v["motor_tau_s"], 0.0)}}
    if effect == "thrust_line":
        return {"extensions": {"thrust_offset_m": x.thrust_offset_m + v["offset_m"],
                               "thrust_angle_deg": x.thrust_angle_deg + v["angle_deg"]}}
    if effect == "imu_bias":
        return {"extensions": {"gyro_bias_rad_s": [b + v[f"gyro_bias_{a}"]
                                                   for a, b in zip("xyz", x.gyro_bias_rad_s)],
                               "acc_bias_m_s2": [b + v[f"acc_bias_{a}"]
                                                 for a, b in zip("xyz", x.acc_bias_m_s2)]}}
    if effect == "imu_misalignment":
        return {"extensions": {"imu_misalignment_deg": [
            b + v[k] for k, b in zip(("roll_deg", "pitch_deg", "yaw_deg"), x.imu_misalignment_deg)]}}
    if effect == "mass_error":
        J = vehicle.mass.payload_inertia
        s = v["payload_inertia_scale"]
        return {"mass": {"payload_kg": v["payload_mass_kg"],
                         "payload_inertia": {"xx": J.xx * s, "yy": J.yy * s, "zz": J.zz * s, "xz": J.xz * s}}}
    if effect == "line_twist":
        return {"joints": {"k": v["k"], "c": v["c"]}}
    if effect == "relative_roll":  # (a joint at least K_ROLL_RIGID stiff is the rigid 8-DOF roll)
        rigid = v["k_roll"] >= K_ROLL_RIGID
        return {"extensions": {"k_roll": 0.0 if rigid else v["k_roll"],
                               "c_roll": 0.0 if rigid else max(v["c_roll"], 0.0)}}
    if effect == "apparent_mass":
        am = vehicle.apparent_mass
        return {"apparent_mass": {"scale_translation": [x * v["scale"] for x in am.scale_translation],
                                  "scale_rotation": [x * v["scale"] for x in am.scale_rotation]}}
    raise ValueError(f"{effect}: no vehicle overlay for this effect")


#: the effects an overlay writes into ``extensions`` (the others change vehicle sections)
EXTENSION_EFFECTS = ("wind", "turbulence", "actuator_lag", "thrust_line", "imu_bias", "imu_misalignment",
                     "relative_roll")


def base_reference(vehicle_arg: str, out: Path) -> str:
    """How the overlay names its base: a bundled name, or the base file's absolute path."""
    p = resolve_vehicle_path(vehicle_arg)
    if p.parent.resolve() == VEHICLE_DIR.resolve():
        return p.stem
    return str(p.resolve())


def write_overlay(path: str | Path, vehicle_arg: str, vehicle, effect: str | Sequence[str],
                  values: dict, sigmas: dict | None = None, source: str = "") -> Path:
    """The overlay of ``effect`` -- one name, or every named cause of a combined diagnosis,
    their sections merged in order -- with all the fitted values (and sigmas) in its header."""
    path = Path(path)
    effects = [effect] if isinstance(effect, str) else list(effect)
    joined = "+".join(effects)
    data = {"base": base_reference(vehicle_arg, path), "name": f"{vehicle.name}+{joined}",
            "description": f"{vehicle.name} with the {joined} fitted by ppg-sitl diagnose"
                           + (f" from {source}" if source else "")}
    for name in effects:
        for sec, keys in _plain(overlay_mapping(vehicle, name, values)).items():
            if isinstance(keys, dict) and isinstance(data.get(sec), dict):
                data[sec].update(keys)
            else:
                data[sec] = keys
    head = [f"# written by ppg-sitl diagnose{(' from ' + source) if source else ''}: {joined}"]
    for k, val in values.items():
        s = (sigmas or {}).get(k)
        head.append(f"#   {k} = {val:.6g}" + (f" +- {s:.2g} (1 sigma)" if s is not None else ""))
    path.write_text("\n".join(head) + "\n" + yaml.safe_dump(data, sort_keys=False, width=100))
    return path


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return float(x)
