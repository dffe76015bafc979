"""Real MAVProxy against the vehicle: what a MAVProxy user sees.

The vehicle runs as ``ppg-sitl run`` in real time with its GCS port on a free
UDP port, where MAVProxy listens (``--master=udpin:``: the vehicle sends to
the GCS port and MAVProxy answers to the address packets come from).  A
separate pymavlink client on the vehicle's API port reads what really
happened (parameter values, heading, servo outputs, mission count).
MAVProxy is driven through its stdin like a user at the prompt; HOME, the
state directory and the logs are all in a temporary directory.
"""

from __future__ import annotations

import collections
import math
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.optional_deps import require_module

require_module("MAVProxy", "MAVProxy")  # a skip locally, a failure under CI

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from ppg_sitl.testing.sitl_vehicle import free_udp_port  # noqa: E402

pytestmark = pytest.mark.slow  # the vehicle and MAVProxy as subprocesses

MISSION = Path(__file__).resolve().parent.parent / "missions" / "home-box.waypoints"
WAIT_S = 60.0  #: wall-clock timeout of a wait for the vehicle's clock (a loaded machine)
#: MAVProxy's default module list without terrain (it downloads SRTM tiles)
MODULES = ("log,signing,wp,rally,fence,ftp,param,relay,tuneopt,arm,mode,calibration,rc,auxopt,misc,"
           "cmdlong,battery,output,adsb,layout")
#: what MAVProxy prints when the vehicle serves something badly
BAD = re.compile(r"No mode mapping|fence breach|ERROR|Error|Failed|BUG|Unexpected|re-requesting|"
                 r"Mission is stale|Wrong mission type|Got COMMAND_ACK: .*(UNSUPPORTED|DENIED|FAILED)|"
                 r"Got MISSION_ACK: .*(?<!ACCEPTED)$|no link|link \d+ down|timeout|Timeout")
#: the failures the tests provoke on purpose
EXPECTED = re.compile(r"Failed to set SIM_WIND_SPD to 100 \(invalid returned value|^MAV Errors: 0$")


