"""Mission files as a ground station reads them: QGC ``.plan``, QGC WPL 110, YAML scenarios.

This is the GCS side (what ``ppg-sitl fly`` uploads); the autopilot has its own
reader for what it is sent.  Every file is read and checked in full before
anything is uploaded: a malformed file raises :class:`MissionFileError` naming
the line (WPL, YAML) or the JSON path (``.plan``) and the field.

A YAML scenario names a mission file (``mission: box.plan``, relative to the
YAML) or lists ``items`` itself, or describes a ``scenario`` (the paper's
step from the glide to level flight, ``kind: step``), plus the vehicle, wind,
start and parameters to fly it with; see missions/paper_fig9.yaml.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from ppg_sitl.sitl.mavlink.dialect import mavlink as M

#: commands with a position (lat/lon/alt are a point to fly to)
NAV_POSITION_COMMANDS = frozenset({
    M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LOITER_TURNS,
    M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_TO_ALT, M.MAV_CMD_NAV_LAND,
    M.MAV_CMD_NAV_TAKEOFF,
})
#: NAV commands (the autopilot reports them reached); DO_ commands are not
NAV_COMMANDS = NAV_POSITION_COMMANDS | {M.MAV_CMD_NAV_RETURN_TO_LAUNCH}
LOITER_COMMANDS = frozenset({M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LOITER_TURNS,
                             M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_TO_ALT})
GLOBAL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                           M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
                           M.MAV_FRAME_MISSION})
RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})


class MissionFileError(ValueError):
    """A malformed mission file; the message names the file, line/path and field."""


@dataclass
class Item:
    """One mission item as uploaded (MISSION_ITEM_INT fields; lat/lon in degrees)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0

    @property
    def has_position(self) -> bool:
        return self.command in NAV_POSITION_COMMANDS

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS


@dataclass
class Mission:
    """A mission (or scenario) ready to fly."""

    name: str
    items: list[Item] = field(default_factory=list)
    home: tuple[float, float, float] | None = None  #: lat, lon, ground alt MSL (if the file has one)
    source: str = ""
    fmt: str = ""  #: "plan", "wpl", "yaml"
    wpl_home_item: bool = False  #: WPL line 0 is home (MAVProxy uploads it as item 0)
    vehicle: str | None = None
    start_agl_m: float | None = None
    start_heading_deg: float | None = None
    disarmed_start: bool = False
    wind: dict = field(default_factory=dict)  #: speed_m_s, from_deg, turbulence_m_s, vertical_m_s
    params: dict[str, float] = field(default_factory=dict)
    timeout_s: float | None = None  #: simulated seconds
    linger_s: float = 0.0  #: keep flying this long after the last item is reached
    scenario: dict | None = None  #: kind "step" (the paper's figure 9)

    def nav_items(self) -> list[Item]:
        return [it for it in self.items if it.is_nav and not (self.wpl_home_item and it.seq == 0)]

    @property
    def last_nav_seq(self) -> int | None:
        nav = self.nav_items()
        return nav[-1].seq if nav else None


