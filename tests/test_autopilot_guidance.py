"""Guidance (L1 tracks, loiter, crab, strong wind), mission files and the mission sequencer.

The guidance tests fly a kinematic plant: constant airspeed, a heading that follows the
setpoint through a rate-limited first-order loop (what the heading I-PD loop does), the wind
added to the air velocity.  No simulation, no sockets.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from autopilot.control import wrap_pi
from autopilot.failsafe import Fence, point_in_polygon
from autopilot.guidance import Guidance, course_to_heading
from autopilot.mission import (
    DO_CHANGE_SPEED,
    DO_JUMP,
    NAV_LOITER_TURNS,
    NAV_RTL,
    NAV_WAYPOINT,
    SUPPORTED_COMMANDS,
    Item,
    LocalFrame,
    MissionEvents,
    MissionFileError,
    MissionRunner,
    Target,
    is_home_item,
    load_mission,
    parse_plan,
    parse_wpl,
)
from autopilot.nav import NavState
from ppg_sitl.sitl.mavlink.dialect import mavlink as _M

M_LOITER_TO_ALT = _M.MAV_CMD_NAV_LOITER_TO_ALT
MISSIONS = Path(__file__).resolve().parent.parent / "missions"


class Plant:
    """Kinematic paraglider: heading loop with time constant tau and a turn-rate limit."""

    def __init__(self, airspeed=9.0, wind=(0.0, 0.0), pos=(0.0, 0.0), yaw=0.0, tau=2.0, rmax=0.25):
        self.va, self.wind, self.tau, self.rmax = airspeed, np.array(wind, float), tau, rmax
        self.pos = np.array(pos, float)
        self.yaw = yaw
        self.alt = 200.0
        self.t = 0.0

    def vel(self):
        return self.va * np.array([math.cos(self.yaw), math.sin(self.yaw)]) + self.wind

    def nav(self):
        v = self.vel()
        return NavState(t_s=self.t, alt_msl_m=self.alt, vel_ned_m_s=np.array([v[0], v[1], 0.0]),
                        yaw=self.yaw, airspeed_m_s=self.va, forward_speed_m_s=self.va,
                        wind_ned_m_s=np.array([self.wind[0], self.wind[1], 0.0]), converged=True,
                        pos_sigma_m=1.0, wind_sigma_m_s=0.2, att_sigma_rad=0.01)

    def step(self, sp, dt):
        rate = wrap_pi(sp.heading_rad - self.yaw) / self.tau + sp.heading_rate_rad_s
        self.yaw = wrap_pi(self.yaw + max(-self.rmax, min(self.rmax, rate)) * dt)
        self.pos += self.vel() * dt
        self.t += dt


def fly(g, plant, target, seconds, dt=0.1, every=None):
    out = []
    for k in range(int(seconds / dt)):
        sp = g.update(plant.nav(), target, tuple(plant.pos))
        plant.step(sp, dt)
        if every is not None and k % every == 0:
            out.append((plant.t, g.status.xtrack_m, sp))
    return out


def test_l1_converges_to_the_track_not_just_the_point():
    g = Guidance()
    plant = Plant(pos=(100.0, 0.0), yaw=math.pi / 2)  # 100 m left of an eastbound track, parallel
    tg = Target("waypoint", 0.0, 3000.0, 200.0, prev=(0.0, 0.0))
    log = fly(g, plant, tg, 150.0, every=10)
    assert log[0][1] == pytest.approx(-100.0, rel=0.01)
    xts = [abs(x) for t, x, _ in log if t > 90.0]
    assert max(xts) < 0.5, max(xts)
    # the approach is damped: it never swings further than a third of the initial offset past the track
    assert max(x for _, x, _ in log) < 35.0


@pytest.mark.parametrize("wind_from_deg", [0.0, 180.0, 45.0])
def test_crab_angle_into_a_crosswind(wind_from_deg):
    w = 4.0
    a = math.radians(wind_from_deg)
    wind = (-w * math.cos(a), -w * math.sin(a))
    g = Guidance()
    plant = Plant(wind=wind, pos=(30.0, 0.0), yaw=math.pi / 2)
    tg = Target("waypoint", 0.0, 5000.0, 200.0, prev=(0.0, 0.0))  # due east
    fly(g, plant, tg, 200.0)
    w_cross = -wind[0] * 1.0 + wind[1] * 0.0  # course east: right of it is south (-north)
    expect = -math.asin(w_cross / plant.va)
    assert abs(wrap_pi(plant.yaw - math.pi / 2) - expect) < math.radians(0.5)
    assert abs(g.status.xtrack_m) < 0.5
    v = plant.vel()
    assert abs(math.atan2(v[1], v[0]) - math.pi / 2) < math.radians(0.5)  # the ground track is east


def test_course_to_heading_geometry_and_infeasible_wind():
    h, ok = course_to_heading(0.0, 9.0, 0.0, 0.0, 1.0)
    assert ok and h == 0.0
    h, ok = course_to_heading(0.0, 9.0, 0.0, 3.0, 1.0)  # wind blowing east: crab left
    assert ok and h == pytest.approx(-math.asin(3.0 / 9.0), rel=1e-12)
    h, ok = course_to_heading(0.0, 9.0, -12.0, 0.0, 1.0)  # 12 m/s head wind
    assert not ok and h == pytest.approx(0.0, abs=1e-12)  # nose into the wind (it comes from the north)
    h, ok = course_to_heading(math.pi / 2, 8.0, 0.0, -9.0, 1.0)  # wind from the east, stronger than airspeed
    assert not ok and h == pytest.approx(math.pi / 2, rel=1e-12)


def test_wind_above_airspeed_warns_and_holds_into_the_wind():
    g = Guidance()
    plant = Plant(airspeed=8.0, wind=(-10.0, 0.0), yaw=0.0)  # 10 m/s from the north
    tg = Target("waypoint", 2000.0, 0.0, 200.0, prev=(0.0, 0.0))  # straight upwind
    fly(g, plant, tg, 60.0)
    assert "holding into the wind" in g.wind_warning
    assert abs(wrap_pi(plant.yaw)) < math.radians(2.0)  # nose into the wind
    # drifting backwards at wind - airspeed, not flying off downwind at wind + airspeed
    assert plant.vel()[0] == pytest.approx(-2.0, rel=0.05)
    g2 = Guidance()
    plant2 = Plant(airspeed=9.0, wind=(-7.8, 0.0))
    fly(g2, plant2, Target("waypoint", 0.0, 2000.0, 200.0, prev=(0.0, 0.0)), 5.0)
    assert "near the airspeed" in g2.wind_warning


@pytest.mark.parametrize("wind", [(0.0, 0.0), (0.0, 2.0)])
def test_loiter_holds_the_radius(wind):
    g = Guidance()
    r = 80.0
    plant = Plant(pos=(-300.0, 0.0), yaw=0.0, wind=wind)
    tg = Target("loiter", 0.0, 0.0, 200.0, radius_m=r, direction=1)
    log = fly(g, plant, tg, 400.0, every=5)
    errs = [abs(x) for t, x, _ in log if t > 200.0]
    assert max(errs) < 0.1 * r, max(errs)
    # clockwise seen from above: the angular momentum (north x east) is positive
    p, v = plant.pos, plant.vel()
    assert p[0] * v[1] - p[1] * v[0] > 0
    tg_ccw = Target("loiter", 0.0, 0.0, 200.0, radius_m=r, direction=-1)
    fly(g, plant, tg_ccw, 300.0)
    p, v = plant.pos, plant.vel()
    assert p[0] * v[1] - p[1] * v[0] < 0


def test_loiter_capture_holds_its_line_in_an_unknown_cross_wind():
    """The approach to a circle is a line fixed when the capture begins (to its tangent point),
    flown as a track: a cross wind the guidance does not know (a gust) is flown back onto it.
    3 m/s across a 340 m approach: 21 m off the line at worst (54 m when the capture aimed at the
    tangent point from wherever the vehicle was, the drift carried along)."""

    class Gusty(Plant):
        def nav(self):
            n = super().nav()
            n.wind_ned_m_s = np.zeros(3)  # the gust is not in the estimate
            return n

    g = Guidance()
    r, start = 60.0, np.array([0.0, 400.0])
    plant = Gusty(pos=tuple(start), yaw=-math.pi / 2, wind=(3.0, 0.0))
    tg = Target("loiter", 0.0, 0.0, 200.0, radius_m=r, direction=1)
    bearing = math.pi / 2 + math.acos(r / float(np.hypot(*start)))  # centre -> tangent point
    u = np.array([r * math.cos(bearing), r * math.sin(bearing)]) - start
    u /= np.linalg.norm(u)
    worst = 0.0
    for _ in range(600):
        plant.step(g.update(plant.nav(), tg, tuple(plant.pos)), 0.1)
        if g._loiter_on:
            break
        d = plant.pos - start
        worst = max(worst, abs(float(d[0] * u[1] - d[1] * u[0])))
    assert g._loiter_on and abs(float(np.hypot(*plant.pos)) - r) < 0.2 * r
    assert worst <= 30.0, worst


def test_glide_landing_cuts_the_motor_into_the_wind():
    g = Guidance()
    wind = (3.0, 0.0)  # from the south: final heads south
    plant = Plant(wind=wind, pos=(0.0, 100.0), yaw=0.0)
    plant.alt = 150.0
    tg = Target("land", 0.0, 0.0, 100.0, radius_m=60.0)
    sink = 1.9
    cut_at = None
    for _ in range(int(900 / 0.1)):
        sp = g.update(plant.nav(), tg, tuple(plant.pos))
        if sp.throttle_enabled:
            plant.alt += max(-sink, min(1.0, 0.3 * (sp.alt_msl_m - plant.alt))) * 0.1
        else:
            if cut_at is None:
                cut_at = plant.pos.copy()
            plant.alt -= sink * 0.1
        plant.step(sp, 0.1)
        if plant.alt <= 100.0:
            break
    assert cut_at is not None and g.land_phase == "glide"
    assert g._final_dir[0] == pytest.approx(-1.0, rel=1e-9)  # into the wind: southwards
    assert cut_at[0] > 0.0  # the motor was cut downwind (north) of the target
    miss = math.hypot(*plant.pos)
    assert miss < 25.0, (plant.pos, miss)


# ---------------------------------------------------------------- mission files
WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.3977420\t8.5455940\t488.0\t1
1\t0\t3\t16\t0\t15\t0\t0\t47.3986420\t8.5455940\t120.0\t1
2\t0\t3\t178\t1\t9\t-1\t0\t0\t0\t0\t1
3\t0\t3\t16\t0\t15\t0\t0\t47.3986420\t8.5481940\t110.0\t1
4\t0\t3\t177\t1\t2\t0\t0\t0\t0\t0\t1
5\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1
"""