class MavproxyProc:
    """MAVProxy as a subprocess: lines of output with their times, commands on stdin."""

    def __init__(self, master: str, workdir: Path):
        home = workdir / "home"
        home.mkdir()
        env = dict(os.environ, HOME=str(home), PYTHONUNBUFFERED="1")
        env.pop("DISPLAY", None)
        # what the README asks a MAVProxy user to do once: teach pymavlink the mode names
        self.mode_map = subprocess.run([sys.executable, "-m", "ppg_sitl.cli", "mode-map"], env=env,
                                       capture_output=True, text=True, timeout=60)
        cmd = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master={master}", "--state-basedir",
               str(workdir / "state"), "--aircraft", "ppg", "--default-modules", MODULES]
        self.proc = subprocess.Popen(cmd, cwd=workdir, env=env, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     bufsize=1)
        self.workdir = workdir
        self.lines: list[str] = []
        self.prompts: list[str] = []
        self._cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            with self._cond:
                # the prompt ("MAV> ", "MANUAL> ") is printed without a newline
                p = re.match(r"^(\S+> )+", line)
                if p:
                    self.prompts.append(p.group(0).split()[-1][:-1])
                self.lines.append(line[p.end() if p else 0:].rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def send(self, line: str) -> int:
        """Type a command; returns the output position before it."""
        with self._cond:
            mark = len(self.lines)
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return mark

    def wait(self, pattern: str, timeout: float, since: int = 0):
        """The first output line from ``since`` on matching ``pattern`` (a re.Match), or None."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        i = since
        with self._cond:
            while True:
                while i < len(self.lines):
                    m = rx.search(self.lines[i])
                    if m:
                        return m
                    i += 1
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    return None
                self._cond.wait(min(left, 0.2))

    def ask(self, line: str, pattern: str, timeout: float, every: float = 1.0):
        """Type ``line`` again every ``every`` s until its output matches ``pattern``."""
        deadline = time.monotonic() + timeout
        while True:
            mark = self.send(line)
            m = self.wait(pattern, min(every, max(0.0, deadline - time.monotonic())), mark)
            if m or time.monotonic() >= deadline:
                return m

    def text(self, since: int = 0) -> str:
        with self._cond:
            return "\n".join(self.lines[since:])

    def stop(self):
        """End of input (how MAVProxy's prompt quits), then SIGTERM, then SIGKILL."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        for action in (None, self.proc.terminate, self.proc.kill):
            if self.proc.poll() is not None:
                return
            if action is not None:
                action()
            try:
                self.proc.wait(3)
            except subprocess.TimeoutExpired:
                pass


class ApiClient:
    """A pymavlink client on the vehicle's API port, drained by a thread.

    Each message is kept with its arrival (wall) time and the vehicle's simulated time: its own
    time_boot_ms, or for a message without one the latest stamp received before it (the vehicle
    sends in order on one socket).  What the tests assert about time is read in simulated time;
    wall-clock waits are timeouts only."""

    def __init__(self, port: int, sysid: int = 1):
        self.sysid = sysid
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254,
                                               source_component=191, dialect="common")
        self.msgs: collections.deque = collections.deque(maxlen=20000)
        self.sim_s = -math.inf  #: the vehicle's latest simulated time stamp received, s
        self._cond = threading.Condition()
        self._stop = False
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        while not self._stop:
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.2)
            except OSError:
                return
            if m is None or m.get_srcSystem() != self.sysid or m.get_type() == "BAD_DATA":
                continue
            with self._cond:
                tb = getattr(m, "time_boot_ms", None)
                if tb is not None:
                    self.sim_s = max(self.sim_s, tb / 1000.0)
                self.msgs.append((time.monotonic(), m, self.sim_s))
                self._cond.notify_all()

    def wait(self, typ: str, timeout: float, cond=None, after: float | None = None):
        """The first ``typ`` message received after ``after`` (default: now) satisfying ``cond``."""
        after = time.monotonic() if after is None else after
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for t, m, _ in self.msgs:
                    if t >= after and m.get_type() == typ and (cond is None or cond(m)):
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.2))

    def sim_of(self, msg) -> float:
        """The simulated time (s) ``msg`` was received at (see the class docstring)."""
        with self._cond:
            return next(s for _, m, s in self.msgs if m is msg)

    def wait_sim(self, until_s: float, timeout: float = WAIT_S) -> bool:
        """Wait until the vehicle's clock, as received, has reached ``until_s`` simulated seconds."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.sim_s < until_s:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.2))
            return True

    def history(self, typ: str, s0: float, s1: float = math.inf) -> list:
        """The ``typ`` messages received at simulated times s0..s1."""
        with self._cond:
            return [m for _, m, s in self.msgs if s0 <= s <= s1 and m.get_type() == typ]

    def get_param(self, name: str, timeout: float = 5.0):
        t = time.monotonic()
        self.conn.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
        return self.wait("PARAM_VALUE", timeout, lambda m: m.param_id == name, after=t)

    def close(self):
        self._stop = True
        time.sleep(0.3)
        self.conn.close()


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    work = tmp_path_factory.mktemp("mavproxy")
    gcs_port, api_port = free_udp_port(), free_udp_port()
    api = ApiClient(api_port)
    vlog = open(work / "vehicle.log", "w")  # noqa: SIM115
    vehicle = subprocess.Popen(
        [sys.executable, "-m", "ppg_sitl.cli", "run", "--no-autopilot", "--gcs-port", str(gcs_port),
         "--api-port", str(api_port), "--log-dir", str(work), "--speedup", "1", "--seed", "1",
         # a wind change blends in over 5 s (default 15 s: the wind test waited for it in real time)
         "--param", "SIM_WIND_RAMP=5"],
        stdout=vlog, stderr=subprocess.STDOUT, cwd=work)
    # MAVProxy says "link 1 down" when its link has been silent for 5 s, also before the first
    # packet: start it once the vehicle is up (a cold numba cache or a loaded machine can make
    # the vehicle's start take longer than that)
    assert api.wait("HEARTBEAT", 120) is not None, (work / "vehicle.log").read_text()[-2000:]
    mp = MavproxyProc(f"udpin:127.0.0.1:{gcs_port}", work)
    try:
        yield mp, api, work
    finally:
        mp.stop()
        vehicle.terminate()
        try:
            vehicle.wait(10)
        except subprocess.TimeoutExpired:
            vehicle.kill()
            vehicle.wait(5)
        vlog.close()
        api.close()


def _why(mp: MavproxyProc, since: int = 0) -> str:
    vlog = mp.workdir / "vehicle.log"
    tail = vlog.read_text()[-2000:] if vlog.exists() else ""
    return f"MAVProxy printed:\n{mp.text(since)[-4000:]}\n--- vehicle log:\n{tail}"


def test_vehicle_online_and_parameters_downloaded(rig):
    mp, api, work = rig
    assert mp.wait(r"online system 1\b", 30), _why(mp)
    assert mp.wait(r"Detected vehicle 1:1 ", 5), _why(mp)
    m = mp.wait(r"Received (\d+) parameters", 30)
    assert m, _why(mp)
    pv = api.get_param("SIM_WIND_SPD")
    assert pv is not None
    assert int(m.group(1)) == pv.param_count
    # MAVProxy kept its state where it was told to, not in ~
    assert mp.wait(r"Saved \d+ parameters to .*mav\.parm", 5), _why(mp)
    assert list(work.glob("state/ppg/logs/*/flight*/mav.parm"))


def test_param_set_echoed_and_takes_effect(rig):
    mp, api, _ = rig
    assert mp.wait(r"Received \d+ parameters", 30), _why(mp)
    assert api.wait("GLOBAL_POSITION_INT", 5)
    ramp_pv = api.get_param("SIM_WIND_RAMP")  # a wind change in flight blends in over this long
    ramp = 0.0 if ramp_pv is None else float(ramp_pv.param_value)
    s_before = api.sim_s
    assert api.wait_sim(s_before + 1.5)  # 1.5 s simulated of still air
    mark = mp.send("param set SIM_WIND_SPD 5")
    # the vehicle echoes PARAM_VALUE to every link: the API client sees the new value too
    pv = api.wait("PARAM_VALUE", 10, lambda m: m.param_id == "SIM_WIND_SPD" and m.param_value == 5.0)
    assert pv is not None, _why(mp, mark)
    s_set = api.sim_of(pv)
    # MAVProxy's table, updated from the echo (its main loop may not have read it yet)
    assert mp.ask("param show SIM_WIND_SPD", r"^SIM_WIND_SPD\s+5\.0\b", 5), _why(mp, mark)
    mark = mp.send("param fetch SIM_WIND_SPD")  # a fresh read from the vehicle
    assert mp.wait(r"SIM_WIND_SPD = 5\.0+$", 10, mark), _why(mp, mark)
    pv = api.get_param("SIM_WIND_SPD")
    assert pv is not None and pv.param_value == pytest.approx(5.0)
    # 5 m/s from the north (SIM_WIND_DIR 0) on a vehicle gliding north (home heading 0): once
    # ramped in (SIM_WIND_RAMP), airspeed - groundspeed = 5 m/s of headwind, and the ground
    # velocity falls (by 5 m/s once the glide has settled): windows in simulated time
    s_on = s_set + ramp
    assert api.wait_sim(s_on + 5.0, WAIT_S + 2 * ramp)

    def mean(xs):
        assert len(xs) > 3
        return sum(xs) / len(xs)

    hud0, hud1 = api.history("VFR_HUD", s_before, s_set - 0.1), api.history("VFR_HUD", s_on + 1.0)
    assert all(abs((h.heading + 180) % 360 - 180) < 30 for h in hud0 + hud1), [h.heading for h in hud1]
    head0 = mean([h.airspeed - h.groundspeed for h in hud0])
    head1 = mean([h.airspeed - h.groundspeed for h in hud1])
    assert abs(head0) < 1.0 and 3.5 < head1 < 6.5, (head0, head1)
    dv = (mean([m.vx / 100 for m in api.history("GLOBAL_POSITION_INT", s_on + 3.0)])
          - mean([m.vx / 100 for m in api.history("GLOBAL_POSITION_INT", s_before, s_set - 0.1)]))
    assert -7.0 < dv < -2.0, dv
    # a refused value: MAVProxy retries, gets the old value back and says so; the vehicle tells why
    mark = mp.send("param set SIM_WIND_SPD 100")
    assert mp.wait(r"Failed to set SIM_WIND_SPD to 100 \(invalid returned value 5\.0", 10, mark), \
        _why(mp, mark)
    assert mp.wait(r"AP: PARAM_SET SIM_WIND_SPD refused", 2, mark), _why(mp, mark)
    mark = mp.send("param set SIM_WIND_SPD 0")
    pv = api.wait("PARAM_VALUE", 10, lambda m: m.param_id == "SIM_WIND_SPD" and m.param_value == 0.0)
    assert pv is not None, _why(mp, mark)


def _read_wpl(path: Path) -> list[list[float]]:
    lines = path.read_text().splitlines()
    assert lines[0].startswith("QGC WPL 110")
    return [[float(x) for x in ln.split("\t")] for ln in lines[1:] if ln.strip()]


def test_wp_load_then_wp_list_reads_back_the_same_items(rig):
    mp, api, work = rig
    assert mp.wait(r"online system 1\b", 30), _why(mp)
    want = _read_wpl(MISSION)
    n = len(want)
    mark = mp.send(f"wp load {MISSION}")
    assert mp.wait(rf"Loaded {n} waypoints from", 5, mark), _why(mp, mark)
    assert mp.wait(rf"Sent all {n} waypoints", 10, mark), _why(mp, mark)
    assert mp.wait(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 10, mark), _why(mp, mark)
    mark = mp.send("wp list")
    m = mp.wait(rf"Saved {n} waypoints to (\S+)", 15, mark)
    assert m, _why(mp, mark)
    got = _read_wpl(work / m.group(1))
    assert len(got) == n
    for w, g in zip(want, got):
        # seq current frame command p1 p2 p3 p4 lat lon alt autocontinue
        assert g[:8] == w[:8] and g[11] == w[11], (w, g)
        assert g[8] == pytest.approx(w[8], abs=2e-7) and g[9] == pytest.approx(w[9], abs=2e-7), (w, g)
        assert g[10] == pytest.approx(w[10], abs=1e-3), (w, g)
    # the vehicle holds the same number of items (asked on the API port)
    t = time.monotonic()
    api.conn.mav.mission_request_list_send(1, 1)
    mc = api.wait("MISSION_COUNT", 5, after=t)
    assert mc is not None and mc.count == n
    assert api.wait("MISSION_CURRENT", 3, lambda c: c.total == n)


def _yaw_deg(api: ApiClient, s0: float, s1: float) -> list[float]:
    out = []
    for m in api.history("ATTITUDE", s0, s1):
        y = math.degrees(m.yaw)
        if out:
            y = out[-1] + (y - out[-1] + 180.0) % 360.0 - 180.0
        out.append(y)
    return out


def test_rc_roll_turns_the_right_way(rig):
    mp, api, _ = rig
    assert mp.wait(r"online system 1\b", 30), _why(mp)
    for pwm, sign in ((1900, 1), (1100, -1)):
        mark = mp.send(f"rc 1 {pwm}")
        rc = api.wait("RC_CHANNELS", 5, lambda m, pwm=pwm: m.chan1_raw == pwm)
        assert rc is not None, _why(mp, mark)
        s0 = api.sim_of(rc)
        assert api.wait_sim(s0 + 4.0)  # 4 s simulated of one brake
        so = api.wait("SERVO_OUTPUT_RAW", 3)
        left, right = so.servo1_raw, so.servo2_raw
        if sign > 0:
            assert right > 1500 and left < 1100, (left, right)  # right brake pulled
        else:
            assert left > 1500 and right < 1100, (left, right)
        yaw = _yaw_deg(api, s0 + 0.5, s0 + 4.0)
        assert len(yaw) > 10
        turned = yaw[-1] - yaw[0]
        assert sign * turned > 20.0, (pwm, turned)  # roll right: heading increases
    mark = mp.send("rc 1 1500")
    assert api.wait("RC_CHANNELS", 5, lambda m: m.chan1_raw == 1500), _why(mp, mark)


def test_mode_manual_with_the_mode_map(rig):
    mp, api, work = rig
    assert mp.mode_map.returncode == 0, mp.mode_map.stdout + mp.mode_map.stderr
    assert (work / "home" / ".pymavlink" / "custom_mode_map.json").exists()
    assert mp.wait(r"online system 1\b", 30), _why(mp)
    mark = mp.send("mode MANUAL")
    assert mp.wait(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10, mark), _why(mp, mark)
    assert api.wait_sim(api.sim_s + 1.5)  # a heartbeat with the mode (1 Hz simulated)
    time.sleep(0.2)  # (and MAVProxy's main loop has read it: a pause, not a threshold)
    mark = mp.send("param show MAV_TYPE")  # any command: MAVProxy prints its prompt again
    assert mp.wait(r"^MAV_TYPE\s+28", 5, mark), _why(mp, mark)
    assert mp.prompts and mp.prompts[-1] == "MANUAL", mp.prompts[-5:]


def test_nothing_bad_printed(rig):
    mp, api, _ = rig
    assert mp.wait(r"Received \d+ parameters", 30), _why(mp)
    for name in ("SIM_WIND_DIR", "SIM_GPS_RATE", "RC_MAP_ROLL", "MAV_TYPE", "SERVO1_FUNCTION"):
        assert api.get_param(name) is not None  # answered on the API link only
    time.sleep(0.5)
    mark = mp.send("link")
    m = mp.wait(r"link \S+ (OK|DOWN) \((\d+) packets.*?(\d+) lost, ([\d.]+)% loss", 5, mark)
    assert m, _why(mp, mark)
    assert m.group(1) == "OK" and int(m.group(2)) > 100, m.group(0)
    # Sequence numbers count per link: the API link's answers (8 in this file) leave no gap on
    # MAVProxy's link.  (At most 1 packet really lost on a loaded machine.)
    assert int(m.group(3)) <= 1, m.group(0)
    bad = [ln for ln in mp.text().splitlines() if BAD.search(ln) and not EXPECTED.search(ln)]
    assert not bad, bad
    assert not [p for p in mp.prompts if p.startswith("Mode(")], sorted(set(mp.prompts))  # a named mode
    assert mp.proc.poll() is None, _why(mp)
    print(mp.text())  # (shown with -s: the whole session as the user saw it)
