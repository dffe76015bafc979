"""Parameters of the bundled autopilot's estimator and controller (MAVLink ParamDefs).

Names are at most 16 characters.  ``estimator_params(values)`` and ``gains_from_params(values)``
turn a {name: value} table (e.g. the vehicle's ParamStore) into what the Estimator and the
Controller take.
"""

from __future__ import annotations

from ppg_sitl.sitl.mavlink.param_protocol import ParamDef

#: estimator parameters (name, default, min, max, unit, doc)
ESTIMATOR_DEFS: list[ParamDef] = [
    ParamDef("EK_GYR_NSE", 0.003, 0.0, 1.0, "gyro noise used by the filter", "rad/s"),
    ParamDef("EK_GBIAS_NSE", 1e-5, 0.0, 0.01, "gyro bias random walk", "rad/s/s^0.5"),
    ParamDef("EK_ACC_NSE", 0.35, 0.0, 10.0, "accelerometer noise used by the filter", "m/s^2"),
    ParamDef("EK_MAG_NSE", 0.01, 0.0, 1.0, "magnetometer noise used by the filter", "gauss"),
    ParamDef("EK_MAG_DEC", 0.0, -180.0, 180.0, "magnetic declination", "deg"),
    ParamDef("EK_MAG_INC", 50.0, -90.0, 90.0, "magnetic inclination", "deg"),
    ParamDef("EK_GPS_P_NSE", 0.3, 0.05, 100.0, "GPS position noise floor (else eph/sqrt 2)", "m"),
    ParamDef("EK_GPS_V_NSE", 0.15, 0.01, 10.0, "GPS velocity noise", "m/s"),
    ParamDef("EK_GPS_DELAY", 0.1, 0.0, 1.0, "GPS fix latency", "s"),
    ParamDef("EK_BARO_NSE", 0.5, 0.01, 50.0, "barometric altitude noise", "m"),
    ParamDef("EK_TAS_NSE", 0.3, 0.01, 10.0, "noise of the along-air row (pitot, air direction)", "m/s"),
    ParamDef("EK_WIND_NSE", 0.47, 0.0, 5.0, "wind random walk (moderate turbulence at 150 m: "
             "sigma_u sqrt(2 V / L_u) = 0.47)", "m/s/s^0.5"),
    ParamDef("EK_BETA_NSE", 0.5, 0.05, 10.0,
             "side-slip pseudo-measurement: payload-y air velocity ~ EK_BETA_K V r within this", "m/s"),
    ParamDef("EK_BETA_K", -0.85, -5.0, 5.0,
             "payload-y air velocity per (pitot airspeed x yaw rate) in turns (gains fit)"),
    ParamDef("EK_BETA_MAX", 1.3, 0.0, 10.0, "limit of the side-slip reference", "m/s"),
    ParamDef("EK_ARM", 6.85, 0.0, 50.0, "canopy CG to payload CG distance (swing correction)", "m"),
    ParamDef("EK_BETA_TAU", 1.5, 0.05, 20.0, "low-pass of the yaw rate in the side-slip reference", "s"),
    ParamDef("EK_BETA_R", 2.0, -20.0, 20.0, "side-slip reference per rad/s of yaw rate above its "
             "EK_BETA_TAU low-pass (the canopy yawing into a side gust)", "m/rad"),
    ParamDef("EK_GATE", 5.0, 1.0, 100.0, "innovation gate", "sigma"),
    ParamDef("EK_ALPHA", 11.0, -10.0, 40.0,
             "angle of the air velocity below the payload x axis (turns the pitot reading into "
             "the true airspeed)", "deg"),
    ParamDef("EK_UC_K0", 0.95384, 0.5, 1.5, "canopy u_c / airspeed (cos alpha_c) at EK_UC_U0 (gains fit)"),
    ParamDef("EK_UC_K1", 0.008473, -1.0, 1.0, "slope of u_c / airspeed", "s/m"),
    ParamDef("EK_UC_U0", 8.4, 0.0, 30.0, "airspeed of the u_c fit reference point", "m/s"),
]

