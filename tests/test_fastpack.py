"""The hot-path framer gives pymavlink's bytes for every message of the dialect and every message
the vehicle sends, and what it frames decodes back."""

from __future__ import annotations

import random
import struct

import pytest

from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.dialect import new_codec
from ppg_sitl.sitl.mavlink.fastpack import Frame

_INT = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
        "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
        "int64_t": (-2**63, 2**63 - 1)}


def _value(rnd, typ, zero):
    if typ in _INT:
        lo, hi = _INT[typ]
        return 0 if zero else rnd.randint(lo, hi)
    if typ == "float":
        return 0.0 if zero else struct.unpack("<f", struct.pack("<f", rnd.uniform(-1e6, 1e6)))[0]
    return 0.0 if zero else rnd.uniform(-1e9, 1e9)  # double


def _random_message(cls, rnd, zero_tail):
    args = []
    n = len(cls.fieldnames)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))  # wire order; fieldtypes: declared
    for i, (name, typ) in enumerate(zip(cls.fieldnames, cls.fieldtypes)):
        length = lengths[name]
        zero = zero_tail and i >= n // 2  # zeros at the end exercise the MAVLink 2 truncation
        if typ == "char":
            k = 0 if zero else rnd.randint(0, length)
            args.append(bytes(rnd.choice(b"abcXYZ_0189") for _ in range(k)))
        elif length:
            args.append([_value(rnd, typ, zero) for _ in range(length)])
        else:
            args.append(_value(rnd, typ, zero))
    return cls(*args)


def _same_bytes(msg, sysid=7, compid=1):
    codec = new_codec(sysid, compid)
    frame = Frame(msg, sysid, compid)
    for seq in (0, 1, 200, 255):
        codec.seq = seq
        assert frame.with_seq(seq) == msg.pack(codec), (msg.get_type(), seq)


@pytest.mark.parametrize("zero_tail", [False, True])
def test_every_dialect_message_frames_like_pymavlink(zero_tail):
    rnd = random.Random(11)
    classes = sorted(set(M.mavlink_map.values()), key=lambda c: c.id)
    assert len(classes) > 200
    for cls in classes:
        for _ in range(3):
            _same_bytes(_random_message(cls, rnd, zero_tail))


def test_all_zero_payload_keeps_one_byte_and_decodes():
    msg = M.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0)
    buf = Frame(msg, 1, 1).with_seq(9)
    assert buf[1] == 1
    parser = new_codec(255, 190)
    out = parser.parse_buffer(buf)
    assert out and out[0].get_type() == "HEARTBEAT" and out[0].get_seq() == 9


def test_the_vehicles_own_telemetry_frames_like_pymavlink(tmp_path):
    from ppg_sitl.sitl.mavlink.streams import DEFAULT_RATES_HZ, statustext_msgs
    from ppg_sitl.sitl.process import SitlConfig, VehicleProcess

    p = VehicleProcess(SitlConfig(gcs=None, api=("127.0.0.1", 0), tlog=False, autopilot=None,
                                  log_dir=str(tmp_path)))
    try:
        for _ in range(50):
            p.step()
        p.mixer.rc_override(p.t, M.MAVLink_rc_channels_override_message(1, 1, 1900, 1500, 1200, 0, 0, 0, 0, 0))
        p.step()
        msgs = [p.telemetry.encode(mid) for mid in DEFAULT_RATES_HZ]
        msgs = [m for m in msgs if m is not None]
        assert len(msgs) >= 15
        msgs += statustext_msgs("x" * 120, M.MAV_SEVERITY_WARNING, 3) + statustext_msgs("ok", 6, 0)
        msgs += p.modes.available_modes(0)
        msgs.append(p.param_proto.value_msg(0))
        for m in msgs:
            _same_bytes(m, p.sysid, p.compid)
    finally:
        p.close()
