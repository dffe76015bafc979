"""The autopilot slot's logic: modes, arming, commands, the mission in flight, failsafes.

The Autopilot runs against a stand-in process (mission store, events, sent messages) with its
estimator and controller replaced: the estimate is a kinematic plant's state (see
test_autopilot_guidance.Plant) and the "controller" hands the setpoint to that plant.  What is
tested is the slot's own logic, not the estimator or the loops.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from autopilot import MODES
from autopilot.control import wrap_pi
from autopilot.core import Autopilot
from autopilot.mission import LocalFrame
from autopilot.modes import AUTO, GUIDED, LAND, LOITER, MANUAL, RTL
from ppg_sitl.sitl.mavlink.command_protocol import Command
from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.inputs import ActuatorCommand
from ppg_sitl.sitl.mavlink.missions import MissionItem, MissionProtocol, MissionStore
from ppg_sitl.sitl.mavlink.modes import ModeService, bundled_modes
from tests.test_autopilot_guidance import Plant

HOME = (47.397742, 8.545594, 488.0)


class FakeEstimator:
    def __init__(self, plant, frame):
        self.plant, self.frame = plant, frame
        self.params = {}
        self.converged = True

    def update(self, t, imu, gps):
        n = self.plant.nav()
        n.lat_deg, n.lon_deg = self.frame.latlon(*self.plant.pos)
        n.alt_msl_m = self.plant.alt
        n.converged = self.converged
        return n


class FakeController:
    def __init__(self):
        self.sp = None
        self.gains = None

    def update(self, dt, nav, sp):
        self.sp = sp
        return ActuatorCommand(0.0, 0.0, 0.5 if sp.throttle_enabled else 0.0, "autopilot")


class FakeProcess:
    def __init__(self):
        self.home = HOME
        self.events: list[tuple[str, int]] = []
        self.sent: list = []
        self.missions = MissionStore()
        self.mission_proto = MissionProtocol(self.missions, self.sent.append, 1)
        self.gps_sample = SimpleNamespace(fix_type=3)
        self.mixer = SimpleNamespace(rc_cmd=None, rc_active=False)
        self.sim = SimpleNamespace(actuators=SimpleNamespace(
            battery=SimpleNamespace(remaining=1.0, failed=False)))
        self.cfg = SimpleNamespace(start_disarmed=False)

    def event(self, text, severity=M.MAV_SEVERITY_INFO):
        self.events.append((text, severity))

    def send(self, msg):
        self.sent.append(msg)

    def texts(self):
        return [t for t, _ in self.events]


class Rig:
    """An Autopilot on a FakeProcess flying a kinematic plant at 10 Hz."""

    def __init__(self, pos=(0.0, 0.0), alt=638.0, wind=(0.0, 0.0)):
        self.proc = FakeProcess()
        self.frame = LocalFrame(HOME[0], HOME[1])
        self.plant = Plant(pos=pos, wind=wind)
        self.plant.alt = alt
        ap = self.ap = Autopilot(self.proc)
        ap.estimator = FakeEstimator(self.plant, self.frame)
        ap.controller = FakeController()
        ap.attach(self.proc)
        self.proc.modes = ModeService(ap, self.proc.send, self.proc.send, self.proc.event)
        self.proc.params = None
        self.t = 0.0
        self.cmd = None

    def run(self, seconds, until=None, dt=0.1):
        for _ in range(int(round(seconds / dt))):
            self.cmd = self.ap.update(self.t, None, self.proc.gps_sample, [])
            sp = self.ap.controller.sp
            if self.cmd is not None and sp is not None:
                if sp.throttle_enabled:
                    self.plant.alt += max(-2.0, min(1.0, 0.3 * (sp.alt_msl_m - self.plant.alt))) * dt
                else:
                    self.plant.alt -= 1.9 * dt
                self.plant.step(sp, dt)
            self.t += dt
            if until is not None and until():
                return True
        return False

    def command(self, cmd, *params, is_int=False, frame=0):
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        return self.proc.modes and self.ap.handle_command(Command(cmd, p, (255, 190), is_int, frame))

    def latlon(self, n, e):
        return self.frame.latlon(n, e)

    def upload(self, items, mtype=0):
        out = []
        for seq, (cmd, n, e, z, p1, p2, p3) in enumerate(items):
            lat, lon = self.latlon(n, e) if (n, e) != (0, 0) else (0.0, 0.0)
            out.append(MissionItem(seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, cmd, 0, 1, p1, p2, p3, 0.0,
                                   int(round(lat * 1e7)), int(round(lon * 1e7)), z, mtype))
        self.proc.missions.replace(mtype, out)

    def dist_from(self, n, e):
        return math.hypot(self.plant.pos[0] - n, self.plant.pos[1] - e)

    def reached(self):
        return [m.seq for m in self.proc.sent if m.get_type() == "MISSION_ITEM_REACHED"]


WP = M.MAV_CMD_NAV_WAYPOINT
BOX = [(WP, 400, 0, 150, 0, 0, 0), (WP, 400, 400, 150, 0, 0, 0), (WP, 0, 400, 150, 0, 0, 0),
       (WP, 0, 0, 150, 0, 0, 0)]


def test_mode_table_is_px4_layout_and_unique():
    names = [m.name for m in MODES]
    assert names == ["MANUAL", "LOITER", "AUTO", "RTL", "LAND", "GUIDED"]
    assert len({m.custom_mode for m in MODES}) == len(MODES)
    assert AUTO.custom_mode == (4 << 16) | (4 << 24) and RTL.standard == M.MAV_STANDARD_MODE_SAFE_RECOVERY
    assert LOITER.standard == M.MAV_STANDARD_MODE_POSITION_HOLD and LAND.standard == M.MAV_STANDARD_MODE_LAND
    assert bundled_modes() == MODES  # what `ppg-sitl mode-map` writes


def test_starts_armed_in_loiter_and_circles_where_it_is():
    rig = Rig()
    assert rig.ap.armed and rig.ap.mode == LOITER
    rig.run(200.0)
    tg = rig.ap.target
    assert tg.kind == "loiter" and tg.radius_m == 80.0
    assert abs(rig.dist_from(tg.n, tg.e) - 80.0) < 8.0
    assert rig.cmd is not None and rig.cmd.throttle == 0.5
    proc = FakeProcess()
    proc.cfg.start_disarmed = True
    assert not Autopilot(proc).armed


def test_arming_checks_refuse_with_a_reason():
    rig = Rig()
    A = M.MAV_CMD_COMPONENT_ARM_DISARM
    assert rig.command(A, 1) == M.MAV_RESULT_ACCEPTED  # armed already: accepted
    assert rig.command(A, 0) == M.MAV_RESULT_ACCEPTED and not rig.ap.armed
    rig.run(1.0)
    assert rig.ap.controller.sp.throttle_enabled is False  # disarmed: motor off, still steering
    rig.proc.gps_sample = SimpleNamespace(fix_type=1)
    rig.ap.estimator.converged = False
    rig.run(0.2)
    assert rig.command(A, 1) == M.MAV_RESULT_DENIED and not rig.ap.armed
    assert any("Arming refused: no 3D GPS fix; estimator not converged" in t for t in rig.proc.texts())
    assert rig.command(A, 1, 21196) == M.MAV_RESULT_ACCEPTED  # forced
    rig.command(A, 0)
    rig.proc.gps_sample = SimpleNamespace(fix_type=3)
    rig.ap.estimator.converged = True
    rig.run(0.2)
    assert rig.command(A, 1) == M.MAV_RESULT_ACCEPTED and rig.ap.armed


def test_auto_flies_the_box_and_reports_progress():
    rig = Rig()
    assert rig.proc.modes.request(AUTO) == M.MAV_RESULT_DENIED  # no mission
    assert any("no mission" in t for t in rig.proc.texts())
    rig.upload(BOX + [(M.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 0, 1, 9.0, -1), (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0)])
    assert rig.command(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_ACCEPTED
    assert rig.ap.mode == AUTO
    assert rig.run(100.0, until=lambda: 0 in rig.reached())
    assert rig.proc.missions.mission_state == M.MISSION_STATE_ACTIVE
    rig.proc.modes.request(LOITER)
    assert rig.proc.missions.mission_state == M.MISSION_STATE_PAUSED
    rig.proc.modes.request(AUTO)  # resumes at the current item
    assert rig.run(900.0, until=lambda: 5 in rig.reached())
    assert rig.reached() == [0, 1, 2, 3, 4, 5]
    cur = [m.seq for m in rig.proc.sent if m.get_type() == "MISSION_CURRENT"]
    assert cur[:4] == [0, 1, 2, 3] and cur[-1] == 5
    assert rig.ap.guidance.speed_m_s == 9.0
    assert rig.ap.mission_complete and "Mission complete" in rig.proc.texts()
    last = [m for m in rig.proc.sent if m.get_type() == "MISSION_CURRENT"][-1]
    assert last.mission_state == M.MISSION_STATE_COMPLETE and last.total == 6
    rig.run(200.0)
    assert abs(rig.dist_from(0.0, 0.0) - 80.0) < 8.0  # loitering at home
    assert rig.ap.target.alt_msl_m == HOME[2] + 100.0  # RTL_ALT
    # a finished mission starts again from its first item (MISSION_START, or AUTO again)
    n_reached = len(rig.reached())
    assert rig.command(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_ACCEPTED
    rig.run(0.2)
    assert rig.proc.missions.current == 0 and rig.proc.missions.mission_state == M.MISSION_STATE_ACTIVE
    assert rig.run(300.0, until=lambda: len(rig.reached()) > n_reached)
    assert rig.reached()[n_reached] == 0
    assert rig.run(900.0, until=lambda: rig.ap.mission_complete)
    rig.proc.modes.request(LOITER)
    rig.proc.modes.request(AUTO)
    rig.run(0.2)
    assert rig.proc.missions.current == 0  # AUTO after a finished mission: from the start again


def test_unsupported_items_are_refused_at_upload():
    rig = Rig()
    sup = rig.proc.missions.supported_commands
    assert M.MAV_CMD_NAV_WAYPOINT in sup and M.MAV_CMD_DO_JUMP in sup
    assert M.MAV_CMD_NAV_VTOL_TAKEOFF not in sup and M.MAV_CMD_DO_SET_SERVO not in sup


def test_rtl_loiters_at_home_within_ten_percent():
    rig = Rig(pos=(600.0, -300.0))
    assert rig.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    assert rig.ap.mode == RTL
    rig.run(400.0)
    errs = []
    for _ in range(300):
        rig.run(1.0)
        errs.append(abs(rig.dist_from(0.0, 0.0) - 80.0))
    assert max(errs) < 8.0
    assert "RTL: at home, loitering" in rig.proc.texts()


def test_guided_reposition_and_position_target():
    rig = Rig()
    rig.run(0.2)
    lat, lon = rig.latlon(-500.0, 500.0)
    res = rig.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 60, math.nan, lat, lon, 120)
    assert res == M.MAV_RESULT_ACCEPTED and rig.ap.mode == GUIDED
    tg = rig.ap.target
    assert tg.radius_m == 60.0 and tg.alt_msl_m == HOME[2] + 120.0
    rig.run(300.0)
    assert abs(rig.dist_from(-500.0, 500.0) - 60.0) < 6.0
    lat2, lon2 = rig.latlon(200.0, 200.0)
    msg = M.MAVLink_set_position_target_global_int_message(
        0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000, int(lat2 * 1e7), int(lon2 * 1e7),
        90.0, 0, 0, 0, 0, 0, 0, 0, 0)
    rig.ap._inbox([msg])
    assert rig.ap.target.alt_msl_m == HOME[2] + 90.0
    assert (rig.ap.target.n, rig.ap.target.e) == pytest.approx((200.0, 200.0), abs=0.05)
    assert rig.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, 0, 0, 0) == M.MAV_RESULT_DENIED  # no position
    rig.proc.modes.request(LOITER)
    rig.proc.modes.request(GUIDED)  # no target given: a loiter where it is, not the old point
    rig.run(0.2)
    assert abs(rig.dist_from(rig.ap.target.n, rig.ap.target.e) - 80.0) < 1.0


def test_change_speed_limits_and_reset():
    rig = Rig()
    assert rig.command(M.MAV_CMD_DO_CHANGE_SPEED, 0, 9.5, -1) == M.MAV_RESULT_ACCEPTED
    assert rig.ap.guidance.speed_sp() == 9.5
    rig.command(M.MAV_CMD_DO_CHANGE_SPEED, 0, 30.0, -1)
    assert rig.ap.guidance.speed_sp() == 10.0  # SPD_MAX
    assert rig.command(M.MAV_CMD_DO_CHANGE_SPEED, 0, -1, -1) == M.MAV_RESULT_ACCEPTED
    assert rig.ap.guidance.speed_sp() == 10.0
    rig.command(M.MAV_CMD_DO_CHANGE_SPEED, 0, -2, -1)
    assert rig.ap.guidance.speed_sp() == 8.0  # CRUISE_SPD
    assert rig.command(M.MAV_CMD_DO_CHANGE_SPEED, 0, math.nan) == M.MAV_RESULT_DENIED


def test_manual_passes_the_inputs_through():
    rig = Rig()
    rig.run(1.0)
    assert rig.cmd is not None
    assert rig.proc.modes.request(MANUAL) == M.MAV_RESULT_ACCEPTED
    rig.run(0.5)
    assert rig.cmd is None


def test_gcs_loss_failsafe_and_its_action_parameter():
    rig = Rig()
    rig.run(1.0)
    rig.ap.on_failsafe("gcs", True)
    assert rig.ap.mode == RTL and any("GCS link lost; RTL" in t for t in rig.proc.texts())
    rig.ap.on_failsafe("gcs", False)
    assert "Failsafe cleared: gcs" in rig.proc.texts()
    rig2 = Rig()
    rig2.ap._param_changed("FS_GCS_ACTION", 0)
    rig2.ap.on_failsafe("gcs", True)
    assert rig2.ap.mode == LOITER and any("continuing in LOITER" in t for t in rig2.proc.texts())


def test_rc_loss_in_manual_and_battery_and_fence():
    rig = Rig()
    rig.proc.modes.request(MANUAL)
    rig.proc.mixer.rc_cmd = object()
    rig.proc.mixer.rc_active = True
    rig.run(1.0)
    assert rig.ap.mode == MANUAL
    rig.proc.mixer.rc_active = False
    rig.run(1.0)
    assert rig.ap.mode == RTL and any("RC signal lost" in t for t in rig.proc.texts())

    rig = Rig()
    rig.ap._param_changed("FS_BATT_ACTION", 3)
    rig.proc.sim.actuators.battery.remaining = 0.15
    rig.run(1.0)
    assert rig.ap.mode == LAND and any("battery 15 %" in t for t in rig.proc.texts())

    rig = Rig(pos=(0.0, 0.0))
    corners = [(-300, -300), (-300, 300), (300, 300), (300, -300)]
    rig.upload([(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, n, e, 0, 4, 0, 0) for n, e in corners], mtype=1)
    rig.run(5.0)
    assert rig.ap.mode == LOITER
    rig.proc.modes.request(GUIDED)
    lat, lon = rig.latlon(2000.0, 0.0)
    rig.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, lat, lon, 150)
    assert rig.run(300.0, until=lambda: rig.ap.mode == RTL)
    assert any("geofence: outside the inclusion fence" in t for t in rig.proc.texts())
    assert rig.ap.fence_breached
    assert abs(rig.plant.pos[0]) < 320.0


def test_land_mode_glides_down_into_the_wind_and_reports_the_touchdown():
    rig = Rig(pos=(0.0, 0.0), alt=HOME[2] + 80.0, wind=(-2.0, 0.0))
    assert rig.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, *rig.latlon(100.0, 100.0), 0) == M.MAV_RESULT_ACCEPTED
    assert rig.ap.mode == LAND

    def down():
        if rig.plant.alt <= HOME[2]:
            rig.plant.alt = HOME[2]
            rig.plant.va = 0.0
            rig.plant.wind[:] = 0.0
        return rig.ap.touchdown is not None

    assert rig.run(1200.0, until=down)
    td = rig.ap.touchdown
    assert td["distance_m"] < 30.0, td
    assert any(t.startswith("Landed ") and "from the target" in t for t in rig.proc.texts())
    assert not rig.ap.armed


def test_losing_the_estimate_holds_level_and_says_so():
    rig = Rig()
    rig.run(5.0)
    assert rig.cmd.throttle == 0.5
    alt, yaw = rig.plant.alt, rig.plant.yaw
    rig.ap.estimator.converged = False  # the position is gone, the attitude is still good
    rig.run(1.0)
    sp = rig.ap.controller.sp
    assert rig.cmd.throttle == 0.5 and sp.throttle_enabled and not sp.course_mode
    assert sp.alt_msl_m == pytest.approx(alt, abs=2.0) and sp.heading_rate_rad_s == 0.0
    assert abs(wrap_pi(sp.heading_rad - yaw)) < math.radians(5.0)
    assert any(t.startswith("Navigation estimate lost: holding level") for t in rig.proc.texts())
    rig.ap.estimator.converged = True
    rig.run(1.0)
    assert rig.cmd.throttle == 0.5 and "Navigation estimate back" in rig.proc.texts()


def test_armed_start_holds_level_until_the_estimate_converges_then_loiters():
    rig = Rig()
    rig.ap.estimator.converged = False  # just started: attitude and altitude, no position yet
    alt0 = rig.plant.alt
    rig.run(3.0)
    sp = rig.ap.controller.sp
    assert rig.ap.armed and rig.cmd.throttle == 0.5 and sp.throttle_enabled
    assert sp.alt_msl_m == pytest.approx(alt0) and rig.plant.alt == pytest.approx(alt0, abs=0.5)
    assert rig.ap.target is None and rig.ap.frame is None
    assert "Holding level at trim until the estimate converges" in rig.proc.texts()
    # AUTO is accepted meanwhile (as a GCS sends it at once); the mission starts at convergence
    rig.upload([(M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 0, 0), (M.MAV_CMD_NAV_WAYPOINT, 500, 0, 150, 0, 0, 0)])
    assert rig.ap.set_mode(AUTO)
    rig.run(1.0)
    assert rig.ap.runner is None and rig.ap.controller.sp.alt_msl_m == pytest.approx(alt0)
    rig.ap.estimator.converged = True
    rig.run(1.0)
    assert rig.ap.runner is not None and rig.ap.target is not None
    assert "Navigation estimate converged: AUTO" in rig.proc.texts()
    assert not any(t.startswith("Navigation estimate lost") for t in rig.proc.texts())


def test_disarmed_start_holds_level_with_the_motor_off():
    rig = Rig()
    rig.ap.armed = False
    rig.ap.estimator.converged = False
    rig.run(2.0)
    assert rig.cmd.throttle == 0.0 and not rig.ap.controller.sp.throttle_enabled


def test_losing_the_estimate_and_the_attitude_glides_and_says_so():
    rig = Rig()
    rig.run(5.0)
    rig.ap.estimator.converged = False
    nav0 = rig.ap.estimator.update

    def no_attitude(t, imu, gps):
        n = nav0(t, imu, gps)
        n.att_sigma_rad = math.inf
        return n

    rig.ap.estimator.update = no_attitude
    rig.run(1.0)
    assert (rig.cmd.brake_left, rig.cmd.brake_right, rig.cmd.throttle) == (0.0, 0.0, 0.0)
    assert any(t.startswith("Navigation estimate lost: gliding") for t in rig.proc.texts())


def test_loiter_unlim_command_circles_the_given_point():
    rig = Rig()
    rig.run(0.2)
    lat, lon = rig.latlon(300.0, -200.0)
    assert rig.command(M.MAV_CMD_NAV_LOITER_UNLIM, 0, 0, -50, 0, lat, lon, 120) == M.MAV_RESULT_ACCEPTED
    tg = rig.ap.target
    assert rig.ap.mode is LOITER and tg.direction == -1 and tg.radius_m == 50.0
    assert tg.alt_msl_m == HOME[2] + 120.0
    rig.run(300.0)
    assert abs(rig.dist_from(300.0, -200.0) - 50.0) < 5.0
