"""The SITL vehicle process: the simulation, its sensors and its MAVLink side, put together.

:class:`VehicleProcess` is the composition root; each job lives in its own module:

- :mod:`~ppg_sitl.sitl.config` -- :class:`SitlConfig`, building the simulation and the autopilot;
- :mod:`~ppg_sitl.sitl.links` -- the UDP endpoints (sending with per-link sequence numbers,
  receiving) and the routing of received messages to the protocols;
- :mod:`~ppg_sitl.sitl.clock` -- the run loop: wall-clock deadlines, speed-up, lock-step;
- :mod:`~ppg_sitl.sitl.logs` -- the .tlog, the truth CSV and their names;
- :mod:`~ppg_sitl.sitl.vehicle_step` -- one step and the command arbitration;
- :mod:`~ppg_sitl.sitl.sensing` -- the sensors sampled at their own rates;
- :mod:`~ppg_sitl.sitl.contracts` -- what the autopilot slot and the simulation must provide.

One loop advances a process clock in physics steps (``vehicle.simulation.
physics_rate_hz``).  Each step: receive (bounded), choose the actuator
command (autopilot slot, else external autopilot / RC inputs, else trim),
step the simulation, sample sensors at their rates and send the telemetry
that is due.  In real time (``speedup`` finite) every step has an absolute
wall-clock deadline ``t0 + k dt / speedup``; with ``speedup = inf`` it runs
lock-step as fast as it can, and every timestamp (SYSTEM_TIME, time_boot_ms,
time_usec, the tlog) is simulated time.

The autopilot slot (:class:`~ppg_sitl.sitl.contracts.AutopilotSlot`) is any object with
``update(t, imu_sample, gps_sample, inbox_messages) -> ActuatorCommand | None``, called at its
control rate with the latest sensor samples and the messages received for the vehicle since the
last call.  Optional: ``control_rate_hz``; ``attach(process)``; ``handle_command(cmd) -> MAV_RESULT
| None`` (commands the process does not serve); ``modes`` (a sequence of
:class:`~ppg_sitl.sitl.mavlink.modes.FlightMode`), ``custom_mode`` and
``set_mode(mode) -> bool`` (it then owns the modes; without them the vehicle
has MANUAL only); ``armed``; ``param_defs() -> list[ParamDef]`` (its
parameters, in the table from the start); ``on_failsafe(kind, active)``
(``"gcs"``: the ground-station link was lost or regained);
``nav_controller_output()``; ``nav`` (its navigation estimate, reported in the
position and attitude telemetry).
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque

from ppg_sitl.sitl.clock import LATE_S, RunLoop  # noqa: F401 (re-exported)
from ppg_sitl.sitl.config import (  # noqa: F401 (re-exported: others import them from here)
    API_PORT_BASE,
    DEFAULT_HOME,
    GCS_PORT,
    SitlConfig,
    SitlConfigError,
    build_sim,
    load_autopilot,
    load_factory,
)
from ppg_sitl.sitl.contracts import has, owns_modes
from ppg_sitl.sitl.links import MAX_DATAGRAMS_PER_TICK, Links, MessageRouter  # noqa: F401
from ppg_sitl.sitl.logs import TRUTH_COLUMNS, FlightLogs  # noqa: F401 (re-exported)
from ppg_sitl.sitl.mavlink.command_protocol import CommandDispatcher
from ppg_sitl.sitl.mavlink.dialect import mavlink
from ppg_sitl.sitl.mavlink.gcs_link import GcsLink
from ppg_sitl.sitl.mavlink.inputs import ActuatorCommand, InputMixer
from ppg_sitl.sitl.mavlink.missions import MissionProtocol, MissionStore
from ppg_sitl.sitl.mavlink.modes import ManualOnly, ModeService
from ppg_sitl.sitl.mavlink.param_protocol import ParamProtocol, ParamStore
from ppg_sitl.sitl.mavlink.streams import StreamScheduler, statustext_msgs
from ppg_sitl.sitl.mavlink.vehicle_commands import VehicleCommands
from ppg_sitl.sitl.mavlink.vehicle_params import build_param_defs
from ppg_sitl.sitl.mavlink.vehicle_telemetry import VehicleTelemetry
from ppg_sitl.sitl.sensing import GPS_FEED_MIN_HZ, SensorSchedule, gps_feed_steps  # noqa: F401
from ppg_sitl.sitl.vehicle_step import VehicleStep

M = mavlink
log = logging.getLogger("ppg_sitl.sitl.process")


class VehicleProcess:
    """One simulated vehicle speaking MAVLink (see the module docstring)."""

    def __init__(self, cfg: SitlConfig, vehicle=None, sim=None):
        from ppg_sitl.config.vehicle import load_vehicle

        self.cfg = cfg
        self.vehicle = vehicle if vehicle is not None else load_vehicle(cfg.vehicle)
        self.sysid = cfg.sysid
        self.compid = M.MAV_COMP_ID_AUTOPILOT1
        self.mav_type = cfg.mav_type
        self.sim = sim = sim if sim is not None else build_sim(cfg, self.vehicle)
        self.dt = float(sim.dt)
        self.k = 0  #: process steps (the process clock is k * dt)
        self.t = 0.0
        self.home = tuple(float(x) for x in cfg.home[:3])  #: reported home (DO_SET_HOME moves it)
        self.origin = tuple(sim.home)  #: the simulation's NED origin (its home)
        self.epoch0 = time.time()
        self.armed = False
        self.paused = False  #: SIM_PAUSE: the clock stands still (no step); the links are served
        self.pause_at = math.inf  #: SIM_PAUSE_AT: the clock holds itself at this simulated time
        self._started = False
        self._truth = None

        self.counts = {"other_system": 0, "bad_packets": 0, "received": 0, "rejected_inputs": 0,
                       "deadline_misses": 0, "late_max_ms": 0.0, "steps": 0, "sent": 0, "slips": 0,
                       "service_errors": 0}

        # links and logs
        self.links = Links(cfg.remotes(), self.sysid, self.compid, cfg.signing_key, cfg.signing_allow_unsigned)
        self.logs = FlightLogs(cfg.log_dir, cfg.instance, cfg.tlog, cfg.truth_log,
                               on_failure=lambda text: self.event(text, M.MAV_SEVERITY_ERROR))
        self.router = MessageRouter(self)

        # protocol pieces
        self.mixer = InputMixer(event=self.event)
        self.streams = StreamScheduler(min_interval_s=self.dt)
        self.telemetry = VehicleTelemetry(self)
        self.gcs_link = GcsLink(on_change=self._gcs_link_change)
        self.after_ack = None  #: what a command handler wants sent after its COMMAND_ACK
        self.missions = MissionStore()
        self.mission_proto = MissionProtocol(self.missions, self.reply, self.sysid)
        self.commands = CommandDispatcher(self.reply)
        self._text_id = 0
        self.inbox: deque = deque(maxlen=2000)

        # sensors at their own rates; the step and its command arbitration
        vs = self.vehicle.sensors
        self.sensing = SensorSchedule(sim.sensors, self.dt, vs.imu_rate_hz, float(sim.sensors.gps_rate_hz))
        self.stepper = VehicleStep(self)

        # autopilot slot; its modes and parameters are part of the vehicle from the start
        self.autopilot = ap = load_autopilot(cfg.autopilot, self)
        self.modes = ModeService(ap if owns_modes(ap) else ManualOnly(), self.send, self.reply, self.event)
        defs = build_param_defs(self)
        if has(ap, "param_defs"):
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
            if has(ap, "attach"):
                ap.attach(self)
            if has(ap, "handle_command"):
                self.commands.fallback = ap.handle_command
        self.stepper.plug_autopilot(ap)

    # ------------------------------------------------------------------ state seen by others
    @property
    def endpoints(self):
        return self.links.endpoints

    @property
    def codec(self):
        return self.links.codec

    @property
    def signing(self):
        return self.links.signing

    @property
    def tlog(self):
        return self.logs.tlog

    @property
    def truth_log_path(self):
        return self.logs.truth_log_path

    @property
    def failed(self) -> bool:
        """The vehicle stopped (left the model's domain); see stopped_reason."""
        return self.stepper.failed

    @property
    def stopped_reason(self) -> str:
        return self.stepper.stopped_reason

    @property
    def applied_command(self) -> ActuatorCommand:
        """What the actuators were last told."""
        return self.stepper.applied_command

    @property
    def imu_sample(self):
        """The latest IMU sample (the sensors are sampled at their rates in the step)."""
        return self.sensing.latest_imu(self.truth)

    @property
    def gps_sample(self):
        """The latest GPS fix."""
        return self.sensing.gps

    def truth(self):
        """The simulation's truth now (computed once a step)."""
        if self._truth is None:
            self._truth = self.sim.truth()
        return self._truth

    def start_line(self) -> str:
        """Where to connect, the system id and the mode (``ppg-sitl run`` prints it at start)."""
        cfg = self.cfg
        gcs = f"{cfg.gcs[0]}:{cfg.gcs[1]}" if cfg.gcs else "none"
        api = cfg.api_address()
        api_s = f"{api[0]}:{api[1]}" if api[1] > 0 else "none"
        outs = "".join(f", out {h}:{p}" for h, p in cfg.outs)
        ap = self.autopilot
        armed = bool(ap.armed) if has(ap, "armed") else self.armed
        who = "bundled autopilot" if ap is not None else "no autopilot"
        return (f"ppg-sitl: system id {self.sysid}, GCS {gcs}, API {api_s}{outs}; mode "
                f"{self.modes.name_of(self.modes.current_custom_mode)}, "
                f"{'armed' if armed else 'disarmed'} ({who}), x"
                f"{'max' if not math.isfinite(cfg.speedup) else f'{cfg.speedup:g}'}")

    # ------------------------------------------------------------------ output
    def timestamp_us(self) -> int:
        return int(round((self.epoch0 + self.t) * 1e6))

    def _emit(self, msg, endpoints) -> None:
        try:
            buf = self.links.emit(msg, endpoints)
        except Exception as exc:  # noqa: BLE001 - a message that will not pack must not stop the vehicle
            self.stepper.service_error(f"sending {msg.get_type()}", exc)
            return
        self.counts["sent"] += 1
        if self.logs.tlog is not None:
            self.logs.packet(self.timestamp_us(), buf)

    def send(self, msg) -> None:
        """Broadcast on every endpoint."""
        self._emit(msg, self.links.endpoints)

    def reply(self, msg) -> None:
        """Answer on the endpoint the request came from (all endpoints outside a request)."""
        ep = self.router.reply_ep
        self._emit(msg, (ep,) if ep is not None else self.links.endpoints)

    def send_now(self, mid: int) -> None:
        """Encode and broadcast one telemetry message now (REQUEST_MESSAGE, events)."""
        m = self.telemetry.encode(mid)
        if m is not None:
            self.send(m)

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
        if has(self.autopilot, "on_failsafe"):
            self.autopilot.on_failsafe("gcs", lost)

    def _param_note(self, text: str) -> None:
        self.event(text, M.MAV_SEVERITY_WARNING)

    def set_paused(self, paused: bool) -> None:
        """SIM_PAUSE: hold the simulated clock where it is (no physics step, no autopilot update;
        heartbeats, parameters, missions and commands are served on the wall clock), or release
        it.  The run loop steps from where it stopped."""
        paused = bool(paused)
        if paused == self.paused:
            return
        self.paused = paused
        if self._started:
            self.event(f"Simulation {'paused' if paused else 'running'} at t={self.t:.3f} s",
                       M.MAV_SEVERITY_NOTICE)

    def set_pause_at(self, t: float) -> None:
        """SIM_PAUSE_AT: hold the clock when it reaches simulated time ``t`` (< 0: never)."""
        self.pause_at = float(t) if t >= 0 else math.inf

    def reach_pause_at(self) -> None:
        """The clock reached SIM_PAUSE_AT: SIM_PAUSE becomes 1 and SIM_PAUSE_AT -1, both told to
        every endpoint (PARAM_VALUE), so a script that ran the clock to a time learns it is there."""
        self.pause_at = math.inf
        for name, value in (("SIM_PAUSE_AT", -1.0), ("SIM_PAUSE", 1.0)):
            if name in self.params:
                self.params.set(name, value)
                self.send(self.param_proto.value_msg(self.params.index_of(name)))
        self.paused = True

    def set_gps_rate(self, hz: float) -> None:
        self.sensing.set_gps_rate(hz)

    # ------------------------------------------------------------------ input
    def poll_inputs(self) -> None:
        """Receive (bounded) and serve what came."""
        self.router.poll()

    def handle(self, msg, ep=None) -> None:
        """Serve one received message (``ep``: the endpoint it came from, for the reply)."""
        self.router.handle(msg, ep)

    # ------------------------------------------------------------------ running
    def start(self) -> None:
        """The samples at t = 0 and the first telemetry (``run`` does this before its clock)."""
        self.stepper.start()
        self.stepper.telemetry()
        self._started = True

    def step(self) -> None:
        """One process step (see :mod:`ppg_sitl.sitl.vehicle_step`)."""
        self.stepper.step()

    def run(self) -> int:
        """Run until stopped (signal, --duration); returns an exit code."""
        return RunLoop(self, self.cfg.speedup, self.cfg.duration_s).run()

    def close(self) -> None:
        self.logs.close()
        self.links.close()
