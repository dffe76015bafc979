"""What ``fly`` records from the link while it flies (the report is computed from this).

Position, velocity, attitude and airspeed come from HIL_STATE_QUATERNION, which
is the simulation's true state (the estimate is in GLOBAL_POSITION_INT and
ATTITUDE); its ``time_usec`` is simulated time, the clock every record uses.
"""

from __future__ import annotations

import math

from ppg_sitl.fly.missionfile import Item, Mission
from ppg_sitl.sitl.mavlink.dialect import mavlink as M

STATE_COLUMNS = ("t", "lat", "lon", "alt", "vn", "ve", "vd", "yaw", "roll", "pitch", "airspeed")


def _euler(q) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


class Recorder:
    def __init__(self, mission: Mission):
        self.mission = mission
        self.items: list[Item] = list(mission.items)
        self.t = 0.0
        self.last = None  #: the latest state row (STATE_COLUMNS)
        self.states: list[tuple] = []
        self.actuators: list[tuple] = []  #: t, brake_left, brake_right, throttle (0..1)
        self.power: list[tuple] = []  #: t, voltage V, current A
        self.energy_Wh = 0.0
        self.consumed_mAh = 0.0  #: BATTERY_STATUS.current_consumed since the first one (cross-check)
        self.consumed_mAh0 = None
        self._last_power = None
        self.reached: list[tuple[float, int]] = []
        self.current: list[tuple[float, int]] = []  #: MISSION_CURRENT changes (t, seq)
        self.mission_state = 0
        self.complete_text_t = None  #: when the vehicle said "Mission complete" (after AUTO)
        self.complete_state_t = None  #: when MISSION_CURRENT first said MISSION_STATE_COMPLETE
        self.landed_t = None  #: when EXTENDED_SYS_STATE first said on the ground
        self.battery: list[tuple[float, float]] = []  #: t, BATTERY_STATUS.current_consumed
        self.texts: list[tuple[float, int, str]] = []
        self.modes: list[tuple[float, int, bool]] = []  #: (t, custom_mode, armed) changes
        self.home = None  #: lat, lon, alt MSL from HOME_POSITION
        self.landed = False
        self.failed_text = ""
        self.uploaded_t = None
        self.auto_t = None
        self.scenario_t0 = None
        self.released_t = None  #: when fly released the vehicle's held clock (SIM_PAUSE 0)
        self.arm_result = None
        self.auto_result = None
        self.completed = False
        self.end_reason = ""
        self.vehicle_exit = None
        self.wall_time_s = 0.0
        self.first_packet_wall = None  #: time.monotonic() of the first state received
        self.flight_wall_s = 0.0  #: from the first state received to the end
        self.end_wall = None  #: time.monotonic() at the end of the flight (before shutdown)
        self.link_counts: dict = {}
        self._first_wall = None
        self._nav_seqs: list[int] = []
        self.set_items(self.items)

    def set_items(self, items: list[Item], scenario_t0=None) -> None:
        self.items = list(items)
        wpl_home = self.mission.wpl_home_item
        self._nav_seqs = [it.seq for it in self.items if it.is_nav and not (wpl_home and it.seq == 0)]

    # ------------------------------------------------------------------ messages
    def on_message(self, m) -> None:
        typ = m.get_type()
        if typ == "HIL_STATE_QUATERNION":
            t = m.time_usec * 1e-6
            roll, pitch, yaw = _euler(m.attitude_quaternion)
            row = (t, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, m.vx * 0.01, m.vy * 0.01, m.vz * 0.01,
                   yaw, roll, pitch, m.true_airspeed * 0.01)
            self.t = t
            if self.last is None:
                import time

                self.first_packet_wall = time.monotonic()
            self.last = row
            self.states.append(row)
        elif typ == "SERVO_OUTPUT_RAW":
            t = m.time_usec * 1e-6
            self.actuators.append((t, (m.servo1_raw - 1000) / 1000.0, (m.servo2_raw - 1000) / 1000.0,
                                   (m.servo3_raw - 1000) / 1000.0))
        elif typ == "SYS_STATUS":
            v, i = m.voltage_battery * 1e-3, m.current_battery * 1e-2
            if m.current_battery < 0:
                i = 0.0
            if self._last_power is not None:
                t0, v0, i0 = self._last_power
                dt = self.t - t0
                if dt > 0:
                    self.energy_Wh += 0.5 * (v0 * i0 + v * i) * dt / 3600.0
            self._last_power = (self.t, v, i)
            self.power.append((self.t, v, i))
        elif typ == "BATTERY_STATUS":
            if self.consumed_mAh0 is None:
                self.consumed_mAh0 = float(m.current_consumed)
            self.consumed_mAh = float(m.current_consumed) - self.consumed_mAh0
            self.battery.append((self.t, float(m.current_consumed)))
        elif typ == "MISSION_ITEM_REACHED":
            self.reached.append((self.t, int(m.seq)))
        elif typ == "MISSION_CURRENT":
            seq = int(m.seq)
            if not self.current or self.current[-1][1] != seq:
                self.current.append((self.t, seq))
            self.mission_state = int(getattr(m, "mission_state", 0) or 0)
            if (self.mission_state == M.MISSION_STATE_COMPLETE and self.auto_t is not None
                    and self.complete_state_t is None):
                self.complete_state_t = self.t
        elif typ == "HEARTBEAT":
            armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            if not self.modes or self.modes[-1][1:] != (m.custom_mode, armed):
                self.modes.append((self.t, int(m.custom_mode), armed))
        elif typ == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            self.texts.append((self.t, int(m.severity), text))
            if "vehicle stopped" in text:
                self.failed_text = text
            if (self.auto_t is not None and self.complete_text_t is None
                    and "mission complete" in text.lower()):
                self.complete_text_t = self.t
        elif typ == "EXTENDED_SYS_STATE":
            self.landed = m.landed_state == M.MAV_LANDED_STATE_ON_GROUND
            if self.landed and self.landed_t is None:
                self.landed_t = self.t
        elif typ == "HOME_POSITION":
            self.home = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)

    # ------------------------------------------------------------------ state
    @property
    def reached_seqs(self) -> set[int]:
        return {s for _, s in self.reached}

    @property
    def waypoints_total(self) -> int:
        return len(self._nav_seqs)

    @property
    def waypoints_reached(self) -> int:
        return len(self.reached_seqs & set(self._nav_seqs))

    def is_complete(self) -> bool:
        sc = self.mission.scenario
        if sc is not None:  # the step was commanded (AUTO accepted) and flown for its duration
            return (self.scenario_t0 is not None and self.auto_result == M.MAV_RESULT_ACCEPTED
                    and self.arm_result == M.MAV_RESULT_ACCEPTED
                    and self.t >= self.scenario_t0 + sc["duration_s"])
        if self.auto_t is None:
            return False
        if self.mission_state == M.MISSION_STATE_COMPLETE or self.complete_text_t is not None:
            return True
        if not self._nav_seqs or self._nav_seqs[-1] not in self.reached_seqs:
            return False
        # a LOITER_TURNS / LOITER_TIME is reached on arrival at its circle; it is done when the
        # vehicle says the mission is complete (MISSION_CURRENT.mission_state or STATUSTEXT)
        last = next(it for it in self.items if it.seq == self._nav_seqs[-1])
        return last.command not in (M.MAV_CMD_NAV_LOITER_TURNS, M.MAV_CMD_NAV_LOITER_TIME)

    def completion_t(self) -> float | None:
        """The simulated time of the event that completed the mission (None: not complete): the
        flight's end is then taken from the vehicle's clock, not from when the client noticed."""
        if not self.is_complete():
            return None
        sc = self.mission.scenario
        if sc is not None:
            return self.scenario_t0 + sc["duration_s"]
        times = [t for t in (self.complete_state_t, self.complete_text_t) if t is not None]
        last = self._nav_seqs[-1] if self._nav_seqs else None
        times += [t for t, s in self.reached if s == last]
        return min(times) if times else self.t

    def truncate(self, t_end: float) -> None:
        """Forget what was recorded after simulated time ``t_end`` (at --speedup max the vehicle
        flies on while the client notices the end: by how much depends on the machine's load)."""
        def cut(rows):
            return [r for r in rows if r[0] <= t_end + 1e-9]

        self.states = cut(self.states)
        self.actuators = cut(self.actuators)
        self.power = cut(self.power)
        self.reached = cut(self.reached)
        self.current = cut(self.current)
        self.texts = cut(self.texts)
        self.modes = cut(self.modes)
        self.battery = cut(self.battery)
        self.last = self.states[-1] if self.states else None
        self.t = min(self.t, t_end)
        e = 0.0
        for (t0, v0, i0), (t1, v1, i1) in zip(self.power, self.power[1:]):
            if t1 > t0:
                e += 0.5 * (v0 * i0 + v1 * i1) * (t1 - t0) / 3600.0
        self.energy_Wh = e
        if self.battery:
            self.consumed_mAh = self.battery[-1][1] - self.battery[0][1]

    def progress_line(self) -> str:
        import time

        now = time.monotonic()
        if self._first_wall is None:
            self._first_wall = (now, self.t)
        w0, t0 = self._first_wall
        ratio = (self.t - t0) / (now - w0) if now > w0 + 0.5 else float("nan")
        cur = self.current[-1][1] if self.current else 0
        if self.last is None:
            return "waiting for the vehicle"
        _, _, _, alt, vn, ve, _, yaw, _, _, air = self.last
        return (f"t={self.t:7.1f} s  wp {self.waypoints_reached}/{self.waypoints_total} (item {cur})  "
                f"alt {alt:6.1f} m  air {air:4.1f} m/s  gnd {math.hypot(vn, ve):4.1f} m/s  "
                f"hdg {math.degrees(yaw) % 360:5.1f}  x{ratio:.0f}")