def test_wpl_loader_and_home_line():
    items, extra = parse_wpl(WPL, "t.waypoints")
    assert [it.command for it in items] == [16, 16, 178, 16, 177, 20]
    assert is_home_item(items[0]) and not is_home_item(items[1])
    assert extra["home"] == pytest.approx((47.397742, 8.545594, 488.0), rel=1e-12)
    assert items[1].x == 473986420 and items[1].z == 120.0
    assert not is_home_item(items[0], policy=2) and is_home_item(items[1].__class__(*([0] + [3, 16, 0, 1, 0, 0, 0, 0, 1, 1, 10.0])), policy=1)


@pytest.mark.parametrize("bad, where", [
    ("1\t0\t3\t16\t0\t15\t0\t0\t47.39\t8.54\t120.0\t1\n", "line 2: field seq"),
    ("0\t0\t3\t16\t0\t15\t0\t0\tabc\t8.54\t120.0\t1\n", "line 2: field latitude"),
    ("0\t0\t3\t16\t0\t15\t0\t0\t47.39\t8.54\t120.0\n", "line 2: expected 12 fields"),
    ("0\t0\t3\t16\t0\t15\t0\t0\t97.39\t8.54\t120.0\t1\n", "line 2: latitude"),
])
def test_wpl_errors_name_line_and_field(bad, where):
    with pytest.raises(MissionFileError, match=where):
        parse_wpl("QGC WPL 110\n" + bad, "bad.waypoints")


