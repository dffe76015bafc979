"""``fly``: start a vehicle, upload a mission as a GCS would, arm, AUTO, fly it, report.

Reentrant and without global state: every call binds its own free UDP port on
127.0.0.1 (the vehicle sends there and nowhere else: no 14550, no API port),
starts its own vehicle process in its own process group and log directory, and
kills that group whatever happens (normal end, exception, KeyboardInterrupt,
interpreter exit via atexit, and on Linux the parent's death via
PR_SET_PDEATHSIG).  The vehicle is also started with ``--duration`` beyond the
flight's simulated time limit (by SETUP_SLACK_SIM_S), so it stops by itself in any case.

Same seed, same inputs, same flight: the vehicle is started with ``--start-paused``.  Its clock
stands at t = 0 while the mission is uploaded, the vehicle armed and switched to AUTO (each
answered); then fly sets SIM_PAUSE to 0, so AUTO takes effect at simulated t = 0+ whatever the
machine's load.  What must happen later in simulated time (the step scenario's settle, arming
again once a simulated second while the estimator converges) is reached by running the held
clock to that time (SIM_PAUSE_AT, see :class:`HeldClock`).  The record ends at the simulated
time of the completing event (plus ``linger_s``) or the limit, not when the client noticed it.
The report then differs between runs only in REPORT_WALL_FIELDS.
"""

from __future__ import annotations

import atexit
import contextlib
import glob
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from ppg_sitl.fly.gcs import GcsLink, LinkError
from ppg_sitl.fly.missionfile import (
    WIND_PARAMS,
    Item,
    Mission,
    MissionFileError,
    load_mission,
)
from ppg_sitl.fly.record import Recorder
from ppg_sitl.fly.report import Report, build_report
from ppg_sitl.sitl.child import child_launch
from ppg_sitl.sitl.mavlink.dialect import mavlink as M

PX4_MAIN_MANUAL, PX4_MAIN_AUTO, PX4_AUTO_MISSION = 1, 4, 4
POLL_S = 0.02  #: the flight loop's period (wall); the socket buffer holds seconds of telemetry
ARM_WAIT_S = 120.0  #: simulated seconds of refused arming before flying on disarmed
STARTUP_WALL_S = 180.0  #: a cold compiled-kernel cache takes ~25-60 s to the first packet on a loaded machine
EARTH_R = 6378137.0


#: simulated seconds the vehicle may fly before AUTO on top of the flight's limit: at --speedup
#: max the simulation does not wait for the upload, so a slow (loaded) client's start-up, upload
#: and arming can take many simulated minutes (the stand-in runs ~160x real time)
SETUP_SLACK_SIM_S = 3600.0


class FlyError(RuntimeError):
    """fly could not run the flight (vehicle did not start, upload refused...)."""