# ----------------------------------------------------------------------- helpers
def _num(value, where: str, field_name: str, allow_nan: bool = True) -> float:
    if value is None:
        if allow_nan:
            return math.nan
        raise MissionFileError(f"{where}: field {field_name!r} is missing")
    if isinstance(value, bool):
        raise MissionFileError(f"{where}: field {field_name!r}: not a number: {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise MissionFileError(f"{where}: field {field_name!r}: not a number: {value!r}") from None
    if math.isinf(v) or (math.isnan(v) and not allow_nan):
        raise MissionFileError(f"{where}: field {field_name!r}: must be finite, got {value!r}")
    return v


def _int(value, where: str, field_name: str) -> int:
    v = _num(value, where, field_name, allow_nan=False)
    if v != int(v):
        raise MissionFileError(f"{where}: field {field_name!r}: not an integer: {value!r}")
    return int(v)


def check_item(it: Item, where: str) -> None:
    """Range checks a GCS makes before upload."""
    known = it.command in M.enums["MAV_CMD"]
    if not known:
        raise MissionFileError(f"{where}: field 'command': unknown MAV_CMD {it.command}")
    if it.has_position:
        if it.frame not in GLOBAL_FRAMES:
            raise MissionFileError(f"{where}: field 'frame': {it.frame} is not a global frame")
        if not -90.0 <= it.lat_deg <= 90.0:
            raise MissionFileError(f"{where}: field 'latitude': {it.lat_deg} out of range")
        if not -180.0 <= it.lon_deg <= 180.0:
            raise MissionFileError(f"{where}: field 'longitude': {it.lon_deg} out of range")
        if not math.isfinite(it.alt_m):
            raise MissionFileError(f"{where}: field 'altitude': must be finite")
    if it.command == M.MAV_CMD_DO_JUMP and not it.param1 >= 0:
        raise MissionFileError(f"{where}: field 'param1': DO_JUMP target {it.param1} is not a sequence")


def _renumber(items: list[Item]) -> None:
    for i, it in enumerate(items):
        it.seq = i


# ----------------------------------------------------------------------- QGC WPL 110
def parse_wpl(text: str, source: str = "<wpl>") -> Mission:
    lines = text.splitlines()
    if not lines or not lines[0].strip().startswith("QGC WPL 110"):
        raise MissionFileError(f"{source}:1: header: expected 'QGC WPL 110', got "
                               f"{(lines[0].strip() if lines else '')!r}")
    names = ("index", "current", "frame", "command", "param1", "param2", "param3", "param4",
             "latitude", "longitude", "altitude", "autocontinue")
    items: list[Item] = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cols = line.split("\t") if "\t" in line else line.split()
        cols = [c.strip() for c in cols if c.strip() != ""]
        where = f"{source}:{n}"
        if len(cols) != 12:
            raise MissionFileError(f"{where}: expected 12 fields, got {len(cols)}")
        idx = _int(cols[0], where, "index")
        if idx != len(items):
            raise MissionFileError(f"{where}: field 'index': {idx}, expected {len(items)}")
        vals = [_num(c, where, names[k]) for k, c in enumerate(cols[4:11], start=4)]
        it = Item(seq=idx, current=_int(cols[1], where, "current"), frame=_int(cols[2], where, "frame"),
                  command=_int(cols[3], where, "command"), param1=vals[0], param2=vals[1],
                  param3=vals[2], param4=vals[3], lat_deg=vals[4], lon_deg=vals[5], alt_m=vals[6],
                  autocontinue=_int(cols[11], where, "autocontinue"))
        check_item(it, where)
        items.append(it)
    if not items:
        raise MissionFileError(f"{source}: no mission items")
    m = Mission(name=Path(source).stem, items=items, source=source, fmt="wpl")
    first = items[0]
    # the convention MAVProxy and Mission Planner follow: line 0 is home, in the absolute frame
    if (first.frame == M.MAV_FRAME_GLOBAL and first.command == M.MAV_CMD_NAV_WAYPOINT
            and first.current == 1):
        m.wpl_home_item = True
        m.home = (first.lat_deg, first.lon_deg, first.alt_m)
    return m


# ----------------------------------------------------------------------- QGC .plan
def parse_plan(text: str, source: str = "<plan>") -> Mission:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{source}:{exc.lineno}: not valid JSON: {exc.msg}") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionFileError(f"{source}: field 'fileType': expected \"Plan\"")
    mis = doc.get("mission")
    if not isinstance(mis, dict) or not isinstance(mis.get("items"), list):
        raise MissionFileError(f"{source}: field 'mission.items': missing or not a list")
    items: list[Item] = []
    jump_ids: dict[int, int] = {}
    for k, raw in enumerate(mis["items"]):
        where = f"{source}: mission.items[{k}]"
        if not isinstance(raw, dict):
            raise MissionFileError(f"{where}: not an object")
        typ = raw.get("type", "SimpleItem")
        if typ != "SimpleItem":
            raise MissionFileError(f"{where}: field 'type': {typ!r} items are not supported "
                                   "(export the survey as simple waypoints)")
        params = raw.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{where}: field 'params': expected a list of 7")
        vals = [_num(v, where, f"params[{i}]") for i, v in enumerate(params)]
        it = Item(seq=len(items), frame=_int(raw.get("frame"), where, "frame"),
                  command=_int(raw.get("command"), where, "command"),
                  autocontinue=1 if raw.get("autoContinue", True) else 0,
                  param1=vals[0], param2=vals[1], param3=vals[2], param4=vals[3],
                  lat_deg=vals[4], lon_deg=vals[5], alt_m=vals[6])
        if it.has_position:
            for i, name in ((4, "latitude"), (5, "longitude"), (6, "altitude")):
                if math.isnan(vals[i]):
                    raise MissionFileError(f"{where}: field 'params[{i}]' ({name}): missing")
        check_item(it, where)
        if "doJumpId" in raw:
            jump_ids[_int(raw["doJumpId"], where, "doJumpId")] = it.seq
        items.append(it)
    for it in items:  # QGC stores a DO_JUMP's target as a doJumpId, and sends its sequence
        if it.command == M.MAV_CMD_DO_JUMP and jump_ids:
            target = int(it.param1)
            if target not in jump_ids:
                raise MissionFileError(f"{source}: mission.items[{it.seq}]: field 'params[0]': "
                                       f"DO_JUMP to unknown doJumpId {target}")
            it.param1 = float(jump_ids[target])
    if not items:
        raise MissionFileError(f"{source}: no mission items")
    home = mis.get("plannedHomePosition")
    m = Mission(name=Path(source).stem, items=items, source=source, fmt="plan")
    if home is not None:
        if not isinstance(home, list) or len(home) != 3:
            raise MissionFileError(f"{source}: field 'mission.plannedHomePosition': expected [lat, lon, alt]")
        m.home = tuple(_num(v, source, f"mission.plannedHomePosition[{i}]", allow_nan=False)
                       for i, v in enumerate(home))
    return m


