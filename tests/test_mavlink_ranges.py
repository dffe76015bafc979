"""Values that end up in integer fields: refused when a command or mission item arrives, saturated
when a message is framed.  Driven in-process (a VehicleProcess on the stand-in sim, no sockets
used), with every request packed and parsed by pymavlink as it would arrive."""

from __future__ import annotations

import math

import pytest

from ppg_sitl.sitl.mavlink import fastpack
from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.dialect import new_codec
from ppg_sitl.sitl.mavlink.fastpack import Frame

NAN, INF = float("nan"), float("inf")
HUGE = 3.4e38


@pytest.fixture
def vehicle(tmp_path):
    from ppg_sitl.sitl.process import SitlConfig, VehicleProcess

    p = VehicleProcess(SitlConfig(gcs=None, api=("127.0.0.1", 0), tlog=False, autopilot=None,
                                  sim="ppg_sitl.testing.fakesim:create_sim", log_dir=str(tmp_path)))
    sent = []
    p._emit = lambda msg, endpoints: sent.append(msg)
    p.sent = sent
    p.gcs_codec = new_codec(255, 190)
    p.gcs_parser = new_codec(1, 1)
    yield p
    p.close()


def arrive(p, msg):
    """``msg`` packed by a GCS (255/190), parsed, and handled by the vehicle; the replies."""
    buf = msg.pack(p.gcs_codec)
    (wire,) = p.gcs_parser.parse_buffer(buf)
    n0 = len(p.sent)
    p.handle(wire)
    return p.sent[n0:]


def command(p, cmd, *params, as_int=False):
    params = list(params) + [0.0] * (7 - len(params))
    if as_int:
        x, y = (int(v) for v in params[4:6])
        msg = M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL, cmd, 0, 0, *params[:4], x, y,
                                            params[6])
    else:
        msg = M.MAVLink_command_long_message(1, 1, cmd, 0, *params)
    out = arrive(p, msg)
    acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1, out
    return acks[0].result, out


def frames_and_decodes(msg):
    buf = Frame(msg, 1, 1).with_seq(3)
    (back,) = new_codec(255, 190).parse_buffer(buf)
    return back


# --- framing ------------------------------------------------------------------------------
def test_out_of_range_values_are_saturated_to_the_field_type():
    n0 = fastpack.counts["saturated"]
    msg = M.MAVLink_home_position_message(int(HUGE * 1e7), -2**40, NAN, INF, 1e300, -1e300,
                                          [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, -5)
    back = frames_and_decodes(msg)
    assert fastpack.counts["saturated"] == n0 + 1
    assert (back.latitude, back.longitude, back.altitude) == (2**31 - 1, -2**31, 0)
    assert back.x == INF and back.y == fastpack.FLT_MAX and back.z == -fastpack.FLT_MAX
    assert back.time_usec == 0
    gpi = M.MAVLink_global_position_int_message(1.5, 2**31, -2**31 - 1, -INF, NAN, 40000, -40000, 1e9, -3)
    back = frames_and_decodes(gpi)
    assert (back.time_boot_ms, back.lat, back.lon, back.alt, back.relative_alt) == (2, 2**31 - 1, -2**31,
                                                                                  -2**31, 0)
    assert (back.vx, back.vy, back.vz, back.hdg) == (32767, -32768, 32767, 0)


def test_in_range_values_keep_pymavlink_bytes():
    msg = M.MAVLink_home_position_message(473977420, 85455940, 488000, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                          0.0, 0.0, 0.0, 12345)
    codec = new_codec(1, 1)
    codec.seq = 3
    n0 = fastpack.counts["saturated"]
    assert Frame(msg, 1, 1).with_seq(3) == msg.pack(codec)
    assert fastpack.counts["saturated"] == n0


# --- DO_SET_HOME ----------------------------------------------------------------------------
@pytest.mark.parametrize("as_int", [False, True])
@pytest.mark.parametrize("alt", [HUGE, -HUGE, 1e7, NAN, INF])
def test_set_home_with_an_altitude_no_field_can_hold_is_denied(vehicle, as_int, alt):
    p = vehicle
    home0 = p.home
    lat, lon = (47.4 * 1e7, 8.5 * 1e7) if as_int else (47.4, 8.5)
    result, _ = command(p, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, alt, as_int=as_int)
    assert result == M.MAV_RESULT_DENIED
    assert p.home == home0
    for _ in range(20):
        p.step()
    for mid in (M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        p.send_now(mid)


def test_set_home_in_range_is_accepted_and_reported(vehicle):
    p = vehicle
    result, out = command(p, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 47.4, 8.5, 1200.0)
    assert result == M.MAV_RESULT_ACCEPTED
    home = [m for m in out if m.get_type() == "HOME_POSITION"]
    assert home and home[-1].altitude == 1200000
    assert abs(home[-1].latitude - 474000000) <= 474000000 * 2.0**-23  # param5 is a float32


def test_home_position_saturates_even_when_home_is_out_of_range(vehicle):
    """Defence in depth: a home set behind the command's back still frames."""
    p = vehicle
    p.home = (47.4, 8.5, HUGE)
    p.step()
    for mid in (M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        m = p.telemetry.encode(mid)
        back = frames_and_decodes(m)
        assert all(math.isfinite(v) for v in back.to_dict().values() if isinstance(v, float))


# --- message intervals --------------------------------------------------------------------
@pytest.mark.parametrize("mid", [NAN, -1.0, -INF, INF, 1e9, 65536.0, 33.5])
def test_get_message_interval_of_an_impossible_id_is_denied(vehicle, mid):
    result, out = command(vehicle, M.MAV_CMD_GET_MESSAGE_INTERVAL, mid)
    assert result == M.MAV_RESULT_DENIED
    assert not [m for m in out if m.get_type() == "MESSAGE_INTERVAL"]


def test_get_message_interval_answers_every_valid_id(vehicle):
    p = vehicle
    result, out = command(p, M.MAV_CMD_GET_MESSAGE_INTERVAL, 9999)
    assert result == M.MAV_RESULT_ACCEPTED
    (mi,) = [m for m in out if m.get_type() == "MESSAGE_INTERVAL"]
    assert (mi.message_id, mi.interval_us) == (9999, 0)  # common.xml: 0 = not available
    result, out = command(p, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
    (mi,) = [m for m in out if m.get_type() == "MESSAGE_INTERVAL"]
    assert mi.interval_us == 100000
    command(p, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    _, out = command(p, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
    assert [m.interval_us for m in out if m.get_type() == "MESSAGE_INTERVAL"] == [-1]


@pytest.mark.parametrize("mid, iv", [(NAN, 1000), (M.MAVLINK_MSG_ID_ATTITUDE, 2**31), (-30, 1000),
                                     (M.MAVLINK_MSG_ID_ATTITUDE, NAN), (2**24, 1000), (30.25, 1000)])
def test_set_message_interval_that_could_not_be_reported_is_denied(vehicle, mid, iv):
    p = vehicle
    before = p.streams.interval_us(M.MAVLINK_MSG_ID_ATTITUDE)
    result, _ = command(p, M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, iv)
    assert result == M.MAV_RESULT_DENIED
    assert p.streams.interval_us(M.MAVLINK_MSG_ID_ATTITUDE) == before


@pytest.mark.parametrize("mid", [NAN, -1, 2**24, 1e30])
def test_request_message_with_an_impossible_id_is_denied(vehicle, mid):
    result, _ = command(vehicle, M.MAV_CMD_REQUEST_MESSAGE, mid)
    assert result == M.MAV_RESULT_DENIED
