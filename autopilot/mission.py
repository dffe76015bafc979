"""Mission items: what the autopilot flies, the file loaders, and the sequencer.

Items are MISSION_ITEM_INT records (``seq, frame, command, current,
autocontinue, param1..4, x, y, z, mission_type``; x/y latitude/longitude
* 1e7), as the vehicle's MissionStore keeps them; :data:`Item` is that record
(:class:`ppg_sitl.sitl.mavlink.mission_item.MissionItem`), also for missions read from files.

Flown (:data:`SUPPORTED_COMMANDS`, anything else is refused at upload with
MAV_MISSION_UNSUPPORTED): NAV_WAYPOINT (param2 acceptance radius, 0 = WP_RADIUS),
NAV_LOITER_UNLIM / NAV_LOITER_TURNS (param1 turns) / NAV_LOITER_TIME (param1
seconds), param3 the radius (0 = LOITER_RAD; negative = counter-clockwise),
NAV_LOITER_TO_ALT (circles, radius in param2, until within 5 m of its altitude),
NAV_RETURN_TO_LAUNCH (to home, then a loiter there), NAV_LAND (a powered-off
glide into the wind onto the item's position; latitude/longitude 0 = where the
vehicle is), NAV_TAKEOFF (airborne already: climb or descend to its altitude
where the vehicle is), DO_JUMP (param1 target seq, param2 repeats, -1 for ever),
DO_CHANGE_SPEED (param2 speed, m/s; -1 no change), DO_LAND_START (a marker).

**Home at item 0.**  MAVProxy's ``wp load`` sends line 0 of a WPL file as item
0, which by the ArduPilot convention is home; QGroundControl sends no home item
to this (generic) firmware.  Policy (parameter MIS_HOME_ITEM): 0 = auto: item 0
is taken as home, and not flown, when it is a NAV_WAYPOINT in an absolute
frame (MAV_FRAME_GLOBAL / GLOBAL_INT) marked current, which is how ArduPilot,
MAVProxy and QGC write the home line; otherwise it is flown like the others.
1 = item 0 is always home; 2 = item 0 is always flown.  The vehicle's own home
(HOME_POSITION) is never moved by a mission.

Altitudes: frames GLOBAL / GLOBAL_INT are MSL; every other frame (relative,
terrain) is above the home ground.
"""

from __future__ import annotations

import json
import json.decoder
import json.scanner
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.mission_item import MissionItem

EARTH_R_M = 6378137.0

NAV_WAYPOINT = M.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = M.MAV_CMD_NAV_LOITER_UNLIM
NAV_LOITER_TURNS = M.MAV_CMD_NAV_LOITER_TURNS
NAV_LOITER_TIME = M.MAV_CMD_NAV_LOITER_TIME
NAV_RTL = M.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LAND = M.MAV_CMD_NAV_LAND
NAV_TAKEOFF = M.MAV_CMD_NAV_TAKEOFF
NAV_LOITER_TO_ALT = M.MAV_CMD_NAV_LOITER_TO_ALT
DO_JUMP = M.MAV_CMD_DO_JUMP
DO_CHANGE_SPEED = M.MAV_CMD_DO_CHANGE_SPEED
DO_LAND_START = M.MAV_CMD_DO_LAND_START

NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME,
                          NAV_LOITER_TO_ALT, NAV_RTL, NAV_LAND, NAV_TAKEOFF})
SUPPORTED_COMMANDS = frozenset(NAV_COMMANDS | {DO_JUMP, DO_CHANGE_SPEED, DO_LAND_START})
ABSOLUTE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
LOITER_COMMANDS = frozenset({NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_LOITER_TO_ALT})
ALT_REACHED_M = 5.0  #: NAV_TAKEOFF / NAV_LOITER_TO_ALT: the altitude is reached within this


Item = MissionItem  #: the store's record (ppg_sitl.sitl.mavlink.mission_item), also for files


