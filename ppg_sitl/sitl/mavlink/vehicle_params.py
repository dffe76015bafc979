"""The vehicle's parameter table: every simulation setting, REAL32, grouped by prefix.

``SIM_*`` the simulated world (wind, gusts, sensor noise, GPS, failures),
``RC*`` the RC input mapping, ``SERVO*`` the external-autopilot output
mapping, ``FS_GCS_*`` the data-link failsafe, ``MAV_TYPE`` the heartbeat type.  Each change is applied at once
through its callback.
"""

from __future__ import annotations

import logging
import math

from ppg_sitl.sim.atmosphere import WIND_RAMP_S
from ppg_sitl.sitl.mavlink.inputs import N_RC, N_SERVO
from ppg_sitl.sitl.mavlink.param_protocol import ParamDef

log = logging.getLogger(__name__)
_warned: set[str] = set()


def _set_if_present(obj, name: str, value) -> None:
    """Set ``obj.name``; a sensor model without that setting (the kinematic stand-in) warns once."""
    if hasattr(obj, name):
        setattr(obj, name, value)
        return
    key = f"{type(obj).__name__}.{name}"
    if key not in _warned:
        _warned.add(key)
        log.warning("%s has no %s: parameter has no effect", type(obj).__name__, name)


def build_param_defs(p) -> list[ParamDef]:
    """``p`` is the VehicleProcess (it has .sim, .mixer, .vehicle, .mav_type)."""
    v = p.vehicle
    s = v.sensors
    sim = p.sim
    wind = sim.wind
    sens = sim.sensors
    act = sim.actuators
    cfg = p.mixer.cfg
    defs: list[ParamDef] = []

    def add(name, default, lo, hi, doc, apply=None, unit="", integer=False):
        defs.append(ParamDef(name, float(default), lo, hi, doc, unit, integer, apply))

    def flag(name, doc, apply, default=0):
        add(name, default, 0, 1, doc, lambda x: apply(bool(x)), integer=True)

    # -- world ----------------------------------------------------------------
    def steady(attr):
        """A steady-wind change: ramped in over SIM_WIND_RAMP in flight; before the first step
        (start parameters) at once, and the simulation then starts in that air mass."""
        def apply(x):
            ramp = p.params.get("SIM_WIND_RAMP", WIND_RAMP_S) if sim.t > 0.0 else 0.0
            wind.change_steady(sim.t, ramp, **{attr: x})
        return apply

    add("SIM_WIND_SPD", wind.speed_m_s, 0, 40, "steady wind speed", steady("speed_m_s"), "m/s")
    add("SIM_WIND_DIR", wind.from_deg, 0, 360, "direction the wind blows from", steady("from_deg"), "deg")
    add("SIM_WIND_VERT", wind.vertical_m_s, -10, 10, "steady vertical wind, up positive",
        steady("vertical_m_s"), "m/s")
    add("SIM_WIND_RAMP", WIND_RAMP_S, 0, 600,
        "time over which a SIM_WIND_SPD/DIR/VERT change blends in (0: a sharp-edged step)", None, "s")
    add("SIM_WIND_TURB", wind.turbulence_sigma_m_s, 0, 10, "Dryden turbulence sigma",
        lambda x: setattr(wind, "turbulence_sigma_m_s", x), "m/s")
    add("SIM_GUST_SPD", 5.0, 0, 30, "gust peak speed (for SIM_GUST_START)", None, "m/s")
    add("SIM_GUST_DIR", 0.0, 0, 360, "direction the gust blows from", None, "deg")
    add("SIM_GUST_DUR", 3.0, 0.1, 120, "gust duration (1-cosine)", None, "s")

    def gust(x):
        if x < 0:
            return
        a = math.radians(p.params.get("SIM_GUST_DIR", 0.0))
        spd = p.params.get("SIM_GUST_SPD", 5.0)
        wind.add_gust(max(x, sim.t), p.params.get("SIM_GUST_DUR", 3.0),
                      (-spd * math.cos(a), -spd * math.sin(a), 0.0))
        p.event(f"Gust {spd:g} m/s from {math.degrees(a):.0f} deg at t={max(x, sim.t):.1f} s", 6)

    add("SIM_GUST_START", -1, -1, 1e7, "set >= 0: schedule a gust at this sim time (past = now)", gust, "s")

    # -- sensors ----------------------------------------------------------------
    # name, SensorSuite attribute (= vehicle.sensors field), max, unit, meaning; set as is
    sensor_settings = (
        ("SIM_ACC_RND", "accel_noise_m_s2", 20, "m/s/s", "accelerometer white noise"),
        ("SIM_GYR_RND", "gyro_noise_rad_s", 2, "rad/s", "gyro white noise"),
        ("SIM_MAG_RND", "mag_noise_gauss", 2, "gauss", "magnetometer white noise"),
        ("SIM_BARO_RND", "baro_noise_pa", 1000, "Pa", "barometer white noise"),
        ("SIM_ARSPD_RND", "diff_pressure_noise_pa", 100, "Pa", "differential pressure white noise"),
        ("SIM_GPS_HACC", "gps_eph_m", 100, "m", "horizontal 1-sigma position error"),
        ("SIM_GPS_VACC", "gps_epv_m", 100, "m", "vertical 1-sigma position error"),
        ("SIM_GPS_VEL_RND", "gps_vel_noise_m_s", 10, "m/s", "GPS velocity noise"),
        ("SIM_TEMP_RND", "temperature_noise_K", 10, "K", "temperature noise"),
    )
    for name, attr, hi, unit, doc in sensor_settings:
        add(name, getattr(s, attr), 0, hi, doc, lambda x, a=attr: _set_if_present(sens, a, x), unit)

    def set_bias(attr, k, x):
        b = getattr(sens, attr, None)
        if b is None:
            _set_if_present(sens, attr, x)
        else:
            b[k] = x

    for attr, name, lim, unit, what in (("accel_bias", "ACC", 5, "m/s/s", "accelerometer"),
                                        ("gyro_bias", "GYR", 0.5, "rad/s", "gyro")):
        for k, axis in enumerate("XYZ"):
            add(f"SIM_{name}_BIAS_{axis}", float(getattr(sens, attr, [0.0] * 3)[k]), -lim, lim,
                f"{what} bias, payload {axis} (default: the seed's turn-on draw, logged in the truth CSV; "
                "all six SIM_*_BIAS_* 0: no bias)",
                lambda x, a=attr, k=k: set_bias(a, k, x), unit)
    flag("SIM_GPS_DISABLE", "1: the GPS gives no fix", lambda b: _set_if_present(sens, "gps_enabled", not b))
    add("SIM_GPS_FIX", s.gps_fix_type, 0, 6, "GPS fix type reported (3 = 3D)",
        lambda x: _set_if_present(sens, "gps_fix_type", int(x)), integer=True)
    add("SIM_GPS_NUMSATS", s.gps_satellites, 0, 64, "satellites visible",
        lambda x: _set_if_present(sens, "gps_satellites", int(x)), integer=True)
    add("SIM_GPS_LAG_MS", s.gps_latency_s * 1000, 0, 2000, "GPS latency",
        lambda x: _set_if_present(sens, "gps_latency_s", x / 1000.0), "ms")
    add("SIM_GPS_RATE", s.gps_rate_hz, 1, 20, "GPS sample rate", lambda x: p.set_gps_rate(x), "Hz")

    # -- failures ----------------------------------------------------------------
    flag("SIM_ENGINE_FAIL", "1: the motor gives no thrust", lambda b: setattr(act.motor, "failed", b))
    flag("SIM_BRK_L_STUCK", "1: left brake servo stuck where it is", lambda b: setattr(act.left, "stuck", b))
    flag("SIM_BRK_R_STUCK", "1: right brake servo stuck", lambda b: setattr(act.right, "stuck", b))
    flag("SIM_BRK_L_BRK", "1: left brake line broken (no deflection)", lambda b: setattr(act.left, "broken", b))
    flag("SIM_BRK_R_BRK", "1: right brake line broken", lambda b: setattr(act.right, "broken", b))
    flag("SIM_BATT_FAIL", "1: battery fails (no power)", lambda b: setattr(act.battery, "failed", b))
    flag("SIM_RC_FAIL", "1: every RC/joystick input is lost", lambda b: setattr(cfg, "rc_fail", b))

    # -- the clock ----------------------------------------------------------------
    flag("SIM_PAUSE", "1: the simulated clock stands still (no physics or autopilot step; heartbeats, "
         "parameters, missions and commands served on the wall clock); 0: it runs",
         lambda b: p.set_paused(b))
    add("SIM_PAUSE_AT", -1, -1, 1e7, "set >= 0: the clock holds itself (SIM_PAUSE 1, both told) when it "
        "reaches this simulated time (past: at once); -1: never", lambda x: p.set_pause_at(x), "s")

    # -- identity ---------------------------------------------------------------
    add("MAV_TYPE", p.mav_type, 0, 255, "HEARTBEAT type (28 = PARAFOIL)",
        lambda x: setattr(p, "mav_type", int(x)), integer=True)

    # -- ground-station link failsafe -------------------------------------------
    link = p.gcs_link
    flag("FS_GCS_ENABLE", "1: a lost GCS heartbeat triggers the data-link failsafe",
         lambda b: setattr(link, "enabled", b), default=1)
    add("FS_GCS_TIMEOUT", link.timeout_s, 1, 120, "GCS heartbeat silence (sim and wall) before the failsafe",
        lambda x: setattr(link, "timeout_s", x), "s")

    # -- RC input mapping --------------------------------------------------------
    add("RC_FS_TIMEOUT", cfg.rc_timeout_s, 0.1, 60, "RC/joystick silence before the failsafe",
        lambda x: setattr(cfg, "rc_timeout_s", x), "s")
    add("RC_MAP_ROLL", cfg.map_roll, 1, N_RC, "RC channel: roll = differential brake",
        lambda x: setattr(cfg, "map_roll", int(x)), integer=True)
    add("RC_MAP_PITCH", cfg.map_pitch, 1, N_RC, "RC channel: pitch = symmetric brake",
        lambda x: setattr(cfg, "map_pitch", int(x)), integer=True)
    add("RC_MAP_THR", cfg.map_throttle, 1, N_RC, "RC channel: throttle",
        lambda x: setattr(cfg, "map_throttle", int(x)), integer=True)
    for i in range(N_RC):
        c = cfg.rc[i]
        n = i + 1
        add(f"RC{n}_MIN", c.min, 800, 2200, f"RC{n} minimum PWM", lambda x, c=c: setattr(c, "min", x), "us")
        add(f"RC{n}_MAX", c.max, 800, 2200, f"RC{n} maximum PWM", lambda x, c=c: setattr(c, "max", x), "us")
        add(f"RC{n}_TRIM", c.trim, 800, 2200, f"RC{n} trim PWM", lambda x, c=c: setattr(c, "trim", x), "us")
        add(f"RC{n}_REVERSED", 0, 0, 1, f"RC{n} reversed", lambda x, c=c: setattr(c, "reversed", bool(x)),
            integer=True)

    # -- external-autopilot outputs ---------------------------------------------
    add("SERVO_TIMEOUT", cfg.servo_timeout_s, 0.05, 10, "servo/HIL output silence before the failsafe",
        lambda x: setattr(cfg, "servo_timeout_s", x), "s")
    for i in range(N_SERVO):
        c = cfg.servo[i]
        n = i + 1
        add(f"SERVO{n}_FUNCTION", c.function, 0, 3, f"output {n}: 0 none, 1 left brake, 2 right brake, 3 throttle",
            lambda x, c=c: setattr(c, "function", int(x)), integer=True)
        add(f"SERVO{n}_MIN", c.min, 500, 2500, f"output {n} minimum PWM", lambda x, c=c: setattr(c, "min", x), "us")
        add(f"SERVO{n}_MAX", c.max, 500, 2500, f"output {n} maximum PWM", lambda x, c=c: setattr(c, "max", x), "us")
        add(f"SERVO{n}_TRIM", c.trim, 500, 2500, f"output {n} PWM for zero command",
            lambda x, c=c: setattr(c, "trim", x), "us")
        add(f"SERVO{n}_REVERSED", 0, 0, 1, f"output {n} reversed",
            lambda x, c=c: setattr(c, "reversed", bool(x)), integer=True)
    return defs
