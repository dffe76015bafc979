"""Fuzz the real vehicle process (`ppg-sitl run`, the model sim, the bundled autopilot) over MAVLink.

Seeded and bounded.  The vehicle gets, in a shuffled stream:

* every message type of the dialect, several times, with adversarial fields: NaN, +-inf,
  +-FLT_MAX, denormals, integer type extremes, random printable strings, and target
  system/component ours, broadcast (0) or someone else's;
* every message type again as raw frames (valid CRC) whose payload is random bytes (any float
  bit pattern, truncated payloads), targets set to ours or broadcast;
* every MAV_CMD of the enum as COMMAND_LONG and COMMAND_INT with extreme parameter sets
  (all NaN, all +-inf, all +-FLT_MAX, zeros, -1, random mixes; int32 extremes in x/y);
* PARAM_SET of every parameter with a NaN, an infinity or +-FLT_MAX (all must be refused);
* garbage datagrams (no magic byte, bad CRC, truncated frames).

Afterwards the vehicle must be alive and must not have logged an exception from any handler
(it runs with --verbose: a handler that raises is logged "message ... raised", a failing
command "command N failed", a failing encoder "encoding N failed"); every message it sent must
decode, with every float field finite (a MISSION_ITEM_INT echoes the uploaded params: the NaN
"unset" value stays NaN); every addressed COMMAND_LONG/COMMAND_INT must have had its COMMAND_ACK;
it must answer PARAM_REQUEST_LIST with every parameter, unchanged; and a mission upload and
download must round-trip.
"""

from __future__ import annotations

import math
import random
import re
import socket
import struct
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from pymavlink import mavutil

from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.dialect import new_codec
from ppg_sitl.sitl.mavlink.fastpack import FLT_MAX, crc16
from ppg_sitl.sitl.mavlink.streams import DEFAULT_RATES_HZ
from ppg_sitl.testing.sitl_vehicle import free_udp_port