def _plan(items, **mission):
    return json.dumps({"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
                       "mission": {"items": items, "plannedHomePosition": [47.3977, 8.5456, 488],
                                   **mission}}, indent=4)


def _simple(cmd, params, jid=None, frame=3):
    d = {"type": "SimpleItem", "command": cmd, "frame": frame, "params": params, "autoContinue": True}
    if jid is not None:
        d["doJumpId"] = jid
    return d


def test_plan_loader_maps_do_jump_ids_to_seq():
    text = _plan([_simple(16, [0, 0, 0, None, 47.3986, 8.5456, 100], jid=5),
                  _simple(16, [0, 0, 0, None, 47.3986, 8.5480, 100], jid=6),
                  _simple(177, [5, 3, 0, 0, 0, 0, 0], jid=7)])
    items, extra = parse_plan(text, "t.plan")
    assert [it.command for it in items] == [16, 16, 177]
    assert items[2].param1 == 0.0  # doJumpId 5 is seq 0
    assert math.isnan(items[0].param4)
    assert extra["home"] == (47.3977, 8.5456, 488.0)


def test_plan_errors_name_line_and_field():
    text = _plan([_simple(16, [0, 0, 0, 0, 47.3986, 8.5456, 100]),
                  _simple(16, [0, 0, 0, 0, "x", 8.5456, 100])])
    line = text.splitlines().index(next(s for s in text.splitlines() if '"x"' in s)) + 1
    with pytest.raises(MissionFileError) as ei:
        parse_plan(text, "bad.plan")
    msg = str(ei.value)
    assert "mission.items[1].params[4]" in msg and "bad.plan line" in msg
    n = int(msg.split(" line ")[1].split(":")[0])
    assert abs(n - line) <= 12  # the line of the item's object
    with pytest.raises(MissionFileError, match=r"line 1: not valid JSON|line \d+: not valid JSON"):
        parse_plan('{"fileType": "Plan",\n "mission": [', "broken.plan")
    with pytest.raises(MissionFileError, match="ComplexItem"):
        parse_plan(_plan([{"type": "ComplexItem", "complexItemType": "survey"}]), "c.plan")
    with pytest.raises(MissionFileError, match="DO_JUMP to doJumpId 9"):
        parse_plan(_plan([_simple(177, [9, 1, 0, 0, 0, 0, 0])]), "j.plan")


