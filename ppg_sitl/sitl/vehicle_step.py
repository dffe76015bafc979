"""One process step, and which actuator command wins.

Each :meth:`VehicleStep.step`:

1. command arbitration (:meth:`VehicleStep.choose_command`): at its control rate the
   autopilot slot is called with the latest sensor samples and the messages received since
   its last call; its latest command holds between calls.  Without a command from it (no
   autopilot, or it returned None: MANUAL) the input mixer decides (RC override / joystick,
   an external autopilot's servo or HIL outputs, else the trim);
2. the simulation steps (not once the vehicle has stopped: it left the model's domain);
3. the sensors are sampled at their rates (:mod:`ppg_sitl.sitl.sensing`) and the truth CSV row
   written;
4. the telemetry that is due goes out (no message, encoder or log error stops the vehicle);
5. every 4th step the protocols' timers run (mission re-requests and timeouts, the parameter
   list, the GCS-link failsafe, the modes) whatever the vehicle's state: a landed or stopped
   vehicle goes on answering every protocol.
"""

from __future__ import annotations

import logging
import math
import time

from ppg_sitl.sitl.contracts import has
from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.inputs import ActuatorCommand

log = logging.getLogger("ppg_sitl.sitl.process")

FAIL_TEXT_EVERY_S = 5.0  #: a stopped vehicle repeats why, this often