# ---------------------------------------------------------------- geometry
class LocalFrame:
    """Flat-earth north/east metres about a reference point (good to cm over a few km)."""

    def __init__(self, lat0_deg: float, lon0_deg: float):
        self.lat0 = float(lat0_deg)
        self.lon0 = float(lon0_deg)
        self._kn = math.radians(1.0) * EARTH_R_M
        self._ke = self._kn * math.cos(math.radians(self.lat0))

    def ne(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        dlon = (lon_deg - self.lon0 + 180.0) % 360.0 - 180.0
        return (lat_deg - self.lat0) * self._kn, dlon * self._ke

    def latlon(self, n: float, e: float) -> tuple[float, float]:
        return self.lat0 + n / self._kn, self.lon0 + e / self._ke


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def is_home_item(item, policy: int = 0) -> bool:
    """Whether item 0 is taken as home (see the module docstring)."""
    if item.seq != 0:
        return False
    if policy == 1:
        return True
    if policy == 2:
        return False
    return item.command == NAV_WAYPOINT and item.frame in ABSOLUTE_FRAMES and bool(item.current)


def item_alt_msl(item, home_alt_msl: float) -> float:
    return float(item.z) if item.frame in ABSOLUTE_FRAMES else home_alt_msl + float(item.z)


def has_position(item) -> bool:
    return not (item.x == 0 and item.y == 0)


# ---------------------------------------------------------------- targets
@dataclass
class Target:
    """What guidance flies to: a point on a track, a loiter circle, a landing."""

    kind: str  #: "waypoint", "loiter" or "land"
    n: float  #: target (circle centre, landing point) north of home, m
    e: float
    alt_msl_m: float  #: altitude to hold (for "land": the ground at the landing point)
    prev: tuple[float, float] | None = None  #: track start (north, east); None = go direct
    radius_m: float = 0.0  #: loiter radius
    direction: int = 1  #: loiter direction, +1 clockwise (seen from above), -1 counter-clockwise
    accept_m: float = 0.0  #: acceptance radius
    seq: int = -1  #: mission item flown (-1: not from the mission)


# ---------------------------------------------------------------- sequencer
@dataclass
class MissionEvents:
    current: Callable[[int], None] = lambda seq: None  #: the current item changed
    reached: Callable[[int], None] = lambda seq: None  #: an item was reached (MISSION_ITEM_REACHED)
    text: Callable[[str, int], None] = lambda text, severity: None
    speed: Callable[[float], None] = lambda speed: None  #: DO_CHANGE_SPEED
    complete: Callable[[], None] = lambda: None


@dataclass
class _Leg:
    item: object
    target: Target
    reached: bool = False  #: arrived (loiters: on the circle)
    t_reached: float = 0.0
    angle: float = 0.0  #: loiter angle swept since arriving, rad
    last_bearing: float | None = None


@dataclass
class MissionRunner:
    """Steps through the mission items: DO items at once, one NAV item at a time.

    ``home()`` gives (north, east, ground alt MSL) of home in the local frame;
    ``params`` holds WP_RADIUS, LOITER_RAD, MIS_HOME_ITEM, RTL_ALT.
    """

    items: list
    frame: LocalFrame
    home: Callable[[], tuple[float, float, float]]
    params: Callable[[str], float]
    events: MissionEvents = field(default_factory=MissionEvents)

    def __post_init__(self):
        self.items = list(self.items)
        self.current = 0
        self.leg: _Leg | None = None
        self.done = False
        self._jumps: dict[int, int] = {}  #: DO_JUMP seq -> jumps left
        self._prev_ne: tuple[float, float] | None = None
        self.first = 1 if self.items and is_home_item(self.items[0], int(self.params("MIS_HOME_ITEM"))) else 0

    @property
    def count(self) -> int:
        return len(self.items)

    def start(self, seq: int | None, pos_ne: tuple[float, float], alt_msl: float) -> None:
        """(Re)start at ``seq`` (None: the first item) from where the vehicle is."""
        self.done = False
        self._jumps = {}
        self._prev_ne = tuple(pos_ne)
        self.current = self.first if seq is None else max(self.first, int(seq))
        self._begin(pos_ne, alt_msl)

    def _begin(self, pos_ne, alt_msl) -> None:
        """Run DO items from ``current`` up to the next NAV item and set its leg."""
        guard = 0
        while self.current < len(self.items):
            guard += 1
            if guard > 10 * len(self.items) + 10:
                self.events.text("Mission: DO_JUMP loop without a NAV item; holding", M.MAV_SEVERITY_WARNING)
                break
            it = self.items[self.current]
            if it.command in NAV_COMMANDS:
                self.leg = _Leg(it, self._target(it, pos_ne, alt_msl))
                self.events.current(self.current)
                return
            self._do(it)
        self._finish(pos_ne, alt_msl)

    def _do(self, it) -> None:
        if it.command == DO_JUMP:
            left = self._jumps.get(it.seq)
            if left is None:
                left = int(it.param2)
            if left != 0 and 0 <= int(it.param1) < len(self.items):
                self._jumps[it.seq] = left - 1 if left > 0 else left
                self.current = max(self.first, int(it.param1))
                return
            self._jumps[it.seq] = 0
        elif it.command == DO_CHANGE_SPEED:
            if it.param2 > 0 and math.isfinite(it.param2):
                self.events.speed(float(it.param2))
        self.events.reached(it.seq)
        self.current += 1

    def _finish(self, pos_ne, alt_msl) -> None:
        if self.done:
            return
        self.done = True
        self.current = max(0, len(self.items) - 1)
        last = self.leg.target if self.leg is not None else None
        if last is None or last.kind == "waypoint":
            n, e = (last.n, last.e) if last is not None else pos_ne
            alt = last.alt_msl_m if last is not None else alt_msl
            r = float(self.params("LOITER_RAD"))
            self.leg = _Leg(None, Target("loiter", n, e, alt, None, r, 1, r, -1), reached=True)
        self.events.text("Mission complete", M.MAV_SEVERITY_INFO)
        self.events.complete()

    def _target(self, it, pos_ne, alt_msl) -> Target:
        hn, he, halt = self.home()
        cmd = it.command
        wp_r = float(self.params("WP_RADIUS"))
        lo_r = float(self.params("LOITER_RAD"))
        if has_position(it):
            n, e = self.frame.ne(it.x * 1e-7, it.y * 1e-7)
        else:
            n, e = pos_ne
        alt = item_alt_msl(it, halt)
        if not math.isfinite(alt) or (it.frame not in ABSOLUTE_FRAMES and it.z == 0):
            alt = alt_msl  # no altitude given: keep the one we have
        prev = self._prev_ne
        if cmd == NAV_WAYPOINT:
            acc = it.param2 if it.param2 > 0 else wp_r
            acc = max(acc, self._turn_anticipation(it, (n, e), prev if prev is not None else pos_ne))
            return Target("waypoint", n, e, alt, prev, 0.0, 1, acc, it.seq)
        if cmd in LOITER_COMMANDS:
            pr = it.param2 if cmd == NAV_LOITER_TO_ALT else it.param3  # LOITER_TO_ALT: radius in param2
            pr = pr if math.isfinite(pr) else 0.0
            r = abs(pr) if pr != 0 else lo_r
            return Target("loiter", n, e, alt, None, r, -1 if pr < 0 else 1, wp_r, it.seq)
        if cmd == NAV_RTL:
            alt = halt + float(self.params("RTL_ALT")) if self.params("RTL_ALT") > 0 else alt_msl
            return Target("loiter", hn, he, alt, None, lo_r, 1, wp_r, it.seq)
        if cmd == NAV_LAND:
            ground = item_alt_msl(it, halt) if it.frame in ABSOLUTE_FRAMES else halt + float(it.z)
            return Target("land", n, e, ground, None, lo_r, 1, wp_r, it.seq)
        if cmd == NAV_TAKEOFF:
            return Target("waypoint", pos_ne[0], pos_ne[1], item_alt_msl(it, halt), None, 0.0, 1, wp_r, it.seq)
        raise ValueError(f"not a NAV command: {cmd}")

    def _turn_anticipation(self, it, wp, prev) -> float:
        """How far before the waypoint to turn onto the next leg: WP_TURN_RAD * tan(turn / 2)
        (the tangent point of a turn of that radius), at most half of either leg; 0 without a
        next waypoint (or with WP_TURN_RAD 0)."""
        R = float(self.params("WP_TURN_RAD")) if self._has_param("WP_TURN_RAD") else 0.0
        if R <= 0.0 or prev is None:
            return 0.0
        nxt = None
        for k in range(it.seq + 1, len(self.items)):
            c = self.items[k].command
            if c in NAV_COMMANDS:
                if c in (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME,
                         NAV_LOITER_TO_ALT) and has_position(self.items[k]):
                    nxt = self.frame.ne(self.items[k].x * 1e-7, self.items[k].y * 1e-7)
                break
            if c == DO_JUMP:
                break
        if nxt is None:
            return 0.0
        l1 = math.hypot(wp[0] - prev[0], wp[1] - prev[1])
        l2 = math.hypot(nxt[0] - wp[0], nxt[1] - wp[1])
        if l1 < 1.0 or l2 < 1.0:
            return 0.0
        turn = abs(wrap_angle(math.atan2(nxt[1] - wp[1], nxt[0] - wp[0])
                              - math.atan2(wp[1] - prev[1], wp[0] - prev[0])))
        turn = min(turn, math.radians(120.0))
        return min(R * math.tan(turn / 2.0), 0.5 * l1, 0.5 * l2)

    def _has_param(self, name: str) -> bool:
        try:
            self.params(name)
        except KeyError:
            return False
        return True

    # ---------------------------------------------------------------- stepping
    def target(self) -> Target | None:
        return self.leg.target if self.leg is not None else None

    def update(self, t: float, pos_ne: tuple[float, float], alt_msl: float, ground_speed: float,
               landed: bool = False) -> Target | None:
        """Advance when the current NAV item is done; the target to fly."""
        leg = self.leg
        if leg is None:
            return None
        tg = leg.target
        if self.done or leg.item is None:
            return tg
        it = leg.item
        cmd = it.command
        dn, de = pos_ne[0] - tg.n, pos_ne[1] - tg.e
        dist = math.hypot(dn, de)
        if tg.kind == "waypoint":
            if cmd == NAV_TAKEOFF:
                arrived = abs(alt_msl - tg.alt_msl_m) < ALT_REACHED_M
            else:
                arrived = dist <= tg.accept_m or self._passed(tg, pos_ne)
            if arrived:
                self._next(t, pos_ne, alt_msl, (tg.n, tg.e))
        elif tg.kind == "loiter":
            on_circle = abs(dist - tg.radius_m) <= max(tg.accept_m, 0.25 * tg.radius_m)
            if not leg.reached:
                if on_circle:
                    leg.reached = True
                    leg.t_reached = t
                    leg.last_bearing = math.atan2(de, dn)
                    self.events.reached(it.seq)
                    if cmd == NAV_RTL:
                        self.events.text("Returned home: loitering", M.MAV_SEVERITY_INFO)
                    if cmd in (NAV_RTL, NAV_LOITER_UNLIM) and self.current >= len(self.items) - 1:
                        self.done = True  # the last item, and it never ends: the mission is complete
                        self.events.text("Mission complete", M.MAV_SEVERITY_INFO)
                        self.events.complete()
                return tg
            b = math.atan2(de, dn)
            if leg.last_bearing is not None:
                leg.angle += ((b - leg.last_bearing + math.pi) % (2 * math.pi) - math.pi) * tg.direction
            leg.last_bearing = b
            if cmd == NAV_LOITER_TURNS and leg.angle >= 2 * math.pi * max(0.0, it.param1):
                self._next(t, pos_ne, alt_msl, None, report=False)
            elif cmd == NAV_LOITER_TIME and t - leg.t_reached >= max(0.0, it.param1):
                self._next(t, pos_ne, alt_msl, None, report=False)
            elif cmd == NAV_LOITER_TO_ALT and abs(alt_msl - tg.alt_msl_m) < ALT_REACHED_M:
                self._next(t, pos_ne, alt_msl, None, report=False)
        elif tg.kind == "land" and landed and not leg.reached:
            leg.reached = True
            self.events.reached(it.seq)
            self.current += 1
            self._finish(pos_ne, alt_msl)
        return self.leg.target if self.leg is not None else None

    @staticmethod
    def _passed(tg: Target, pos_ne) -> bool:
        """Past the waypoint along its track (missed the acceptance circle)."""
        if tg.prev is None:
            return False
        tn, te = tg.n - tg.prev[0], tg.e - tg.prev[1]
        L = math.hypot(tn, te)
        if L < 1.0:
            return False
        s = ((pos_ne[0] - tg.prev[0]) * tn + (pos_ne[1] - tg.prev[1]) * te) / L
        return s >= L

    def _next(self, t, pos_ne, alt_msl, prev_ne, report: bool = True) -> None:
        it = self.leg.item
        if report:
            self.events.reached(it.seq)
        self._prev_ne = tuple(prev_ne) if prev_ne is not None else tuple(pos_ne)
        if not it.autocontinue and self.current + 1 < len(self.items):
            r = float(self.params("LOITER_RAD"))
            tg = self.leg.target
            self.leg = _Leg(None, Target("loiter", tg.n, tg.e, tg.alt_msl_m, None, r, 1, r, it.seq),
                            reached=True)
            self.events.text(f"Mission paused at item {it.seq} (autocontinue 0)", M.MAV_SEVERITY_INFO)
            return
        self.current += 1
        self._begin(pos_ne, alt_msl)

    def set_current(self, seq: int, pos_ne, alt_msl) -> bool:
        if not 0 <= seq < len(self.items):
            return False
        self.done = False
        self._prev_ne = tuple(pos_ne)
        self.current = max(self.first, seq)
        self._begin(pos_ne, alt_msl)
        return True


# ---------------------------------------------------------------- files
class MissionFileError(ValueError):
    """A mission file that cannot be read: the message names the file, line and field."""


def load_mission(path: str | Path) -> tuple[list[Item], dict]:
    """Read a QGC ``.plan`` (JSON) or a QGC WPL 110 file.

    Returns ``(items, extra)``: the mission items (seq 0..n-1) and a dict that
    may hold ``home`` (lat, lon, alt MSL) and ``fence`` (mission_type 1 items).
    The whole file is checked before anything is returned.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise MissionFileError(f"{p}: {exc.strerror or exc}") from None
    if text.lstrip().startswith("{"):
        return parse_plan(text, p.name)
    if text.lstrip().startswith("QGC WPL"):
        return parse_wpl(text, p.name)
    raise MissionFileError(f"{p.name} line 1: neither a QGC .plan (JSON) nor 'QGC WPL 110'")


def parse_wpl(text: str, name: str = "<wpl>") -> tuple[list[Item], dict]:
    lines = text.splitlines()
    if not lines or not lines[0].strip().startswith("QGC WPL"):
        raise MissionFileError(f"{name} line 1: header: expected 'QGC WPL 110'")
    head = lines[0].split()
    if len(head) < 3 or head[2] != "110":
        raise MissionFileError(f"{name} line 1: version: expected 110, got {' '.join(head[2:]) or 'none'}")
    cols = ("seq", "current", "frame", "command", "param1", "param2", "param3", "param4",
            "latitude", "longitude", "altitude", "autocontinue")
    items: list[Item] = []
    extra: dict = {}
    for ln, raw in enumerate(lines[1:], start=2):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        f = s.split()
        if len(f) != 12:
            raise MissionFileError(f"{name} line {ln}: expected 12 fields ({', '.join(cols)}), got {len(f)}")
        vals = []
        for col, v in zip(cols, f, strict=True):
            try:
                x = float(v)
            except ValueError:
                raise MissionFileError(f"{name} line {ln}: field {col}: not a number: {v!r}") from None
            if not math.isfinite(x) and col not in ("param1", "param2", "param3", "param4"):
                raise MissionFileError(f"{name} line {ln}: field {col}: not finite")
            vals.append(x)
        seq, cur, frame, cmd = (int(v) for v in vals[:4])
        if seq != len(items):
            raise MissionFileError(f"{name} line {ln}: field seq: expected {len(items)}, got {seq}")
        for col, v in (("current", vals[1]), ("frame", vals[2]), ("command", vals[3]),
                       ("autocontinue", vals[11])):
            if v != int(v) or v < 0:
                raise MissionFileError(f"{name} line {ln}: field {col}: not a whole number >= 0: {v:g}")
        _check_latlon(name, ln, vals[8], vals[9], cmd)
        items.append(Item(seq, frame, cmd, cur, int(vals[11]), *vals[4:8], int(round(vals[8] * 1e7)),
                          int(round(vals[9] * 1e7)), vals[10]))
    if not items:
        raise MissionFileError(f"{name}: no mission items")
    if is_home_item(items[0]):
        extra["home"] = (items[0].lat_deg, items[0].lon_deg, items[0].z)
    return items, extra


def _check_latlon(name, ln, lat, lon, cmd, where="") -> None:
    if not -90.0 <= lat <= 90.0:
        raise MissionFileError(f"{name} line {ln}: {where}latitude: outside -90..90: {lat:g}")
    if not -180.0 <= lon <= 180.0:
        raise MissionFileError(f"{name} line {ln}: {where}longitude: outside -180..180: {lon:g}")


class _Obj(dict):
    line = 0


def _located_json(text: str):
    """json.loads, with each object's line number in ``obj.line``."""
    dec = json.JSONDecoder()
    base = json.decoder.JSONObject

    def parse_object(s_and_end, strict, scan_once, object_hook, object_pairs_hook, memo=None):
        s, end = s_and_end
        obj, new_end = base(s_and_end, strict, scan_once, None, None, memo)
        o = _Obj(obj)
        o.line = s.count("\n", 0, end) + 1
        return o, new_end

    dec.parse_object = parse_object
    dec.scan_once = json.scanner.py_make_scanner(dec)
    return dec.decode(text)


def parse_plan(text: str, name: str = "<plan>") -> tuple[list[Item], dict]:
    try:
        doc = _located_json(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{name} line {exc.lineno}: not valid JSON: {exc.msg}") from None
    if not isinstance(doc, dict):
        raise MissionFileError(f"{name} line 1: top level: expected a JSON object")
    if doc.get("fileType") != "Plan":
        raise MissionFileError(f"{name} line {getattr(doc, 'line', 1)}: fileType: expected \"Plan\"")
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        raise MissionFileError(f"{name} line {getattr(doc, 'line', 1)}: mission: missing or not an object")
    raw = mission.get("items")
    if not isinstance(raw, list):
        raise MissionFileError(f"{name} line {mission.line}: mission.items: missing or not a list")
    extra: dict = {}
    hp = mission.get("plannedHomePosition")
    if hp is not None:
        if (not isinstance(hp, list) or len(hp) != 3
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in hp)):
            raise MissionFileError(f"{name} line {mission.line}: mission.plannedHomePosition: "
                                   f"expected [lat, lon, alt]")
        _check_latlon(name, mission.line, hp[0], hp[1], 0, "mission.plannedHomePosition ")
        extra["home"] = (float(hp[0]), float(hp[1]), float(hp[2]))
    flat = []
    for i, it in enumerate(raw):
        where = f"mission.items[{i}]"
        ln = getattr(it, "line", mission.line)
        if not isinstance(it, dict):
            raise MissionFileError(f"{name} line {mission.line}: {where}: not an object")
        typ = it.get("type")
        if typ == "ComplexItem":
            raise MissionFileError(f"{name} line {ln}: {where}.type: ComplexItem "
                                   f"({it.get('complexItemType', '?')}) is not supported; "
                                   f"export the plan with its items expanded (simple items)")
        if typ != "SimpleItem":
            raise MissionFileError(f"{name} line {ln}: {where}.type: expected \"SimpleItem\", got {typ!r}")
        flat.append((i, ln, it))
    items: list[Item] = []
    jump_ids: dict[int, int] = {}
    for seq, (i, ln, it) in enumerate(flat):
        where = f"mission.items[{i}]"
        for key in ("command", "frame"):
            v = it.get(key)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise MissionFileError(f"{name} line {ln}: {where}.{key}: expected a whole number >= 0")
        params = it.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{name} line {ln}: {where}.params: expected a list of 7 numbers")
        vals = []
        for k, v in enumerate(params):
            if v is None:
                v = math.nan
            if not isinstance(v, int | float) or isinstance(v, bool):
                raise MissionFileError(f"{name} line {ln}: {where}.params[{k}]: not a number: {v!r}")
            if k >= 4 and not math.isfinite(v):
                if k == 6:
                    raise MissionFileError(f"{name} line {ln}: {where}.params[6] (altitude): not a number")
                v = 0.0
            vals.append(float(v))
        _check_latlon(name, ln, vals[4], vals[5], it["command"], f"{where}.params[4..5] ")
        ac = it.get("autoContinue", True)
        if not isinstance(ac, bool):
            raise MissionFileError(f"{name} line {ln}: {where}.autoContinue: expected true or false")
        jid = it.get("doJumpId")
        if jid is not None:
            if not isinstance(jid, int) or isinstance(jid, bool):
                raise MissionFileError(f"{name} line {ln}: {where}.doJumpId: expected a whole number")
            jump_ids[jid] = seq
        items.append(Item(seq, int(it["frame"]), int(it["command"]), 0, int(ac), *vals[:4],
                          int(round(vals[4] * 1e7)), int(round(vals[5] * 1e7)), vals[6]))
    # QGC's DO_JUMP names the target by doJumpId; on the wire it is the item's seq
    for k, item in enumerate(items):
        if item.command == DO_JUMP:
            i, ln, _ = flat[k]
            tgt = jump_ids.get(int(item.param1))
            if tgt is None:
                raise MissionFileError(f"{name} line {ln}: mission.items[{i}].params[0]: DO_JUMP to "
                                       f"doJumpId {int(item.param1)}, which no item has")
            items[k] = Item(item.seq, item.frame, item.command, item.current, item.autocontinue,
                            float(tgt), item.param2, item.param3, item.param4, item.x, item.y, item.z)
    if not items:
        raise MissionFileError(f"{name} line {mission.line}: mission.items: empty")
    gf = doc.get("geoFence")
    if isinstance(gf, dict):
        extra["fence"] = _plan_fence(gf, name)
    return items, extra


def _plan_fence(gf, name) -> list[Item]:
    out: list[Item] = []
    for i, poly in enumerate(gf.get("polygons", []) or []):
        pts = poly.get("polygon", []) if isinstance(poly, dict) else []
        incl = bool(poly.get("inclusion", True)) if isinstance(poly, dict) else True
        ln = getattr(poly, "line", 0)
        if len(pts) < 3:
            raise MissionFileError(f"{name} line {ln}: geoFence.polygons[{i}].polygon: fewer than 3 vertices")
        cmd = (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if incl
               else M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
        for pt in pts:
            out.append(Item(len(out), M.MAV_FRAME_GLOBAL, cmd, 0, 1, float(len(pts)), 0, 0, 0,
                            int(round(pt[0] * 1e7)), int(round(pt[1] * 1e7)), 0.0, 1))
    for i, c in enumerate(gf.get("circles", []) or []):
        ln = getattr(c, "line", 0)
        try:
            (lat, lon), r, incl = c["circle"]["center"], float(c["circle"]["radius"]), bool(c.get("inclusion", True))
        except (KeyError, TypeError, ValueError):
            raise MissionFileError(f"{name} line {ln}: geoFence.circles[{i}]: expected circle.center "
                                   f"and circle.radius") from None
        cmd = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if incl else M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
        out.append(Item(len(out), M.MAV_FRAME_GLOBAL, cmd, 0, 1, r, 0, 0, 0,
                        int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, 1))
    return out


def check_supported(items: Iterable) -> list[str]:
    """Why each unsupported item cannot be flown (empty when all can)."""
    return [f"item {it.seq}: command {it.command} is not supported"
            for it in items if it.command not in SUPPORTED_COMMANDS]
