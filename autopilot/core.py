"""The bundled autopilot in the vehicle process's slot: Estimator + Guidance + Controller.

``update(t, imu, gps, inbox)`` runs at ``control_rate_hz``: the estimator
takes the sensor samples, the mode picks a target (a loiter circle, the
mission's current item, home, a landing), guidance turns it into altitude /
speed / heading setpoints and the controller into brake and throttle
commands.  MANUAL returns None: the process then applies RC / servo inputs
as without an autopilot.

What it reads besides the sensor samples and the MAVLink messages, through
the process it is attached to: the home position (HOME_POSITION), the
mission store, the RC receiver state (for the RC-loss failsafe) and the
battery monitor (voltage, remaining charge).  Never the true state.

Start: airborne, armed, in LOITER about where it is (``--disarmed``: motor off
until armed).  Arming checks (ARM_CHECK = 1): a 3D GPS fix and a converged
estimator; a refusal says why in a STATUSTEXT.  Arming an armed vehicle is
ACCEPTED.

Commands served (the process serves the rest): COMPONENT_ARM_DISARM,
MISSION_START (param1 first item), NAV_RETURN_TO_LAUNCH, NAV_LOITER_UNLIM
(param3 radius, negative = counter-clockwise; lat/lon 0 = here), NAV_LAND
(lat/lon 0 = here), DO_REPOSITION (GUIDED loiter at lat/lon/alt; param1
speed, param3 radius), DO_CHANGE_SPEED (param2 m/s, -1 no change, -2 back
to CRUISE_SPD), DO_SET_MISSION_CURRENT, DO_PAUSE_CONTINUE, DO_FENCE_ENABLE.
SET_POSITION_TARGET_GLOBAL_INT moves the GUIDED target (in GUIDED only).
"""

from __future__ import annotations

import math

from autopilot import params as ap_params
from autopilot.control import Controller, Setpoint
from autopilot.estimator import Estimator
from autopilot.failsafe import Failsafes, Fence
from autopilot.gains import Gains
from autopilot.guidance import Guidance, GuidanceParams
from autopilot.mission import (
    ABSOLUTE_FRAMES,
    SUPPORTED_COMMANDS,
    LocalFrame,
    MissionEvents,
    MissionRunner,
    Target,
    is_home_item,
)
from autopilot.modes import (
    ACT_NONE,
    ACTION_DOC,
    ACTION_MODE,
    AUTO,
    GUIDED,
    LAND,
    LOITER,
    MANUAL,
    MODES,
    RTL,
    arming_problems,
)
from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.inputs import ActuatorCommand
from ppg_sitl.sitl.mavlink.param_protocol import ParamDef

FORCE_ARM = 21196  #: COMPONENT_ARM_DISARM param2 magic: skip the checks
WIND_TEXT_EVERY_S = 30.0
WIND_CLEAR_S = 10.0
CHECK_EVERY_S = 0.5  #: failsafe checks
GUIDANCE_RATE_HZ = 10.0  #: mode targets, mission sequencing and guidance (the loops run at control_rate_hz)
_MANUAL = object()  #: _navigate's answer in MANUAL: the RC / servo inputs go through


#: the attitude hold before the estimate converges needs the filter's attitude 1-sigma below this
#: (it starts at 3 deg roll/pitch and 10 deg yaw from the accelerometer and magnetometer)
HOLD_ATT_SIGMA_RAD = math.radians(15.0)
HOLD_MIN_AIRSPEED_M_S = 3.0


def _attitude_usable(nav) -> bool:
    """An attitude within HOLD_ATT_SIGMA_RAD, an altitude and an airspeed reading (the speed loop
    engaged on a pitot not read yet, 0 m/s, kicked both brakes to full travel)."""
    s = getattr(nav, "att_sigma_rad", math.inf)
    return (s < HOLD_ATT_SIGMA_RAD and math.isfinite(float(nav.alt_msl_m)) and math.isfinite(float(nav.yaw))
            and float(getattr(nav, "airspeed_m_s", 0.0)) > HOLD_MIN_AIRSPEED_M_S)