class VehicleRun:
    """A ``ppg-sitl run`` subprocess in its own process group; ``stop()`` is idempotent."""

    def __init__(self, args: list[str], log_path: Path, cwd: str | None = None):
        self.log = open(log_path, "w")  # noqa: SIM115 - closed in stop()
        self.cmd = [sys.executable, "-m", "ppg_sitl.cli", "run", *args]
        launch, env = child_launch(self.cmd)
        env["PPG_SITL_FAST_EXIT"] = "1"  # (sitl.cli_run.FAST_EXIT_ENV) no interpreter teardown
        self.proc = subprocess.Popen(launch, stdout=self.log, stderr=subprocess.STDOUT, cwd=cwd,
                                     env=env, start_new_session=True)
        self._stopped = False
        atexit.register(self.stop)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def last_log_line(self) -> str:
        """The vehicle log's last line (the exception, when it crashed)."""
        try:
            self.log.flush()
            lines = [ln for ln in Path(self.log.name).read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            return ""
        return lines[-1].strip()[:300] if lines else ""

    def stop(self, timeout: float = 10.0) -> int | None:
        if self._stopped:
            return self.proc.returncode
        self._stopped = True
        with contextlib.suppress(Exception):
            atexit.unregister(self.stop)
        try:
            if self.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(self.proc.pid, signal.SIGTERM)
                try:
                    self.proc.wait(timeout)
                except subprocess.TimeoutExpired:
                    with contextlib.suppress(ProcessLookupError, PermissionError):
                        os.killpg(self.proc.pid, signal.SIGKILL)
                    self.proc.wait(5.0)
        finally:
            with contextlib.suppress(Exception):
                self.log.close()
        return self.proc.returncode


def offset_deg(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    dlat = math.degrees(north_m / EARTH_R)
    dlon = math.degrees(east_m / (EARTH_R * math.cos(math.radians(lat))))
    return lat + dlat, lon + dlon


def estimate_timeout_s(mission: Mission, speed_m_s: float = 8.0) -> float:
    """Simulated-time limit: three times the path length at cruise speed, plus loiters, + 120 s."""
    if mission.scenario is not None:
        return mission.scenario["settle_s"] + mission.scenario["duration_s"] + 30.0
    pts = [(it.lat_deg, it.lon_deg) for it in mission.nav_items() if it.has_position]
    length = 0.0
    for (a, b), (c, d) in zip(pts, pts[1:]):
        n = math.radians(c - a) * EARTH_R
        e = math.radians(d - b) * EARTH_R * math.cos(math.radians(a))
        length += math.hypot(n, e)
    extra = 0.0
    for it in mission.items:
        if it.command == M.MAV_CMD_NAV_LOITER_TIME:
            extra += max(0.0, it.param1)
        elif it.command == M.MAV_CMD_NAV_LOITER_TURNS:
            extra += max(0.0, it.param1) * 2 * math.pi * max(abs(it.param3), 30.0) / speed_m_s
        elif it.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            extra += 600.0
    return 3.0 * length / speed_m_s + extra + 120.0 + mission.linger_s


def scenario_items(sc: dict, lat: float, lon: float, alt_msl: float, heading_deg: float) -> list[Item]:
    """What the step commands, as items: DO_CHANGE_SPEED to the forward speed and the far point
    on the new heading at the new altitude (absolute frame).  ``fly`` sends them as commands
    (DO_CHANGE_SPEED, then DO_REPOSITION in GUIDED: direct-to the point, so that the heading
    step is a heading step, not an L1 track to join), and the report draws them."""
    hdg = math.radians(heading_deg + sc["heading_change_deg"])
    leg = sc["leg_m"]
    wlat, wlon = offset_deg(lat, lon, leg * math.cos(hdg), leg * math.sin(hdg))
    return [
        Item(seq=0, frame=M.MAV_FRAME_MISSION, command=M.MAV_CMD_DO_CHANGE_SPEED,
             param1=0.0, param2=sc["forward_speed_m_s"], param3=-1.0),
        Item(seq=1, frame=M.MAV_FRAME_GLOBAL, command=M.MAV_CMD_NAV_WAYPOINT,
             lat_deg=wlat, lon_deg=wlon, alt_m=alt_msl + sc["alt_change_m"]),
    ]


def fly(mission, *, speedup: float = math.inf, params: dict | None = None, seed: int = 0,
        report_dir=None, timeout_s: float | None = None, vehicle: str | None = None,
        wind: dict | None = None, autopilot: bool = True, truth_log: bool | None = None,
        wall_timeout_s: float | None = None, plots: bool = True, linger_s: float | None = None,
        progress: Callable[[str], None] | None = None, extra_args: list[str] | None = None) -> Report:
    """Fly ``mission`` (a path to a .plan / .waypoints / .yaml file, or a Mission) and return the
    Report (also written to ``report_dir``/report.json with PNG plots when given).

    ``timeout_s`` is simulated time (default: from the mission's length); ``wall_timeout_s``
    bounds the wall clock after the vehicle is up (default: the simulated limit, plus 60 s).
    ``wind``: speed_m_s, from_deg, turbulence_m_s, vertical_m_s (overrides the file's).
    ``autopilot=False`` flies with ``--no-autopilot`` (plumbing only: nothing arms or flies).
    ``linger_s``: simulated seconds flown on after completion (the report's ``loiter`` figures
    need 20 s on the circle and more).
    """
    m = mission if isinstance(mission, Mission) else load_mission(mission)
    if linger_s is not None:  # fly on after completion (e.g. to measure a final loiter's circle)
        m.linger_s = max(0.0, float(linger_s))
    sim_limit = float(timeout_s) if timeout_s is not None else (
        m.timeout_s if m.timeout_s is not None else estimate_timeout_s(m))
    if not sim_limit > 0:
        raise FlyError(f"timeout {sim_limit} must be > 0")
    wall_limit = wall_timeout_s if wall_timeout_s is not None else (
        sim_limit / min(speedup, 1.0) + 60.0 if math.isfinite(speedup) else sim_limit + 60.0)
    want_truth = m.scenario is not None if truth_log is None else truth_log

    tmp = None
    if report_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="ppg-fly-")
        work = Path(tmp.name)
    else:
        work = Path(report_dir)
        work.mkdir(parents=True, exist_ok=True)

    allp: dict[str, float] = dict(m.params)
    w = dict(m.wind)
    w.update(wind or {})
    for k, v in w.items():
        allp[WIND_PARAMS[k]] = float(v)
    allp.update({str(k).upper(): float(v) for k, v in (params or {}).items()})

    rec = Recorder(m)
    link = GcsLink(sysid=1, on_message=rec.on_message)
    args = ["--gcs-port", str(link.port), "--api-port", "0", "--instance", "0",
            "--speedup", "max" if not math.isfinite(speedup) else f"{speedup:g}",
            "--seed", str(int(seed)), "--log-dir", str(work),
            "--duration", f"{sim_limit + SETUP_SLACK_SIM_S:.3f}"]
    veh = vehicle or m.vehicle
    if veh:
        args += ["--vehicle", str(veh)]
    if m.home is not None or m.start_heading_deg is not None:
        from ppg_sitl.config.defaults import DEFAULT_HOME  # (not via sitl.process: numba)

        h = m.home if m.home is not None else DEFAULT_HOME[:3]
        hdg = m.start_heading_deg if m.start_heading_deg is not None else DEFAULT_HOME[3]
        args += ["--home", f"{h[0]:.8f},{h[1]:.8f},{h[2]:.3f},{hdg:.3f}"]
    if m.start_agl_m is not None:
        args += ["--start-agl", f"{m.start_agl_m:g}"]
    if m.disarmed_start:
        args.append("--disarmed")
    # the clock held at t = 0 until upload, arm and AUTO are answered (the vehicle is this
    # package's own ``run``: no need to ask its parser, which would import numba here first)
    paused = True
    args.append("--start-paused")
    if want_truth:
        args.append("--truth-log")
    if not autopilot:
        args.append("--no-autopilot")
    for k, v in allp.items():
        args += ["--param", f"{k}={v:.9g}"]
    args += list(extra_args or [])

    wall0 = time.monotonic()
    run = None
    say = progress or (lambda s: None)
    try:
        run = VehicleRun(args, work / "vehicle.log")
        _fly_loop(m, run, link, rec, sim_limit, wall_limit, say, paused=paused)
    except BaseException:
        if tmp is not None:  # the caller sees the error; the vehicle log is not kept
            if run is not None:
                run.stop()
            tmp.cleanup()
        raise
    finally:
        if run is not None:
            rc = run.stop()
            rec.vehicle_exit = rc
        link.close()
    end = time.monotonic()
    rec.wall_time_s = end - wall0
    if rec.first_packet_wall is not None:
        rec.flight_wall_s = (rec.end_wall or end) - rec.first_packet_wall
    rec.link_counts = {"received": link.received, "decoded": link.decoded, "bad": link.bad}
    truth = None
    if want_truth:
        found = sorted(glob.glob(str(work / "*-truth.csv")))
        truth = found[-1] if found else None
    report = build_report(m, rec, truth_csv=truth, speedup=speedup, seed=seed, params=allp)
    if report_dir is not None:
        report.write(work, plots=plots)
    if tmp is not None:
        tmp.cleanup()
    return report


class HeldClock:
    """The vehicle's clock while fly holds it (``run --start-paused``): ``run_to(t)`` lets it run
    to simulated time ``t`` exactly and hold again (SIM_PAUSE_AT t, SIM_PAUSE 0, then the
    vehicle's own PARAM_VALUE SIM_PAUSE 1); ``release()`` lets it run on.  Each PARAM_SET is sent
    once (loopback UDP) with a long wait: a second SIM_PAUSE 0 could release a clock that had
    already held itself.  Without a held clock (``held=False``) both do nothing."""

    def __init__(self, link: GcsLink, rec: Recorder, check_alive, held: bool):
        self.link, self.rec, self.check_alive = link, rec, check_alive
        self.held = held
        self.t = 0.0  #: the simulated time it holds at

    def _set(self, name: str, value: float) -> None:
        pv = self.link.param_set(name, value, timeout=STARTUP_WALL_S, tries=1, idle=self.check_alive)
        if pv is None or pv.param_value != value:
            raise FlyError(f"the vehicle did not take {name} = {value:g}")

    def run_to(self, t: float) -> None:
        if not self.held:
            return
        self._set("SIM_PAUSE_AT", t)
        self._set("SIM_PAUSE", 0.0)
        m = self.link.wait("PARAM_VALUE", STARTUP_WALL_S, idle=self.check_alive,
                           cond=lambda m: _param_name(m) == "SIM_PAUSE" and m.param_value == 1.0)
        if m is None:
            raise FlyError(f"the vehicle's clock did not hold at t={t:g} s")
        self.t = t

    def release(self) -> None:
        if not self.held:
            return
        self._set("SIM_PAUSE", 0.0)
        self.held = False
        self.rec.released_t = self.t


def _param_name(m) -> str:
    pid = m.param_id
    return (pid.decode(errors="replace") if isinstance(pid, bytes) else str(pid)).rstrip("\0")


def _fly_loop(m: Mission, run: VehicleRun, link: GcsLink, rec: Recorder, sim_limit: float,
              wall_limit: float, say: Callable[[str], None], paused: bool = False) -> None:
    t_up = time.monotonic() + STARTUP_WALL_S

    def check_alive():
        if not run.alive():
            raise FlyError(f"vehicle exited with code {run.proc.returncode}: {run.last_log_line()}")

    # 1. the vehicle's first packets (and a HIL_STATE_QUATERNION: where it is)
    while rec.last is None:
        check_alive()
        if time.monotonic() > t_up:
            raise FlyError(f"no telemetry from the vehicle in {STARTUP_WALL_S:.0f} s")
        link.pump(0.2)
    # the vehicle's clock moving: it is past its first autopilot update, which loads (on a
    # cold cache: compiles, for a minute) the estimator's kernels; requests sent during that
    # stall would be answered late and all at once
    clock = HeldClock(link, rec, check_alive, paused)
    t_first = rec.t
    while not paused and rec.t < t_first + 1.0:
        check_alive()
        if time.monotonic() > t_up:
            raise FlyError(f"the vehicle's clock did not move in {STARTUP_WALL_S:.0f} s")
        link.pump(0.2)
        link.heartbeat()
    link.command_long(M.MAV_CMD_GET_HOME_POSITION, timeout=1.0, tries=2)
    wall_end = time.monotonic() + wall_limit
    items = m.items
    if m.scenario is not None:
        # the steady glide: MANUAL without RC input is the trim (brakes released, motor off) in
        # which the vehicle starts; the autopilot takes over at the step
        sc = m.scenario
        link.command_long(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MANUAL, 0,
                          idle=check_alive)
        t_go = rec.t + sc["settle_s"]
        clock.run_to(t_go)  # held: runs to t_go exactly; else the glide is waited for
        while rec.t < t_go and not clock.held:
            check_alive()
            link.pump(0.05)
            link.heartbeat()
        # armed before the step's point is placed: arming waits for the estimator (the glide
        # goes on meanwhile), and the point's bearing is taken from where the step starts
        _arm(link, rec, check_alive, say, clock=clock)
        lat, lon, alt, _, _, _, yaw = rec.last[1:8]
        items = scenario_items(sc, lat, lon, alt, math.degrees(yaw))
        rec.set_items(items, scenario_t0=None)
        _scenario_step(link, rec, items, check_alive, say, t_step=clock.t if clock.held else None)
        clock.release()
        _fly_on(m, run, link, rec, sim_limit, wall_end, say)
        return
    rec.set_items(items)

    # 2. upload (a refused upload is an error: the mission was not flown)
    try:
        res = link.upload_mission(items, idle=check_alive)
    except LinkError as exc:
        raise FlyError(str(exc)) from None
    if res != M.MAV_MISSION_ACCEPTED:
        name = M.enums["MAV_MISSION_RESULT"].get(res)
        raise FlyError(f"mission upload refused: {name.name if name else res} "
                       f"({'; '.join(link.statustexts[-3:])})")
    rec.uploaded_t = rec.t
    say(f"uploaded {len(items)} items at t={rec.t:.1f} s")

    # 3. arm, then AUTO (DO_SET_MODE in PX4's layout; MISSION_START if refused)
    _arm(link, rec, check_alive, say, clock=clock)
    ack = link.command_long(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            PX4_MAIN_AUTO, PX4_AUTO_MISSION, idle=check_alive)
    if ack is None or ack.result != M.MAV_RESULT_ACCEPTED:
        ack = link.command_long(M.MAV_CMD_MISSION_START, 0, 0, idle=check_alive)
    rec.auto_result = None if ack is None else int(ack.result)
    rec.auto_t = clock.t if clock.held else rec.t
    clock.release()
    say(f"arm {_result_name(rec.arm_result)}, auto {_result_name(rec.auto_result)} at t={rec.t:.1f} s")
    _fly_on(m, run, link, rec, sim_limit, wall_end, say)


def _scenario_step(link: GcsLink, rec: Recorder, items: list[Item], check_alive, say,
                   t_step: float | None = None) -> None:
    """The paper's step as an operator flies a heading step: DO_CHANGE_SPEED (taken in MANUAL,
    held from the next automatic mode on), then DO_REPOSITION (COMMAND_INT, absolute altitude,
    switching to GUIDED) to the far point on the new heading: GUIDED flies direct-to the point
    (50 m off a line 20 km long is 0.14 degrees of bearing), so the altitude, speed and heading
    loops see the three steps at the instant GUIDED starts."""
    spd, pt = items[0], items[1]
    ack = link.command_long(M.MAV_CMD_DO_CHANGE_SPEED, 0.0, spd.param2, -1.0, idle=check_alive)
    if ack is None or ack.result != M.MAV_RESULT_ACCEPTED:
        say(f"DO_CHANGE_SPEED {_result_name(None if ack is None else ack.result)}")
    ack = link.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1.0,
                           float(M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), 0.0, math.nan,
                           pt.lat_deg, pt.lon_deg, pt.alt_m, idle=check_alive)
    rec.auto_result = None if ack is None else int(ack.result)
    rec.auto_t = rec.scenario_t0 = rec.t if t_step is None else t_step
    say(f"arm {_result_name(rec.arm_result)}, guided {_result_name(rec.auto_result)} "
        f"at t={rec.t:.1f} s")