#: controller parameters; the defaults are the output of `ppg-sitl gains` for the default vehicle
#: (u_c = 8 m/s, 0 m MSL; tests/test_gains.py checks that the design still gives them)
CONTROL_DEFS: list[ParamDef] = [
    ParamDef("AP_ALT_KI", 4.28955, 0.0, 1000.0, "altitude I-PD: integral gain", "N/(m s)"),
    ParamDef("AP_ALT_KP", 45.0966, 0.0, 10000.0, "altitude I-PD: gain on altitude", "N/m"),
    ParamDef("AP_ALT_KD", 144.708, 0.0, 10000.0, "altitude I-PD: gain on climb rate", "N s/m"),
    ParamDef("AP_THR_FF", 200.371, 0.0, 2000.0, "thrust feed-forward (level-flight trim)", "N"),
    ParamDef("AP_SPD_KI", -0.0141566, -10.0, 10.0, "speed I-PD: integral gain (brake sum per m/s s)", "s/m"),
    ParamDef("AP_SPD_KP", 0.0, -10.0, 10.0, "speed I-PD: gain on u_c (brake sum per m/s)", "s/m"),
    ParamDef("AP_SPD_KD", 0.0, -10.0, 10.0, "speed I-PD: gain on du_c/dt", "s^2/m"),
    ParamDef("AP_BRK_FF", 0.0133167, 0.0, 2.0, "brake-sum feed-forward (trim delta_L + delta_R)"),
    ParamDef("AP_HDG_KI", 0.103947, -10.0, 10.0, "heading I-PD: integral gain (brake difference per rad s)",
             "1/(rad s)"),
    ParamDef("AP_HDG_KP", 0.144491, -10.0, 10.0, "heading I-PD: gain on heading", "1/rad"),
    ParamDef("AP_HDG_KD", 0.0211421, -10.0, 10.0, "heading I-PD: gain on yaw rate", "s/rad"),
    ParamDef("AP_HDG_EMAX", 0.3, 0.05, 3.2, "heading error clip at the integrator", "rad"),
    ParamDef("AP_THR_STATIC", 400.0, 1.0, 10000.0, "motor: static thrust at full throttle", "N"),
    ParamDef("AP_THR_V0", 25.0, 1.0, 200.0, "motor: zero-thrust airspeed at full throttle", "m/s"),
    ParamDef("AP_THR_MAX", 400.0, 0.0, 10000.0, "thrust demand limit", "N"),
    ParamDef("AP_BRK_MAXDEF", 0.25, 0.01, 1.5, "brake deflection at full command"),
    ParamDef("AP_HDG_RMAX", 0.2, 0.01, 1.0, "heading loop: turn-rate limit of the reference", "rad/s"),
    ParamDef("AP_HDG_AMAX", 0.04, 0.001, 10.0, "heading loop: turn-rate change limit of the reference",
             "rad/s^2"),
    ParamDef("AP_HDG_KROLL", 0.0108191, -10.0, 10.0, "heading loop: roll damper (brake difference per rad/s of "
             "payload roll rate)", "s/rad"),
    ParamDef("AP_HDG_KPHI", 0.466026, -10.0, 10.0, "heading loop: roll-angle gain (brake difference per rad "
             "of payload roll)", "1/rad"),
    ParamDef("AP_HDG_NOTCH", 5.03724, 0.0, 100.0, "heading loop: notch on the brake difference at the payload's "
             "relative-yaw mode (0: none)", "rad/s"),
    ParamDef("AP_HDG_NZETA", 0.5, 0.05, 2.0, "heading loop: damping (width) of the brake-difference notch"),
    ParamDef("AP_HDG_RTAU", 0.4, 0.0, 5.0, "heading loop: low-pass of heading and yaw rate", "s"),
    ParamDef("AP_HDG_RFF", 0.857036, 0.0, 10.0, "heading loop: brake difference per rad/s of turn-rate demand",
             "s/rad"),
    ParamDef("AP_REF_TAU", 10.0, 0.0, 1000.0, "I-PD: lag of the proportional parts' zeros behind the set "
             "points (0: PI-D)", "s"),
]


def param_defs() -> list[ParamDef]:
    """All estimator and controller ParamDefs (fresh objects)."""
    return [ParamDef(d.name, d.default, d.min, d.max, d.doc, d.unit) for d in ESTIMATOR_DEFS + CONTROL_DEFS]


def estimator_defaults() -> dict[str, float]:
    return {d.name: float(d.default) for d in ESTIMATOR_DEFS}


def control_defaults() -> dict[str, float]:
    return {d.name: float(d.default) for d in CONTROL_DEFS}
