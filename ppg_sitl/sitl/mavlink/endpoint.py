"""UDP endpoints and the telemetry log (.tlog).

Each endpoint is one non-blocking UDP socket that sends to a fixed remote
address and receives on the same socket (what QGroundControl, MAVProxy and
MAVSDK expect: they answer to the address a packet came from).  A remote that
is not listening is normal: ECONNREFUSED and friends are ignored.

The tlog is MAVProxy's format: for every packet, an 8-byte big-endian
microsecond timestamp followed by the raw MAVLink packet.
"""

from __future__ import annotations

import errno
import logging
import socket
import struct
import time
from pathlib import Path

from ppg_sitl.sitl.mavlink.dialect import mavlink, new_codec

log = logging.getLogger(__name__)

_IGNORED_ERRNOS = {
    errno.ECONNREFUSED,
    errno.EAGAIN,
    errno.EWOULDBLOCK,
    errno.ENETUNREACH,
    errno.EHOSTUNREACH,
    errno.ECONNRESET,
    errno.ENOBUFS,
    errno.EPERM,
}

MSG_ID_SETUP_SIGNING = 256
_MAGIC = (0xFD, 0xFE)  #: MAVLink 2, MAVLink 1 start bytes


def parse_hostport(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT`` or ``PORT`` (an optional ``udp:`` prefix is accepted)."""
    s = text.strip()
    if s.startswith("udp:"):
        s = s[4:]
    if ":" in s:
        host, _, port = s.rpartition(":")
        host = host or default_host
    else:
        host, port = default_host, s
    p = int(port)
    if not 0 < p < 65536:
        raise ValueError(f"port out of range in {text!r}")
    return host, p


class UdpEndpoint:
    """One UDP peer: a socket bound to ``bind`` (ephemeral by default) sending to ``remote``."""

    def __init__(self, remote: tuple[str, int], bind: tuple[str, int] = ("0.0.0.0", 0),
                 name: str = ""):
        self.remote = remote
        self.name = name or f"{remote[0]}:{remote[1]}"
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        except OSError:  # pragma: no cover
            pass
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.parser = new_codec()
        self.sent_packets = 0
        self.tx_seq = 0  #: MAVLink sequence number of the next packet sent on this link
        self.send_errors = 0
        self.recv_datagrams = 0
        self.recv_bytes = 0
        self.bad_packets = 0
        self.peer: tuple[str, int] | None = None  #: last address a packet came from

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.remote)
            self.sent_packets += 1
        except OSError as exc:
            if exc.errno not in _IGNORED_ERRNOS:
                self.send_errors += 1
                if self.send_errors < 5:
                    log.warning("%s: send failed: %s", self.name, exc)

    def receive(self, max_datagrams: int) -> list:
        """Drain at most ``max_datagrams`` datagrams; return the MAVLink messages parsed.

        Each datagram is parsed on its own (a truncated packet never swallows
        the next one).  Bad data is counted in ``bad_packets``.
        """
        out = []
        for _ in range(max_datagrams):
            try:
                data, addr = self.sock.recvfrom(4096)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno in _IGNORED_ERRNOS:
                    continue  # ICMP port-unreachable reported on a later recv
                break
            self.recv_datagrams += 1
            self.recv_bytes += len(data)
            self.peer = addr
            out.extend(self.parse_datagram(data))
        return out

    def parse_datagram(self, data: bytes) -> list:
        """The MAVLink messages in one datagram (bad data counted in ``bad_packets``)."""
        if not data or data[0] not in _MAGIC:
            # UDP senders put whole packets in a datagram: one that does not start with a
            # MAVLink magic byte is garbage, and pymavlink's byte-by-byte resync on it costs
            # ~40 us per 300 bytes (a flood of it would eat the physics budget)
            self.bad_packets += 1
            return []
        parser = self.parser
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        try:
            msgs = parser.parse_buffer(data)
        except Exception:  # noqa: BLE001 - anything a random datagram may trigger
            self.bad_packets += 1
            return []
        if parser.buf_len() > 0:
            self.bad_packets += 1  # truncated tail
        out = []
        for m in msgs or ():
            if isinstance(m, mavlink.MAVLink_bad_data) or m.get_type() == "BAD_DATA":
                self.bad_packets += 1
            else:
                out.append(m)
        return out

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:  # pragma: no cover
            pass


class TlogWriter:
    """MAVProxy-format telemetry log, flushed at least once per wall-clock second."""

    def __init__(self, path: str | Path, flush_interval_s: float = 0.5):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")  # noqa: SIM115
        self._pack = struct.Struct(">Q").pack
        self._flush_interval = flush_interval_s
        self._next_flush = time.monotonic() + flush_interval_s
        self.packets = 0

    def write(self, timestamp_us: int, packet: bytes) -> None:
        if len(packet) > 10 and frame_msgid(packet) == MSG_ID_SETUP_SIGNING:
            return  # the signing key never reaches a log
        f = self._f
        if f is None:
            return
        f.write(self._pack(timestamp_us & 0xFFFFFFFFFFFFFFFF))
        f.write(packet)
        self.packets += 1

    def maybe_flush(self, now_mono: float | None = None) -> None:
        now = time.monotonic() if now_mono is None else now_mono
        if now >= self._next_flush and self._f is not None:
            self._f.flush()
            self._next_flush = now + self._flush_interval

    def close(self) -> None:
        if self._f is not None:
            self._f.flush()
            self._f.close()
            self._f = None


def frame_msgid(packet: bytes) -> int:
    """The message id in a MAVLink 2 (0xFD) or 1 (0xFE) frame's header, or -1."""
    if packet[0] == 0xFD and len(packet) >= 10:
        return packet[7] | (packet[8] << 8) | (packet[9] << 16)
    if packet[0] == 0xFE and len(packet) >= 6:
        return packet[5]
    return -1