def _fly_on(m: Mission, run: VehicleRun, link: GcsLink, rec: Recorder, sim_limit: float,
            wall_end: float, say: Callable[[str], None]) -> None:
    """4. fly: until the mission (or the scenario's duration) is complete, or a limit."""
    wall_limit = wall_end - time.monotonic()
    next_say = 0.0
    done_t = None
    while True:
        # a short sleep, then everything that arrived: at --speedup max thousands of datagrams a
        # second come in, and waking for each one costs the client more than the decoding
        time.sleep(POLL_S)
        now = time.monotonic()
        link.pump(0)
        link.heartbeat(now)
        if now >= next_say:
            next_say = now + 0.5
            say(rec.progress_line())
        if not run.alive():
            rec.end_reason = f"vehicle exited ({run.proc.returncode}): {run.last_log_line()}"
            break
        if rec.failed_text:
            rec.end_reason = rec.failed_text
            break
        if done_t is None and rec.is_complete():
            done_t = rec.completion_t()
        if done_t is not None and rec.t >= done_t + m.linger_s:
            rec.completed = True
            rec.end_reason = "mission complete"
            rec.truncate(done_t + m.linger_s)
            break
        if rec.t - (rec.auto_t or 0.0) > sim_limit:
            rec.end_reason = f"timeout: {sim_limit:.0f} s simulated"
            rec.truncate((rec.auto_t or 0.0) + sim_limit)
            break
        if now > wall_end:
            rec.end_reason = f"timeout: {wall_limit:.0f} s wall"
            break
        if rec.landed and done_t is None:
            rec.end_reason = "landed before the mission completed"
            rec.truncate(rec.landed_t if rec.landed_t is not None else rec.t)
            break
    rec.end_wall = time.monotonic()
    say(rec.progress_line() + f"  -> {rec.end_reason}")