def guidance_param_defs() -> list[ParamDef]:
    """The guidance / mission / failsafe parameters (name, default, min, max, doc, unit, integer)."""
    d = [
        ("CRUISE_SPD", 8.0, 5.0, 12.0, "forward speed u_c held in the automatic modes", "m/s", False),
        ("SPD_MIN", 6.5, 4.0, 12.0, "lowest speed DO_CHANGE_SPEED / DO_REPOSITION may ask", "m/s", False),
        ("SPD_MAX", 10.0, 5.0, 15.0, "highest speed DO_CHANGE_SPEED / DO_REPOSITION may ask", "m/s", False),
        ("WP_RADIUS", 30.0, 1.0, 1000.0, "waypoint acceptance radius (item param2 0)", "m", False),
        ("WP_TURN_RAD", 80.0, 0.0, 1000.0, "turn onto the next leg WP_TURN_RAD * tan(turn/2) before a "
                                            "waypoint (0 = at the acceptance radius)", "m", False),
        ("LOITER_RAD", 80.0, 20.0, 2000.0, "loiter radius (LOITER, RTL, item param3 0)", "m", False),
        ("RTL_ALT", 100.0, 0.0, 3000.0, "RTL height above home (0 = the height RTL began at)", "m", False),
        ("L1_PERIOD", 30.0, 5.0, 60.0, "L1 path-following period (tracks and loiter capture)", "s", False),
        ("L1_DAMPING", 0.75, 0.5, 1.0, "L1 path-following damping", "", False),
        ("LAND_APP_ALT", 30.0, 5.0, 300.0, "landing: height of the final approach above ground", "m", False),
        ("LAND_SINK", 1.9, 0.5, 5.0, "landing: motor-off sink rate for the glide distance", "m/s", False),
        ("LAND_FINAL", 150.0, 20.0, 2000.0, "landing: straight final before the motor cut", "m", False),
        ("MIS_HOME_ITEM", 0, 0, 2, "mission item 0: 0 auto (home if NAV_WAYPOINT, absolute frame, "
                                   "current), 1 always home, 2 always flown", "", True),
        ("ARM_CHECK", 1, 0, 1, "1: arming needs a 3D GPS fix and a converged estimator", "", True),
        ("FS_RC_ACTION", 1, 0, 3, "RC loss in MANUAL: " + ACTION_DOC, "", True),
        ("FS_GCS_ACTION", 1, 0, 3, "GCS link loss (FS_GCS_ENABLE 1): " + ACTION_DOC, "", True),
        ("FS_BATT_ACTION", 1, 0, 3, "battery below FS_BATT_PCT: " + ACTION_DOC, "", True),
        ("FS_BATT_PCT", 20.0, 0.0, 100.0, "battery failsafe below this remaining charge", "%", False),
        ("FENCE_ENABLE", 1, 0, 1, "1: an uploaded fence (and FENCE_ALT_MAX) is enforced", "", True),
        ("FENCE_ACTION", 1, 0, 3, "geofence breach: " + ACTION_DOC, "", True),
        ("FENCE_ALT_MAX", 0.0, 0.0, 10000.0, "fence ceiling above home (0 = none)", "m", False),
    ]
    return [ParamDef(n, float(v), lo, hi, doc, unit, integer) for n, v, lo, hi, doc, unit, integer in d]


#: guidance (crab, wind warning, landing direction) sees the estimated wind low-passed with this time
#: constant: the raw estimate moves with the vehicle's own heading swing, and a crab taken from it
#: closes a loop (heading swing -> wind error -> crab -> swing) that held the paper's heading step
#: 8 deg off (4 deg 1 Hz yaw oscillation); 10 s: 2.6 deg; 30 s: 0.75 deg (0.71 with a fixed heading)
GUIDANCE_WIND_TAU_S = 30.0


