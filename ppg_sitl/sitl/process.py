"""The SITL vehicle process: scheduler, simulation, MAVLink wiring.

One loop advances a process clock in physics steps (``vehicle.simulation.
physics_rate_hz``).  Each step: receive (bounded), choose the actuator
command (autopilot slot, else external autopilot / RC inputs, else trim),
step the simulation, sample sensors at their rates and send the telemetry
that is due.  In real time (``speedup`` finite) every step has an absolute
wall-clock deadline ``t0 + k dt / speedup``; a late step is counted as a
deadline miss when more than 2 ms late and the loop catches up without
drift.  With ``speedup = inf`` it runs lock-step as fast as it can, and every
timestamp (SYSTEM_TIME, time_boot_ms, time_usec, the tlog) is simulated
time.

The autopilot slot is any object with ``update(t, imu_sample, gps_sample,
inbox_messages) -> ActuatorCommand | None``, called at its control rate with
the messages received for the vehicle since the last call.  Optional:
``control_rate_hz``; ``attach(process)``; ``handle_command(cmd) -> MAV_RESULT
| None`` (commands the process does not serve); ``modes`` (a sequence of
:class:`~ppg_sitl.sitl.mavlink.modes.FlightMode`), ``custom_mode`` and
``set_mode(mode) -> bool`` (it then owns the modes; without them the vehicle
has MANUAL only); ``armed``; ``param_defs() -> list[ParamDef]`` (its
parameters, in the table from the start); ``on_failsafe(kind, active)``
(``"gcs"``: the ground-station link was lost or regained);
``nav_controller_output()``.
"""

from __future__ import annotations

import csv
import importlib
import logging
import math
import signal
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from ppg_sitl.sitl.mavlink.commands import CommandDispatcher
from ppg_sitl.sitl.mavlink.dialect import mavlink, new_codec
from ppg_sitl.sitl.mavlink.endpoint import TlogWriter, UdpEndpoint
from ppg_sitl.sitl.mavlink.fastpack import Frame
from ppg_sitl.sitl.mavlink.ftp import ftp_nak
from ppg_sitl.sitl.mavlink.gcs_link import GcsLink
from ppg_sitl.sitl.mavlink.inputs import (
    ActuatorCommand,
    InputMixer,
)
from ppg_sitl.sitl.mavlink.missions import MissionProtocol, MissionStore
from ppg_sitl.sitl.mavlink.modes import ManualOnly, ModeService
from ppg_sitl.sitl.mavlink.params import ParamProtocol, ParamStore
from ppg_sitl.sitl.mavlink.signing import Signing
from ppg_sitl.sitl.mavlink.sitl_params import build_param_defs
from ppg_sitl.sitl.mavlink.telemetry import StreamScheduler, statustext_msgs
from ppg_sitl.sitl.mavlink.vehicle_commands import VehicleCommands
from ppg_sitl.sitl.mavlink.vehicle_telemetry import VehicleTelemetry
from ppg_sitl.sitl.sensing import GPS_FEED_MIN_HZ, SensorSchedule, gps_feed_steps  # noqa: F401 (re-exported)

M = mavlink
log = logging.getLogger("ppg_sitl.sitl.process")

DEFAULT_HOME = (47.397742, 8.545594, 488.0, 0.0)  #: lat, lon, ground elevation MSL, heading
GCS_PORT = 14550
API_PORT_BASE = 14540
LATE_S = 0.002
MAX_DATAGRAMS_PER_TICK = 24


class SitlConfigError(ValueError):
    """A configuration the vehicle cannot start with (bad parameter, unknown sim or autopilot)."""