NAN, INF = float("nan"), float("inf")
DENORMAL = 1.4e-45
FLOATS = [NAN, INF, -INF, FLT_MAX, -FLT_MAX, 0.0, -0.0, DENORMAL, -1.0, 1e9, 3.4e38, -3.4e38]
DOUBLES = FLOATS + [1e300, -1e300, 5e-324]
INTS = {"uint8_t": (0, 2**8 - 1), "int8_t": (-2**7, 2**7 - 1), "uint16_t": (0, 2**16 - 1),
        "int16_t": (-2**15, 2**15 - 1), "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
        "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1)}
SIZES = {"char": 1, "uint8_t": 1, "int8_t": 1, "uint16_t": 2, "int16_t": 2, "uint32_t": 4, "int32_t": 4,
         "float": 4, "uint64_t": 8, "int64_t": 8, "double": 8}
SYSID = 1
TARGET_SYS = [SYSID, SYSID, SYSID, 0, 2, 255]
TARGET_COMP = [1, 1, 0, 190, 255]
MESSAGE_CLASSES = sorted(set(M.mavlink_map.values()), key=lambda c: c.id)
COMMANDS = sorted(k for k, v in M.enums["MAV_CMD"].items() if not v.name.endswith("ENUM_END"))
#: not fuzzed with a key: a SETUP_SIGNING addressed to the vehicle turns signing on, after which
#: it rightly ignores every unsigned packet (the checks after the fuzz); it goes to other systems
SIGNING_OTHERS_ONLY = {M.MAVLINK_MSG_ID_SETUP_SIGNING}
#: flow control: an unknown command (answered UNSUPPORTED) from a component of its own, so that
#: its ACK (addressed to that component) tells the fuzz's ACKs apart; sent after every CHUNK frames
MARKER_CMD, MARKER_COMP, CHUNK = 65000, 191, 256


def is_marker_ack(m) -> bool:
    return (m.get_type() == "COMMAND_ACK" and m.command == MARKER_CMD
            and m.target_component == MARKER_COMP)


# ---------------------------------------------------------------------------- generators
def _scalar(rnd: random.Random, typ: str):
    if typ in INTS:
        lo, hi = INTS[typ]
        return rnd.choice([lo, hi, 0, lo + 1, hi - 1, rnd.randint(lo, hi)])
    if typ == "float":
        return rnd.choice(FLOATS + [rnd.uniform(-1e6, 1e6)])
    return rnd.choice(DOUBLES + [rnd.uniform(-1e12, 1e12)])


def adversarial_message(cls, rnd: random.Random):
    """An instance of ``cls`` (every field an adversarial but packable value)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args = []
    for name, typ in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths[name]
        if name == "target_system" and cls.id not in SIGNING_OTHERS_ONLY:
            args.append(rnd.choice(TARGET_SYS))
        elif name == "target_system":
            args.append(rnd.choice([2, 255]))
        elif name == "target_component":
            args.append(rnd.choice(TARGET_COMP))
        elif typ == "char":
            k = rnd.randint(0, n)
            args.append(bytes(rnd.randrange(32, 127) for _ in range(k)))
        elif n:
            args.append([_scalar(rnd, typ) for _ in range(n)])
        else:
            args.append(_scalar(rnd, typ))
    return cls(*args)


def raw_frame(cls, payload: bytes, seq: int, sysid: int = 255, compid: int = 190) -> bytes:
    """A MAVLink 2 frame of message ``cls`` around ``payload`` (any bytes) with a valid CRC."""
    n = len(payload)
    head = struct.pack("<BBBBBBBHB", 0xFD, n, 0, 0, seq & 0xFF, sysid, compid, cls.id & 0xFFFF, cls.id >> 16)
    crc = crc16(head[1:] + payload + bytes([cls.crc_extra]))
    return head + payload + struct.pack("<H", crc)


def random_payload(cls, rnd: random.Random) -> bytes:
    """Random bytes in every field (any float bit pattern), targets ours or broadcast, and
    sometimes truncated (MAVLink 2 zero-fills a short payload)."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    out = bytearray()
    for name in cls.ordered_fieldnames:
        size = SIZES[types[name]] * max(1, lengths[name])
        if name == "target_system":
            out += bytes([rnd.choice([SYSID, 0]) if cls.id not in SIGNING_OTHERS_ONLY else rnd.randrange(2, 256)])
        elif name == "target_component":
            out += bytes([rnd.choice([1, 0])])
        else:
            out += bytes(rnd.randrange(256) for _ in range(size))
    if rnd.random() < 0.3 and cls.id not in SIGNING_OTHERS_ONLY:  # (a cut target would read 0)
        out = out[:rnd.randint(1, len(out))]
    return bytes(out)


def param_sets(rnd: random.Random) -> list[list[float]]:
    sets = [[NAN] * 7, [INF] * 7, [-INF] * 7, [FLT_MAX] * 7, [-FLT_MAX] * 7, [0.0] * 7, [-1.0] * 7,
            [1.0, 21196.0, NAN, INF, 47.4, 8.5, 3.4e38], [1.0, 0.0, 0.0, 0.0, 47.4, 8.5, 3.4e38]]
    sets += [[rnd.choice(FLOATS + [1.0, 2.0, 4.0, 33.0, 512.0]) for _ in range(7)] for _ in range(3)]
    return sets


def command_messages(rnd: random.Random) -> list:
    out = []
    for cmd in COMMANDS:
        for ps in param_sets(rnd):
            ts, tc = rnd.choice([(SYSID, 1), (SYSID, 1), (0, 0), (SYSID, 0), (3, 1)])
            out.append(M.MAVLink_command_long_message(ts, tc, cmd, rnd.choice([0, 1, 255]), *ps))
            x = rnd.choice([-2**31, 2**31 - 1, 0, 474000000, rnd.randint(-2**31, 2**31 - 1)])
            y = rnd.choice([-2**31, 2**31 - 1, 0, 85000000])
            out.append(M.MAVLink_command_int_message(ts, tc, rnd.randrange(256), cmd, 0, 0, *ps[:4], x, y,
                                                     ps[6]))
    return out


def garbage(rnd: random.Random, good: bytes) -> list[bytes]:
    return [bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 300))),
            b"\xfd" + bytes(rnd.randrange(256) for _ in range(rnd.randint(0, 280))),
            good[:rnd.randint(1, len(good) - 1)],
            good[:-1] + bytes([good[-1] ^ 0xFF]),
            b"\xfe" + bytes(rnd.randrange(256) for _ in range(rnd.randint(0, 270)))]


