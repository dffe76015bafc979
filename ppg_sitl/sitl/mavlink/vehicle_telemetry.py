"""The vehicle's telemetry messages, encoded from the process's state.

One method per message id (see ``ENCODERS``); each returns a pymavlink
message or None (nothing to say: no autopilot output, a stopped vehicle's
state).  They read the vehicle process (its simulation's :class:`Truth` and
sensors, the input mixer, the modes, the links) and never change it; they
never draw a sensor sample either: HIGHRES_IMU and HIL_SENSOR report the
latest IMU sample of the process's sensor schedule, GPS_RAW_INT and HIL_GPS
its latest fix (:mod:`ppg_sitl.sitl.sensing`).

Numbers are made safe for the wire: every float that may be non-finite goes
through :func:`fin`, every scaled integer through :func:`i16` / :func:`u16`,
so a bad value is clipped rather than raising in the middle of a tick.
"""

from __future__ import annotations

import math

from ppg_sitl.model.isa import G0_M_S2
from ppg_sitl.sim.geo import ned_to_geodetic
from ppg_sitl.sitl.contracts import has
from ppg_sitl.sitl.mavlink.dialect import mavlink
from ppg_sitl.sitl.mavlink.inputs import FUNC_BRAKE_LEFT, FUNC_BRAKE_RIGHT, FUNC_THROTTLE

M = mavlink
MG_PER_M_S2 = 1000.0 / G0_M_S2

SENSORS_PRESENT = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
                   | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
                   | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_SENSOR_PROPULSION
                   | M.MAV_SYS_STATUS_PREARM_CHECK)


def fin(x) -> float:
    """``x`` as a finite float (0 for NaN, infinities and non-numbers)."""
    try:
        x = float(x)
    except (TypeError, ValueError):
        return 0.0
    return x if math.isfinite(x) else 0.0


def i16(x: float) -> int:
    """A scaled value as int16, clipped (NaN -> 0; infinities clip)."""
    x = float(x)
    if x != x:
        return 0
    return -32767 if x < -32767.0 else 32767 if x > 32767.0 else int(round(x))


def u16(x: float) -> int:
    """A scaled value as uint16 below the 65535 'unknown' marker, clipped (NaN -> 0)."""
    x = float(x)
    if x != x:
        return 0
    return 0 if x < 0.0 else 65534 if x > 65534.0 else int(round(x))


def i32(x: float) -> int:
    """A scaled value as int32, clipped (NaN -> 0; infinities clip): positions, altitudes in mm."""
    x = float(x)
    if x != x:
        return 0
    return -2147483647 if x < -2147483647.0 else 2147483647 if x > 2147483647.0 else int(round(x))


def e7(deg: float) -> int:
    return i32(deg * 1e7)


