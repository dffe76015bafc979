"""MAVLink 2 message signing for the vehicle's links.

A 32-byte secret key signs every packet the vehicle sends (incompatibility
flag 0x01, a 13-byte trailer: link id, 48-bit timestamp in 10 µs units since
2015-01-01 UTC, the first 6 bytes of SHA-256(key + header + payload + CRC +
link id + timestamp)); pymavlink's codec computes the trailer and checks the
received ones, including the per-stream timestamp that defeats replays.

Where the key comes from:

* ``ppg-sitl run --signing-key KEY``: 64 hex digits, or any other text as a
  passphrase hashed with SHA-256 (MAVProxy's ``signing setup PASSPHRASE``
  derives its key the same way, so the same passphrase works on both ends);
* a ``SETUP_SIGNING`` message addressed to the vehicle (MAVProxy's
  ``signing setup``): it sets the key and the timestamp; an all-zero key with
  a zero timestamp turns signing off.  SETUP_SIGNING is never logged.  One sent
  to the broadcast system id 0 is refused, and while a key is set only a
  SETUP_SIGNING signed with that key is applied (the key travels in plain text:
  the MAVLink guide asks for an addressed message over a secure link).

With a key, incoming packets must be signed with it (``--signing-allow-unsigned``
relaxes this); RADIO_STATUS, which radios inject unsigned, is always accepted.
Rejected packets are counted as bad packets.
"""

from __future__ import annotations

import hashlib
import re
import time

from ppg_sitl.sitl.mavlink.dialect import mavlink

M = mavlink

EPOCH_2015 = 1420070400.0  #: 2015-01-01T00:00:00Z, the signing epoch
ALWAYS_UNSIGNED = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS})
_HEX_KEY = re.compile(r"^[0-9a-fA-F]{64}$")


def key_from_text(text: str) -> bytes:
    """A 32-byte key: 64 hex digits as is, anything else as a SHA-256 passphrase."""
    text = text.strip()
    if not text:
        raise ValueError("an empty signing key")
    if _HEX_KEY.match(text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


def signing_timestamp(now: float | None = None) -> int:
    """The signing timestamp (10 µs units since 2015-01-01) for a Unix time."""
    return int(((time.time() if now is None else now) - EPOCH_2015) * 1e5)


class Signing:
    """The key and policy shared by the sending codec and every receiving parser."""

    def __init__(self, key: bytes | None = None, allow_unsigned: bool = False, link_id: int = 0):
        self.allow_unsigned = bool(allow_unsigned)
        self.link_id = int(link_id) & 0xFF
        self.codecs: list = []
        self.set_key(key)

    @property
    def enabled(self) -> bool:
        return self.key is not None

    def _accept_unsigned(self, _codec, msgid: int) -> bool:
        return self.allow_unsigned or msgid in ALWAYS_UNSIGNED

    def attach(self, codec, outgoing: bool = False) -> None:
        """Give ``codec`` the key (``outgoing``: it signs what it packs)."""
        self.codecs.append((codec, outgoing))
        self._configure(codec, outgoing, signing_timestamp())

    def _configure(self, codec, outgoing: bool, timestamp: int) -> None:
        s = codec.signing
        s.secret_key = self.key
        s.link_id = self.link_id
        s.sign_outgoing = outgoing and self.key is not None
        s.allow_unsigned_callback = self._accept_unsigned if self.key is not None else None
        s.timestamp = max(int(s.timestamp), int(timestamp))

    def set_key(self, key: bytes | None, timestamp: int | None = None) -> None:
        """Change (or, with None, remove) the key on every attached codec."""
        if key is not None and len(key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        self.key = key
        ts = max(signing_timestamp(), int(timestamp or 0))
        for codec, outgoing in self.codecs:
            codec.signing.stream_timestamps.clear()
            self._configure(codec, outgoing, ts)

    def setup_signing(self, msg) -> str:
        """Apply a SETUP_SIGNING message; returns what happened, for the event log.

        Refused (the key kept): one sent to the broadcast system (target_system 0; the
        MAVLink guide: SETUP_SIGNING is never broadcast), and, while a key is set, one that
        did not come signed with it (an unsigned packet let in by ``allow_unsigned``): only
        a link that is already secured by the key may change or remove it."""
        if int(msg.target_system) == 0:
            return "SETUP_SIGNING refused: broadcast (target_system 0), it must be addressed"
        if self.key is not None and not msg.get_signed():
            return "SETUP_SIGNING refused: not signed with the current key"
        key = bytes(bytearray(msg.secret_key))
        ts = int(msg.initial_timestamp)
        if not any(key) and ts == 0:
            self.set_key(None)
            return "Signing disabled by SETUP_SIGNING"
        self.set_key(key, ts)
        return "Signing key set by SETUP_SIGNING"
