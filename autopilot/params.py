"""Parameters of the bundled autopilot's estimator and controller (MAVLink ParamDefs).

Names are at most 16 characters.  ``estimator_params(values)`` and ``gains_from_params(values)``
turn a {name: value} table (e.g. the vehicle's ParamStore) into what the Estimator and the
Controller take.
"""

from __future__ import annotations

from ppg_sitl.sitl.mavlink.params import ParamDef

#: estimator parameters (name, default, min, max, unit, doc)
ESTIMATOR_DEFS: list[ParamDef] = [
    ParamDef("EK_GYR_NSE", 0.003, 0.0, 1.0, "gyro noise used by the filter", "rad/s"),
    ParamDef("EK_GBIAS_NSE", 1e-5, 0.0, 0.01, "gyro bias random walk", "rad/s/s^0.5"),
    ParamDef("EK_ACC_NSE", 0.35, 0.0, 10.0, "accelerometer noise used by the filter", "m/s^2"),
    ParamDef("EK_MAG_NSE", 0.01, 0.0, 1.0, "magnetometer noise used by the filter", "gauss"),
    ParamDef("EK_MAG_DEC", 0.0, -180.0, 180.0, "magnetic declination", "deg"),
    ParamDef("EK_MAG_INC", 50.0, -90.0, 90.0, "magnetic inclination", "deg"),
    ParamDef("EK_GPS_P_NSE", 1.2, 0.05, 100.0, "GPS horizontal position noise (default eph)", "m"),
    ParamDef("EK_GPS_V_NSE", 0.15, 0.01, 10.0, "GPS velocity noise", "m/s"),
    ParamDef("EK_GPS_DELAY", 0.1, 0.0, 1.0, "GPS fix latency", "s"),
    ParamDef("EK_BARO_NSE", 0.5, 0.01, 50.0, "barometric altitude noise", "m"),
    ParamDef("EK_TAS_NSE", 0.3, 0.01, 10.0, "airspeed noise used by the filter", "m/s"),
    ParamDef("EK_WIND_NSE", 0.05, 0.0, 5.0, "wind random walk", "m/s/s^0.5"),
    ParamDef("EK_ALPHA", 15.0, -10.0, 40.0,
             "angle between the payload x axis and the air velocity in pitch (canopy AoA + payload "
             "pitch offset) used to turn the pitot airspeed into an air-velocity vector", "deg"),
]

#: controller parameters; the defaults are the output of `ppg-sitl gains` for the default vehicle
CONTROL_DEFS: list[ParamDef] = [
    ParamDef("AP_ALT_KI", 0.02, 0.0, 10.0, "altitude I-PD: integral gain (thrust / (m s))", "1/(m s)"),
    ParamDef("AP_ALT_KP", 0.08, 0.0, 10.0, "altitude I-PD: proportional gain on altitude", "1/m"),
    ParamDef("AP_ALT_KD", 0.15, 0.0, 10.0, "altitude I-PD: gain on climb rate", "s/m"),
    ParamDef("AP_THR_TRIM", 0.5, 0.0, 1.0, "throttle feed-forward (level-flight trim)"),
    ParamDef("AP_SPD_KI", 0.05, 0.0, 10.0, "speed I-PD: integral gain (brake / (m/s s))", "s/m"),
    ParamDef("AP_SPD_KP", 0.15, 0.0, 10.0, "speed I-PD: proportional gain", "s/m"),
    ParamDef("AP_SPD_KD", 0.0, 0.0, 10.0, "speed I-PD: derivative gain (on -du/dt)", "s^2/m"),
    ParamDef("AP_BRK_TRIM", 0.0, 0.0, 1.0, "symmetric-brake feed-forward"),
    ParamDef("AP_HDG_KI", 0.02, 0.0, 10.0, "heading I-PD: integral gain (brake / (rad s))", "1/s"),
    ParamDef("AP_HDG_KP", 0.3, 0.0, 10.0, "heading I-PD: proportional gain", "1/rad"),
    ParamDef("AP_HDG_KD", 0.3, 0.0, 10.0, "heading I-PD: gain on yaw rate", "s/rad"),
    ParamDef("AP_HDG_RMAX", 0.3, 0.01, 2.0, "heading loop: yaw-rate demand limit", "rad/s"),
    ParamDef("AP_HDG_EMAX", 0.6, 0.05, 3.2, "heading error clip for the loop", "rad"),
]


def param_defs() -> list[ParamDef]:
    """All estimator and controller ParamDefs (fresh objects)."""
    return [ParamDef(d.name, d.default, d.min, d.max, d.doc, d.unit) for d in ESTIMATOR_DEFS + CONTROL_DEFS]


def estimator_defaults() -> dict[str, float]:
    return {d.name: float(d.default) for d in ESTIMATOR_DEFS}


def control_defaults() -> dict[str, float]:
    return {d.name: float(d.default) for d in CONTROL_DEFS}