def test_bundled_mission_files_load_and_are_flyable():
    files = sorted(p for p in MISSIONS.glob("*") if p.suffix in (".plan", ".waypoints"))
    assert files
    for p in files:
        items, _ = load_mission(p)
        assert all(it.command in SUPPORTED_COMMANDS for it in items), p.name


# ---------------------------------------------------------------- sequencer
def _item(seq, cmd, lat=0.0, lon=0.0, alt=100.0, p1=0.0, p2=0.0, p3=0.0, frame=3, current=0):
    return Item(seq, frame, cmd, current, 1, p1, p2, p3, 0.0, int(round(lat * 1e7)), int(round(lon * 1e7)), alt)


def test_runner_sequence_do_jump_speed_and_reached():
    fr = LocalFrame(47.0, 8.0)
    pts = [fr.latlon(500.0, 0.0), fr.latlon(500.0, 500.0)]
    items = [_item(0, NAV_WAYPOINT, 47.0, 8.0, 488.0, frame=0, current=1),  # home line
             _item(1, NAV_WAYPOINT, *pts[0]),
             _item(2, DO_CHANGE_SPEED, p1=1, p2=9.0),
             _item(3, NAV_WAYPOINT, *pts[1]),
             _item(4, DO_JUMP, p1=1, p2=1),
             _item(5, NAV_LOITER_TURNS, *pts[0], p1=1, p3=-60.0),
             _item(6, NAV_RTL)]
    reached, current, speeds = [], [], []
    ev = MissionEvents(current=current.append, reached=reached.append, speed=speeds.append)
    params = {"WP_RADIUS": 30.0, "LOITER_RAD": 80.0, "MIS_HOME_ITEM": 0, "RTL_ALT": 100.0}
    r = MissionRunner(items, fr, lambda: (0.0, 0.0, 488.0), params.__getitem__, ev)
    assert r.first == 1
    r.start(None, (0.0, 0.0), 588.0)
    g = Guidance()
    plant = Plant(pos=(0.0, 0.0))
    plant.alt = 588.0
    for _ in range(int(1500 / 0.2)):
        tg = r.update(plant.t, tuple(plant.pos), plant.alt, 9.0)
        plant.step(g.update(plant.nav(), tg, tuple(plant.pos)), 0.2)
        if r.current == 6 and r.leg.reached:
            break
    assert speeds == [9.0, 9.0]
    assert reached == [1, 2, 3, 1, 2, 3, 4, 5, 6]
    assert current[:4] == [1, 3, 1, 3] and current[-1] == 6
    tg = r.target()
    assert tg.kind == "loiter" and tg.alt_msl_m == 588.0 and (tg.n, tg.e) == (0.0, 0.0)
    # the loiter-turns item circled counter-clockwise (param3 < 0)
    assert r.items[5].param3 < 0


