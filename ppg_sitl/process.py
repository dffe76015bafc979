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
:class:`~ppg_sitl.mavlink.modes.FlightMode`), ``custom_mode`` and
``set_mode(mode) -> bool`` (it then owns the modes; without them the vehicle
has MANUAL only); ``armed``; ``param_defs() -> list[ParamDef]`` (its
parameters, in the table from the start); ``on_failsafe(kind, active)``
(``"gcs"``: the ground-station link was lost or regained);
``nav_controller_output()``.
"""

from __future__ import annotations

import csv
import logging
import math
import signal
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .mavlink.commands import CommandDispatcher
from .mavlink.dialect import mavlink, new_codec
from .mavlink.endpoint import TlogWriter, UdpEndpoint
from .mavlink.gcs_link import GcsLink
from .mavlink.inputs import (
    FUNC_BRAKE_LEFT,
    FUNC_BRAKE_RIGHT,
    FUNC_THROTTLE,
    ActuatorCommand,
    InputMixer,
)
from .mavlink.missions import MissionProtocol, MissionStore
from .mavlink.modes import ManualOnly, ModeService
from .mavlink.params import ParamProtocol, ParamStore
from .mavlink.signing import Signing
from .mavlink.sitl_params import build_param_defs
from .mavlink.telemetry import StreamScheduler, statustext_msgs

M = mavlink
log = logging.getLogger("ppg_sitl.process")

DEFAULT_HOME = (47.397742, 8.545594, 488.0, 0.0)  #: lat, lon, ground elevation MSL, heading
GCS_PORT = 14550
API_PORT_BASE = 14540
LATE_S = 0.002
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
MAX_DATAGRAMS_PER_TICK = 24
GPS_FEED_HZ = 50.0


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
    sim: str = "model"  #: "model" (ppg_sitl.sim) or "fake" (kinematic stand-in)
    start_agl_m: float = 150.0  #: start height above home ground, in trimmed glide
    signing_key: bytes | None = None  #: MAVLink 2 signing key (32 bytes)
    signing_allow_unsigned: bool = False  #: with a key, still accept unsigned packets
    params: dict = field(default_factory=dict)  #: parameter values set at start (name -> value)

    @property
    def sysid(self) -> int:
        return self.instance + 1


def load_autopilot(spec: str | None, process):
    """``None``: nothing; ``"bundled"``: the project's autopilot if installed; ``module:factory``."""
    if not spec:
        return None
    import importlib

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
    modname, _, attr = spec.partition(":")
    return getattr(importlib.import_module(modname), attr or "create_autopilot")(process)


