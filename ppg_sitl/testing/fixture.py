"""A vehicle with the bundled autopilot for your own pymavlink tests: context manager + pytest fixture.

    from ppg_sitl.testing.fixture import sitl_vehicle

    with sitl_vehicle(speedup=20) as v:          # started, first HEARTBEAT received
        v.upload_mission("missions/box.plan")    # or a list of fly.missionfile.Item
        v.arm()
        v.set_mode("AUTO")
        m = v.wait("MISSION_ITEM_REACHED", timeout=120)

As pytest fixtures (registered through the ``pytest11`` entry point ``ppg_sitl``
once the package is installed; or ``from ppg_sitl.testing.fixture import
ppg_vehicle, ppg_vehicle_factory`` in a test module or conftest.py):

    def test_box(ppg_vehicle):                   # speedup 20, seed 0, autopilot on
        ppg_vehicle.upload_mission("missions/box.plan")
        ...

    def test_windy(ppg_vehicle_factory):
        v = ppg_vehicle_factory(speedup=50, params={"SIM_WIND_SPD": 4})

Each vehicle binds its own free UDP port on 127.0.0.1 (never 14550) and runs
in its own process group, killed when the ``with`` block or the test ends
(also on an exception or Ctrl-C; atexit as a last resort).  ``v.conn`` is a
plain pymavlink ``mavutil`` connection.
"""

from __future__ import annotations

import atexit
import contextlib
import math
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ppg_sitl.sitl.child import child_launch

os.environ.setdefault("MAVLINK20", "1")

#: name -> (main, sub) in PX4's layout, when the bundled autopilot's table cannot be imported
PX4_MODES = {"MANUAL": (1, 0), "LOITER": (4, 3), "HOLD": (4, 3), "AUTO": (4, 4), "MISSION": (4, 4),
             "RTL": (4, 5), "LAND": (4, 6), "GUIDED": (6, 0)}


def mode_main_sub(name: str) -> tuple[int, int]:
    """(main, sub) of a mode name, from the bundled autopilot's MODES when it is installed."""
    try:
        from autopilot import MODES

        for m in MODES:
            if m.name == name.upper():
                return m.main, m.sub
    except ImportError:
        pass
    return PX4_MODES[name.upper()]