def load_factory(spec: str, default_attr: str, what: str):
    """The callable named by ``MODULE[:CALLABLE]``; SitlConfigError if there is none."""
    modname, _, attr = spec.partition(":")
    try:
        mod = importlib.import_module(modname)
    except ImportError as exc:
        raise SitlConfigError(f"{what} {spec!r}: cannot import {modname!r} ({exc})") from None
    f = getattr(mod, attr or default_attr, None)
    if not callable(f):
        raise SitlConfigError(f"{what} {spec!r}: {modname} has no callable {attr or default_attr!r}")
    return f


@dataclass
class SitlConfig:
    vehicle: str = "default"
    home: tuple = DEFAULT_HOME
    seed: int = 0
    instance: int = 0
    speedup: float = 1.0  #: math.inf = as fast as possible (lock-step)
    gcs: tuple | None = ("127.0.0.1", GCS_PORT)
    api: tuple | None = None  #: default 127.0.0.1:14540+instance
    outs: list = field(default_factory=list)
    log_dir: str = "."
    tlog: bool = True
    truth_log: bool = False
    autopilot: str | None = "bundled"
    mav_type: int = M.MAV_TYPE_PARAFOIL
    duration_s: float | None = None  #: stop after this much simulated time
    sim: str = "model"  #: "model" (ppg_sitl.sim.simulation) or a stand-in's "MODULE:FACTORY"
    start_agl_m: float = 150.0  #: start height above home ground, in trimmed glide
    signing_key: bytes | None = None  #: MAVLink 2 signing key (32 bytes)
    signing_allow_unsigned: bool = False  #: with a key, still accept unsigned packets
    params: dict = field(default_factory=dict)  #: parameter values set at start (name -> value)
    start_disarmed: bool = False  #: the autopilot starts disarmed (motor off) instead of armed

    @property
    def sysid(self) -> int:
        return self.instance + 1


def load_autopilot(spec: str | None, process):
    """``None``: nothing; ``"bundled"``: the project's autopilot if installed; ``module:factory``."""
    if not spec:
        return None
    if spec == "bundled":
        try:
            mod = importlib.import_module("autopilot")
        except ImportError:
            log.info("no bundled autopilot installed: actuators from RC / servo / HIL inputs")
            return None
        factory = getattr(mod, "create_autopilot", None)
        if factory is None:
            log.info("bundled autopilot has no create_autopilot(): not plugged in")
            return None
        return factory(process)
    return load_factory(spec, "create_autopilot", "--autopilot")(process)