class VehicleStep:
    """The step of one :class:`~ppg_sitl.sitl.process.VehicleProcess` and its arbitration state."""

    def __init__(self, process):
        self.p = process
        self.applied_command = ActuatorCommand()  #: what the actuators were last told
        self.ap_cmd: ActuatorCommand | None = None  #: the autopilot's latest command
        self.failed = False  #: the vehicle stopped (left the model's domain); see stopped_reason
        self.stopped_reason = ""
        self._next_fail_text = 0.0
        self._last_status = process.sim.status
        self.ctrl_every = 0  #: steps between autopilot calls (0: no autopilot)

    def plug_autopilot(self, ap) -> None:
        """Call ``ap`` (the process's autopilot slot, or None) at its control rate."""
        if ap is None:
            self.ctrl_every = 0
            return
        rate = float(ap.control_rate_hz) if has(ap, "control_rate_hz") else 50.0
        self.ctrl_every = max(1, int(round(1.0 / (rate * self.p.dt))))

    # ---------------------------------------------------------------- arbitration
    def choose_command(self) -> ActuatorCommand:
        p = self.p
        t = p.t
        ap = p.autopilot
        if ap is not None and self.ctrl_every and p.k % self.ctrl_every == 0:
            sensing = p.sensing
            imu = sensing.latest_imu(p.truth)
            inbox = list(p.inbox)
            p.inbox.clear()
            cmd = ap.update(t, imu, sensing.gps, inbox)
            self.ap_cmd = cmd  # None: the autopilot passes the RC / servo inputs through (MANUAL)
            if cmd is not None:
                return cmd
        if self.ap_cmd is not None:
            return self.ap_cmd
        return p.mixer.command(t)

    def imu_wanted(self, k: int) -> bool:
        """Will the IMU sample of tick ``k`` be read before the next tick: an autopilot control step
        or a due HIGHRES_IMU / HIL_SENSOR in steps k .. k + imu_every - 1?"""
        p = self.p
        n = p.sensing.imu_every
        if self.ctrl_every and (-k) % self.ctrl_every < n:
            return True
        nd = p.streams.next_due
        due = min(nd.get(M.MAVLINK_MSG_ID_HIGHRES_IMU, math.inf), nd.get(M.MAVLINK_MSG_ID_HIL_SENSOR, math.inf))
        return due < (k + n - 0.5) * p.dt

    # ---------------------------------------------------------------- the step
    def start(self) -> None:
        """The samples at the start (before the first step)."""
        p = self.p
        if not p.sensing.started:
            p.sensing.tick(p.k, p.truth, self.imu_wanted)

    def step(self) -> None:
        """One process step: command, physics, sensors, telemetry, protocol timers."""
        p = self.p
        sensing = p.sensing
        if not sensing.started:
            self.start()
        k = p.k
        if not self.failed:
            # between the autopilot's calls its latest command holds (the fast path of
            # choose_command, without the call)
            every = self.ctrl_every
            if every and k % every and self.ap_cmd is not None and p.autopilot is not None:
                cmd = self.ap_cmd
            else:
                cmd = self.choose_command()
            if cmd is not self.applied_command:
                try:
                    p.sim.actuators.command(cmd.brake_left, cmd.brake_right, cmd.throttle)
                    self.applied_command = cmd
                except ValueError:
                    p.counts["rejected_inputs"] += 1
            sim = p.sim
            sim.step()
            p._truth = None
            if sim.status != self._last_status:
                self._check_status()
        p.k = k = k + 1
        p.t = t = k * p.dt
        if not self.failed:  # a stopped vehicle has no state to sense or log; it still talks
            if k % sensing.gps_every == 0 or k % sensing.imu_every == 0:
                sensing.tick(k, p.truth, self.imu_wanted)
            if p.logs.truth_logging:
                p.logs.truth(p.truth(), getattr(p.sim, "sensors", None))
        if t + 1e-9 >= p.streams._earliest:
            self.telemetry()
        if k & 3 == 0:
            self.services()

    def _check_status(self) -> None:
        p = self.p
        st = p.sim.status
        if st == self._last_status:
            return
        self._last_status = st
        if st == "landed":
            td = p.sim.touchdown or {}
            p.event(f"Touchdown: vertical {td.get('vertical_m_s', float('nan')):.2f} m/s, "
                    f"horizontal {td.get('horizontal_m_s', float('nan')):.2f} m/s", M.MAV_SEVERITY_NOTICE)
        elif st == "failed":
            self.fail(f"Simulation failed: {p.sim.status_text or 'left the model domain'}")

    def fail(self, reason: str) -> None:
        """Stop the vehicle (no more physics or sensing; the links and protocols go on)."""
        if self.failed:
            return
        p = self.p
        self.stopped_reason = reason
        self.failed = True
        log.error("t=%.2f %s; vehicle stopped", p.t, reason)
        p.event(reason + "; vehicle stopped", M.MAV_SEVERITY_EMERGENCY)
        self._next_fail_text = p.t + FAIL_TEXT_EVERY_S

    # ---------------------------------------------------------------- telemetry
    def _truth_ok(self) -> bool:
        """Every reported quantity is finite (one sum: a NaN or an infinity anywhere spoils it)."""
        tr = self.p.truth()
        total = (float(tr.pos_ned.sum()) + float(tr.vel_ned.sum()) + float(tr.q_p.sum())
                 + float(tr.omega_p.sum()) + tr.airspeed_m_s + tr.alt_msl_m)
        return math.isfinite(total)

    def telemetry(self) -> None:
        """Send the telemetry that is due now."""
        p = self.p
        due = p.streams.due(p.t)
        if not due:
            return
        if not self.failed and not self._truth_ok():
            self.fail("Simulation state is not finite")
        encode = p.telemetry.encode
        for mid in due:
            try:
                m = encode(mid)
                if m is not None:
                    p.send(m)
            except Exception as exc:  # noqa: BLE001 - no message may stop the vehicle (encode or pack)
                self.service_error(f"telemetry {mid}", exc)
        if self.failed and p.t >= self._next_fail_text:
            self._next_fail_text = p.t + FAIL_TEXT_EVERY_S
            p.event(self.stopped_reason + "; vehicle stopped", M.MAV_SEVERITY_EMERGENCY)

    def service_error(self, what: str, exc: Exception) -> None:
        """Count an exception in a periodic job (telemetry, protocol timers); the step goes on."""
        p = self.p
        n = p.counts["service_errors"] = p.counts["service_errors"] + 1
        (log.warning if n <= 5 else log.debug)("t=%.2f %s raised %s: %s", p.t, what, type(exc).__name__, exc)

    # ---------------------------------------------------------------- protocol timers
    def services(self) -> None:
        """The protocols' timers (every 4th step), whatever the vehicle's state."""
        p = self.p
        try:
            p.mission_proto.poll(time.monotonic())  # protocol timeouts run on the wall clock
        except Exception as exc:  # noqa: BLE001
            self.service_error("mission protocol", exc)
        if p.param_proto.pending:
            try:
                p.param_proto.pump(20)
            except Exception as exc:  # noqa: BLE001
                self.service_error("parameter protocol", exc)
        if p.k & 63 == 0:
            try:
                p.gcs_link.poll(p.t)
                p.modes.poll()
            except Exception as exc:  # noqa: BLE001
                self.service_error("link / modes", exc)