# ---------------------------------------------------------------------------- the vehicle
#: `ppg-sitl run --verbose` with numba's own debug chatter off (a cold cache compiles for minutes)
_LAUNCH = ("import logging, sys; logging.getLogger('numba').setLevel(logging.WARNING); "
           "from ppg_sitl.cli import main; sys.exit(main(sys.argv[1:]))")


class Vehicle:
    """`ppg-sitl run` (model sim, bundled autopilot, --verbose) sending to our UDP port; its log
    goes to a file (a pipe nobody reads would block it)."""

    def __init__(self, log_path, *args: str):
        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=255,
                                               source_component=190, dialect="development")
        # a REQUEST_DATA_STREAM in the fuzz may raise every stream to the physics rate: a deep
        # buffer, so that no reply is lost on our side while we are busy sending
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 24)
        cmd = [sys.executable, "-c", _LAUNCH, "run", "--gcs-port", str(self.port), "--api-port", "0",
               "--no-tlog", "--verbose", "--start-agl", "1500", *args]
        self.log_path = log_path
        self._log = open(log_path, "w")  # noqa: SIM115
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, text=True)
        self.received: list = []
        self.markers_sent = 0

    def pump(self, timeout: float = 0.0) -> list:
        """Everything the vehicle sent since the last call (kept in ``received``)."""
        got = []
        deadline = time.monotonic() + timeout
        while True:
            m = self.conn.recv_match(blocking=timeout > 0, timeout=max(0.0, deadline - time.monotonic()))
            if m is None:
                if time.monotonic() >= deadline:
                    break
                continue
            got.append(m)
            if timeout > 0 and time.monotonic() >= deadline:
                break
        self.received.extend(got)
        return got

    def wait(self, typ: str, timeout: float, cond=lambda m: True):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for m in self.pump(0.05):
                if m.get_type() == typ and m.get_srcSystem() == SYSID and cond(m):
                    return m
            if self.proc.poll() is not None:
                return None
        return None

    def vehicle_addr(self):
        clients = getattr(self.conn, "clients", None)
        return next(iter(clients)) if clients else getattr(self.conn, "last_address", None)

    def send_raw(self, data: bytes) -> None:
        addr = self.vehicle_addr()
        if addr is not None:
            self.conn.port.sendto(data, addr)

    def marker(self) -> int:
        """Send the next flow-control marker (an unknown command from MARKER_COMP: answered
        UNSUPPORTED, its ACK addressed to that component); returns its number."""
        self.markers_sent += 1
        mav = self.conn.mav
        comp, mav.srcComponent = mav.srcComponent, MARKER_COMP
        try:  # (through the connection: signed when signing is on)
            mav.command_long_send(SYSID, 1, MARKER_CMD, 0, self.markers_sent, 0, 0, 0, 0, 0, 0)
        finally:
            mav.srcComponent = comp
        return self.markers_sent

    def markers_acked(self) -> int:
        return sum(1 for m in self.received if is_marker_ack(m))

    def wait_marker(self, k: int, timeout: float = 120.0) -> bool:
        """Pump until marker ``k`` is ACKed: the vehicle has handled everything sent before it
        (one socket, read in order).  A wall-clock timeout for a loaded machine, no threshold."""
        deadline = time.monotonic() + timeout
        while self.markers_acked() < k:
            if time.monotonic() >= deadline or self.proc.poll() is not None:
                return False
            self.pump(0.02)
        return True

    def send_paced(self, frames: list[bytes], chunk: int = CHUNK) -> dict:
        """Send ``frames`` as fast as the vehicle takes them: a marker after every ``chunk``, and
        at most two chunks unread (else the kernel drops what overflows the vehicle's socket
        buffer on a loaded machine, and a lost command looks like an unanswered one)."""
        late = 0
        for i, data in enumerate(frames):
            self.send_raw(data)
            if i % 16 == 15:
                self.pump(0.002)  # what the vehicle sends is drained meanwhile
            if i % chunk == chunk - 1:
                k = self.marker()
                if k > 1 and not self.wait_marker(k - 1):
                    late += 1
        k = self.marker()
        return {"markers": k, "markers_late": late + (not self.wait_marker(k))}

    def socket_drops(self) -> dict:
        """Datagrams the kernel dropped on the vehicle's socket and on ours (/proc/net/udp)."""
        ports = {"vehicle": (self.vehicle_addr() or (None, None))[1], "client": self.port}
        out = {}
        try:
            lines = Path("/proc/net/udp").read_text().splitlines()[1:]
        except OSError:
            return out
        for ln in lines:
            f = ln.split()
            port = int(f[1].split(":")[1], 16)
            for who, p in ports.items():
                if p == port:
                    out[who] = int(f[-1])
        return out

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._log.close()
        self.conn.close()
        with open(self.log_path, errors="replace") as f:
            return f.read()


