"""The process clock: the run loop, its wall-clock deadlines and the speed-up.

The loop advances the vehicle in physics steps of ``dt``.  In real time
(``speedup`` finite) step k has the absolute wall-clock deadline
``t0 + k dt / speedup``: the loop sleeps to it (the last 50 us spinning), a
step more than LATE_S late counts as a deadline miss, and the loop catches
up without drift; a slip of more than a second re-anchors t0 and says so.
With ``speedup = inf`` it runs lock-step as fast as it can (receiving every
4th step), and every timestamp the vehicle sends is simulated time.  SIGINT
and SIGTERM end the loop after the step in progress; ``duration_s`` ends it
at that simulated time.

While the process is paused (parameter SIM_PAUSE = 1, ``run --start-paused``) the loop does no
step: it receives and serves what came as it comes (waiting up to PAUSE_POLL_S of wall time on
the links' sockets; parameters, missions, commands: the protocols' timers run too) and once a wall second it sends a HEARTBEAT, so the
simulated clock stays where it is (SYSTEM_TIME, time_boot_ms, time_usec do not move) until
SIM_PAUSE is set to 0.  SIM_PAUSE_AT = T holds it when it reaches simulated time T (a script runs
the clock to T: SIM_PAUSE_AT T, SIM_PAUSE 0, then waits for PARAM_VALUE SIM_PAUSE 1).  The first step after the release is the step the clock stood at; in real
time its deadline is re-anchored to the release.
"""

from __future__ import annotations

import gc
import logging
import math
import select
import signal
import time

from ppg_sitl.sitl.mavlink.dialect import mavlink as M

log = logging.getLogger("ppg_sitl.sitl.process")

LATE_S = 0.002  #: a step later than this past its deadline is a deadline miss
REPORT_EVERY_S = 10.0  #: deadline misses are reported at most this often (simulated s)
PAUSE_POLL_S = 0.005  #: while paused: the receive / protocol-timer period (wall)
PAUSE_HEARTBEAT_S = 1.0  #: while paused: a HEARTBEAT this often (wall)


class RunLoop:
    """Runs one :class:`~ppg_sitl.sitl.process.VehicleProcess` (``step()``, ``poll_inputs()``,
    ``counts``, ``event``, ``logs``) on the wall clock."""

    def __init__(self, process, speedup: float, duration_s: float | None):
        self.p = process
        self.speedup = speedup
        self.duration_s = duration_s
        self._last_miss_report = 0.0
        self._misses_reported = 0

    def run(self) -> int:
        """Run until stopped (signal, duration); returns an exit code."""
        p = self.p
        stop = {"flag": False}

        def _sig(signum, frame):
            stop["flag"] = True

        old = {}
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                old[s] = signal.signal(s, _sig)
            except ValueError:  # not the main thread
                pass
        speed = self.speedup
        realtime = math.isfinite(speed)
        dt = p.dt
        period = dt / speed if realtime else 0.0
        io_every = 1 if realtime else 4
        end_k = int(round(self.duration_s / dt)) if self.duration_s is not None else None
        perf = time.perf_counter
        mono = time.monotonic
        sleep = time.sleep
        counts = p.counts
        logs = p.logs
        # t = 0: the first samples and telemetry (this also compiles what the first calls compile),
        # then start the wall clock
        p.event(f"ppg-sitl {p.vehicle.name[:12]} id {p.sysid} x{'max' if not realtime else f'{speed:g}'}"
                f" {1 / dt:.0f} Hz")
        p.start()
        gc.freeze()  # nothing allocated so far is ever collected: shorter GC pauses (no collect()
        # first: it finds ~nothing after the start and cost 50-100 ms before the first request)
        wall0 = perf()
        try:
            while not stop["flag"]:
                if p.t + 1e-9 >= p.pause_at:
                    p.reach_pause_at()
                if p.paused:
                    self._paused(stop)
                    wall0 = perf() - p.k * period  # released: deadlines from now on
                    continue
                if end_k is not None and p.k >= end_k:
                    break
                if realtime:
                    deadline = wall0 + p.k * period
                    now = perf()
                    if deadline - now > 0.0001:
                        sleep(deadline - now - 0.00005)
                        now = perf()
                        while now < deadline:
                            now = perf()
                    late = now - deadline
                    if late > LATE_S:
                        counts["deadline_misses"] += 1
                        counts["late_max_ms"] = max(counts["late_max_ms"], late * 1000)
                        if late > 1.0:
                            counts["slips"] += 1
                            wall0 = now - p.k * period
                            p.event(f"Real-time clock slipped {late:.1f} s: re-anchored", M.MAV_SEVERITY_WARNING)
                if p.k % io_every == 0:
                    p.poll_inputs()
                p.step()
                if logs.tlog is not None and (realtime or p.k % 400 == 0):
                    logs.flush(mono())  # twice a wall second, whatever the speed
                if realtime and p.k % 400 == 0:
                    self._report_misses()
        finally:
            counts["steps"] = p.k
            counts["wall_s"] = perf() - wall0
            for s, h in old.items():
                signal.signal(s, h)
            p.close()
        return 0

    def _paused(self, stop: dict) -> None:
        """Serve the links on the wall clock, without a step, until released (or stopped)."""
        p = self.p
        mono = time.monotonic
        next_hb = 0.0
        while p.paused and not stop["flag"]:
            now = mono()
            if now >= next_hb:
                next_hb = now + PAUSE_HEARTBEAT_S
                p.send_now(M.MAVLINK_MSG_ID_HEARTBEAT)
            p.poll_inputs()
            p.stepper.services()
            if p.logs.tlog is not None:
                p.logs.flush(now)
            if p.paused:
                self._wait_input(PAUSE_POLL_S)

    def _wait_input(self, timeout: float) -> None:
        """Sleep until a datagram arrives on one of the links (or ``timeout``): a request while
        paused (an upload item, a command, SIM_PAUSE) is served at once, not on the next poll."""
        try:
            socks = [ep.sock for ep in self.p.links.endpoints]
            if socks:
                select.select(socks, [], [], timeout)
                return
        except (AttributeError, OSError, ValueError):  # a stand-in's links, a closed socket
            pass
        time.sleep(timeout)

    def _report_misses(self) -> None:
        """Every 10 s: late steps go to the log; more than 1 % late also to the GCS."""
        p = self.p
        if p.t - self._last_miss_report < REPORT_EVERY_S:
            return
        n = p.counts["deadline_misses"]
        new = n - self._misses_reported
        window = max(1, int(round((p.t - self._last_miss_report) / p.dt)))
        self._misses_reported = n
        self._last_miss_report = p.t
        if new == 0:
            return
        text = (f"Real-time: {new} of {window} steps >2 ms late "
                f"(worst so far {p.counts['late_max_ms']:.1f} ms)")
        if new > 0.01 * window:
            p.event(text + ": the machine cannot keep up", M.MAV_SEVERITY_WARNING)
        else:
            log.info("t=%.1f %s", p.t, text)
