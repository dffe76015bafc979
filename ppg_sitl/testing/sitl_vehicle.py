"""Helpers for driving a SITL vehicle subprocess from tests and scripts.

``SitlVehicle`` binds a pymavlink client on a free UDP port first, then starts
``python -m ppg_sitl.sitl.cli_run`` sending to it (and nowhere else: no 14550, no
14540+N), so tests can run in parallel beside a user's ground station.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from ppg_sitl.sitl.child import child_launch  # noqa: E402
from ppg_sitl.sitl.mavlink.dialect import mavlink as M  # noqa: E402
from ppg_sitl.testing.fixture import free_udp_port  # noqa: E402,F401 (re-exported)


class SitlVehicle:
    def __init__(self, *args: str, sim: str | None = None, log_dir: str | None = None,
                 instance: int = 0, cwd: str | None = None, dialect: str = "common"):
        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=255,
                                               source_component=190, dialect=dialect)
        self.sim = sim or "model"
        cmd = [sys.executable, "-m", "ppg_sitl.cli", "run", "--gcs-port", str(self.port), "--api-port", "0",
               "--sim", "ppg_sitl.testing.fakesim:create_sim" if self.sim == "fake" else self.sim, "--instance", str(instance), "--no-autopilot"]
        if log_dir is not None:
            cmd += ["--log-dir", str(log_dir)]
        else:
            cmd += ["--no-tlog"]
        cmd += list(args)
        self.sysid = instance + 1
        launch, env = child_launch(cmd)  # dies with the test process, even a SIGKILLed one
        self.proc = subprocess.Popen(launch, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=cwd,
                                     text=True, env=env)
        self.output = ""

    # -- lifecycle -------------------------------------------------------------
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()

    def stop(self, timeout: float = 10.0) -> str:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        self.output += out or ""
        self.conn.close()
        return self.output

    def alive(self) -> bool:
        return self.proc.poll() is None

    # -- messages ----------------------------------------------------------------
    def recv(self, types=None, timeout: float = 5.0, cond=None):
        """The next message of ``types`` (str or list) from the vehicle satisfying ``cond``."""
        if isinstance(types, str):
            types = [types]
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(type=types, blocking=True, timeout=min(left, 0.5))
            if m is None:
                if not self.alive():
                    return None
                continue
            if m.get_srcSystem() != self.sysid:
                continue
            if cond is None or cond(m):
                return m

    def collect(self, duration: float, types=None) -> list:
        out = []
        deadline = time.monotonic() + duration
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=types, blocking=True, timeout=0.2)
            if m is not None and m.get_srcSystem() == self.sysid:
                out.append(m)
        return out

    def drain(self) -> int:
        """Discard what has queued on the client socket (telemetry backs up while a test is busy
        elsewhere, and a full socket buffer drops the replies a test waits for); returns the count."""
        n = 0
        while self.conn.recv_match(blocking=False) is not None:
            n += 1
        return n

    def wait_heartbeat(self, timeout: float = 60.0):  # a cold numba cache: ~25 s to the first packet
        return self.recv("HEARTBEAT", timeout)

    @property
    def vehicle_address(self):
        """The (host, port) the vehicle sends from (known after its first packet)."""
        clients = getattr(self.conn, "clients", None)
        return next(iter(clients)) if clients else None

    @property
    def mav(self):
        return self.conn.mav

    def command_long(self, command: int, *params: float, target: int | None = None, timeout: float = 5.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.sysid if target is None else target, 1, command, 0, *p)
        return self.recv("COMMAND_ACK", timeout, cond=lambda m: m.command == command)

    def set_param(self, name: str, value: float, timeout: float = 5.0):
        self.mav.param_set_send(self.sysid, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        return self.recv("PARAM_VALUE", timeout, cond=lambda m: m.param_id == name)

    def get_param(self, name: str, timeout: float = 5.0):
        self.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
        m = self.recv("PARAM_VALUE", timeout, cond=lambda m: m.param_id == name)
        return None if m is None else m.param_value

    def set_interval(self, msgid: int, hz: float):
        return self.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / hz if hz > 0 else -1)

    def rc_override(self, *pwm: int):
        vals = list(pwm) + [65535] * (18 - len(pwm))
        self.mav.rc_channels_override_send(self.sysid, 1, *vals)