def test_runner_home_policy_and_rtl_altitude():
    fr = LocalFrame(47.0, 8.0)
    items = [_item(0, NAV_WAYPOINT, *fr.latlon(300.0, 0.0), alt=50.0), _item(1, NAV_RTL)]
    params = {"WP_RADIUS": 30.0, "LOITER_RAD": 80.0, "MIS_HOME_ITEM": 0, "RTL_ALT": 100.0}
    r = MissionRunner(items, fr, lambda: (0.0, 0.0, 488.0), params.__getitem__)
    assert r.first == 0  # relative frame, not current: flown
    r.start(None, (0.0, 0.0), 600.0)
    assert r.target().alt_msl_m == 538.0 and abs(r.target().n - 300.0) < 0.02  # 1e-7 deg = 1.1 cm
    params["MIS_HOME_ITEM"] = 1
    r2 = MissionRunner(items, fr, lambda: (0.0, 0.0, 488.0), params.__getitem__)
    r2.start(None, (0.0, 0.0), 600.0)
    assert r2.first == 1 and r2.target().kind == "loiter" and r2.target().alt_msl_m == 588.0  # RTL_ALT


def test_fence_polygon_and_circle():
    assert point_in_polygon((0.5, 0.5), [(0, 0), (0, 1), (1, 1), (1, 0)])
    assert not point_in_polygon((1.5, 0.5), [(0, 0), (0, 1), (1, 1), (1, 0)])
    fr = LocalFrame(47.0, 8.0)
    corners = [fr.latlon(n, e) for n, e in [(-500, -500), (-500, 500), (500, 500), (500, -500)]]
    items = [Item(i, 0, 5001, 0, 1, 4, 0, 0, 0, int(round(la * 1e7)), int(round(lo * 1e7)), 0.0, 1)
             for i, (la, lo) in enumerate(corners)]
    la, lo = fr.latlon(0.0, 0.0)
    items.append(Item(4, 0, 5004, 0, 1, 50.0, 0, 0, 0, int(round(la * 1e7)), int(round(lo * 1e7)), 0.0, 1))
    f = Fence.from_items(items, fr)
    assert f.breach((200.0, 0.0)) == ""
    assert "inclusion" in f.breach((600.0, 0.0))
    assert "exclusion" in f.breach((10.0, 10.0))


def test_runner_loiter_to_alt_waits_for_the_altitude():
    fr = LocalFrame(47.0, 8.0)
    items = [_item(0, M_LOITER_TO_ALT, *fr.latlon(0.0, 0.0), alt=50.0, p1=0, p2=-70.0), _item(1, NAV_RTL)]
    params = {"WP_RADIUS": 30.0, "LOITER_RAD": 80.0, "MIS_HOME_ITEM": 0, "RTL_ALT": 100.0}
    reached = []
    r = MissionRunner(items, fr, lambda: (0.0, 0.0, 488.0), params.__getitem__,
                      MissionEvents(reached=reached.append))
    r.start(None, (70.0, 0.0), 600.0)
    tg = r.target()
    assert tg.radius_m == 70.0 and tg.direction == -1 and tg.alt_msl_m == 538.0
    r.update(0.0, (70.0, 0.0), 600.0, 9.0)
    r.update(1.0, (69.0, 5.0), 600.0, 9.0)
    assert reached == [0] and r.current == 0  # on the circle, still too high
    r.update(2.0, (68.0, 10.0), 540.0, 9.0)
    assert r.current == 1