def all_params(v: Vehicle, timeout: float = 20.0) -> dict[str, float] | None:
    """PARAM_REQUEST_LIST, then missing indices by PARAM_REQUEST_READ, as QGC does."""
    v.pump()
    v.conn.mav.param_request_list_send(SYSID, 1)
    got: dict[int, tuple[str, float]] = {}
    count = None
    deadline = time.monotonic() + timeout
    last_new = time.monotonic()
    while time.monotonic() < deadline:
        for m in v.pump(0.1):
            if m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == SYSID:
                count = m.param_count
                if m.param_index not in got:
                    last_new = time.monotonic()
                got[m.param_index] = (m.param_id, m.param_value)
        if count is not None and len(got) >= count:
            return dict(got.values())
        if count is not None and time.monotonic() - last_new > 1.0:
            for i in range(count):
                if i not in got:
                    v.conn.mav.param_request_read_send(SYSID, 1, b"", i)
            last_new = time.monotonic()
    return None


def round_trip_mission(v: Vehicle, n: int = 5) -> list | None:
    mav = v.conn.mav
    items = [(i, 6, 16, 0, 1, 0.0, 10.0, 0.0, NAN, 465000000 + 997 * i, 75000000 - 13 * i, 120.0 + i)
             for i in range(n)]
    mav.mission_count_send(SYSID, 1, n, 0)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        m = v.wait("MISSION_REQUEST_INT", 2.0)
        if m is None:
            mav.mission_count_send(SYSID, 1, n, 0)
            continue
        it = items[m.seq]
        mav.mission_item_int_send(SYSID, 1, *it, 0)
        if m.seq == n - 1:
            ack = v.wait("MISSION_ACK", 2.0)
            if ack is not None and ack.type == M.MAV_MISSION_ACCEPTED:
                break
    mav.mission_request_list_send(SYSID, 1, 0)
    mc = v.wait("MISSION_COUNT", 5.0, lambda m: m.mission_type == 0)
    if mc is None or mc.count != n:
        return None
    got = []
    for seq in range(n):
        mav.mission_request_int_send(SYSID, 1, seq, 0)
        it = v.wait("MISSION_ITEM_INT", 5.0, lambda m, s=seq: m.seq == s)
        if it is None:
            return None
        got.append((it.seq, it.frame, it.command, it.x, it.y, it.z))
    mav.mission_ack_send(SYSID, 1, M.MAV_MISSION_ACCEPTED, 0)
    return got == [(i[0], i[1], i[2], i[9], i[10], i[11]) for i in items] or got