# ----------------------------------------------------------------------- YAML
YAML_KEYS = {"name", "description", "mission", "items", "home", "vehicle", "start", "wind",
             "params", "timeout_s", "linger_s", "scenario"}
SCENARIO_KEYS = {"kind", "settle_s", "alt_change_m", "forward_speed_m_s", "heading_change_deg",
                 "duration_s", "final_window_s", "leg_m"}


def parse_yaml(text: str, source: str = "<yaml>") -> Mission:
    import yaml

    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise MissionFileError(f"{source}{line}: not valid YAML: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(doc, dict):
        raise MissionFileError(f"{source}: expected a mapping at the top")
    unknown = set(doc) - YAML_KEYS
    if unknown:
        raise MissionFileError(f"{source}: unknown field(s) {sorted(unknown)}; known: {sorted(YAML_KEYS)}")
    base = Path(source).parent
    if "mission" in doc:
        m = load_mission(base / str(doc["mission"]))
        m.fmt = "yaml"
    else:
        m = Mission(name=Path(source).stem, source=source, fmt="yaml")
        for k, raw in enumerate(doc.get("items") or []):
            where = f"{source}: items[{k}]"
            if not isinstance(raw, dict):
                raise MissionFileError(f"{where}: not a mapping")
            cmd = raw.get("command", "NAV_WAYPOINT")
            if isinstance(cmd, str):
                name = cmd if cmd.startswith("MAV_CMD_") else "MAV_CMD_" + cmd
                if not hasattr(M, name):
                    raise MissionFileError(f"{where}: field 'command': unknown {cmd!r}")
                cmd = getattr(M, name)
            it = Item(seq=k, frame=_int(raw.get("frame", M.MAV_FRAME_GLOBAL_RELATIVE_ALT), where, "frame"),
                      command=_int(cmd, where, "command"),
                      param1=_num(raw.get("param1", 0.0), where, "param1"),
                      param2=_num(raw.get("param2", 0.0), where, "param2"),
                      param3=_num(raw.get("param3", 0.0), where, "param3"),
                      param4=_num(raw.get("param4", 0.0), where, "param4"),
                      lat_deg=_num(raw.get("lat", 0.0), where, "lat"),
                      lon_deg=_num(raw.get("lon", 0.0), where, "lon"),
                      alt_m=_num(raw.get("alt", 0.0), where, "alt"))
            check_item(it, where)
            m.items.append(it)
    m.source = source
    m.name = str(doc.get("name", Path(source).stem))
    if "mission" in doc and "items" in doc:
        raise MissionFileError(f"{source}: give 'mission' or 'items', not both")
    if "home" in doc:
        h = doc["home"]
        if not isinstance(h, list) or len(h) not in (3, 4):
            raise MissionFileError(f"{source}: field 'home': expected [lat, lon, ground_alt_msl(, heading)]")
        vals = [_num(v, source, f"home[{i}]", allow_nan=False) for i, v in enumerate(h)]
        m.home = tuple(vals[:3])
        if len(vals) == 4:
            m.start_heading_deg = vals[3]
    if "vehicle" in doc:
        m.vehicle = str(doc["vehicle"])
    start = doc.get("start") or {}
    if not isinstance(start, dict):
        raise MissionFileError(f"{source}: field 'start': expected a mapping")
    for key in start:
        if key not in ("agl_m", "heading_deg", "disarmed"):
            raise MissionFileError(f"{source}: field 'start.{key}': unknown (agl_m, heading_deg, disarmed)")
    if "agl_m" in start:
        m.start_agl_m = _num(start["agl_m"], source, "start.agl_m", allow_nan=False)
    if "heading_deg" in start:
        m.start_heading_deg = _num(start["heading_deg"], source, "start.heading_deg", allow_nan=False)
    if "disarmed" in start:
        m.disarmed_start = bool(start["disarmed"])
    # what this file gives overrides what a `mission:` it names gave
    wind = doc.get("wind") or {}
    if not isinstance(wind, dict):
        raise MissionFileError(f"{source}: field 'wind': expected a mapping")
    m.wind = {**m.wind, **parse_wind(wind, f"{source}: wind")}
    params = doc.get("params") or {}
    if not isinstance(params, dict):
        raise MissionFileError(f"{source}: field 'params': expected a mapping NAME: VALUE")
    m.params = {**m.params, **{str(k).upper(): _num(v, source, f"params.{k}", allow_nan=False)
                               for k, v in params.items()}}
    if "timeout_s" in doc:
        m.timeout_s = _num(doc["timeout_s"], source, "timeout_s", allow_nan=False)
    if "linger_s" in doc:
        m.linger_s = _num(doc["linger_s"], source, "linger_s", allow_nan=False)
    sc = doc.get("scenario")
    if sc is not None:
        if not isinstance(sc, dict):
            raise MissionFileError(f"{source}: field 'scenario': expected a mapping")
        unknown = set(sc) - SCENARIO_KEYS
        if unknown:
            raise MissionFileError(f"{source}: field 'scenario': unknown key(s) {sorted(unknown)}")
        kind = sc.get("kind", "step")
        if kind != "step":
            raise MissionFileError(f"{source}: field 'scenario.kind': only 'step' is known, got {kind!r}")
        m.scenario = {"kind": "step", "settle_s": 5.0, "alt_change_m": 0.0, "forward_speed_m_s": 8.0,
                      "heading_change_deg": 90.0, "duration_s": 60.0, "final_window_s": 5.0,
                      "leg_m": 20000.0}
        for k in SCENARIO_KEYS - {"kind"}:
            if k in sc:
                m.scenario[k] = _num(sc[k], source, f"scenario.{k}", allow_nan=False)
        if m.items:
            raise MissionFileError(f"{source}: a 'scenario' takes no 'items' or 'mission'")
    elif not m.items and m.scenario is None:
        raise MissionFileError(f"{source}: needs 'mission', 'items' or 'scenario'")
    return m


#: scenario wind keys -> the vehicle's parameters
WIND_PARAMS = {"speed_m_s": "SIM_WIND_SPD", "from_deg": "SIM_WIND_DIR", "turbulence_m_s": "SIM_WIND_TURB",
               "vertical_m_s": "SIM_WIND_VERT"}


def parse_wind(d: dict, where: str) -> dict:
    out = {}
    for k, v in d.items():
        if k not in WIND_PARAMS:
            raise MissionFileError(f"{where}: unknown field {k!r} (known: {sorted(WIND_PARAMS)})")
        out[k] = _num(v, where, k, allow_nan=False)
    return out


def load_mission(path) -> Mission:
    """Read a ``.plan``, ``.waypoints``/``.txt`` (QGC WPL 110) or ``.yaml`` file in full."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise MissionFileError(f"{p}: {exc.strerror or exc}") from None
    suffix = p.suffix.lower()
    if suffix == ".plan":
        return parse_plan(text, str(p))
    if suffix in (".yaml", ".yml"):
        return parse_yaml(text, str(p))
    if text.lstrip().startswith("QGC WPL"):
        return parse_wpl(text, str(p))
    if text.lstrip().startswith("{"):
        return parse_plan(text, str(p))
    raise MissionFileError(f"{p}:1: unknown mission format (want .plan, QGC WPL 110 or .yaml)")


def write_wpl(items: list[Item], path) -> Path:
    """Write items as QGC WPL 110 (for MAVProxy's ``wp load``)."""
    p = Path(path)
    rows = ["QGC WPL 110"]
    for it in items:
        rows.append("\t".join([str(it.seq), str(it.current), str(it.frame), str(it.command)]
                              + [f"{v:.8g}" for v in (it.param1, it.param2, it.param3, it.param4)]
                              + [f"{it.lat_deg:.8f}", f"{it.lon_deg:.8f}", f"{it.alt_m:.3f}",
                                 str(it.autocontinue)]))
    p.write_text("\n".join(rows) + "\n")
    return p