def _arm(link: GcsLink, rec: Recorder, check_alive, say, wait_sim_s: float = ARM_WAIT_S,
         clock: HeldClock | None = None) -> None:
    """Arm as an operator would: again once a simulated second while it is refused (the arming
    checks wait for a GPS fix and the estimator), for up to ``wait_sim_s``; with a held
    ``clock``, by running it one simulated second at a time."""
    held = clock is not None and clock.held
    t_end = (clock.t if held else rec.t) + wait_sim_s
    while True:
        ack = link.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, idle=check_alive)
        rec.arm_result = None if ack is None else int(ack.result)
        if rec.arm_result == M.MAV_RESULT_ACCEPTED or rec.arm_result == M.MAV_RESULT_UNSUPPORTED:
            return
        if held:
            if clock.t >= t_end:
                say(f"arming refused for {wait_sim_s:.0f} s: {'; '.join(link.statustexts[-2:])}")
                return
            clock.run_to(clock.t + 1.0)
            continue
        if rec.t >= t_end:
            say(f"arming refused for {wait_sim_s:.0f} s: {'; '.join(link.statustexts[-2:])}")
            return
        t_next = rec.t + 1.0
        while rec.t < t_next:
            check_alive()
            link.pump(0.05)
            link.heartbeat()


def _result_name(r) -> str:
    if r is None:
        return "no answer"
    e = M.enums["MAV_RESULT"].get(r)
    return e.name.replace("MAV_RESULT_", "") if e else str(r)


__all__ = ["fly", "FlyError", "MissionFileError", "Report"]