def nan_means_unknown() -> set[tuple[str, str]]:
    """(message, field) whose 'unknown' value is NaN in the dialect's XML (invalid="NaN")."""
    import pymavlink

    out = set()
    root = Path(pymavlink.__file__).parent / "dialects" / "v20"
    for name in ("common.xml", "development.xml", "standard.xml", "minimal.xml"):
        path = root / name
        if not path.exists():
            continue
        for msg in ET.parse(path).getroot().iter("message"):
            for f in msg.iter("field"):
                if "nan" in f.get("invalid", "").lower():
                    out.add((msg.get("name"), f.get("name")))
    return out


NAN_OK = None


def nonfinite_fields(m) -> list[str]:
    """Float fields that are NaN or infinite where the dialect does not say NaN means unknown."""
    global NAN_OK
    if NAN_OK is None:
        NAN_OK = nan_means_unknown()
    bad = []
    typ = m.get_type()
    echo = typ == "MISSION_ITEM_INT"  # params echo the upload; NaN = unset
    for name, val in m.to_dict().items():
        vals = val if isinstance(val, list) else [val]
        for x in vals:
            if isinstance(x, float) and not math.isfinite(x):
                if (echo and name in ("param1", "param2", "param3", "param4")) or (
                        math.isnan(x) and (typ, name) in NAN_OK):
                    continue
                bad.append(f"{typ}.{name}={x}")
    return bad


#: what the process logs when a handler, a command or an encoder raised, or Python itself
ERRORS = re.compile(r"ppg_sitl\S*: (message \S+ raised|command \d+ failed|encoding \d+ failed"
                    r"|gps sample failed)|^Traceback|^\w*Error: ")


def signed_phase(v: Vehicle, rnd: random.Random, cmds: list, n: int = 600) -> dict:
    """Signing on (SETUP_SIGNING with a random key), a share of the fuzz again, signed: replies now
    go through pymavlink's signing packer (not fastpack); an unsigned request is ignored; then
    signing off again with a signed all-zero SETUP_SIGNING."""
    from ppg_sitl.sitl.mavlink.signing import signing_timestamp

    out: dict = {}
    key = bytes(rnd.randrange(256) for _ in range(32))
    v.conn.mav.setup_signing_send(SYSID, 1, list(key), signing_timestamp())
    out["signing_on"] = v.wait("STATUSTEXT", 10.0, lambda m: "Signing key set" in m.text) is not None
    v.conn.setup_signing(key, sign_outgoing=True)
    start = len(v.received)
    msgs = rnd.sample(cmds, min(n, len(cmds)))
    msgs += [adversarial_message(cls, rnd) for cls in MESSAGE_CLASSES if cls.id not in SIGNING_OTHERS_ONLY]
    rnd.shuffle(msgs)
    late = 0
    for i, m in enumerate(msgs):
        v.conn.mav.send(m)
        if i % 16 == 15:
            v.pump(0.002)
        if i % CHUNK == CHUNK - 1:
            k = v.marker()
            late += k > 1 and not v.wait_marker(k - 1)
    unsigned = new_codec(255, 190)  # no key: must be ignored
    v.send_raw(M.MAVLink_command_long_message(SYSID, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, 4242,
                                              0, 0, 0, 0, 0, 0).pack(unsigned))
    late += not v.wait_marker(v.marker())  # (signed) everything before it has been handled
    out["signed_markers_late"] = late
    got = v.received[start:]
    addressed: dict[int, int] = {}
    for m in msgs:
        if m.get_type() in ("COMMAND_LONG", "COMMAND_INT") and m.target_system in (0, SYSID) \
                and m.target_component in (0, 1):
            addressed[m.command] = addressed.get(m.command, 0) + 1
    acks: dict[int, int] = {}
    for m in got:
        if m.get_type() == "COMMAND_ACK":
            acks[m.command] = acks.get(m.command, 0) + 1
    out["signed_unanswered"] = {c: k - acks.get(c, 0) for c, k in addressed.items() if acks.get(c, 0) < k}
    out["signed_replies"] = sum(1 for m in got if m.get_signed())
    out["unsigned_ignored"] = not any(m.get_type() == "MESSAGE_INTERVAL" and m.message_id == 4242 for m in got)
    v.conn.mav.signing.allow_unsigned_callback = lambda mav, msgid: True  # its answer is unsigned
    v.conn.mav.setup_signing_send(SYSID, 1, [0] * 32, 0)
    out["signing_off"] = v.wait("STATUSTEXT", 10.0, lambda m: "Signing disabled" in m.text) is not None
    v.conn.disable_signing()
    return out


