"""The fitted extension as a vehicle overlay: ``base:`` plus the changed keys.

``ppg-sitl simulate --vehicle OVERLAY.yaml`` and ``ppg-sitl run --vehicle OVERLAY.yaml`` load
it onto its base (:func:`ppg_sitl.config.vehicle.load_vehicle`) and fly every effect (``run``:
:class:`ppg_sitl.sim.simulation.Simulation`; ``simulate`` leaves out the turbulence).  Effects the vehicle sections
already describe change those keys (payload mass and inertia, line spring and
damper, apparent-mass factors); the others go to its ``extensions`` section.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from ppg_sitl.config.vehicle import VEHICLE_DIR, resolve_vehicle_path


def overlay_mapping(vehicle, effect: str, values: dict[str, float]) -> dict:
    """The keys an overlay changes for one fitted effect (``values``: parameter -> value)."""
    v = values
    if effect == "wind":
        return {"extensions": {"wind_n_m_s": v["wind_n_m_s"], "wind_e_m_s": v["wind_e_m_s"],
                               "wind_d_m_s": v["wind_d_m_s"]}}
    if effect == "turbulence":
        return {"extensions": {"turbulence_sigma_m_s": max(v["sigma_m_s"], 0.0),
                               "turbulence_length_m": max(v["length_m"], 0.0)}}
    if effect == "actuator_lag":
        return {"extensions": {"brake_tau_s": max(v["brake_tau_s"], 0.0),
                               "motor_tau_s": max(v["motor_tau_s"], 0.0)}}
    if effect == "thrust_line":
        return {"extensions": {"thrust_offset_m": v["offset_m"], "thrust_angle_deg": v["angle_deg"]}}
    if effect == "imu_bias":
        return {"extensions": {"gyro_bias_rad_s": [v[f"gyro_bias_{a}"] for a in "xyz"],
                               "acc_bias_m_s2": [v[f"acc_bias_{a}"] for a in "xyz"]}}
    if effect == "imu_misalignment":
        return {"extensions": {"imu_misalignment_deg": [v["roll_deg"], v["pitch_deg"], v["yaw_deg"]]}}
    if effect == "mass_error":
        J = vehicle.mass.payload_inertia
        s = v["payload_inertia_scale"]
        return {"mass": {"payload_kg": v["payload_mass_kg"],
                         "payload_inertia": {"xx": J.xx * s, "yy": J.yy * s, "zz": J.zz * s, "xz": J.xz * s}}}
    if effect == "line_twist":
        return {"joints": {"k": v["k"], "c": v["c"]}}
    if effect == "relative_roll":  # (a joint at least K_ROLL_RIGID stiff is the rigid 8-DOF roll)
        from ppg_sitl.ident.effects import K_ROLL_RIGID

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


def extension_values(ext) -> dict[str, dict[str, float]]:
    """The inverse of :func:`overlay_mapping` for the ``extensions`` section: effect -> its
    parameter values, for every effect the section turns on (all zero: none)."""
    out: dict[str, dict[str, float]] = {}
    if ext.wind_n_m_s or ext.wind_e_m_s or ext.wind_d_m_s:
        out["wind"] = {"wind_n_m_s": ext.wind_n_m_s, "wind_e_m_s": ext.wind_e_m_s,
                       "wind_d_m_s": ext.wind_d_m_s}
    if ext.turbulence_sigma_m_s > 0.0:
        out["turbulence"] = {"sigma_m_s": ext.turbulence_sigma_m_s, "length_m": ext.turbulence_length_m}
    if ext.brake_tau_s > 0.0 or ext.motor_tau_s > 0.0:
        out["actuator_lag"] = {"brake_tau_s": ext.brake_tau_s, "motor_tau_s": ext.motor_tau_s}
    if ext.thrust_offset_m or ext.thrust_angle_deg:
        out["thrust_line"] = {"offset_m": ext.thrust_offset_m, "angle_deg": ext.thrust_angle_deg}
    if any(ext.gyro_bias_rad_s) or any(ext.acc_bias_m_s2):
        out["imu_bias"] = {**{f"gyro_bias_{a}": b for a, b in zip("xyz", ext.gyro_bias_rad_s)},
                           **{f"acc_bias_{a}": b for a, b in zip("xyz", ext.acc_bias_m_s2)}}
    if any(ext.imu_misalignment_deg):
        out["imu_misalignment"] = dict(zip(("roll_deg", "pitch_deg", "yaw_deg"), ext.imu_misalignment_deg))
    if ext.k_roll > 0.0:
        out["relative_roll"] = {"k_roll": ext.k_roll, "c_roll": ext.c_roll}
    return out


def apply_extensions(model, v):
    """Put the vehicle's ``extensions`` into the replay variant ``v`` with the effects' own
    ``apply`` (what the diagnosis's nominal model needs to treat an overlay as the vehicle; the
    turbulence, a random field, is left out).  Returns ``v``."""
    from ppg_sitl.ident import effects as fx

    for name, vals in extension_values(model.vehicle.extensions).items():
        if name != "turbulence":
            e = fx.get(name)
            e.apply(v, fx.values_of(e, model, vals))
    return v


def base_reference(vehicle_arg: str, out: Path) -> str:
    """How the overlay names its base: a bundled name, or the base file's absolute path."""
    p = resolve_vehicle_path(vehicle_arg)
    if p.parent.resolve() == VEHICLE_DIR.resolve():
        return p.stem
    return str(p.resolve())


def write_overlay(path: str | Path, vehicle_arg: str, vehicle, effect: str, values: dict,
                  sigmas: dict | None = None, source: str = "") -> Path:
    path = Path(path)
    data = {"base": base_reference(vehicle_arg, path), "name": f"{vehicle.name}+{effect}",
            "description": f"{vehicle.name} with the {effect} fitted by ppg-sitl diagnose"
                           + (f" from {source}" if source else "")}
    data.update(_plain(overlay_mapping(vehicle, effect, values)))
    head = [f"# written by ppg-sitl diagnose{(' from ' + source) if source else ''}: {effect}"]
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