class VehicleProcess:
    def __init__(self, cfg: SitlConfig, vehicle=None, sim=None):
        from ppg_sitl.config.vehicle import load_vehicle

        self.cfg = cfg
        self.vehicle = vehicle if vehicle is not None else load_vehicle(cfg.vehicle)
        self.sysid = cfg.sysid
        self.compid = M.MAV_COMP_ID_AUTOPILOT1
        self.mav_type = cfg.mav_type
        if sim is None:
            if cfg.sim != "model":  # a stand-in "MODULE:FACTORY" (tests, benchmarks)
                factory = load_factory(cfg.sim, "create_sim", "--sim")
                sim = factory(self.vehicle, home=tuple(cfg.home), seed=cfg.seed,
                              start_agl_m=cfg.start_agl_m)
            else:
                from ppg_sitl.analysis.trim import TrimError
                from ppg_sitl.sim.simulation import Simulation

                try:
                    sim = Simulation(self.vehicle, home=tuple(cfg.home), start_agl_m=cfg.start_agl_m,
                                     seed=cfg.seed)
                except TrimError as exc:
                    raise SitlConfigError(f"no trimmed start at the home and start height: {exc}") from None
        self.sim = sim
        self.dt = float(sim.dt)
        self.k = 0  #: process steps (the process clock is k * dt)
        self.t = 0.0
        self.home = tuple(float(x) for x in cfg.home[:3])  #: reported home (DO_SET_HOME moves it)
        self.origin = tuple(sim.home) if hasattr(sim, "home") else tuple(cfg.home)
        self.codec = new_codec(self.sysid, self.compid)
        self.epoch0 = time.time()
        self.stopped_reason = ""
        self.failed = False  #: the vehicle stopped (left the model's domain); see stopped_reason
        self.armed = False

        # counters
        self.counts = {"other_system": 0, "bad_packets": 0, "received": 0, "rejected_inputs": 0,
                       "deadline_misses": 0, "late_max_ms": 0.0, "steps": 0, "sent": 0, "slips": 0,
                       "service_errors": 0}

        # endpoints
        self.endpoints: list[UdpEndpoint] = []
        remotes = []
        if cfg.gcs:
            remotes.append(tuple(cfg.gcs))
        api = tuple(cfg.api) if cfg.api is not None else ("127.0.0.1", API_PORT_BASE + cfg.instance)
        if api[1] > 0:
            remotes.append(api)
        remotes.extend(tuple(o) for o in cfg.outs)
        for r in dict.fromkeys(remotes):
            self.endpoints.append(UdpEndpoint(r))
        self.signing = Signing(cfg.signing_key, cfg.signing_allow_unsigned)
        self.signing.attach(self.codec, outgoing=True)
        for ep in self.endpoints:
            self.signing.attach(ep.parser)

        # logs
        self.tlog: TlogWriter | None = None
        logdir = Path(cfg.log_dir)
        base = _log_base(logdir, cfg.instance)
        if cfg.tlog:
            self.tlog = TlogWriter(logdir / f"{base}.tlog")
        self._truth_csv = None
        if cfg.truth_log:
            path = logdir / f"{base}-truth.csv"
            self._truth_file = open(path, "w", newline="")  # noqa: SIM115
            self._truth_csv = csv.writer(self._truth_file)
            self._truth_csv.writerow(TRUTH_COLUMNS)
            self.truth_log_path = path

        # protocol pieces
        self.mixer = InputMixer(event=self.event)
        self.streams = StreamScheduler(min_interval_s=self.dt)
        self.telemetry = VehicleTelemetry(self)
        self.gcs_link = GcsLink(on_change=self._gcs_link_change)
        self._reply_ep: UdpEndpoint | None = None
        self.after_ack = None  #: what a command handler wants sent after its COMMAND_ACK
        self.missions = MissionStore()
        self.mission_proto = MissionProtocol(self.missions, self.reply, self.sysid)
        self.commands = CommandDispatcher(self.reply)
        self._text_id = 0
        self.inbox: deque = deque(maxlen=2000)

        # sensors
        # the GPS model buffers truth for its latency and decides when a fix is due;
        # it is fed on a grid that contains every fix time (truth is costly) and returns a fix
        # when one is due
        vs = self.vehicle.sensors
        self.sensing = SensorSchedule(sim.sensors, self.dt, vs.imu_rate_hz,
                                      float(getattr(sim.sensors, "gps_rate_hz", vs.gps_rate_hz)))
        self._truth = None
        self._last_status = sim.status
        self.applied_command = ActuatorCommand()  #: what the actuators were last told
        self._ap_cmd: ActuatorCommand | None = None  #: the autopilot's latest command
        self._next_fail_text = 0.0
        self._last_miss_report = 0.0
        self._misses_reported = 0

        # autopilot slot; its modes and parameters are part of the vehicle from the start
        self.autopilot = ap = load_autopilot(cfg.autopilot, self)
        owner = ap if ap is not None and hasattr(ap, "modes") and hasattr(ap, "set_mode") else ManualOnly()
        self.modes = ModeService(owner, self.send, self.reply, self.event)
        defs = build_param_defs(self)
        if ap is not None and hasattr(ap, "param_defs"):
            defs = defs + list(ap.param_defs())
        self.params = ParamStore(defs)
        self.params.apply_all()
        for name, value in cfg.params.items():
            ok, why = self.params.set(name, value)
            if not ok:
                raise SitlConfigError(f"parameter {name} = {value:g}: {why}")
        self.param_proto = ParamProtocol(self.params, self.reply, self._param_note, broadcast=self.send)
        self.vehicle_commands = VehicleCommands(self)
        self.vehicle_commands.register(self.commands)
        if ap is not None:
            if hasattr(ap, "attach"):
                ap.attach(self)
            if hasattr(ap, "handle_command"):
                self.commands.fallback = ap.handle_command
            rate = float(getattr(ap, "control_rate_hz", 50.0))
            self._ctrl_every = max(1, int(round(1.0 / (rate * self.dt))))
        else:
            self._ctrl_every = 0

    def start_line(self) -> str:
        """Where to connect, the system id and the mode (``ppg-sitl run`` prints it at start)."""
        cfg = self.cfg
        gcs = f"{cfg.gcs[0]}:{cfg.gcs[1]}" if cfg.gcs else "none"
        api = cfg.api if cfg.api is not None else ("127.0.0.1", API_PORT_BASE + cfg.instance)
        api_s = f"{api[0]}:{api[1]}" if api[1] > 0 else "none"
        outs = "".join(f", out {h}:{p}" for h, p in cfg.outs)
        ap = self.autopilot
        armed = bool(getattr(ap, "armed", self.armed)) if ap is not None else self.armed
        who = "bundled autopilot" if ap is not None else "no autopilot"
        return (f"ppg-sitl: system id {self.sysid}, GCS {gcs}, API {api_s}{outs}; mode "
                f"{self.modes.name_of(self.modes.current_custom_mode)}, "
                f"{'armed' if armed else 'disarmed'} ({who}), x"
                f"{'max' if not math.isfinite(cfg.speedup) else f'{cfg.speedup:g}'}")

    # ------------------------------------------------------------------ output
    def timestamp_us(self) -> int:
        return int(round((self.epoch0 + self.t) * 1e6))

    def _emit(self, msg, endpoints) -> None:
        # Sequence numbers count per link: a reply on one link must not show as a lost
        # packet on the others; links whose counters agree share one packed buffer.  Unsigned
        # packets are framed once and re-stamped per link (fastpack); signed ones go through
        # pymavlink's codec, which holds the signing state.
        if self.signing.enabled:
            codec = self.codec

            def pack(seq):
                codec.seq = seq
                return msg.pack(codec)
        else:
            pack = Frame(msg, self.sysid, self.compid).with_seq
        buf = None
        last_seq = -1
        for ep in endpoints:
            seq = ep.tx_seq
            if seq != last_seq:
                buf = pack(seq)
                last_seq = seq
            ep.send(buf)
            ep.tx_seq = (seq + 1) & 0xFF
        if buf is None:
            buf = pack(0)
        self.counts["sent"] += 1
        if self.tlog is not None:
            self._tlog_write(buf)

    def _tlog_write(self, buf: bytes) -> None:
        try:
            self.tlog.write(self.timestamp_us(), buf)
        except (OSError, ValueError) as exc:  # a full disk, a closed file: the vehicle flies on
            self._tlog_failed(exc)

    def _tlog_failed(self, exc: Exception) -> None:
        log.error("t=%.2f telemetry log %s failed: %s; no more logging", self.t, self.tlog.path, exc)
        tlog, self.tlog = self.tlog, None
        try:
            tlog.close()
        except (OSError, ValueError):
            pass
        self.event(f"Telemetry log stopped: {exc}"[:200], M.MAV_SEVERITY_ERROR)

    def send(self, msg) -> None:
        """Broadcast on every endpoint."""
        self._emit(msg, self.endpoints)

    def reply(self, msg) -> None:
        """Answer on the endpoint the request came from (all endpoints outside a request)."""
        self._emit(msg, (self._reply_ep,) if self._reply_ep is not None else self.endpoints)

    def event(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        log.log(logging.WARNING if severity <= M.MAV_SEVERITY_WARNING else logging.INFO,
                "t=%.2f %s", self.t, text)
        self._text_id = self._text_id % 65535 + 1
        for m in statustext_msgs(text, severity, self._text_id):
            self.send(m)

    def _gcs_link_change(self, lost: bool, text: str) -> None:
        if not self.gcs_link.enabled:
            log.warning("t=%.2f %s (FS_GCS_ENABLE = 0: no failsafe)", self.t, text)
            return
        self.event(text, M.MAV_SEVERITY_CRITICAL if lost else M.MAV_SEVERITY_NOTICE)
        hook = getattr(self.autopilot, "on_failsafe", None)
        if callable(hook):
            hook("gcs", lost)

    def _param_note(self, text: str) -> None:
        self.event(text, M.MAV_SEVERITY_WARNING)

    def set_gps_rate(self, hz: float) -> None:
        self.sensing.set_gps_rate(hz)

    @property
    def imu_sample(self):
        """The latest IMU sample (the sensors are sampled at their rates in the step)."""
        return self.sensing.latest_imu(self.truth)

    @property
    def gps_sample(self):
        """The latest GPS fix."""
        return self.sensing.gps

    def _imu_wanted(self, k: int) -> bool:
        """Will the IMU sample of tick ``k`` be read before the next tick: an autopilot control step
        or a due HIGHRES_IMU / HIL_SENSOR in steps k .. k + imu_every - 1?"""
        n = self.sensing.imu_every
        if self._ctrl_every and (-k) % self._ctrl_every < n:
            return True
        nd = self.streams.next_due
        due = min(nd.get(M.MAVLINK_MSG_ID_HIGHRES_IMU, math.inf), nd.get(M.MAVLINK_MSG_ID_HIL_SENSOR, math.inf))
        return due < (k + n - 0.5) * self.dt

    # ---------------------------------------------------------------- receive
    def poll_inputs(self) -> None:
        self.mixer.wall = time.monotonic()
        budget = MAX_DATAGRAMS_PER_TICK
        per = max(1, budget // max(1, len(self.endpoints)))
        for ep in self.endpoints:
            bad0 = ep.bad_packets
            msgs = ep.receive(per)
            self.counts["bad_packets"] += ep.bad_packets - bad0
            for m in msgs:
                try:
                    self.handle(m, ep)
                except Exception as exc:  # noqa: BLE001 - never let a message stop the vehicle
                    self.counts["bad_packets"] += 1
                    log.debug("message %s raised %s", m.get_type(), exc)

    def handle(self, msg, ep: UdpEndpoint | None = None) -> None:
        self.counts["received"] += 1
        typ = msg.get_type()
        if self.tlog is not None and typ != "SETUP_SIGNING":
            self._tlog_write(bytes(msg.get_msgbuf()))
        src = msg.get_srcSystem()
        if src == self.sysid and msg.get_srcComponent() == self.compid:
            return  # our own packet looped back
        ts = getattr(msg, "target_system", None)
        if ts is not None and ts not in (0, self.sysid):
            self.counts["other_system"] += 1
            return
        tc = getattr(msg, "target_component", None)
        if tc is not None and tc not in (0, self.compid) and typ not in ("MISSION_ACK",):
            self.counts["other_system"] += 1
            return
        self._reply_ep = ep
        self.after_ack = None
        try:
            self._dispatch(typ, msg)
        finally:
            self._reply_ep = None
        if self.autopilot is not None and typ != "SETUP_SIGNING":
            self.inbox.append(msg)

    def _dispatch(self, typ: str, msg) -> None:
        t = self.t
        if typ.startswith("PARAM_"):
            self.param_proto.handle(msg)
        elif typ in ("COMMAND_LONG", "COMMAND_INT"):
            self.commands.handle(msg)
            if self.after_ack is not None:
                self.after_ack()
        elif typ.startswith("MISSION_"):
            self.mission_proto.handle(time.monotonic(), msg)  # protocol timeouts run on the wall clock
        elif typ == "RC_CHANNELS_OVERRIDE":
            self.mixer.rc_override(t, msg)
        elif typ == "MANUAL_CONTROL":
            self.mixer.manual_control(t, msg)
        elif typ == "SERVO_OUTPUT_RAW":
            self.mixer.servo_output_raw(t, msg)
        elif typ == "HIL_ACTUATOR_CONTROLS":
            self.mixer.hil_actuator_controls(t, msg)
        elif typ == "REQUEST_DATA_STREAM":
            self.streams.request_data_stream(int(msg.req_stream_id), int(msg.req_message_rate),
                                             bool(msg.start_stop), t)
        elif typ == "FILE_TRANSFER_PROTOCOL":
            nak = ftp_nak(msg)
            if nak is not None:
                self.reply(nak)
        elif typ == "HEARTBEAT":
            self.gcs_link.heartbeat(t, msg)
        elif typ == "SET_MODE":
            self.modes.set_mode_message(msg)
        elif typ == "SETUP_SIGNING":
            self.event(self.signing.setup_signing(msg), M.MAV_SEVERITY_NOTICE)
        self.counts["rejected_inputs"] = self.mixer.rejected

    # ---------------------------------------------------------------- state
    def truth(self):
        if self._truth is None:
            self._truth = self.sim.truth()
        return self._truth

    def _check_status(self) -> None:
        st = self.sim.status
        if st == self._last_status:
            return
        self._last_status = st
        if st == "landed":
            td = self.sim.touchdown or {}
            self.event(f"Touchdown: vertical {td.get('vertical_m_s', float('nan')):.2f} m/s, "
                       f"horizontal {td.get('horizontal_m_s', float('nan')):.2f} m/s", M.MAV_SEVERITY_NOTICE)
        elif st == "failed":
            self._fail(f"Simulation failed: {self.sim.status_text or 'left the model domain'}")

    def _fail(self, reason: str) -> None:
        if self.failed:
            return
        self.stopped_reason = reason
        self.failed = True
        log.error("t=%.2f %s; vehicle stopped", self.t, reason)
        self.event(reason + "; vehicle stopped", M.MAV_SEVERITY_EMERGENCY)
        self._next_fail_text = self.t + 5.0

    # ---------------------------------------------------------------- telemetry
    def send_now(self, mid: int) -> None:
        """Encode and broadcast one telemetry message now (REQUEST_MESSAGE, events)."""
        m = self.telemetry.encode(mid)
        if m is not None:
            self.send(m)

    def _truth_ok(self) -> bool:
        """Every reported quantity is finite (one sum: a NaN or an infinity anywhere spoils it)."""
        tr = self.truth()
        total = (float(tr.pos_ned.sum()) + float(tr.vel_ned.sum()) + float(tr.q_p.sum())
                 + float(tr.omega_p.sum()) + tr.airspeed_m_s + tr.alt_msl_m)
        return math.isfinite(total)

    def _telemetry(self) -> None:
        due = self.streams.due(self.t)
        if not due:
            return
        if not self.failed and not self._truth_ok():
            self._fail("Simulation state is not finite")
        for mid in due:
            try:
                m = self.telemetry.encode(mid)
                if m is not None:
                    self.send(m)
            except Exception as exc:  # noqa: BLE001 - no message may stop the vehicle (encode or pack)
                self._service_error(f"telemetry {mid}", exc)
        if self.failed and self.t >= self._next_fail_text:
            self._next_fail_text = self.t + 5.0
            self.event(self.stopped_reason + "; vehicle stopped", M.MAV_SEVERITY_EMERGENCY)

    def _service_error(self, what: str, exc: Exception) -> None:
        """Count an exception in a periodic job (telemetry, protocol timers); the step goes on."""
        n = self.counts["service_errors"] = self.counts["service_errors"] + 1
        (log.warning if n <= 5 else log.debug)("t=%.2f %s raised %s: %s", self.t, what,
                                               type(exc).__name__, exc)

    # ---------------------------------------------------------------- stepping
    def _choose_command(self) -> ActuatorCommand:
        t = self.t
        ap = self.autopilot
        if ap is not None and self._ctrl_every and self.k % self._ctrl_every == 0:
            sensing = self.sensing
            imu = sensing.latest_imu(self.truth)
            inbox = list(self.inbox)
            self.inbox.clear()
            cmd = ap.update(t, imu, sensing.gps, inbox)
            self._ap_cmd = cmd  # None: the autopilot passes the RC / servo inputs through (MANUAL)
            if cmd is not None:
                return cmd
        if self._ap_cmd is not None:
            return self._ap_cmd
        return self.mixer.command(t)

    def step(self) -> None:
        """One process step: command, physics, sensors, telemetry."""
        if not self.sensing.started:
            self.sensing.tick(self.k, self.truth, self._imu_wanted)  # the samples at the start
        if not self.failed:
            cmd = self._choose_command()
            if cmd is not self.applied_command:
                try:
                    self.sim.actuators.command(cmd.brake_left, cmd.brake_right, cmd.throttle)
                    self.applied_command = cmd
                except ValueError:
                    self.counts["rejected_inputs"] += 1
            self.sim.step()
            self._truth = None
            self._check_status()
        self.k += 1
        self.t = self.k * self.dt
        if not self.failed:  # a stopped vehicle has no state to sense or log; it still talks
            self.sensing.tick(self.k, self.truth, self._imu_wanted)
            if self._truth_csv is not None:
                self._write_truth()
        if self.t + 1e-9 >= self.streams._earliest:
            self._telemetry()
        if self.k & 3 == 0:
            self._services()

    def _services(self) -> None:
        """The protocols' timers (every 4th step), whatever the vehicle's state: a landed or
        stopped vehicle goes on answering parameter, mission, command and mode requests."""
        try:
            self.mission_proto.poll(time.monotonic())  # protocol timeouts run on the wall clock
        except Exception as exc:  # noqa: BLE001
            self._service_error("mission protocol", exc)
        if self.param_proto.pending:
            try:
                self.param_proto.pump(20)
            except Exception as exc:  # noqa: BLE001
                self._service_error("parameter protocol", exc)
        if self.k & 63 == 0:
            try:
                self.gcs_link.poll(self.t)
                self.modes.poll()
            except Exception as exc:  # noqa: BLE001
                self._service_error("link / modes", exc)

    def _write_truth(self) -> None:
        tr = self.truth()
        row = [f"{tr.t:.4f}"]
        for attr, i in _TRUTH_FIELDS:
            v = getattr(tr, attr)
            row.append(f"{float(v if i is None else v[i]):.6g}")
        self._truth_csv.writerow(row)

    def run(self) -> int:
        """Run until stopped (signal, --duration); returns an exit code."""
        stop = {"flag": False}

        def _sig(signum, frame):
            stop["flag"] = True

        old = {}
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                old[s] = signal.signal(s, _sig)
            except ValueError:  # not the main thread
                pass
        speed = self.cfg.speedup
        realtime = math.isfinite(speed)
        period = self.dt / speed if realtime else 0.0
        io_every = 1 if realtime else 4
        duration = self.cfg.duration_s
        end_k = int(round(duration / self.dt)) if duration is not None else None
        perf = time.perf_counter
        mono = time.monotonic
        sleep = time.sleep
        # t = 0: first GPS feed and telemetry (this also compiles what the first calls compile),
        # then start the wall clock
        self.event(f"ppg-sitl {self.vehicle.name[:12]} id {self.sysid} x{'max' if not realtime else f'{speed:g}'}"
                   f" {1 / self.dt:.0f} Hz")
        if not self.sensing.started:
            self.sensing.tick(self.k, self.truth, self._imu_wanted)
        self._telemetry()
        import gc

        gc.collect()
        gc.freeze()  # nothing allocated so far is ever collected: shorter GC pauses
        wall0 = perf()
        try:
            while not stop["flag"]:
                if end_k is not None and self.k >= end_k:
                    break
                if realtime:
                    deadline = wall0 + self.k * period
                    now = perf()
                    if deadline - now > 0.0001:
                        sleep(deadline - now - 0.00005)
                        now = perf()
                        while now < deadline:
                            now = perf()
                    late = now - deadline
                    if late > LATE_S:
                        self.counts["deadline_misses"] += 1
                        self.counts["late_max_ms"] = max(self.counts["late_max_ms"], late * 1000)
                        if late > 1.0:
                            self.counts["slips"] += 1
                            wall0 = now - self.k * period
                            self.event(f"Real-time clock slipped {late:.1f} s: re-anchored", M.MAV_SEVERITY_WARNING)
                if self.k % io_every == 0:
                    self.poll_inputs()
                self.step()
                if self.tlog is not None and (realtime or self.k % 400 == 0):
                    try:
                        self.tlog.maybe_flush(mono())  # twice a wall second, whatever the speed
                    except (OSError, ValueError) as exc:
                        self._tlog_failed(exc)
                if realtime and self.k % 400 == 0:
                    self._report_misses()
        finally:
            self.counts["steps"] = self.k
            self.counts["wall_s"] = perf() - wall0
            for s, h in old.items():
                signal.signal(s, h)
            self.close()
        return 0

    def _report_misses(self) -> None:
        """Every 10 s of real time: late steps go to the log; more than 1 % late also to the GCS."""
        if self.t - self._last_miss_report < 10.0:
            return
        n = self.counts["deadline_misses"]
        new = n - self._misses_reported
        window = max(1, int(round((self.t - self._last_miss_report) / self.dt)))
        self._misses_reported = n
        self._last_miss_report = self.t
        if new == 0:
            return
        text = (f"Real-time: {new} of {window} steps >2 ms late "
                f"(worst so far {self.counts['late_max_ms']:.1f} ms)")
        if new > 0.01 * window:
            self.event(text + ": the machine cannot keep up", M.MAV_SEVERITY_WARNING)
        else:
            log.info("t=%.1f %s", self.t, text)

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.close()
        if self._truth_csv is not None:
            self._truth_file.close()
            self._truth_csv = None
        for ep in self.endpoints:
            ep.close()


TRUTH_COLUMNS = ["t", "pos_ned_0", "pos_ned_1", "pos_ned_2", "vel_ned_0", "vel_ned_1", "vel_ned_2",
                 "q_p_0", "q_p_1", "q_p_2", "q_p_3", "euler_p_0", "euler_p_1", "euler_p_2",
                 "omega_p_0", "omega_p_1", "omega_p_2", "airspeed_m_s", "alpha_c", "beta_c",
                 "theta_pc", "psi_pc", "alt_msl_m", "delta_left", "delta_right", "thrust_N"]


#: (Truth attribute, index or None) of each TRUTH_COLUMNS entry after "t": "q_p_2" is q_p[2]
_TRUTH_FIELDS = [(c[:-2], int(c[-1])) if c[-2:] in ("_0", "_1", "_2", "_3") else (c, None)
                 for c in TRUTH_COLUMNS[1:]]


def _log_base(logdir: Path, instance: int) -> str:
    """``ppg-sitl-YYYYmmdd-HHMMSS-iN``, with a -2, -3... suffix rather than overwrite a log."""
    base = f"ppg-sitl-{time.strftime('%Y%m%d-%H%M%S')}-i{instance}"
    name, n = base, 1
    while (logdir / f"{name}.tlog").exists() or (logdir / f"{name}-truth.csv").exists():
        n += 1
        name = f"{base}-{n}"
    return name