def run_fuzz(log_path, seed: int, variants: int, raw_variants: int, extra_args: tuple = (),
             signed: bool = True) -> dict:
    rnd = random.Random(seed)
    v = Vehicle(log_path, "--seed", str(seed), *extra_args)
    report: dict = {}
    t_start = time.monotonic()
    try:
        hb = v.wait("HEARTBEAT", 300.0)  # (a cold numba cache on a loaded machine: minutes)
        assert hb is not None, v.stop()
        # warm: numba compiles some kernels at their first call (autopilot, sensors), which can
        # stall a loaded machine for many seconds; fuzz a vehicle that has flown 3 s already
        warm = v.wait("SYSTEM_TIME", 240.0, lambda m: m.time_boot_ms >= 3000)
        assert warm is not None, "the vehicle never reached t = 3 s"
        report["warm_s"] = round(time.monotonic() - t_start, 1)
        before = all_params(v, 60.0)
        assert before is not None, "no full parameter list before the fuzz"
        codec = new_codec(255, 190)
        frames: list[tuple[str, bytes]] = []
        for cls in MESSAGE_CLASSES:
            for _ in range(variants):
                msg = adversarial_message(cls, rnd)
                frames.append((cls.name, msg.pack(codec)))
            for _ in range(raw_variants):
                frames.append((cls.name + "/raw", raw_frame(cls, random_payload(cls, rnd), rnd.randrange(256))))
        cmds = command_messages(rnd)
        for m in cmds:
            frames.append((m.get_type(), m.pack(codec)))
        for name in before:
            for val in (NAN, INF, -INF, FLT_MAX, -FLT_MAX):
                frames.append(("PARAM_SET", M.MAVLink_param_set_message(SYSID, 1, name.encode(), val,
                                                                         M.MAV_PARAM_TYPE_REAL32).pack(codec)))
        good = frames[0][1]
        for _ in range(200):
            for g in garbage(rnd, good):
                frames.append(("garbage", g))
        rnd.shuffle(frames)
        addressed = {}  # command id -> how many sent to us (broadcast or our id, component 0 or 1)
        for m in cmds:
            if m.target_system in (0, SYSID) and m.target_component in (0, 1):
                addressed[m.command] = addressed.get(m.command, 0) + 1
        t0 = time.monotonic()
        report.update(v.send_paced([data for _, data in frames]))
        report["sent"] = len(frames)
        report["send_s"] = round(time.monotonic() - t0, 1)  # (the last marker ACKed: all handled)
        assert v.proc.poll() is None, "the vehicle exited during the fuzz:\n" + v.stop()[-4000:]
        acks: dict[int, int] = {}
        for m in v.received:
            if m.get_type() == "COMMAND_ACK":
                acks[m.command] = acks.get(m.command, 0) + 1
        report["unanswered"] = {c: n - acks.get(c, 0) for c, n in addressed.items() if acks.get(c, 0) < n}
        if signed:
            report.update(signed_phase(v, rnd, cmds))
        # the fuzz may have set any stream to any rate (SET_MESSAGE_INTERVAL allows up to the
        # physics rate, one message at a time): defaults again, so that this client keeps up
        for mid in sorted(DEFAULT_RATES_HZ):
            v.conn.mav.command_long_send(SYSID, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 0, 0, 0, 0, 0, 0)
        v.wait_marker(v.marker())
        # the vehicle still serves everything
        hb = v.wait("HEARTBEAT", 30.0)
        report["heartbeat"] = hb is not None
        after = all_params(v, 60.0)
        report["params_answered"] = after is not None
        report["params_changed"] = sorted(k for k in before if after is not None
                                          and not (after.get(k) == before[k]))
        report["mission"] = round_trip_mission(v)
        report["alive"] = v.proc.poll() is None
        report["total_s"] = round(time.monotonic() - t_start, 1)
        report["bad_data"] = sum(1 for m in v.received if m.get_type() == "BAD_DATA")
        report["nonfinite"] = sorted({b for m in v.received for b in nonfinite_fields(m)})
        report["received"] = len(v.received)
        report["socket_drops"] = v.socket_drops()
        report["types_received"] = len({m.get_type() for m in v.received})
    finally:
        out = v.stop()
    report["errors"] = [ln for ln in out.splitlines() if ERRORS.search(ln)][:40]
    report["status"] = [ln for ln in out.splitlines() if "stopped" in ln or "Simulation failed" in ln][:5]
    return report


