"""SETUP_SIGNING must be addressed, and while a key is set it must come signed with that key.

The MAVLink guide (message signing, secret key management): SETUP_SIGNING is never
broadcast and carries the key in plain text, so it is only accepted over a secure link.
"""

from __future__ import annotations

import time

from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.signing import Signing, key_from_text, signing_timestamp
from ppg_sitl.testing.sitl_vehicle import SitlVehicle

KEY = key_from_text("the vehicle's key")
OTHER = key_from_text("somebody else's key")


def _parsed(msg, sign_with: bytes | None = None):
    """``msg`` packed (signed with ``sign_with``) and parsed back by a codec holding KEY."""
    tx = M.MAVLink(None, srcSystem=255, srcComponent=190)
    if sign_with is not None:
        tx.signing.secret_key = sign_with
        tx.signing.sign_outgoing = True
        tx.signing.timestamp = signing_timestamp()
    buf = msg.pack(tx)
    rx = M.MAVLink(None)
    rx.signing.secret_key = KEY
    rx.signing.allow_unsigned_callback = lambda _mav, _msgid: True
    return rx.parse_char(buf)


def test_broadcast_setup_signing_is_refused_and_the_key_kept():
    s = Signing(None)
    note = s.setup_signing(M.MAVLink_setup_signing_message(0, 0, list(OTHER), signing_timestamp()))
    assert "refused" in note and "broadcast" in note
    assert s.key is None
    s = Signing(KEY)
    note = s.setup_signing(_parsed(M.MAVLink_setup_signing_message(0, 1, [0] * 32, 0), KEY))
    assert "refused" in note and s.key == KEY  # broadcast even when signed


def test_addressed_setup_signing_sets_the_first_key():
    s = Signing(None)
    note = s.setup_signing(M.MAVLink_setup_signing_message(1, 1, list(KEY), signing_timestamp()))
    assert note == "Signing key set by SETUP_SIGNING" and s.key == KEY


def test_with_a_key_only_a_setup_signing_signed_with_it_changes_it():
    s = Signing(KEY, allow_unsigned=True)
    unsigned = _parsed(M.MAVLink_setup_signing_message(1, 1, list(OTHER), signing_timestamp()))
    assert not unsigned.get_signed()
    assert "refused" in s.setup_signing(unsigned) and s.key == KEY
    off = _parsed(M.MAVLink_setup_signing_message(1, 1, [0] * 32, 0))
    assert "refused" in s.setup_signing(off) and s.key == KEY
    signed = _parsed(M.MAVLink_setup_signing_message(1, 1, list(OTHER), signing_timestamp()), KEY)
    assert signed.get_signed()
    assert s.setup_signing(signed) == "Signing key set by SETUP_SIGNING" and s.key == OTHER


def test_the_vehicle_ignores_a_broadcast_setup_signing():
    with SitlVehicle("--speedup", "1") as v:
        assert v.wait_heartbeat() is not None
        ts = int((time.time() - 1420070400) * 1e5)
        v.mav.setup_signing_send(0, 0, list(KEY), ts)
        assert v.recv("STATUSTEXT", 3, cond=lambda m: "SETUP_SIGNING refused" in m.text) is not None
        assert v.get_param("SIM_WIND_SPD", timeout=3) is not None  # unsigned still answered
        assert v.alive()