class VehicleProcess:
    def __init__(self, cfg: SitlConfig, vehicle=None, sim=None):
        from .vehicle import load_vehicle

        self.cfg = cfg
        self.vehicle = vehicle if vehicle is not None else load_vehicle(cfg.vehicle)
        self.sysid = cfg.sysid
        self.compid = M.MAV_COMP_ID_AUTOPILOT1
        self.mav_type = cfg.mav_type
        if sim is None:
            if cfg.sim == "fake":
                from .mavlink.fakesim import FakeSimulation

                sim = FakeSimulation(self.vehicle, home=tuple(cfg.home), seed=cfg.seed,
                                     ground_depth_m=cfg.start_agl_m)
            else:
                from .sim import Simulation

                sim = Simulation(self.vehicle, home=tuple(cfg.home), start_agl_m=cfg.start_agl_m,
                                 seed=cfg.seed)
        self.sim = sim
        self.dt = float(sim.dt)
        self.k = 0  #: process steps (the process clock is k * dt)
        self.t = 0.0
        self.home = tuple(float(x) for x in cfg.home[:3])  #: reported home (DO_SET_HOME moves it)
        self.origin = tuple(sim.home) if hasattr(sim, "home") else tuple(cfg.home)
        self.codec = new_codec(self.sysid, self.compid)
        self.epoch0 = time.time()
        self.running = True
        self.stopped_reason = ""
        self.armed = False

        # counters
        self.counts = {"other_system": 0, "bad_packets": 0, "received": 0, "rejected_inputs": 0,
                       "deadline_misses": 0, "late_max_ms": 0.0, "steps": 0, "sent": 0, "slips": 0}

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
        self.gcs_link = GcsLink(on_change=self._gcs_link_change)
        self._reply_ep: UdpEndpoint | None = None
        self.missions = MissionStore()
        self.mission_proto = MissionProtocol(self.missions, self.reply, self.sysid)
        self.commands = CommandDispatcher(self.reply)
        self._text_id = 0
        self.inbox: deque = deque(maxlen=2000)

        # sensors
        # the GPS model buffers truth for its latency and decides when a fix is due;
        # it is fed at GPS_FEED_HZ (truth is costly) and returns a fix when one is due
        self._gps_every = max(1, int(round(1.0 / (GPS_FEED_HZ * self.dt))))
        self.imu_sample = None
        self.gps_sample = None
        self._truth = None
        self._last_status = sim.status
        self._command = ActuatorCommand()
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
                raise ValueError(f"parameter {name} = {value:g}: {why}")
        self.param_proto = ParamProtocol(self.params, self.reply, self._param_note, broadcast=self.send)
        self._register_commands()
        if ap is not None:
            if hasattr(ap, "attach"):
                ap.attach(self)
            if hasattr(ap, "handle_command"):
                self.commands.fallback = ap.handle_command
            rate = float(getattr(ap, "control_rate_hz", 50.0))
            self._ctrl_every = max(1, int(round(1.0 / (rate * self.dt))))
        else:
            self._ctrl_every = 0

    # ------------------------------------------------------------------ output
    def timestamp_us(self) -> int:
        return int(round((self.epoch0 + self.t) * 1e6))

    def _emit(self, msg, endpoints) -> None:
        # Sequence numbers count per link: a reply on one link must not show as a lost
        # packet on the others.  Links whose counters agree share one packed buffer.
        codec = self.codec
        buf = None
        for ep in endpoints:
            if buf is None or codec.seq != ep.tx_seq:
                codec.seq = ep.tx_seq
                buf = msg.pack(codec)
            ep.send(buf)
            ep.tx_seq = (ep.tx_seq + 1) & 0xFF
        if buf is None:
            buf = msg.pack(codec)
        self.counts["sent"] += 1
        if self.tlog is not None:
            self.tlog.write(self.timestamp_us(), buf)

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
        if hasattr(self.sim.sensors, "gps_rate_hz"):
            self.sim.sensors.gps_rate_hz = float(hz)
        self._gps_every = max(1, int(round(1.0 / (max(GPS_FEED_HZ, 2 * hz) * self.dt))))

    # ---------------------------------------------------------------- commands
    def _register_commands(self) -> None:
        c = self.commands
        c.register(M.MAV_CMD_REQUEST_MESSAGE, self._cmd_request_message)
        c.register(M.MAV_CMD_SET_MESSAGE_INTERVAL, self._cmd_set_interval)
        c.register(M.MAV_CMD_GET_MESSAGE_INTERVAL, self._cmd_get_interval)
        c.register(M.MAV_CMD_GET_HOME_POSITION, self._cmd_get_home)
        c.register(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, self._cmd_capabilities)
        c.register(M.MAV_CMD_DO_SET_HOME, self._cmd_set_home)
        c.register(M.MAV_CMD_DO_SET_MODE, self.modes.cmd_do_set_mode)
        c.register(M.MAV_CMD_DO_SET_STANDARD_MODE, self.modes.cmd_do_set_standard_mode)

    def _cmd_request_message(self, cmd):
        mid = cmd.p(1)
        if not math.isfinite(mid):
            return M.MAV_RESULT_DENIED
        mid = int(mid)
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._after_ack = self._autopilot_version
        elif mid == M.MAVLINK_MSG_ID_AVAILABLE_MODES:
            idx = cmd.p(2)
            idx = int(idx) if math.isfinite(idx) else -1
            msgs = self.modes.available_modes(idx)
            if not msgs:
                return M.MAV_RESULT_DENIED
            self._after_ack = lambda: [self.reply(m) for m in msgs]
        elif self.streams.supported(mid) or mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            self._after_ack = lambda: self._send_stream(mid)
        else:
            return M.MAV_RESULT_UNSUPPORTED
        return M.MAV_RESULT_ACCEPTED

    def _cmd_set_interval(self, cmd):
        mid, iv = cmd.p(1), cmd.p(2)
        if not (math.isfinite(mid) and math.isfinite(iv)):
            return M.MAV_RESULT_DENIED
        return M.MAV_RESULT_ACCEPTED if self.streams.set_interval_us(int(mid), iv, self.t) else M.MAV_RESULT_DENIED

    def _cmd_get_interval(self, cmd):
        mid = int(cmd.p(1)) if math.isfinite(cmd.p(1)) else -1
        self._after_ack = lambda: self.reply(M.MAVLink_message_interval_message(mid, self.streams.interval_us(mid)))
        return M.MAV_RESULT_ACCEPTED

    def _cmd_get_home(self, cmd):
        self._after_ack = lambda: self._send_stream(M.MAVLINK_MSG_ID_HOME_POSITION)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_capabilities(self, cmd):
        self._after_ack = self._autopilot_version
        return M.MAV_RESULT_ACCEPTED

    def _cmd_set_home(self, cmd):
        if cmd.p(1) == 1:
            from .geo import ned_to_geodetic

            tr = self.truth()
            self.home = ned_to_geodetic(self.origin[0], self.origin[1], self.origin[2], tr.pos_ned)
        else:
            lat, lon, alt = cmd.p(5), cmd.p(6), cmd.p(7)
            if not (all(math.isfinite(v) for v in (lat, lon, alt)) and -90 <= lat <= 90
                    and -180 <= lon <= 180 and (lat, lon) != (0, 0)):
                return M.MAV_RESULT_DENIED
            self.home = (float(lat), float(lon), float(alt))
        self.event(f"Home set to {self.home[0]:.7f}, {self.home[1]:.7f}, {self.home[2]:.1f} m")
        self.send(self._msg(M.MAVLINK_MSG_ID_HOME_POSITION))
        return M.MAV_RESULT_ACCEPTED

    def _autopilot_version(self):
        uid = 0x5050470000000000 | self.sysid
        self.reply(M.MAVLink_autopilot_version_message(
            CAPABILITIES, (0 << 24) | (1 << 16) | (0 << 8) | 255, 0, 0, 0,
            [0] * 8, [0] * 8, [0] * 8, 0, 0, uid))

    # ---------------------------------------------------------------- receive
    _TARGETED = {"target_system"}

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
            self.tlog.write(self.timestamp_us(), bytes(msg.get_msgbuf()))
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
        self._after_ack = None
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
            if self._after_ack is not None:
                self._after_ack()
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
            self._ftp_nak(msg)
        elif typ == "HEARTBEAT":
            self.gcs_link.heartbeat(t, msg)
        elif typ == "SET_MODE":
            self.modes.set_mode_message(msg)
        elif typ == "SETUP_SIGNING":
            self.event(self.signing.setup_signing(msg), M.MAV_SEVERITY_NOTICE)
        self.counts["rejected_inputs"] = self.mixer.rejected

    def _ftp_nak(self, msg) -> None:
        p = bytes(msg.payload)
        if len(p) < 12:
            return
        seq = p[0] | (p[1] << 8)
        session, opcode = p[2], p[3]
        if opcode in (128, 129):
            return  # an ACK/NAK, not a request
        err = 10 if opcode in (4, 6, 7) else 7  # FileNotFound for open/create, else UnknownCommand
        out = bytearray(251)
        nseq = (seq + 1) & 0xFFFF
        out[0], out[1], out[2], out[3], out[4], out[5] = nseq & 0xFF, nseq >> 8, session, 129, 1, opcode
        out[12] = err
        self.reply(M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                            list(out)))

    # ---------------------------------------------------------------- state
    def truth(self):
        if self._truth is None:
            self._truth = self.sim.truth()
        return self._truth

    @property
    def failed(self) -> bool:
        return bool(self.stopped_reason)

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
        if self.stopped_reason:
            return
        self.stopped_reason = reason
        log.error("t=%.2f %s; vehicle stopped", self.t, reason)
        self.event(reason + "; vehicle stopped", M.MAV_SEVERITY_EMERGENCY)
        self._next_fail_text = self.t + 5.0

    # ---------------------------------------------------------------- telemetry
    def _send_stream(self, mid: int) -> None:
        m = self._msg(mid)
        if m is not None:
            self.send(m)

    def _msg(self, mid: int):  # noqa: C901 - one encoder per message
        t = self.t
        tb = int(t * 1000) & 0xFFFFFFFF
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self._armed() else 0)
            if self.failed:
                status = M.MAV_STATE_EMERGENCY
            elif self.sim.status == "landed":
                status = M.MAV_STATE_STANDBY
            elif self.mixer._active == "trim" and (self.mixer.rc_cmd is not None or self.mixer.ext_cmd is not None):
                status = M.MAV_STATE_CRITICAL  # failsafe
            elif self.gcs_link.failsafe:
                status = M.MAV_STATE_CRITICAL
            else:
                status = M.MAV_STATE_ACTIVE
            cm = self.modes.current_custom_mode
            return M.MAVLink_heartbeat_message(self.mav_type, M.MAV_AUTOPILOT_GENERIC, base, cm, status, 3)
        if mid == M.MAVLINK_MSG_ID_CURRENT_MODE:
            return self.modes.current_mode_msg()
        if mid == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return M.MAVLink_system_time_message(self.timestamp_us(), tb)
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            h = self.home
            return M.MAVLink_home_position_message(int(round(h[0] * 1e7)), int(round(h[1] * 1e7)),
                                                   int(round(h[2] * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                                   0.0, 0.0, 0.0, int(t * 1e6))
        if mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            landed = M.MAV_LANDED_STATE_ON_GROUND if self.sim.status != "flying" else M.MAV_LANDED_STATE_IN_AIR
            return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            return self._sys_status()
        if mid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            return self._battery_status()
        if mid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.mission_proto.current_msg()
        if mid == M.MAVLINK_MSG_ID_RC_CHANNELS:
            pwm = [p if p else 0 for p in self.mixer.rc_pwm]
            seen = self.mixer.rc_cmd is not None
            rssi = 255 if self.mixer.rc_active else (0 if seen else 255)
            return M.MAVLink_rc_channels_message(tb, 8 if seen else 0, *pwm[:18], rssi)
        if mid == M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            cmd = self._command
            vals = [0] * 16
            for i, s in enumerate(self.mixer.cfg.servo):
                if s.function == FUNC_BRAKE_LEFT:
                    vals[i] = s.pwm(cmd.brake_left)
                elif s.function == FUNC_BRAKE_RIGHT:
                    vals[i] = s.pwm(cmd.brake_right)
                elif s.function == FUNC_THROTTLE:
                    vals[i] = s.pwm(cmd.throttle)
            return M.MAVLink_servo_output_raw_message(int(t * 1e6) & 0xFFFFFFFF, 0, *vals)
        if mid == M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT:
            nav = getattr(self.autopilot, "nav_controller_output", None)
            return nav() if callable(nav) else None
        if self.failed:
            return None  # no state telemetry from a stopped vehicle (never NaN)
        tr = self.truth()
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            e, w = tr.euler_p, tr.omega_p
            return M.MAVLink_attitude_message(tb, e[0], e[1], e[2], w[0], w[1], w[2])
        if mid == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q, w = tr.q_p, tr.omega_p
            return M.MAVLink_attitude_quaternion_message(tb, q[0], q[1], q[2], q[3], w[0], w[1], w[2])
        if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = self._geo(tr)
            v = tr.vel_ned
            hdg = int(round(math.degrees(tr.euler_p[2]) % 360.0 * 100)) % 36000
            return M.MAVLink_global_position_int_message(
                tb, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                int(round((alt - self.home[2]) * 1000)), _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100), hdg)
        if mid == M.MAVLINK_MSG_ID_VFR_HUD:
            v = tr.vel_ned
            thr = int(round(100 * self.sim.actuators.motor.throttle))
            return M.MAVLink_vfr_hud_message(tr.airspeed_m_s, math.hypot(v[0], v[1]),
                                             int(math.degrees(tr.euler_p[2]) % 360.0) % 360, thr,
                                             tr.alt_msl_m, -v[2])
        if mid == M.MAVLINK_MSG_ID_HIGHRES_IMU:
            s = self.imu_sample = self.sim.sensors.imu(tr)
            a, g, mg = s.accel, s.gyro, s.mag
            return M.MAVLink_highres_imu_message(int(s.time_usec), a[0], a[1], a[2], g[0], g[1], g[2],
                                                 mg[0], mg[1], mg[2], s.abs_pressure_hPa, s.diff_pressure_hPa,
                                                 s.pressure_alt_m, s.temperature_C, 0x1FFF, 0)
        if mid == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            g = self.gps_sample
            if g is None or not self._gps_ok():
                fix = M.GPS_FIX_TYPE_NO_FIX if self._gps_ok() else M.GPS_FIX_TYPE_NO_GPS
                return M.MAVLink_gps_raw_int_message(int(t * 1e6), fix, 0, 0, 0,
                                                     65535, 65535, 65535, 65535, 0)
            vel = g.ground_speed_m_s
            return M.MAVLink_gps_raw_int_message(
                int(g.time_usec), int(g.fix_type), int(round(g.lat_deg * 1e7)), int(round(g.lon_deg * 1e7)),
                int(round(g.alt_msl_m * 1000)), _u16(g.eph_m * 100), _u16(g.epv_m * 100), _u16(vel * 100),
                _u16((g.course_deg % 360.0) * 100) if vel > 0.1 else 65535, int(g.satellites),
                0, int(g.eph_m * 1000), int(g.epv_m * 1000), 200, 0, 0)
        if mid == M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
            lat, lon, alt = self._geo(tr)
            q, w, v, f = tr.q_p, tr.omega_p, tr.vel_ned, tr.specific_force_p
            mg = 1000.0 / 9.80665
            return M.MAVLink_hil_state_quaternion_message(
                int(t * 1e6), [q[0], q[1], q[2], q[3]], w[0], w[1], w[2], int(round(lat * 1e7)),
                int(round(lon * 1e7)), int(round(alt * 1000)), _i16(v[0] * 100), _i16(v[1] * 100),
                _i16(v[2] * 100), _u16(tr.airspeed_m_s * 100), _u16(tr.airspeed_m_s * 100),
                _i16(f[0] * mg), _i16(f[1] * mg), _i16(f[2] * mg))
        return None

    def _armed(self) -> bool:
        if self.autopilot is not None and hasattr(self.autopilot, "armed"):
            return bool(self.autopilot.armed)
        return self.armed

    def _gps_ok(self) -> bool:
        return bool(self.sim.sensors.gps_enabled)

    def _geo(self, tr):
        from .geo import ned_to_geodetic

        o = self.origin
        return ned_to_geodetic(o[0], o[1], o[2], tr.pos_ned)

    def _sys_status(self):
        S = M
        present = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL | S.MAV_SYS_STATUS_SENSOR_3D_MAG
                   | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | S.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
                   | S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                   | S.MAV_SYS_STATUS_SENSOR_RC_RECEIVER | S.MAV_SYS_STATUS_SENSOR_BATTERY
                   | S.MAV_SYS_STATUS_SENSOR_PROPULSION | S.MAV_SYS_STATUS_PREARM_CHECK)
        enabled = present
        if self.mixer.rc_cmd is None:
            enabled &= ~S.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        health = present
        act = self.sim.actuators
        if not self._gps_ok() or self.gps_sample is None or self.gps_sample.fix_type < 3:
            health &= ~S.MAV_SYS_STATUS_SENSOR_GPS
        if act.motor.failed:
            health &= ~(S.MAV_SYS_STATUS_SENSOR_PROPULSION | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
        if act.left.stuck or act.right.stuck or act.left.broken or act.right.broken:
            health &= ~S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        if act.battery.failed:
            health &= ~S.MAV_SYS_STATUS_SENSOR_BATTERY
        if self.mixer.rc_cmd is not None and not self.mixer.rc_active:
            health &= ~S.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        if self.failed or health != present:
            health &= ~S.MAV_SYS_STATUS_PREARM_CHECK
        health |= S.MAV_SYS_STATUS_GEOFENCE  # no fence, never breached: MAVProxy says "fence breach" when clear
        b = act.battery
        volt = _u16(_fin(b.voltage_V) * 1000)
        cur = _i16(_fin(b.current_A) * 100)
        rem = int(round(100 * _fin(b.remaining)))
        load = 0
        return M.MAVLink_sys_status_message(present, enabled, health, load, volt, cur, max(-1, min(100, rem)),
                                            0, 0, 0, 0, 0, 0)

    def _battery_status(self):
        b = self.sim.actuators.battery
        cells = self.vehicle.battery.cells
        v = _fin(b.voltage_V)
        cell_mv = min(65534, int(round(v / cells * 1000)))
        volts = [cell_mv if i < cells else 65535 for i in range(10)]
        ext = [cell_mv if 10 + i < cells else 0 for i in range(4)]
        if cells > 14:  # cannot list them: total in the first cell
            volts = [min(65534, int(v * 1000))] + [65535] * 9
            ext = [0] * 4
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, volts,
            _i16(_fin(b.current_A) * 100), int(_fin(b.consumed_mAh)), -1,
            max(0, min(100, int(round(100 * _fin(b.remaining))))), 0,
            M.MAV_BATTERY_CHARGE_STATE_FAILED if b.failed else M.MAV_BATTERY_CHARGE_STATE_OK, ext, 0,
            0)

    def _truth_ok(self) -> bool:
        tr = self.truth()
        return bool(np.all(np.isfinite(tr.pos_ned)) and np.all(np.isfinite(tr.vel_ned))
                    and np.all(np.isfinite(tr.q_p)) and np.all(np.isfinite(tr.omega_p))
                    and math.isfinite(tr.airspeed_m_s) and math.isfinite(tr.alt_msl_m))

    def _telemetry(self) -> None:
        due = self.streams.due(self.t)
        if not due:
            return
        if not self.failed and not self._truth_ok():
            self._fail("Simulation state is not finite")
        for mid in due:
            try:
                m = self._msg(mid)
            except (ValueError, OverflowError, TypeError) as exc:
                log.debug("encoding %d failed: %s", mid, exc)
                continue
            if m is not None:
                self.send(m)
        if self.failed and self.t >= self._next_fail_text:
            self._next_fail_text = self.t + 5.0
            self.event(self.stopped_reason + "; vehicle stopped", M.MAV_SEVERITY_EMERGENCY)

    # ---------------------------------------------------------------- stepping
    def _choose_command(self) -> ActuatorCommand:
        t = self.t
        ap = self.autopilot
        if ap is not None and self._ctrl_every and self.k % self._ctrl_every == 0:
            imu = self.sim.sensors.imu(self.truth())
            self.imu_sample = imu
            inbox = list(self.inbox)
            self.inbox.clear()
            cmd = ap.update(t, imu, self.gps_sample, inbox)
            if cmd is not None:
                self._ap_cmd = cmd
                return cmd
        if ap is not None and getattr(self, "_ap_cmd", None) is not None:
            return self._ap_cmd
        return self.mixer.command(t)

    def step(self) -> None:
        """One process step: command, physics, sensors, telemetry."""
        if not self.failed:
            cmd = self._choose_command()
            if cmd is not self._command:
                try:
                    self.sim.actuators.command(cmd.brake_left, cmd.brake_right, cmd.throttle)
                    self._command = cmd
                except ValueError:
                    self.counts["rejected_inputs"] += 1
            self.sim.step()
            self._truth = None
            self._check_status()
        self.k += 1
        self.t = self.k * self.dt
        if self.failed:
            self._telemetry()
            return
        if self.k % self._gps_every == 0:
            try:
                g = self.sim.sensors.gps(self.truth())
            except Exception as exc:  # noqa: BLE001
                log.debug("gps sample failed: %s", exc)
                g = None
            if g is not None:
                self.gps_sample = g
        if self._truth_csv is not None:
            self._write_truth()
        if self.t + 1e-9 >= self.streams._earliest:
            self._telemetry()
        if self.k & 3 == 0:
            self.mission_proto.poll(self.mixer.wall if self.mixer.wall is not None else time.monotonic())
            if self.param_proto.pending:
                self.param_proto.pump(20)
            if self.k & 63 == 0:
                self.gcs_link.poll(self.t)
                self.modes.poll()

    def _write_truth(self) -> None:
        tr = self.truth()
        row = [f"{tr.t:.4f}"]
        for name in TRUTH_COLUMNS[1:]:
            v = getattr(tr, name.rsplit("_", 1)[0], None) if name[-2:] in ("_0", "_1", "_2", "_3") else getattr(tr, name)
            if name[-2:] in ("_0", "_1", "_2", "_3"):
                v = v[int(name[-1])]
            row.append(f"{float(v):.6g}")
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
        try:
            self.gps_sample = self.sim.sensors.gps(self.truth()) or self.gps_sample
        except Exception:  # noqa: BLE001
            pass
        self._telemetry()
        import gc

        gc.collect()
        gc.freeze()  # nothing allocated so far is ever collected: shorter GC pauses
        wall0 = perf()
        late_hist = [0, 0]  # on time, late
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
                        late_hist[1] += 1
                        self.counts["deadline_misses"] += 1
                        self.counts["late_max_ms"] = max(self.counts["late_max_ms"], late * 1000)
                        if late > 1.0:
                            self.counts["slips"] += 1
                            wall0 = now - self.k * period
                            self.event(f"Real-time clock slipped {late:.1f} s: re-anchored", M.MAV_SEVERITY_WARNING)
                    else:
                        late_hist[0] += 1
                if self.k % io_every == 0:
                    self.poll_inputs()
                self.step()
                if self.tlog is not None and (realtime or self.k % 400 == 0):
                    self.tlog.maybe_flush(mono())  # twice a wall second, whatever the speed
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
        n = self.counts["deadline_misses"]
        if n > self._misses_reported and self.t - self._last_miss_report >= 10.0:
            self.event(f"Real-time: {n - self._misses_reported} steps >2 ms late "
                       f"(worst {self.counts['late_max_ms']:.1f} ms)", M.MAV_SEVERITY_WARNING)
            self._misses_reported = n
            self._last_miss_report = self.t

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


def _log_base(logdir: Path, instance: int) -> str:
    """``ppg-sitl-YYYYmmdd-HHMMSS-iN``, with a -2, -3... suffix rather than overwrite a log."""
    base = f"ppg-sitl-{time.strftime('%Y%m%d-%H%M%S')}-i{instance}"
    name, n = base, 1
    while (logdir / f"{name}.tlog").exists() or (logdir / f"{name}-truth.csv").exists():
        n += 1
        name = f"{base}-{n}"
    return name


def _fin(x) -> float:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return 0.0
    return x if math.isfinite(x) else 0.0


def _i16(x: float) -> int:
    x = _fin(x)
    return int(max(-32767, min(32767, round(x))))


def _u16(x: float) -> int:
    x = _fin(x)
    return int(max(0, min(65534, round(x))))