class Autopilot:
    control_rate_hz = 50.0

    def __init__(self, process=None, *, start_armed: bool | None = None):
        self.process = process
        self.values: dict[str, float] = {}
        for d in guidance_param_defs() + ap_params.param_defs():
            self.values[d.name] = float(d.default)
        self.estimator = Estimator(ap_params.estimator_defaults())
        self.controller = Controller(Gains.from_params(self.values))
        self.guidance = Guidance(GuidanceParams())
        self._apply_guidance_params()
        self._gains_dirty = False
        self.modes = MODES
        self.mode = LOITER
        cfg = getattr(process, "cfg", None)
        if start_armed is None:
            start_armed = not bool(getattr(cfg, "start_disarmed", False))
        self.armed = bool(start_armed)
        self.frame: LocalFrame | None = None
        self.target: Target | None = None
        self._need_target = True  #: the mode's target is set at the first usable estimate
        self._guided: Target | None = None
        self._land_at: tuple[float, float] | None = None
        self.runner: MissionRunner | None = None
        self.mission_complete = False
        self.failsafes = Failsafes()
        self.fence = Fence()
        self._t = None
        self._next_check = 0.0
        self._wind_text = ""
        self._wind_next = 0.0
        self._landed = False
        self._last_cmd = ActuatorCommand(source="autopilot")
        self._mission_current = -1
        self.touchdown: dict | None = None
        self.nav_state = None

    # ------------------------------------------------------------------ slot API
    @property
    def custom_mode(self) -> int:
        return self.mode.custom_mode

    @property
    def fence_breached(self) -> bool:
        """The geofence failsafe is active (SYS_STATUS clears its GEOFENCE health bit)."""
        return self.failsafes.active["fence"]

    @property
    def nav(self):
        """The estimate, once it has converged (the process reports it); else None."""
        n = self.nav_state
        return n if n is not None and n.converged else None

    def param_defs(self) -> list[ParamDef]:
        out = []
        for d in guidance_param_defs() + ap_params.param_defs():
            d.apply = (lambda x, name=d.name: self._param_changed(name, x))
            out.append(d)
        return out

    def attach(self, process) -> None:
        self.process = process
        store = getattr(process, "missions", None)
        if store is not None:
            store.supported_commands = set(SUPPORTED_COMMANDS)
            store.on_change = self._mission_changed
            self._mission_state(M.MISSION_STATE_NOT_STARTED if store.items(0) else M.MISSION_STATE_NO_MISSION, 0)

    def on_failsafe(self, kind: str, active: bool) -> None:
        self._replan = True
        if kind == "gcs":
            self._failsafe("gcs", active, "GCS link lost", self.values["FS_GCS_ACTION"],
                           applies=self.mode in (LOITER, AUTO, GUIDED, MANUAL))

    # ------------------------------------------------------------------ helpers
    def _event(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        ev = getattr(self.process, "event", None)
        if ev is not None:
            ev(text, severity)

    def _send(self, msg) -> None:
        send = getattr(self.process, "send", None)
        if send is not None:
            send(msg)

    def _param_changed(self, name: str, value: float) -> None:
        self.values[name] = float(value)
        if name.startswith("AP_"):
            self._gains_dirty = True
        elif name in self.estimator.params:
            self.estimator.params[name] = float(value)
        else:
            self._apply_guidance_params()

    def _apply_guidance_params(self) -> None:
        v = self.values
        gp = self.guidance.p
        gp.cruise_speed_m_s = v["CRUISE_SPD"]
        gp.l1_period_s = v["L1_PERIOD"]
        gp.l1_damping = v["L1_DAMPING"]
        gp.land_app_alt_m = v["LAND_APP_ALT"]
        gp.land_sink_m_s = v["LAND_SINK"]
        gp.land_final_m = v["LAND_FINAL"]

    def _param(self, name: str) -> float:
        return self.values[name]

    def home(self) -> tuple[float, float, float]:
        """Home (north, east, ground alt MSL) in the local frame."""
        h = getattr(self.process, "home", None)
        if h is None:
            h = self._home_fallback
        n, e = self.frame.ne(h[0], h[1]) if self.frame is not None else (0.0, 0.0)
        return n, e, float(h[2])

    _home_fallback = (0.0, 0.0, 0.0)

    def _pos(self, nav) -> tuple[float, float]:
        return self.frame.ne(nav.lat_deg, nav.lon_deg)

    def _store(self):
        return getattr(self.process, "missions", None)

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode) -> bool:
        if mode not in MODES:
            return False
        self._replan = True
        if mode == AUTO:
            store = self._store()
            items = store.items(0) if store is not None else []
            first = 1 if items and is_home_item(items[0], int(self.values["MIS_HOME_ITEM"])) else 0
            if len(items) <= first:
                self._event("AUTO refused: no mission uploaded", M.MAV_SEVERITY_WARNING)
                return False
        if self.mode is GUIDED and mode is not GUIDED:
            self._guided = None  # GUIDED entered again without a target: a loiter where it is
        if mode != AUTO and self.mode == AUTO and self.runner is not None and not self.mission_complete:
            self._mission_state(M.MISSION_STATE_PAUSED, 2)
        if mode != self.mode or mode in (LOITER, LAND):
            self.mode = mode
            self._need_target = True
            if mode != LAND:
                self.guidance.reset_land()
        return True

    def _enter(self, nav, pos) -> None:
        """Set the target of the mode just entered (at the first usable estimate)."""
        self._need_target = False
        m = self.mode
        alt = nav.alt_msl_m
        r = self.values["LOITER_RAD"]
        if m == LOITER:
            self.target = self._loiter_here(nav, pos, alt, r)
        elif m == GUIDED:
            if self._guided is None:
                self._guided = self._loiter_here(nav, pos, alt, r)
            self.target = self._guided
        elif m == RTL:
            hn, he, halt = self.home()
            ra = self.values["RTL_ALT"]
            self.target = Target("loiter", hn, he, halt + ra if ra > 0 else alt, None, r, 1,
                                 self.values["WP_RADIUS"])
            self._rtl_reported = False
        elif m == LAND:
            n, e = self._land_at if self._land_at is not None else pos
            self._land_at = None
            self.target = Target("land", n, e, self.home()[2], None, r, 1, self.values["WP_RADIUS"])
            self._landed = False
            self.guidance.reset_land()
        elif m == AUTO:
            self._start_mission(nav, pos, None)
        else:
            self.target = None

    def _loiter_here(self, nav, pos, alt, r) -> Target:
        """A clockwise circle that passes through the vehicle, tangent to its course."""
        c = nav.course_rad if nav.ground_speed_m_s > 1.0 else nav.yaw
        n, e = pos[0] - r * math.sin(c), pos[1] + r * math.cos(c)
        return Target("loiter", n, e, alt, None, r, 1, self.values["WP_RADIUS"])

    # ------------------------------------------------------------------ mission
    def _mission_changed(self, mtype: int) -> None:
        self._replan = True
        if mtype == 1:
            self.fence = Fence.from_items(self._store().items(1), self.frame) if self.frame else Fence()
            self._fence_items_pending = self.frame is None
            return
        if mtype != 0:
            return
        self.runner = None
        self.mission_complete = False
        self._mission_current = -1
        store = self._store()
        self._mission_state(M.MISSION_STATE_NOT_STARTED if store is not None and store.items(0)
                            else M.MISSION_STATE_NO_MISSION, 0)
        if self.mode == AUTO:
            self._need_target = True

    _fence_items_pending = False

    def _start_mission(self, nav, pos, seq) -> None:
        store = self._store()
        items = store.items(0) if store is not None else []
        ev = MissionEvents(current=self._on_current, reached=self._on_reached,
                           text=lambda t, s: self._event(t, s), speed=self._set_speed,
                           complete=self._on_complete)
        finished = getattr(store, "mission_state", 0) == M.MISSION_STATE_COMPLETE
        self.runner = MissionRunner(items, self.frame, self.home, self._param, ev)
        self.mission_complete = False
        self._mission_state(M.MISSION_STATE_ACTIVE, 1)
        start = seq
        if start is None and store is not None and store.current > self.runner.first and not finished:
            start = store.current  # resume where it was (a finished mission starts again)
        self.runner.start(start, pos, nav.alt_msl_m)
        self.target = self.runner.target()

    def _on_current(self, seq: int) -> None:
        store = self._store()
        if store is not None:
            store.current = seq
        if seq != self._mission_current:
            self._mission_current = seq
            proto = getattr(self.process, "mission_proto", None)
            if proto is not None:
                self._send(proto.current_msg())

    def _on_reached(self, seq: int) -> None:
        self._send(M.MAVLink_mission_item_reached_message(seq))

    def _on_complete(self) -> None:
        self.mission_complete = True
        self._mission_state(M.MISSION_STATE_COMPLETE, 1)
        proto = getattr(self.process, "mission_proto", None)
        if proto is not None:
            self._send(proto.current_msg())

    def _mission_state(self, state: int, mode: int) -> None:
        """MISSION_CURRENT's mission_state / mission_mode (kept in the mission store)."""
        store = self._store()
        if store is not None:
            store.mission_state = state
            store.mission_mode = mode

    def _set_speed(self, speed: float) -> None:
        v = self.values
        self.guidance.speed_m_s = min(v["SPD_MAX"], max(v["SPD_MIN"], float(speed)))
        self._event(f"Speed {self.guidance.speed_m_s:.1f} m/s")

    # ------------------------------------------------------------------ commands
    def handle_command(self, cmd):
        self._replan = True
        c = cmd.command
        p = cmd.p
        if c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(p(1), p(2))
        if c == M.MAV_CMD_MISSION_START:
            if not self.set_mode(AUTO):
                return M.MAV_RESULT_DENIED
            first = p(1)  # MISSION_START runs the mission from its first item (param1), not resumes
            self._pending_start = int(first) if math.isfinite(first) and first > 0 else 0
            self._need_target = True
            store = self._store()
            if store is not None and self._pending_start < len(store.items(0)):
                store.current = self._pending_start
            return M.MAV_RESULT_ACCEPTED
        if c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._mode_result(RTL)
        if c == M.MAV_CMD_NAV_LOITER_UNLIM:
            pt = self._cmd_point(cmd)
            r = p(3)
            radius = abs(r) if math.isfinite(r) and r != 0 else self.values["LOITER_RAD"]
            if pt is None:
                return self._mode_result(LOITER)
            n, e, alt = pt
            res = self._mode_result(LOITER)
            if res != M.MAV_RESULT_ACCEPTED:
                return res
            self._need_target = False
            self.target = Target("loiter", n, e, alt, None, radius, -1 if (math.isfinite(r) and r < 0) else 1,
                                 self.values["WP_RADIUS"])
            return M.MAV_RESULT_ACCEPTED
        if c == M.MAV_CMD_NAV_LAND:
            pt = self._cmd_point(cmd)
            self._land_at = (pt[0], pt[1]) if pt is not None else None
            return self._mode_result(LAND)
        if c == M.MAV_CMD_DO_REPOSITION:
            return self._reposition(cmd)
        if c == M.MAV_CMD_DO_CHANGE_SPEED:
            s = p(2)
            if not math.isfinite(s):
                return M.MAV_RESULT_DENIED
            if s == -2:
                self.guidance.speed_m_s = None
            elif s > 0:
                self._set_speed(s)
            elif s != -1:
                return M.MAV_RESULT_DENIED
            return M.MAV_RESULT_ACCEPTED
        if c == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            return self._set_current(p(1))
        if c == M.MAV_CMD_DO_PAUSE_CONTINUE:
            return self._mode_result(AUTO if p(1) == 1 else LOITER)
        if c == M.MAV_CMD_DO_FENCE_ENABLE:
            if p(1) not in (0, 1):
                return M.MAV_RESULT_DENIED
            self._set_param("FENCE_ENABLE", p(1))
            return M.MAV_RESULT_ACCEPTED
        return None

    def _set_param(self, name: str, value: float) -> None:
        params = getattr(self.process, "params", None)
        if params is not None and name in params:
            params.set(name, value)
        else:
            self._param_changed(name, value)

    def _mode_result(self, mode) -> int:
        modes = getattr(self.process, "modes", None)
        if modes is not None and hasattr(modes, "request"):
            return modes.request(mode)
        return M.MAV_RESULT_ACCEPTED if self.set_mode(mode) else M.MAV_RESULT_DENIED

    def _arm(self, p1, p2) -> int:
        if p1 == 1:
            if self.armed:
                return M.MAV_RESULT_ACCEPTED
            if p2 != FORCE_ARM:
                gps = getattr(self.process, "gps_sample", None) if self.process is not None else self._gps
                why = arming_problems(self.nav_state, gps, int(self.values["ARM_CHECK"]))
                if why:
                    self._event("Arming refused: " + "; ".join(why), M.MAV_SEVERITY_CRITICAL)
                    return M.MAV_RESULT_DENIED
            self.armed = True
            self._event("Armed", M.MAV_SEVERITY_NOTICE)
            return M.MAV_RESULT_ACCEPTED
        if p1 == 0:
            if self.armed:
                self.armed = False
                self._event("Disarmed: motor off", M.MAV_SEVERITY_NOTICE)
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_DENIED

    _gps = None
    _pending_start = None

    def _cmd_point(self, cmd):
        """(north, east, alt MSL) of a command's lat/lon/alt; None without a position."""
        lat, lon, alt = cmd.p(5), cmd.p(6), cmd.p(7)
        if self.frame is None or not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0 and lon == 0):
            return None
        n, e = self.frame.ne(lat, lon)
        nav = self.nav_state
        if not math.isfinite(alt):
            alt_msl = nav.alt_msl_m if nav is not None else self.home()[2] + 100.0
        elif cmd.is_int and cmd.frame in ABSOLUTE_FRAMES:
            alt_msl = alt
        else:
            alt_msl = self.home()[2] + alt  # relative to home (COMMAND_LONG: MAVSDK, MAVProxy)
        return n, e, alt_msl

    def _reposition(self, cmd) -> int:
        pt = self._cmd_point(cmd)
        if pt is None:
            return M.MAV_RESULT_DENIED
        n, e, alt = pt
        r = cmd.p(3)
        radius = abs(r) if math.isfinite(r) and r != 0 else self.values["LOITER_RAD"]
        spd = cmd.p(1)
        if math.isfinite(spd) and spd > 0:
            self._set_speed(spd)
        prev = None
        nav = self.nav_state
        if nav is not None and self.frame is not None:
            prev = self._pos(nav)
        self._guided = Target("loiter", n, e, alt, prev, radius, -1 if (math.isfinite(r) and r < 0) else 1,
                              self.values["WP_RADIUS"])
        if self.mode != GUIDED:
            res = self._mode_result(GUIDED)
            if res != M.MAV_RESULT_ACCEPTED:
                return res
        self.target = self._guided
        self._need_target = False
        return M.MAV_RESULT_ACCEPTED

    def _set_current(self, seq) -> int:
        store = self._store()
        if store is None or not math.isfinite(seq) or not 0 <= int(seq) < len(store.items(0)):
            return M.MAV_RESULT_DENIED
        store.current = int(seq)
        nav = self.nav_state
        if self.mode == AUTO and self.runner is not None and nav is not None and self.frame is not None:
            self.runner.set_current(int(seq), self._pos(nav), nav.alt_msl_m)
            self.target = self.runner.target()
        else:
            self._on_current(int(seq))
        return M.MAV_RESULT_ACCEPTED

    def _inbox(self, msgs) -> None:
        # only the messages it acts on replan: a GCS heartbeat (1 Hz on the wall clock) arriving at
        # a load-dependent simulated time must not move the guidance steps (same seed, same flight)
        for m in msgs:
            typ = m.get_type()
            if typ == "SET_POSITION_TARGET_GLOBAL_INT":
                self._replan = True
                self._position_target(m)
            elif typ == "MISSION_SET_CURRENT":
                self._replan = True
                self._set_current(float(m.seq))

    def _position_target(self, m) -> None:
        if self.mode != GUIDED or self.frame is None:
            return
        if int(m.type_mask) & 0b111 == 0b111:  # position ignored
            return
        lat, lon = m.lat_int * 1e-7, m.lon_int * 1e-7
        n, e = self.frame.ne(lat, lon)
        fr = int(m.coordinate_frame)
        alt = float(m.alt) if fr in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT) else self.home()[2] + float(m.alt)
        r = self.values["LOITER_RAD"]
        self._guided = Target("loiter", n, e, alt, None, r, 1, self.values["WP_RADIUS"])
        self.target = self._guided

    # ------------------------------------------------------------------ failsafes
    def _failsafe(self, kind: str, on: bool, reason: str, action: float, applies: bool = True) -> None:
        change = self.failsafes.set(kind, on, reason)
        if change > 0:
            act = int(action)
            mode = ACTION_MODE.get(act)
            if act == ACT_NONE or mode is None or not applies or self.mode in (mode, LAND):
                self._event(f"Failsafe: {reason}; continuing in {self.mode.name}", M.MAV_SEVERITY_CRITICAL)
                return
            self._event(f"Failsafe: {reason}; {mode.name}", M.MAV_SEVERITY_CRITICAL)
            self._mode_result(mode)
        elif change < 0:
            self._event(f"Failsafe cleared: {kind}", M.MAV_SEVERITY_NOTICE)

    def _checks(self, t, nav, pos) -> None:
        p = self.process
        v = self.values
        mx = getattr(p, "mixer", None)
        if mx is not None:
            lost = mx.rc_cmd is not None and not mx.rc_active
            self._failsafe("rc", lost, "RC signal lost", v["FS_RC_ACTION"], applies=self.mode == MANUAL)
        act = getattr(getattr(p, "sim", None), "actuators", None)  # the battery monitor
        b = getattr(act, "battery", None)
        if b is not None:
            pct = 100.0 * float(b.remaining)
            low = bool(b.failed) or pct < v["FS_BATT_PCT"]
            self._failsafe("battery", low, "battery failed" if b.failed else f"battery {pct:.0f} %",
                           v["FS_BATT_ACTION"])
        if self._fence_items_pending and self.frame is not None and self._store() is not None:
            self.fence = Fence.from_items(self._store().items(1), self.frame)
            self._fence_items_pending = False
        if v["FENCE_ENABLE"] and (not self.fence.empty or v["FENCE_ALT_MAX"] > 0):
            why = self.fence.breach(pos)
            if not why and v["FENCE_ALT_MAX"] > 0 and nav.alt_msl_m - self.home()[2] > v["FENCE_ALT_MAX"]:
                why = f"above the fence ceiling {v['FENCE_ALT_MAX']:.0f} m"
            self._failsafe("fence", bool(why), "geofence: " + why, v["FENCE_ACTION"],
                           applies=self.mode != MANUAL)

    # ------------------------------------------------------------------ the loop
    def update(self, t, imu, gps, inbox):
        dt = 1.0 / self.control_rate_hz if self._t is None else max(1e-4, t - self._t)
        self._t = t
        self._gps = gps
        if inbox:
            self._inbox(inbox)
        nav = self.estimator.update(t, imu, gps)
        self.nav_state = nav
        if self._gains_dirty:
            self.controller.gains = Gains.from_params(self.values)
            self._gains_dirty = False
        # guidance (mode targets, mission, failsafes) at GUIDANCE_RATE_HZ, or at once after an event;
        # the loops at the control rate on the latest setpoint
        if self._replan or t >= self._next_guidance:
            gdt = t - self._t_guidance if self._t_guidance is not None else dt
            self._t_guidance = t
            self._next_guidance = t + 1.0 / GUIDANCE_RATE_HZ - 1e-6
            self._replan = False
            self._sp = self._navigate(t, nav, max(gdt, dt))
        sp = self._sp
        if sp is _MANUAL or sp is None:
            if self._loops_on:  # the loops engage afresh (at the outputs then) when next used
                self._loops_on = False
                reset = getattr(self.controller, "reset", None)
                if reset is not None:
                    reset()
            return None if sp is _MANUAL else self._glide()
        self._loops_on = True
        cmd = self.controller.update(dt, nav, sp)
        self._last_cmd = cmd
        return cmd

    _replan = True
    _loops_on = False
    _next_guidance = 0.0
    _t_guidance = None
    _sp = None

    def _navigate(self, t, nav, dt):
        """The setpoint for the mode now; None: motor off and brakes off; _MANUAL: RC through."""
        if self.frame is None and nav.converged:
            h = getattr(self.process, "home", None)
            self.frame = LocalFrame(h[0], h[1]) if h is not None else LocalFrame(nav.lat_deg, nav.lon_deg)
            if h is None:
                self._home_fallback = (nav.lat_deg, nav.lon_deg, nav.alt_msl_m)
        mode = self.mode
        if not nav.converged or self.frame is None:
            hold = mode is not MANUAL and not self._landed and _attitude_usable(nav)
            if self._had_estimate:
                self._had_estimate = False
                self._event("Navigation estimate lost: "
                            + ("holding level at trim" if hold else "gliding, brakes and motor off")
                            + ("" if mode is MANUAL else f" ({mode.name} resumes when it is back)"),
                            M.MAV_SEVERITY_CRITICAL)
            if mode is MANUAL:
                return _MANUAL
            return self._hold(nav) if hold else None
        self._hold_sp = None
        if not self._had_estimate:
            self._had_estimate = True
            if self._estimate_seen:
                self._event("Navigation estimate back", M.MAV_SEVERITY_NOTICE)
            elif self._held:
                self._event(f"Navigation estimate converged: {mode.name}", M.MAV_SEVERITY_INFO)
            self._estimate_seen = True
        pos = self._pos(nav)
        if t >= self._next_check:
            self._next_check = t + CHECK_EVERY_S
            self._checks(t, nav, pos)
            mode = self.mode
        if mode is MANUAL:
            return _MANUAL
        if self._landed:
            return None
        if self._need_target:
            seq = self._pending_start
            self._pending_start = None
            if mode is AUTO and seq is not None:
                self._need_target = False
                self._start_mission(nav, pos, seq)
            else:
                self._enter(nav, pos)
        tg = self.target
        if mode is AUTO and self.runner is not None:
            tg = self.target = self.runner.update(t, pos, nav.alt_msl_m, 0.0, self._landed)
        elif mode is RTL and tg is not None and not self._rtl_reported:
            d = math.hypot(pos[0] - tg.n, pos[1] - tg.e)
            if abs(d - tg.radius_m) < 0.25 * tg.radius_m:
                self._rtl_reported = True
                self._event("RTL: at home, loitering")
        if tg is None:
            return None
        self.guidance.dt_s = dt
        raw = nav.wind_ned_m_s
        nav.wind_ned_m_s = self._guidance_wind(nav)
        try:
            sp = self.guidance.update(nav, tg, pos)
        finally:
            nav.wind_ned_m_s = raw
        self._wind(t)
        if tg.kind == "land":
            self._touchdown_check(t, nav, pos)
            if self._landed:
                return None
        if not self.armed:
            sp = Setpoint(sp.alt_msl_m, sp.forward_speed_m_s, sp.heading_rad, False,
                          sp.heading_rate_rad_s, sp.course_mode)
        return sp

    _wind_f = None
    _wind_t = None

    def _guidance_wind(self, nav):
        """The estimated wind low-passed (GUIDANCE_WIND_TAU_S, on the estimate's clock); starts,
        and starts again after a gap of more than 1 s, at the estimate."""
        t = float(nav.t_s)
        w = nav.wind_ned_m_s
        dt = t - self._wind_t if self._wind_t is not None else -1.0
        if self._wind_f is None or not 0.0 <= dt <= 1.0:
            self._wind_f = w.copy()
        else:
            self._wind_f += (dt / (GUIDANCE_WIND_TAU_S + dt)) * (w - self._wind_f)
        self._wind_t = t
        return self._wind_f

    _rtl_reported = True
    _had_estimate = False
    _estimate_seen = False
    _hold_sp = None
    _held = False

    def _hold(self, nav) -> Setpoint:
        """While the estimate converges (or after it is lost) with the attitude usable: hold the
        estimated (barometric) altitude and the heading the hold began at, at the cruise speed,
        through the same three loops (wings level: the heading loop holds a constant yaw). Without
        a position the mode's target cannot be flown, but the vehicle does not glide down."""
        if self._hold_sp is None:
            u = float(nav.forward_speed_m_s)
            u = u if self.values["SPD_MIN"] <= u <= self.values["SPD_MAX"] else self.guidance.speed_sp()
            self._hold_sp = Setpoint(float(nav.alt_msl_m), u, float(nav.yaw))
            if not self._held:
                self._event("Holding level at trim until the estimate converges",
                            M.MAV_SEVERITY_INFO)
            self._held = True
        sp = self._hold_sp
        return Setpoint(sp.alt_msl_m, sp.forward_speed_m_s, sp.heading_rad, self.armed)

    def _glide(self) -> ActuatorCommand:
        """No estimate or landed: brakes off, motor off."""
        return ActuatorCommand(0.0, 0.0, 0.0, "autopilot")

    def _wind(self, t) -> None:
        """The wind warning as STATUSTEXT: at once, then every WIND_TEXT_EVERY_S while it lasts;
        'below' once it has been clear for WIND_CLEAR_S (no chatter at the threshold)."""
        w = self.guidance.wind_warning
        if w:
            self._wind_clear_since = None
            if not self._wind_text or t >= self._wind_next:
                self._event(w, M.MAV_SEVERITY_WARNING)
                self._wind_next = t + WIND_TEXT_EVERY_S
            self._wind_text = w
        elif self._wind_text:
            if self._wind_clear_since is None:
                self._wind_clear_since = t
            elif t - self._wind_clear_since >= WIND_CLEAR_S:
                self._event("Wind below the warning level again", M.MAV_SEVERITY_NOTICE)
                self._wind_text = ""

    _wind_clear_since = None

    def _touchdown_check(self, t, nav, pos) -> None:
        tg = self.target
        h = nav.alt_msl_m - tg.alt_msl_m
        # on the ground: at (estimated) ground level, or low and no longer sinking
        if self.guidance.land_phase not in ("glide", "final") or not (
                h < 0.5 or (h < 3.0 and nav.alt_rate_m_s > -0.3)):
            return
        self._landed = True
        fd = self.guidance._final_dir
        dn, de = pos[0] - tg.n, pos[1] - tg.e
        along = dn * fd[0] + de * fd[1]
        right = -dn * fd[1] + de * fd[0]
        dist = math.hypot(dn, de)
        self.touchdown = {"distance_m": dist, "long_m": along, "right_m": right, "t": t}
        self._event(f"Landed {dist:.1f} m from the target: {abs(along):.1f} m "
                    f"{'long' if along >= 0 else 'short'}, {abs(right):.1f} m "
                    f"{'right' if right >= 0 else 'left'}", M.MAV_SEVERITY_NOTICE)
        if self.mode == AUTO and self.runner is not None:
            self.runner.update(t, pos, nav.alt_msl_m, 0.0, landed=True)
        self.armed = False

    # ------------------------------------------------------------------ telemetry
    def nav_controller_output(self):
        st = self.guidance.status
        nav = self.nav_state
        aspd_err = 0.0
        if nav is not None:
            aspd_err = self.guidance.speed_sp() - nav.forward_speed_m_s
        return M.MAVLink_nav_controller_output_message(
            0.0, 0.0, int(round(math.degrees(st.heading_sp_rad))) % 360,
            int(round(math.degrees(st.target_bearing_rad))) % 360,
            max(0, min(65535, int(round(st.wp_dist_m)))), float(st.alt_error_m), float(aspd_err),
            float(st.xtrack_m))


def create_autopilot(process=None) -> Autopilot:
    return Autopilot(process)