class VehicleTelemetry:
    """Encodes the telemetry of one :class:`~ppg_sitl.sitl.process.VehicleProcess`."""

    def __init__(self, process):
        self.p = process
        self.encoders = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            M.MAVLINK_MSG_ID_CURRENT_MODE: lambda: self.p.modes.current_mode_msg(),
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: lambda: self.p.mission_proto.current_msg(),
            M.MAVLINK_MSG_ID_RC_CHANNELS: self.rc_channels,
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: self.nav_controller_output,
            M.MAVLINK_MSG_ID_WIND_COV: self.wind_cov,
        }
        #: messages about the flight state: none from a stopped vehicle (never NaN)
        self.state_encoders = {
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            M.MAVLINK_MSG_ID_HIGHRES_IMU: self.highres_imu,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: self.hil_state_quaternion,
            M.MAVLINK_MSG_ID_HIL_SENSOR: self.hil_sensor,
            M.MAVLINK_MSG_ID_HIL_GPS: self.hil_gps,
        }

    def encode(self, mid: int):
        """The message ``mid`` now, or None."""
        f = self.encoders.get(mid)
        if f is not None:
            return f()
        f = self.state_encoders.get(mid)
        if f is None or self.p.failed:
            return None
        return f(self.p.truth())

    # --- helpers -------------------------------------------------------------
    @property
    def _tb(self) -> int:
        return int(self.p.t * 1000) & 0xFFFFFFFF

    def armed(self) -> bool:
        ap = self.p.autopilot
        return bool(ap.armed) if has(ap, "armed") else self.p.armed

    def gps_ok(self) -> bool:
        return bool(self.p.sim.sensors.gps_enabled)

    def geodetic(self, tr):
        o = self.p.origin
        return ned_to_geodetic(o[0], o[1], o[2], tr.pos_ned)

    def in_failsafe(self) -> bool:
        """An input source that was in control fell silent, or the GCS link is lost."""
        mx = self.p.mixer
        return ((mx.active_source == "trim" and (mx.rc_cmd is not None or mx.ext_cmd is not None))
                or self.p.gcs_link.failsafe)

    # --- status ----------------------------------------------------------------
    def heartbeat(self):
        p = self.p
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed() else 0)
        if p.failed:
            status = M.MAV_STATE_EMERGENCY
        elif p.sim.status == "landed":
            status = M.MAV_STATE_STANDBY
        elif self.in_failsafe():
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE
        return M.MAVLink_heartbeat_message(p.mav_type, M.MAV_AUTOPILOT_GENERIC, base,
                                           p.modes.current_custom_mode, status, 3)

    def system_time(self):
        return M.MAVLink_system_time_message(self.p.timestamp_us(), self._tb)

    def home_position(self):
        h = self.p.home
        return M.MAVLink_home_position_message(e7(h[0]), e7(h[1]), i32(h[2] * 1000), 0.0, 0.0, 0.0,
                                               [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self.p.t * 1e6))

    def extended_sys_state(self):
        landed = M.MAV_LANDED_STATE_ON_GROUND if self.p.sim.status != "flying" else M.MAV_LANDED_STATE_IN_AIR
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)

    def sys_status(self):
        p = self.p
        mx = p.mixer
        present = SENSORS_PRESENT
        enabled = present
        if mx.rc_cmd is None:
            enabled &= ~M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        health = present
        act = p.sim.actuators
        g = p.gps_sample
        if not self.gps_ok() or g is None or g.fix_type < 3:
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        if act.motor.failed:
            health &= ~(M.MAV_SYS_STATUS_SENSOR_PROPULSION | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
        if act.left.stuck or act.right.stuck or act.left.broken or act.right.broken:
            health &= ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        if act.battery.failed:
            health &= ~M.MAV_SYS_STATUS_SENSOR_BATTERY
        if mx.rc_cmd is not None and not mx.rc_active:
            health &= ~M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        if p.failed or health != present:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        # the geofence bit is healthy unless the autopilot reports a breach (MAVProxy says "fence
        # breach" when the bit is clear)
        if not (has(p.autopilot, "fence_breached") and p.autopilot.fence_breached):
            health |= M.MAV_SYS_STATUS_GEOFENCE
        b = act.battery
        rem = int(round(100 * fin(b.remaining)))
        return M.MAVLink_sys_status_message(present, enabled, health, 0, u16(fin(b.voltage_V) * 1000),
                                            i16(fin(b.current_A) * 100), max(-1, min(100, rem)),
                                            0, 0, 0, 0, 0, 0)

    def battery_status(self):
        b = self.p.sim.actuators.battery
        cells = self.p.vehicle.battery.cells
        v = fin(b.voltage_V)
        cell_mv = min(65534, int(round(v / cells * 1000)))
        volts = [cell_mv if i < cells else 65535 for i in range(10)]
        ext = [cell_mv if 10 + i < cells else 0 for i in range(4)]
        if cells > 14:  # cannot list them: total in the first cell
            volts = [min(65534, int(v * 1000))] + [65535] * 9
            ext = [0] * 4
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, volts,
            i16(fin(b.current_A) * 100), int(fin(b.consumed_mAh)), -1,
            max(0, min(100, int(round(100 * fin(b.remaining))))), 0,
            M.MAV_BATTERY_CHARGE_STATE_FAILED if b.failed else M.MAV_BATTERY_CHARGE_STATE_OK, ext, 0, 0)

    def rc_channels(self):
        mx = self.p.mixer
        pwm = [v if v else 0 for v in mx.rc_pwm]
        seen = mx.rc_cmd is not None
        rssi = 255 if mx.rc_active else (0 if seen else 255)
        return M.MAVLink_rc_channels_message(self._tb, 8 if seen else 0, *pwm[:18], rssi)

    def servo_output_raw(self):
        cmd = self.p.applied_command
        vals = [0] * 16
        for i, s in enumerate(self.p.mixer.cfg.servo):
            if s.function == FUNC_BRAKE_LEFT:
                vals[i] = s.pwm(cmd.brake_left)
            elif s.function == FUNC_BRAKE_RIGHT:
                vals[i] = s.pwm(cmd.brake_right)
            elif s.function == FUNC_THROTTLE:
                vals[i] = s.pwm(cmd.throttle)
        return M.MAVLink_servo_output_raw_message(int(self.p.t * 1e6) & 0xFFFFFFFF, 0, *vals)

    def nav_controller_output(self):
        nav = getattr(self.p.autopilot, "nav_controller_output", None)
        m = nav() if callable(nav) else None
        if m is not None:  # the autopilot's numbers: a NaN (an estimate not ready) is 0 on the wire
            for f in ("nav_roll", "nav_pitch", "alt_error", "aspd_error", "xtrack_error"):
                setattr(m, f, fin(getattr(m, f)))
        return m

    def wind_cov(self):
        """The autopilot's wind estimate (WIND_COV: wind_x/y/z are the air's velocity, NED)."""
        n = self.estimate()
        if n is None:
            return None
        w = [fin(x) for x in n.wind_ned_m_s.tolist()]
        s = fin(n.wind_sigma_m_s) if math.isfinite(n.wind_sigma_m_s) else math.nan
        # var_horiz is a 1-sigma figure in m/s (common.xml), not a variance
        return M.MAVLink_wind_cov_message(int(self.p.t * 1e6), w[0], w[1], w[2], s, math.nan,
                                          fin(n.alt_msl_m), fin(n.pos_sigma_m), 0.0)  # 0 = unknown

    # --- flight state -------------------------------------------------------------
    # numpy arrays become lists of Python floats first: scalar arithmetic on them is several
    # times cheaper than on numpy scalars, and this is the hot path at --speedup max
    def estimate(self):
        """The autopilot's navigation estimate (NavState), or None: then the truth is reported.

        With the bundled autopilot GLOBAL_POSITION_INT, ATTITUDE(_QUATERNION) and VFR_HUD show
        what the flight controller believes, as a real one does; HIL_STATE_QUATERNION stays
        the truth."""
        ap = self.p.autopilot
        return ap.nav if has(ap, "nav") else None

    def attitude(self, tr):
        n = self.estimate()
        if n is not None:
            w = n.omega_p.tolist()
            return M.MAVLink_attitude_message(self._tb, fin(n.roll), fin(n.pitch), fin(n.yaw),
                                              fin(w[0]), fin(w[1]), fin(w[2]))
        e, w = tr.euler_p.tolist(), tr.omega_p.tolist()
        return M.MAVLink_attitude_message(self._tb, e[0], e[1], e[2], w[0], w[1], w[2])

    def attitude_quaternion(self, tr):
        n = self.estimate()
        if n is not None:
            q, w = [fin(x) for x in n.quat.tolist()], [fin(x) for x in n.omega_p.tolist()]
            return M.MAVLink_attitude_quaternion_message(self._tb, q[0], q[1], q[2], q[3], w[0], w[1], w[2])
        q, w = tr.q_p.tolist(), tr.omega_p.tolist()
        return M.MAVLink_attitude_quaternion_message(self._tb, q[0], q[1], q[2], q[3], w[0], w[1], w[2])

    def global_position_int(self, tr):
        n = self.estimate()
        if n is not None:
            lat, lon, alt = fin(n.lat_deg), fin(n.lon_deg), fin(n.alt_msl_m)
            v = [fin(x) for x in n.vel_ned_m_s.tolist()]
            yaw = fin(n.yaw)
        else:
            lat, lon, alt = self.geodetic(tr)
            v = tr.vel_ned.tolist()
            yaw = float(tr.euler_p[2])
        hdg = int(round(math.degrees(yaw) % 360.0 * 100)) % 36000
        return M.MAVLink_global_position_int_message(
            self._tb, e7(lat), e7(lon), i32(alt * 1000), i32((alt - self.p.home[2]) * 1000),
            i16(v[0] * 100), i16(v[1] * 100), i16(v[2] * 100), hdg)

    def vfr_hud(self, tr):
        thr = int(round(100 * self.p.sim.actuators.motor.throttle))
        n = self.estimate()
        if n is not None:
            v = [fin(x) for x in n.vel_ned_m_s.tolist()]
            return M.MAVLink_vfr_hud_message(fin(n.airspeed_m_s), math.hypot(v[0], v[1]),
                                             int(math.degrees(fin(n.yaw)) % 360.0) % 360, thr,
                                             fin(n.alt_msl_m), fin(n.alt_rate_m_s))
        v = tr.vel_ned.tolist()
        return M.MAVLink_vfr_hud_message(tr.airspeed_m_s, math.hypot(v[0], v[1]),
                                         int(math.degrees(float(tr.euler_p[2])) % 360.0) % 360, thr,
                                         tr.alt_msl_m, -v[2])

    def _imu_fields(self) -> tuple | None:
        """The latest IMU sample of the sensor schedule (reporting never draws a new one)."""
        s = self.p.imu_sample
        if s is None:
            return None
        a, g, mg = s.accel.tolist(), s.gyro.tolist(), s.mag.tolist()
        return (int(s.time_usec), fin(a[0]), fin(a[1]), fin(a[2]), fin(g[0]), fin(g[1]), fin(g[2]), fin(mg[0]),
                fin(mg[1]), fin(mg[2]), fin(s.abs_pressure_hPa), fin(s.diff_pressure_hPa), fin(s.pressure_alt_m),
                fin(s.temperature_C), 0x1FFF, 0)

    def highres_imu(self, tr):
        f = self._imu_fields()
        return None if f is None else M.MAVLink_highres_imu_message(*f)

    def hil_sensor(self, tr):
        """The IMU as PX4's simulator interface sends it (off by default; for an external autopilot)."""
        f = self._imu_fields()
        return None if f is None else M.MAVLink_hil_sensor_message(*f)

    def hil_gps(self, tr):
        """The latest GPS fix in PX4's simulator form (off by default)."""
        g = self.p.gps_sample
        if g is None or not self.gps_ok():
            return M.MAVLink_hil_gps_message(int(self.p.t * 1e6), M.GPS_FIX_TYPE_NO_GPS, 0, 0, 0, 65535, 65535,
                                             65535, 0, 0, 0, 65535, 255, 0, 0)
        v = g.vel_ned
        return M.MAVLink_hil_gps_message(
            int(g.time_usec), int(g.fix_type), e7(g.lat_deg), e7(g.lon_deg), i32(g.alt_msl_m * 1000),
            u16(g.eph_m * 100), u16(g.epv_m * 100), u16(g.ground_speed_m_s * 100), i16(v[0] * 100),
            i16(v[1] * 100), i16(v[2] * 100), u16((g.course_deg % 360.0) * 100), int(g.satellites), 0, 0)

    def gps_raw_int(self, tr):
        g = self.p.gps_sample
        if g is None or not self.gps_ok():
            fix = M.GPS_FIX_TYPE_NO_FIX if self.gps_ok() else M.GPS_FIX_TYPE_NO_GPS
            return M.MAVLink_gps_raw_int_message(int(self.p.t * 1e6), fix, 0, 0, 0, 65535, 65535, 65535,
                                                 65535, 0)
        vel = g.ground_speed_m_s
        return M.MAVLink_gps_raw_int_message(
            int(g.time_usec), int(g.fix_type), e7(g.lat_deg), e7(g.lon_deg), i32(g.alt_msl_m * 1000),
            u16(g.eph_m * 100), u16(g.epv_m * 100), u16(vel * 100),
            u16((g.course_deg % 360.0) * 100) if vel > 0.1 else 65535, int(g.satellites),
            0, int(g.eph_m * 1000), int(g.epv_m * 1000), 200, 0, 0)

    def hil_state_quaternion(self, tr):
        lat, lon, alt = self.geodetic(tr)
        q, w, v, f = tr.q_p.tolist(), tr.omega_p.tolist(), tr.vel_ned.tolist(), tr.specific_force_p.tolist()
        return M.MAVLink_hil_state_quaternion_message(
            int(self.p.t * 1e6), q, w[0], w[1], w[2], e7(lat), e7(lon),
            i32(alt * 1000), i16(v[0] * 100), i16(v[1] * 100), i16(v[2] * 100),
            u16(tr.airspeed_m_s * 100), u16(tr.airspeed_m_s * 100),
            i16(f[0] * MG_PER_M_S2), i16(f[1] * MG_PER_M_S2), i16(f[2] * MG_PER_M_S2))