def check(report: dict) -> None:
    assert report["alive"], report
    assert report["heartbeat"], report
    assert report["errors"] == [], report["errors"]
    assert report["nonfinite"] == [], report["nonfinite"]
    assert report["bad_data"] == 0, report
    assert report["unanswered"] == {}, {k: report.get(k) for k in (
        "unanswered", "socket_drops", "markers", "markers_late", "send_s")}
    assert report["params_answered"], report
    # DO_FENCE_ENABLE p1 = 0 is a legitimate FENCE_ENABLE = 0 (its default); nothing else may move
    assert set(report["params_changed"]) <= {"FENCE_ENABLE"}, report["params_changed"]
    assert report["mission"] is True, report["mission"]
    if "signing_on" in report:
        assert report["signing_on"] and report["signing_off"], report
        assert report["signed_unanswered"] == {}, report["signed_unanswered"]
        assert report["signed_replies"] > 100 and report["unsigned_ignored"], report


@pytest.mark.slow  # a vehicle subprocess (~20 s here with a warm numba cache)
def test_fuzz_every_message_and_command(tmp_path, record_property):
    """The CI run: every message type 3 times typed + 2 times raw, every command 12 x 2 ways."""
    report = run_fuzz(tmp_path / "vehicle.log", seed=1, variants=3, raw_variants=2)
    record_property("fuzz", {k: report.get(k) for k in ("sent", "send_s", "received", "markers_late",
                                                        "socket_drops")})
    check(report)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 3, 4])
def test_fuzz_longer_runs(tmp_path, seed):
    report = run_fuzz(tmp_path / "vehicle.log", seed=seed, variants=10, raw_variants=10)
    check(report)


@pytest.mark.slow
def test_fuzz_without_autopilot(tmp_path):
    report = run_fuzz(tmp_path / "vehicle.log", seed=7, variants=6, raw_variants=6,
                      extra_args=("--no-autopilot",))
    check(report)


@pytest.mark.slow
def test_fuzz_a_landed_vehicle(tmp_path):
    """A stopped vehicle (the stand-in touches down at t = 2.5 s) goes on serving every protocol."""
    report = run_fuzz(tmp_path / "vehicle.log", seed=9, variants=3, raw_variants=2,
                      extra_args=("--sim", "ppg_sitl.testing.fakesim:create_sim", "--start-agl", "3"))
    check(report)


def test_raw_frames_are_what_pymavlink_parses():
    """The generator's raw frames are valid MAVLink 2 (else the fuzz would test only the CRC)."""
    rnd = random.Random(0)
    parser = new_codec(1, 1)
    n = 0
    for cls in MESSAGE_CLASSES:
        data = raw_frame(cls, random_payload(cls, rnd), 7)
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink may refuse a random payload (e.g. char decoding)
            msgs = []
        n += sum(1 for m in msgs if m.get_type() == cls.name)
    assert n >= 0.9 * len(MESSAGE_CLASSES)


