"""The flight report: metrics from the recorded (true) track, report.json and PNG plots.

Definitions (all positions are the true state, from HIL_STATE_QUATERNION):

* a *leg* runs from the previous positional item reached (for the first leg,
  where the vehicle was when AUTO started) to the item the vehicle is flying
  to; the target is the next NAV item after the last MISSION_ITEM_REACHED, or
  MISSION_CURRENT's item when that changes later;
* ``max_cross_track_m`` / ``rms_cross_track_m``: distance from the leg's line,
  counted from the leg's *capture*: the first sample within 5 m of the line with
  the ground course within 30 degrees of the leg's, or the end of the turn onto
  the leg, whichever comes first.  The turn is the one from the ground course the
  vehicle had when the leg began onto the leg's course; it ends where a turn of
  radius WP_TURN_RAD meets the leg, WP_TURN_RAD * tan(turn / 2) along it (at
  most the leg).  A user asks "how far off the line once it has turned onto
  it", not "how wide was the corner"; a leg that ends inside its turn (a short
  leg, or one cut short by a loiter) counts nothing.  The first leg (from where
  the vehicle was when AUTO was sent) counts from its capture only: the vehicle
  leaves its loiter on whatever course it had, and until its estimator has
  converged (about 10 s after a start) the autopilot holds level on its start
  heading.  ``max_cross_track_all_m`` includes the turns.  Legs to a loiter stop counting within two loiter radii
  of its centre, and the circling after a loiter is reached is reported as
  ``loiter`` (mean radius and the worst deviation after 20 s on the circle; a LOITER_TURNS /
  LOITER_TIME circles from its MISSION_ITEM_REACHED, on arrival, until MISSION_CURRENT moves on).
  A leg to a NAV_LAND counts until it first comes within two loiter radii of the landing point
  (the landing then flies its own pattern: a descending circle, downwind, the final), and its
  descent is not an altitude error;
* ``max_altitude_error_m``: |altitude - the target item's altitude| from the
  leg's altitude capture (within 2 m);
* ``energy_Wh``: the battery's V * I (SYS_STATUS) integrated over the flight;
* the paper scenario (``scenario: kind: step``) is measured on the vehicle's
  truth CSV (physics rate): ``final_speed_m_s`` is the canopy's body-axis
  u_c = V_air cos(alpha_c) cos(beta_c), averaged like every ``final_*`` figure
  over the last ``final_window_s`` seconds; ``altitude_undershoot_m`` is the
  deepest drop below the step's start altitude plus its altitude change.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ppg_sitl.fly.missionfile import LOITER_COMMANDS, RELATIVE_FRAMES, Item, Mission
from ppg_sitl.fly.record import Recorder
from ppg_sitl.sitl.mavlink.dialect import mavlink as M

EARTH_R = 6378137.0
CAPTURE_XT_M = 5.0
CAPTURE_COURSE_RAD = math.radians(30.0)  #: a leg is captured on its line within this of its course
TURN_RAD_DEFAULT_M = 80.0  #: the autopilot's WP_TURN_RAD default (the turn zone without the param)
CAPTURE_ALT_M = 2.0
LAND_LOITER_RAD_DEFAULT_M = 80.0  #: the autopilot's LOITER_RAD default (a landing's descent circle)
LOITER_SETTLE_S = 20.0
STALE_CURRENT_S = 1.5  #: a MISSION_CURRENT naming an earlier item this soon after a switch is stale


#: the report's fields that depend on the wall clock (machine, load): with the same seed and
#: inputs, two reports of a mission flown from a held clock differ only in these
REPORT_WALL_FIELDS = ("wall_time_s", "flight_wall_s", "speedup_achieved", "link")


@dataclass
class Report:
    mission: str
    completed: bool
    end_reason: str
    waypoints_reached: int
    waypoints_total: int
    sim_time_s: float
    wall_time_s: float  #: the whole call: vehicle start-up, upload, flight, shutdown
    flight_wall_s: float  #: from the vehicle's first state to the end of the flight
    speedup_achieved: float  #: sim_time_s / flight_wall_s (upload included, start-up not)
    max_cross_track_m: float
    rms_cross_track_m: float
    max_cross_track_all_m: float
    max_altitude_error_m: float
    energy_Wh: float
    battery_consumed_mAh: float = 0.0  #: the battery monitor's own count over the flight
    arm_result: str = ""
    auto_result: str = ""
    seed: int = 0
    speedup: str = "max"
    params: dict = field(default_factory=dict)
    wind: dict = field(default_factory=dict)
    loiter: list = field(default_factory=list)
    legs: list = field(default_factory=list)  #: per leg: target, previous item, cross-track
    reached: list = field(default_factory=list)  #: [sim time, seq]
    statustext: list = field(default_factory=list)  #: the last warnings and up
    link: dict = field(default_factory=dict)
    # the paper scenario
    altitude_undershoot_m: float | None = None
    final_thrust_N: float | None = None
    final_speed_m_s: float | None = None
    final_heading_deg: float | None = None
    heading_error_after_30s_deg: float | None = None
    speed_error_after_30s_m_s: float | None = None
    alt_msl_m: float | None = None
    trim_thrust_N: float | None = None
    thrust_error_pct: float | None = None
    targets_met: dict | None = None
    series: dict = field(default_factory=dict, repr=False)  #: for the plots (not in the JSON)

    @property
    def exit_code(self) -> int:
        return 0 if self.completed else 1

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("series")
        return _json_safe(d)

    def write(self, directory, plots: bool = True) -> Path:
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        path = d / "report.json"
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        if plots and self.series:
            plot_report(self, d)
        return path


def _json_safe(v):
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_safe(x) for x in v]
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


# ----------------------------------------------------------------------- geometry
class Local:
    """North/east metres about a reference point (flat earth: missions span a few km)."""

    def __init__(self, lat0: float, lon0: float):
        self.lat0, self.lon0 = lat0, lon0
        self.kn = math.radians(1.0) * EARTH_R
        self.ke = self.kn * math.cos(math.radians(lat0))

    def ne(self, lat, lon):
        return (np.asarray(lat) - self.lat0) * self.kn, (np.asarray(lon) - self.lon0) * self.ke


def _item_alt_msl(it: Item, home_alt: float) -> float:
    return it.alt_m + home_alt if it.frame in RELATIVE_FRAMES else it.alt_m


def _result(r) -> str:
    if r is None:
        return "no answer"
    e = M.enums["MAV_RESULT"].get(r)
    return e.name if e else str(r)


# ----------------------------------------------------------------------- report
def build_report(m: Mission, rec: Recorder, truth_csv=None, speedup=math.inf, seed=0,
                 params=None) -> Report:
    st = np.array(rec.states, dtype=float).reshape(-1, 11)
    t_start = st[0, 0] if len(st) else 0.0
    sim_time = (st[-1, 0] - t_start) if len(st) else 0.0
    home = rec.home or (m.home if m.home is not None else (st[0, 1], st[0, 2], 0.0) if len(st)
                        else (0.0, 0.0, 0.0))
    loc = Local(home[0], home[1])
    wind = {k: params.get(v) for k, v in (("speed_m_s", "SIM_WIND_SPD"), ("from_deg", "SIM_WIND_DIR"),
                                            ("turbulence_m_s", "SIM_WIND_TURB")) if v in (params or {})}
    rep = Report(
        mission=m.name, completed=rec.completed, end_reason=rec.end_reason,
        waypoints_reached=rec.waypoints_reached, waypoints_total=rec.waypoints_total,
        sim_time_s=float(sim_time), wall_time_s=float(rec.wall_time_s),
        flight_wall_s=float(rec.flight_wall_s),
        speedup_achieved=float(sim_time / rec.flight_wall_s) if rec.flight_wall_s > 0 else math.nan,
        max_cross_track_m=math.nan, rms_cross_track_m=math.nan, max_cross_track_all_m=math.nan,
        max_altitude_error_m=math.nan, energy_Wh=float(rec.energy_Wh),
        battery_consumed_mAh=float(rec.consumed_mAh),
        arm_result=_result(rec.arm_result), auto_result=_result(rec.auto_result), seed=int(seed),
        speedup="max" if not math.isfinite(speedup) else f"{speedup:g}",
        params=dict(params or {}), wind=wind, reached=[[round(t, 3), s] for t, s in rec.reached],
        statustext=[f"{t:.1f} {text}" for t, sev, text in rec.texts if sev <= M.MAV_SEVERITY_WARNING][-20:],
        link=dict(rec.link_counts))
    if len(st):
        _track_metrics(rep, m, rec, st, loc, home)
    if m.scenario is not None and truth_csv is not None:
        _scenario_metrics(rep, m, rec, truth_csv)
    return rep


def _targets_over_time(rec: Recorder, items: list[Item], nav_seqs: list[int]):
    """[(t, target seq, previous positional seq or None)] from the reached / current events."""
    by_seq = {it.seq: it for it in items}

    def next_nav(after: int):
        return next((s for s in nav_seqs if s > after), None)

    # at one instant the item reached comes before the new current item
    events = sorted([(t, 0, s) for t, s in rec.reached] + [(t, 1, s) for t, s in rec.current])
    out = []
    target = nav_seqs[0] if nav_seqs else None
    out.append((rec.auto_t or 0.0, target, None))
    reached: set[int] = set()

    def prev_of(seq):
        """The positional item before ``seq`` that was reached (the leg's start), or None."""
        return next((q for q in reversed(nav_seqs) if q < seq and q in reached
                     and by_seq[q].has_position), None)

    for t, kind, s in events:
        if rec.auto_t is not None and t < rec.auto_t:
            continue
        if kind == 0:
            reached.add(s)
            it = by_seq.get(s)
            new = next_nav(s)
            if it is not None and (it.command in LOITER_COMMANDS or (
                    it.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH and new is None)):
                new = s  # a loiter (reached on arrival) circles there until MISSION_CURRENT moves on;
                #          the last RTL keeps circling at home
        else:
            new = s if s in nav_seqs else next_nav(s - 1)
            if (new is not None and new < (target or 0) and new in reached
                    and t - out[-1][0] < STALE_CURRENT_S):
                continue  # a MISSION_CURRENT sent before the switch, arriving after it (a DO_JUMP back
                #           shows later, and stays)
        if new is not None and (new != target or (kind == 0 and new == s)):
            target = new
            out.append((t, target, prev_of(target)))
    return out


def _turn_distance(course0: float, leg_course: float, leg_m: float, turn_rad: float) -> float:
    """Where the turn onto a leg ends, along it: the tangent point of a turn of radius
    ``turn_rad`` (WP_TURN_RAD) from the ground course the vehicle had when the leg began,
    turn_rad * tan(turn / 2), at most the leg's length."""
    if turn_rad <= 0.0 or not math.isfinite(course0):
        return 0.0
    turn = abs(math.remainder(leg_course - course0, 2.0 * math.pi))
    if turn >= math.radians(179.0):
        return leg_m
    return min(turn_rad * math.tan(turn / 2.0), leg_m)


def _track_metrics(rep: Report, m: Mission, rec: Recorder, st: np.ndarray, loc: Local, home) -> None:
    items = rec.items
    by_seq = {it.seq: it for it in items}
    nav = rec._nav_seqs
    t = st[:, 0]
    n, e = loc.ne(st[:, 1], st[:, 2])
    alt = st[:, 3]
    home_alt = home[2]
    auto_t = rec.auto_t if rec.auto_t is not None else t[0]
    sched = _targets_over_time(rec, items, nav)
    reached_at = {}
    for tt, s in rec.reached:
        reached_at.setdefault(s, tt)
    xt_cap, xt_all, alt_err = [], [], []
    loiters, legs = [], []
    series_target = np.full(len(t), np.nan)
    for k, (t0, target, prev) in enumerate(sched):
        t1 = sched[k + 1][0] if k + 1 < len(sched) else math.inf
        sel = np.nonzero((t >= max(t0, auto_t)) & (t < t1))[0]
        if target is None or len(sel) == 0:
            continue
        it = by_seq[target]
        if it.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            tlat, tlon, talt = home[0], home[1], math.nan
        elif it.command == M.MAV_CMD_NAV_LAND:  # the descent to the ground is not an altitude error
            tlat, tlon, talt = it.lat_deg, it.lon_deg, math.nan
        elif it.has_position:
            tlat, tlon, talt = it.lat_deg, it.lon_deg, _item_alt_msl(it, home_alt)
        else:
            continue
        tn, te = loc.ne(tlat, tlon)
        tn, te = float(tn), float(te)
        series_target[sel] = talt
        circling = target in reached_at and reached_at[target] <= t0 + 1e-9 and (
            it.command in LOITER_COMMANDS or it.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        if circling:
            r = np.hypot(n[sel] - tn, e[sel] - te)
            tt = t[sel]
            settled = r[tt >= t0 + LOITER_SETTLE_S]
            radius = abs(it.param3) if it.command in LOITER_COMMANDS and it.param3 else None
            if it.command == M.MAV_CMD_NAV_LOITER_TIME or it.command == M.MAV_CMD_NAV_LOITER_TO_ALT:
                radius = abs(it.param2) if it.param2 else radius
            entry = {"seq": target, "command": M.enums["MAV_CMD"][it.command].name,
                     "radius_target_m": radius,
                     "radius_mean_m": float(settled.mean()) if len(settled) else None,
                     "radius_min_m": float(settled.min()) if len(settled) else None,
                     "radius_max_m": float(settled.max()) if len(settled) else None,
                     "time_s": float(tt[-1] - tt[0])}
            if radius and len(settled):
                entry["radius_error_max_pct"] = float(100 * np.max(np.abs(settled - radius)) / radius)
            loiters.append(entry)
            continue
        if prev is not None and by_seq[prev].has_position:
            pn, pe = loc.ne(by_seq[prev].lat_deg, by_seq[prev].lon_deg)
            pn, pe = float(pn), float(pe)
        else:
            i0 = sel[0]
            pn, pe = float(n[i0]), float(e[i0])
        dn, de = tn - pn, te - pe
        L = math.hypot(dn, de)
        if L < 1.0:
            continue
        xt = ((n[sel] - pn) * de - (e[sel] - pe) * dn) / L
        keep = np.ones(len(sel), bool)
        if it.command in LOITER_COMMANDS:
            rad = max(abs(it.param3) if it.param3 else 0.0, abs(it.param2) if it.command in (
                M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_TO_ALT) else 0.0, 30.0)
            keep = np.hypot(n[sel] - tn, e[sel] - te) > 2 * rad
        elif it.command == M.MAV_CMD_NAV_LAND:
            # a landing flies its own pattern (a descending circle over the point, downwind, the
            # final into the wind): the leg counts until it first comes within two loiter radii
            rad = max(float(rep.params.get("LOITER_RAD", LAND_LOITER_RAD_DEFAULT_M)), 30.0)
            near = np.nonzero(np.hypot(n[sel] - tn, e[sel] - te) <= 2 * rad)[0]
            keep = np.arange(len(sel)) < (near[0] if len(near) else len(sel))
        xa = np.abs(xt[keep])
        xt_all.extend(xa.tolist())
        # captured: on the line and flying along it (a first leg starts on its own line, at
        # whatever course the vehicle had); otherwise once past the turn onto the leg
        vn, ve = st[sel, 4][keep], st[sel, 5][keep]
        along_ok = (vn * dn + ve * de) >= math.cos(CAPTURE_COURSE_RAD) * np.hypot(vn, ve) * L
        along = ((n[sel] - pn) * dn + (e[sel] - pe) * de)[keep] / L
        v0 = st[sel[0], 4:6]
        course0 = math.atan2(v0[1], v0[0]) if math.hypot(v0[0], v0[1]) > 1.0 else math.nan
        d_turn = L if prev is None else _turn_distance(
            course0, math.atan2(de, dn), L, float(rep.params.get("WP_TURN_RAD", TURN_RAD_DEFAULT_M)))
        cap = np.nonzero(((xa <= CAPTURE_XT_M) & along_ok) | (along >= d_turn))[0]
        counted = xa[cap[0]:] if len(cap) else xa[:0]  # never captured: all of it was the turn
        xt_cap.extend(counted.tolist())
        legs.append({"to": target, "from": prev, "t0": round(float(t[sel[0]]), 2),
                     "length_m": round(L, 1), "captured": bool(len(cap)),
                     "max_cross_track_m": round(float(counted.max()), 2) if len(counted) else None,
                     "max_cross_track_all_m": round(float(xa.max()), 2) if len(xa) else None})
        if math.isfinite(talt):
            ae = np.abs(alt[sel] - talt)
            capa = np.nonzero(ae <= CAPTURE_ALT_M)[0]
            alt_err.extend((ae[capa[0]:] if len(capa) else ae).tolist())
    if xt_cap:
        rep.max_cross_track_m = float(max(xt_cap))
        rep.rms_cross_track_m = float(math.sqrt(np.mean(np.square(xt_cap))))
        rep.max_cross_track_all_m = float(max(xt_all))
    if alt_err:
        rep.max_altitude_error_m = float(max(alt_err))
    rep.loiter = loiters
    rep.legs = legs
    act = np.array(rec.actuators, dtype=float).reshape(-1, 4)
    wp = [(it.seq, *map(float, loc.ne(it.lat_deg, it.lon_deg)), _item_alt_msl(it, home_alt), it.command)
          for it in items if it.has_position and not (m.wpl_home_item and it.seq == 0)]
    rep.series = {"t": t, "n": n, "e": e, "alt": alt, "alt_target": series_target,
                  "airspeed": st[:, 10], "groundspeed": np.hypot(st[:, 4], st[:, 5]),
                  "yaw_deg": np.degrees(st[:, 7]) % 360.0, "act": act, "waypoints": wp,
                  "home_ne": (0.0, 0.0), "auto_t": auto_t, "reached": list(rec.reached),
                  "auto_ne": (float(np.interp(auto_t, t, n)), float(np.interp(auto_t, t, e)))}


def _read_truth(path) -> dict[str, np.ndarray]:
    with open(path) as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(header)}


def _scenario_metrics(rep: Report, m: Mission, rec: Recorder, truth_csv) -> None:
    sc = m.scenario
    tr = _read_truth(truth_csv)
    t = tr["t"]
    t0 = rec.scenario_t0 if rec.scenario_t0 is not None else t[0]
    t_end = min(t[-1], t0 + sc["duration_s"])
    alt = tr["alt_msl_m"]
    alt0 = float(np.interp(t0, t, alt))
    target_alt = alt0 + sc["alt_change_m"]
    after = t >= t0
    u_c = tr["airspeed_m_s"] * np.cos(tr["alpha_c"]) * np.cos(tr["beta_c"])
    yaw = np.degrees(tr["euler_p_2"])
    rep.altitude_undershoot_m = float(max(0.0, target_alt - alt[after].min())) if after.any() else None
    win = (t >= t_end - sc["final_window_s"]) & (t <= t_end)
    if not win.any():
        return
    rep.final_thrust_N = float(tr["thrust_N"][win].mean())
    rep.final_speed_m_s = float(u_c[win].mean())
    h = np.radians(yaw[win])
    rep.final_heading_deg = float(math.degrees(math.atan2(np.sin(h).mean(), np.cos(h).mean())) % 360.0)
    rep.alt_msl_m = float(alt[win].mean())
    hdg0 = float(np.degrees(np.interp(t0, t, np.unwrap(np.radians(yaw)))))
    target_hdg = (hdg0 + sc["heading_change_deg"]) % 360.0
    late = (t >= t0 + 30.0) & (t <= t_end)
    if late.any():
        dh = (yaw[late] - target_hdg + 180.0) % 360.0 - 180.0
        rep.heading_error_after_30s_deg = float(np.max(np.abs(dh)))
        rep.speed_error_after_30s_m_s = float(np.max(np.abs(u_c[late] - sc["forward_speed_m_s"])))
    try:
        from ppg_sitl.analysis.trim import trim_forward_speed
        from ppg_sitl.model.model import Model

        trim = trim_forward_speed(Model.load(m.vehicle or "default"), sc["forward_speed_m_s"],
                                  alt_msl_m=target_alt)
        rep.trim_thrust_N = float(trim.thrust_N)
        rep.thrust_error_pct = float(100 * (rep.final_thrust_N - trim.thrust_N) / trim.thrust_N)
    except Exception:  # noqa: BLE001 - the reference is optional in the report
        pass
    rep.targets_met = {
        "undershoot_le_2.4m": rep.altitude_undershoot_m is not None and rep.altitude_undershoot_m <= 2.4,
        "thrust_within_5pct": rep.thrust_error_pct is not None and abs(rep.thrust_error_pct) <= 5.0,
        "heading_within_2deg": rep.heading_error_after_30s_deg is not None
        and rep.heading_error_after_30s_deg <= 2.0,
        "speed_within_0.2": rep.speed_error_after_30s_m_s is not None
        and rep.speed_error_after_30s_m_s <= 0.2,
    }
    rep.series["truth"] = {"t": t - t0, "alt": alt - alt0, "u_c": u_c, "yaw": yaw,
                           "thrust": tr["thrust_N"], "dl": tr["delta_left"], "dr": tr["delta_right"],
                           "u_ref": sc["forward_speed_m_s"], "hdg_ref": target_hdg,
                           "alt_ref": sc["alt_change_m"], "thrust_ref": rep.trim_thrust_N}


# ----------------------------------------------------------------------- plots
def plot_report(rep: Report, d: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = rep.series
    out = []
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot(s["e"], s["n"], "-", lw=1.2, label="track (true)")
    wp = s["waypoints"]
    if wp:
        ax.plot([w[2] for w in wp], [w[1] for w in wp], "--o", color="tab:red", lw=0.8, ms=5,
                label="mission")
        for w in wp:
            ax.annotate(str(w[0]), (w[2], w[1]), textcoords="offset points", xytext=(4, 4), fontsize=8)
    if "truth" in s and wp:  # the step: the leg from where AUTO began to the far waypoint
        an, ae = s["auto_ne"]
        ax.plot([ae, wp[-1][2]], [an, wp[-1][1]], ":", color="tab:red", lw=1.2,
                label="commanded leg (new heading)")
        ax.plot([ae], [an], "rs", ms=5, label="step")
    ax.plot([0], [0], "k^", ms=8, label="home")
    ax.plot(s["e"][:1], s["n"][:1], "go", ms=6, label="start")
    spd = rep.wind.get("speed_m_s") or 0.0
    if spd > 0:
        to = math.radians((rep.wind.get("from_deg") or 0.0) + 180.0)
        span = max(np.ptp(s["e"]), np.ptp(s["n"]), 100.0)
        L = 0.15 * span
        x0, y0 = float(np.min(s["e"])) + 0.1 * span, float(np.max(s["n"])) - 0.1 * span
        ax.annotate("", xy=(x0 + L * math.sin(to), y0 + L * math.cos(to)), xytext=(x0, y0),
                    arrowprops={"arrowstyle": "->", "lw": 2, "color": "tab:blue"})
        ax.text(x0, y0, f" wind {spd:g} m/s", color="tab:blue", fontsize=9)
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    if "truth" in s:  # the step scenario: its waypoint is far off on purpose; frame the track
        span = max(np.ptp(s["e"]), np.ptp(s["n"]), 100.0) * 0.6
        ce, cn = (np.max(s["e"]) + np.min(s["e"])) / 2, (np.max(s["n"]) + np.min(s["n"])) / 2
        ax.set_xlim(ce - span, ce + span)
        ax.set_ylim(cn - span, cn + span)
        ax.set_aspect("equal", adjustable="box")
    else:
        ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{rep.mission}: {rep.waypoints_reached}/{rep.waypoints_total} reached, "
                 f"{'completed' if rep.completed else rep.end_reason}")
    p = d / "track.png"
    fig.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(fig)
    out.append(p)

    tr = s.get("truth")
    fig, axs = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    if tr is not None:  # the step scenario: time from the step, paper-style panels
        tt = tr["t"]
        axs[0].plot(tt, tr["alt"], label="altitude change")
        axs[0].axhline(tr["alt_ref"], color="k", lw=0.6, ls="--", label="reference")
        axs[0].set_ylabel("altitude change, m")
        axs[1].plot(tt, tr["u_c"], label="forward speed u_c")
        axs[1].axhline(tr["u_ref"], color="k", lw=0.6, ls="--", label="reference")
        axs[1].set_ylabel("u_c, m/s")
        axs[2].plot(tt, tr["yaw"] % 360.0, label="heading")
        axs[2].axhline(tr["hdg_ref"], color="k", lw=0.6, ls="--", label="reference")
        axs[2].set_ylabel("heading, deg")
        axs[3].plot(tt, tr["dl"], label="brake left")
        axs[3].plot(tt, tr["dr"], label="brake right")
        ax2 = axs[3].twinx()
        ax2.plot(tt, tr["thrust"], color="tab:red", lw=0.8, label="thrust")
        if tr["thrust_ref"]:
            ax2.axhline(tr["thrust_ref"], color="tab:red", lw=0.6, ls="--")
        ax2.set_ylabel("thrust, N (dashed: trim)", color="tab:red")
        axs[3].set_xlabel("time from the step, s")
    else:
        t = s["t"]
        axs[0].plot(t, s["alt"], label="altitude MSL")
        axs[0].plot(t, s["alt_target"], "--", lw=0.8, label="target")
        axs[0].set_ylabel("altitude, m")
        axs[1].plot(t, s["airspeed"], label="airspeed")
        axs[1].plot(t, s["groundspeed"], label="ground speed")
        axs[1].set_ylabel("speed, m/s")
        axs[2].plot(t, s["yaw_deg"], ".", ms=1.5, label="heading")
        axs[2].set_ylabel("heading, deg")
        a = s["act"]
        if len(a):
            axs[3].plot(a[:, 0], a[:, 1], label="brake left")
            axs[3].plot(a[:, 0], a[:, 2], label="brake right")
            axs[3].plot(a[:, 0], a[:, 3], label="throttle")
        axs[3].set_ylabel("command, 0..1")
        axs[3].set_xlabel("simulated time, s")
        for ax in axs:
            ax.axvline(s["auto_t"], color="k", lw=0.6, ls=":")
            for tt, _ in s["reached"]:
                ax.axvline(tt, color="tab:green", lw=0.4, alpha=0.5)
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axs[0].set_title(f"{rep.mission}")
    p = d / "timeseries.png"
    fig.savefig(p, dpi=110, bbox_inches="tight")
    plt.close(fig)
    out.append(p)
    return out