def free_udp_port() -> int:
    """A loopback UDP port free at the time of the call."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Vehicle:
    """A started ``ppg-sitl run`` and a pymavlink connection to it (see the module docstring)."""

    def __init__(self, *args: str, speedup: float = 20.0, seed: int = 0, params: dict | None = None,
                 autopilot: bool = True, log_dir: str | None = None, start_timeout: float = 180.0,
                 instance: int = 0):
        from pymavlink import mavutil

        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=255,
                                               source_component=190, dialect="development")
        with contextlib.suppress(OSError):
            self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sysid = instance + 1
        self._id_cache: dict = {}
        self._tmp = None
        if log_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="ppg-vehicle-")
            log_dir = self._tmp.name
        self.log_dir = Path(log_dir)
        cmd = [sys.executable, "-m", "ppg_sitl.cli", "run", "--gcs-port", str(self.port),
               "--api-port", "0", "--instance", str(instance), "--seed", str(int(seed)),
               "--speedup", "max" if not math.isfinite(speedup) else f"{speedup:g}",
               "--log-dir", str(self.log_dir)]
        if not autopilot:
            cmd.append("--no-autopilot")
        for k, v in (params or {}).items():
            cmd += ["--param", f"{str(k).upper()}={float(v):.9g}"]
        cmd += list(args)
        self._log = open(self.log_dir / "vehicle.log", "w")  # noqa: SIM115 - closed in stop()
        launch, env = child_launch(cmd)  # dies with the caller, even a SIGKILLed one
        self.proc = subprocess.Popen(launch, stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True, env=env)
        self._stopped = False
        atexit.register(self.stop)
        try:
            if self.wait("HEARTBEAT", start_timeout) is None:
                raise RuntimeError(f"no HEARTBEAT from the vehicle in {start_timeout:.0f} s "
                                   f"(log: {self.log_dir / 'vehicle.log'})")
        except BaseException:
            self.stop()
            raise

    # -------------------------------------------------------------- lifecycle
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> None:
        if self._stopped:
            return
        self._stopped = True
        with contextlib.suppress(Exception):
            atexit.unregister(self.stop)
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5.0)
        with contextlib.suppress(Exception):
            self.conn.close()
        with contextlib.suppress(Exception):
            self._log.close()
        if self._tmp is not None:
            with contextlib.suppress(Exception):
                self._tmp.cleanup()

    # -------------------------------------------------------------- messages
    @property
    def mav(self):
        return self.conn.mav

    def wait(self, types, timeout: float = 10.0, cond=None):
        """The next message of ``types`` (a name or a list) from the vehicle, or None."""
        if isinstance(types, str):
            types = [types]
        deadline = time.monotonic() + timeout
        hb = 0.0
        while True:
            now = time.monotonic()
            if now >= deadline:
                return None
            if now >= hb and self.conn.target_system:
                hb = now + 1.0
                self.mav.heartbeat_send(6, 8, 0, 0, 4)  # a GCS heartbeat (MAV_TYPE_GCS)
            m = self._recv_of(types, min(0.2, deadline - now))
            if m is None:
                if not self.alive():
                    return None
                continue
            if m.get_srcSystem() != self.sysid:
                continue
            if cond is None or cond(m):
                return m

    def _recv_of(self, types, timeout: float):
        """The next message of ``types`` within ``timeout``, or None.

        Datagrams of other ids are skipped unparsed (their id read from the frame header): at
        ``--speedup max`` the vehicle sends thousands of messages a wall second, more than a
        Python client parses on a loaded machine, and a client that falls behind lets the kernel
        drop what overflows its socket buffer, one-shot messages (STATUSTEXT, MISSION_ITEM_REACHED,
        COMMAND_ACK) among them.  HEARTBEATs are always parsed (the target system)."""
        from ppg_sitl.sitl.mavlink.endpoint import frame_msgid  # (pymavlink: not at plugin load)

        ids = self._ids_of(types)
        sock = self.conn.port
        deadline = time.monotonic() + max(timeout, 0.0)
        while True:
            left = deadline - time.monotonic()
            if left <= 0.0 or not select.select([sock], [], [], left)[0]:
                return None
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:  # an ICMP error from an earlier send
                continue
            if not data:
                continue
            self._seen(addr)
            mid = frame_msgid(data)
            if mid != -1 and mid not in ids and mid != 0:
                continue
            found = None
            for m in self.conn.mav.parse_buffer(data) or ():
                self.conn.post_message(m)
                if found is None and m.get_type() in types:
                    found = m
            if found is not None:
                return found

    def _seen(self, addr) -> None:
        """What pymavlink's own receive does with the sender's address (where replies go)."""
        c = self.conn
        if getattr(c, "udp_server", False):
            c.clients.add(addr)
            c.clients_last_alive[addr] = time.time()
        else:
            c.last_address = addr

    def _ids_of(self, types) -> frozenset:
        key = tuple(types)
        ids = self._id_cache.get(key)
        if ids is None:
            from ppg_sitl.sitl.mavlink.dialect import mavlink as dialect

            by_name = {c.msgname: i for i, c in dialect.mavlink_map.items()}
            ids = self._id_cache[key] = frozenset(by_name[t] for t in types if t in by_name)
        return ids

    def command_long(self, command: int, *params: float, timeout: float = 3.0):
        p = list(params) + [0.0] * (7 - len(params))
        for k in range(3):
            self.mav.command_long_send(self.sysid, 1, command, k, *p)
            ack = self.wait("COMMAND_ACK", timeout / 3, cond=lambda m: m.command == command)
            if ack is not None:
                return ack
        return None

    def arm(self):
        return self.command_long(400, 1.0)  # MAV_CMD_COMPONENT_ARM_DISARM

    def set_mode(self, name: str):
        """DO_SET_MODE with the PX4-layout main/sub mode of ``name`` (AUTO, LOITER, RTL...)."""
        main, sub = mode_main_sub(name)
        return self.command_long(176, 1.0, main, sub)  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

    def upload_mission(self, mission, timeout: float = 20.0) -> int:
        """Upload a mission file (.plan, .waypoints, .yaml with items) or a list of Items;
        returns the MISSION_ACK type (0 = accepted)."""
        from ppg_sitl.fly.missionfile import load_mission

        items = mission if isinstance(mission, list) else load_mission(mission).items
        mav = self.mav
        mav.mission_count_send(self.sysid, 1, len(items), 0)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 2.0)
            if m is None:
                continue
            if m.get_type() == "MISSION_ACK":
                return int(m.type)
            it = items[m.seq]
            mav.mission_item_int_send(self.sysid, 1, it.seq, it.frame, it.command, it.current,
                                      it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                      int(round(it.lat_deg * 1e7)), int(round(it.lon_deg * 1e7)),
                                      it.alt_m, 0)
        raise TimeoutError("mission upload timed out")


@contextlib.contextmanager
def sitl_vehicle(*args: str, **kw):
    """``with sitl_vehicle(speedup=20) as v:`` a started vehicle, stopped at the end."""
    v = Vehicle(*args, **kw)
    try:
        yield v
    finally:
        v.stop()


# ------------------------------------------------------------------ pytest
try:
    import pytest
except ImportError:  # pragma: no cover - the context manager works without pytest
    pytest = None

if pytest is not None:
    @pytest.fixture
    def ppg_vehicle_factory():
        """Call it with Vehicle's arguments; every vehicle started is stopped after the test."""
        started: list[Vehicle] = []

        def make(*args, **kw) -> Vehicle:
            v = Vehicle(*args, **kw)
            started.append(v)
            return v

        yield make
        for v in started:
            v.stop()

    @pytest.fixture
    def ppg_vehicle(ppg_vehicle_factory):
        """A vehicle with the bundled autopilot at 20x real time, seed 0."""
        return ppg_vehicle_factory()