@pytest.mark.slow
def test_coverage_guided_fuzz_of_parse_and_dispatch(tmp_path):
    """atheris (libFuzzer) on the parse/dispatch path for a bounded time: no crash (see below)."""
    from tests.optional_deps import require_module  # (here: the file also runs as the fuzzer)

    require_module("atheris", "atheris")  # a skip locally, a failure under CI
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    cp = subprocess.run([sys.executable, __file__, "atheris", "-max_total_time=45", "-seed=1",
                         f"-artifact_prefix={tmp_path}/", str(corpus)],
                        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    tail = "\n".join(ln for ln in cp.stderr.splitlines() if not ln.startswith("#"))[-4000:]
    crashes = [f.name for f in tmp_path.iterdir() if f.name.startswith("crash-")]
    assert cp.returncode == 0 and not crashes, f"atheris found a crash {crashes}:\n{tail}"
    assert "Done" in cp.stderr, tail


# ---------------------------------------------------------------------------- atheris (coverage-guided)
def _atheris_main(argv: list[str]) -> None:
    """``python tests/test_fuzz_mavlink.py atheris [libFuzzer options]``: coverage-guided fuzzing of
    the parse and dispatch path in-process (endpoint parsing, VehicleProcess.handle with the bundled
    autopilot, one step and its telemetry per input).  An input is a message index, target flags and
    payload bytes, framed here with a valid CRC (or, for a first byte >= 224, a raw datagram).
    A crash is: an exception from the handlers, a reply that fastpack had to saturate (a value was
    accepted that its field cannot hold), or a non-finite float the dialect does not allow."""
    import atheris

    with atheris.instrument_imports(include=["ppg_sitl.sitl", "autopilot"],
                                    exclude=["autopilot.ekf_kernel", "autopilot.estimator"]):
        from ppg_sitl.sitl.mavlink import fastpack as fp
        from ppg_sitl.sitl.mavlink.endpoint import UdpEndpoint
        from ppg_sitl.sitl.process import SitlConfig, VehicleProcess
        from ppg_sitl.testing.fakesim import FAKE

    p = VehicleProcess(SitlConfig(gcs=None, api=("127.0.0.1", 0), tlog=False, sim=FAKE, start_agl_m=1e5))
    ep = UdpEndpoint(("127.0.0.1", 9))
    classes = MESSAGE_CLASSES

    found: list[str] = []  # the process swallows what its telemetry raises: collected here

    def emit(msg, endpoints):
        n0 = fp.counts["saturated"]
        fp.Frame(msg, p.sysid, p.compid).with_seq(0)
        if fp.counts["saturated"] != n0:
            found.append(f"{msg.get_type()} needed saturating: {msg.to_dict()}")
        bad = nonfinite_fields(msg)
        if bad:
            found.append(f"non-finite fields {bad}")

    p._emit = emit

    def one_input(data: bytes) -> None:
        if len(data) < 4:
            return
        if data[0] >= 224:
            msgs = ep.parse_datagram(data[1:])
        else:
            cls = classes[(data[1] | data[2] << 8) % len(classes)]
            types = dict(zip(cls.fieldnames, cls.fieldtypes))
            payload = bytearray(data[4:4 + cls.unpacker.size])
            # targets: ours or broadcast unless the flags say otherwise
            off = 0
            lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
            for name in cls.ordered_fieldnames:
                size = SIZES[types[name]] * max(1, lengths[name])
                if name in ("target_system", "target_component") and off < len(payload) and data[3] & 1:
                    payload[off] = (SYSID if name == "target_system" else 1) if data[3] & 2 else 0
                off += size
            msgs = ep.parse_datagram(raw_frame(cls, bytes(payload) or b"\0", data[0]))
        for m in msgs:
            p.handle(m, None)
        p.step()
        p.mission_proto.poll(time.monotonic())
        p.param_proto.pump(200)
        if found:
            raise AssertionError(found[0])

    atheris.Setup([sys.argv[0], *argv], one_input)
    atheris.Fuzz()


if __name__ == "__main__" and len(sys.argv) > 1 and sys.argv[1] == "atheris":
    _atheris_main(sys.argv[2:])
