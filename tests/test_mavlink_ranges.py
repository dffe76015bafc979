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


# --- missions ------------------------------------------------------------------------------
def _upload_start(p, n):
    out = arrive(p, M.MAVLink_mission_count_message(1, 1, n, 0))
    assert out[-1].get_type() == "MISSION_REQUEST_INT" and out[-1].seq == 0


def _wp(seq, lat=47.4, lon=8.5, z=100.0, params=(0.0, 10.0, 0.0, NAN), as_float=False,
        frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
    if as_float:
        f = {M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(frame, frame)
        return M.MAVLink_mission_item_message(1, 1, seq, f, 16, 0, 1, *params, lat, lon, z, 0)
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, 16, 0, 1, *params, lat, lon, z, 0)


BAD_ITEMS = [
    (dict(lat=NAN, as_float=True), M.MAV_MISSION_INVALID_PARAM5_X),
    (dict(lat=INF, as_float=True), M.MAV_MISSION_INVALID_PARAM5_X),
    (dict(lat=HUGE, as_float=True), M.MAV_MISSION_INVALID_PARAM5_X),
    (dict(lat=95.0, as_float=True), M.MAV_MISSION_INVALID_PARAM5_X),
    (dict(lon=-INF, as_float=True), M.MAV_MISSION_INVALID_PARAM6_Y),
    (dict(lon=1e30, as_float=True), M.MAV_MISSION_INVALID_PARAM6_Y),
    (dict(lat=2**31 - 1, lon=85000000), M.MAV_MISSION_INVALID_PARAM5_X),
    (dict(lat=474000000, lon=-2**31), M.MAV_MISSION_INVALID_PARAM6_Y),
    (dict(lat=474000000, lon=85000000, z=NAN), M.MAV_MISSION_INVALID_PARAM7),
    (dict(lat=474000000, lon=85000000, z=-INF), M.MAV_MISSION_INVALID_PARAM7),
    (dict(lat=474000000, lon=85000000, params=(INF, 0, 0, 0)), M.MAV_MISSION_INVALID_PARAM1),
    (dict(lat=474000000, lon=85000000, params=(0, 0, 0, -INF)), M.MAV_MISSION_INVALID_PARAM4),
    (dict(lat=1e9, lon=1e9, as_float=True, frame=M.MAV_FRAME_LOCAL_NED), M.MAV_MISSION_INVALID_PARAM5_X),
]


@pytest.mark.parametrize("kw, err", BAD_ITEMS)
def test_a_mission_item_no_field_can_hold_is_refused_with_its_error(vehicle, kw, err):
    p = vehicle
    _upload_start(p, 1)
    arrive(p, M.MAVLink_mission_count_message(1, 1, 2, 0))
    arrive(p, _wp(0, 474000000, 85000000))
    out = arrive(p, _wp(1, **kw))
    acks = [m for m in out if m.get_type() == "MISSION_ACK"]
    assert [a.type for a in acks] == [err]
    assert p.missions.items() == []  # the old (empty) mission stays
    out = arrive(p, M.MAVLink_mission_request_list_message(1, 1, 0))
    assert [m.count for m in out if m.get_type() == "MISSION_COUNT"] == [0]


def test_float_items_are_stored_with_the_int_scaling_and_download(vehicle):
    p = vehicle
    _upload_start(p, 3)
    arrive(p, _wp(0, 47.4, 8.5, as_float=True))
    arrive(p, _wp(1, 120.0, -35.0, as_float=True, frame=M.MAV_FRAME_LOCAL_NED))
    out = arrive(p, _wp(2, 3.0, 4.0, as_float=True, frame=M.MAV_FRAME_MISSION))
    assert out[-1].get_type() == "MISSION_ACK" and out[-1].type == M.MAV_MISSION_ACCEPTED
    items = p.missions.items()
    assert abs(items[0].x - 474000000) <= 474000000 * 2.0**-23 and math.isnan(items[0].param4)
    assert (items[1].x, items[1].y) == (1200000, -350000)
    assert (items[2].x, items[2].y) == (3, 4)
    for seq in range(3):
        out = arrive(p, M.MAVLink_mission_request_int_message(1, 1, seq, 0))
        (it,) = [m for m in out if m.get_type() == "MISSION_ITEM_INT"]
        assert (it.x, it.y) == (items[seq].x, items[seq].y)
        Frame(it, 1, 1).with_seq(0)


def test_the_last_item_resent_after_a_lost_final_ack_is_acked_again(vehicle):
    p = vehicle
    _upload_start(p, 2)
    arrive(p, _wp(0, 474000000, 85000000))
    out = arrive(p, _wp(1, 474000100, 85000000))
    assert out[-1].get_type() == "MISSION_ACK" and out[-1].type == M.MAV_MISSION_ACCEPTED
    stored = p.missions.items()
    # the ACK was lost: the client sends the last item again (MAVSDK) -> ACCEPTED, as PX4
    for _ in range(2):
        out = arrive(p, _wp(1, 474000100, 85000000))
        assert [(m.get_type(), m.type) for m in out] == [("MISSION_ACK", M.MAV_MISSION_ACCEPTED)]
    assert p.missions.items() == stored
    # an item with no upload in progress that is not that duplicate is still refused
    out = arrive(p, _wp(0, 474000000, 85000000))
    assert [(m.get_type(), m.type) for m in out] == [("MISSION_ACK", M.MAV_MISSION_DENIED)]
    # a new transfer forgets the old one
    arrive(p, M.MAVLink_mission_clear_all_message(1, 1, 0))
    out = arrive(p, _wp(1, 474000100, 85000000))
    assert [(m.get_type(), m.type) for m in out] == [("MISSION_ACK", M.MAV_MISSION_DENIED)]


def test_a_resent_previous_item_gets_the_request_again_and_others_are_ignored(vehicle):
    p = vehicle
    _upload_start(p, 3)
    arrive(p, _wp(0, 474000000, 85000000))
    out = arrive(p, _wp(0, 474000000, 85000000))  # our request for 1 was lost
    assert [(m.get_type(), m.seq) for m in out] == [("MISSION_REQUEST_INT", 1)]
    assert arrive(p, _wp(2, 474000000, 85000000)) == []  # out of order: ignored
    arrive(p, _wp(1, 474000000, 85000000))
    out = arrive(p, _wp(2, 474000000, 85000000))
    assert out[-1].get_type() == "MISSION_ACK" and out[-1].type == M.MAV_MISSION_ACCEPTED
    assert [i.seq for i in p.missions.items()] == [0, 1, 2]


@pytest.mark.parametrize("iv", [-1, 2e6, 1e9])
def test_heartbeat_cannot_be_silenced(vehicle, iv):
    p = vehicle
    result, _ = command(p, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, iv)
    assert result == M.MAV_RESULT_DENIED
    assert p.streams.interval_us(M.MAVLINK_MSG_ID_HEARTBEAT) == 1000000
    result, _ = command(p, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, 5e5)
    assert result == M.MAV_RESULT_ACCEPTED


def test_packable_saturates_in_place_for_pymavlink_signed_packing():
    from ppg_sitl.sitl.mavlink.signing import Signing

    msg = M.MAVLink_home_position_message(int(HUGE * 1e7), -2**40, NAN, INF, 1e300, -1e300,
                                          [1.0, 1e300, 0.0, 0.0], 0.0, 0.0, 0.0, -5)
    assert fastpack.packable(msg) is msg
    assert (msg.latitude, msg.longitude, msg.altitude, msg.time_usec) == (2**31 - 1, -2**31, 0, 0)
    assert msg.q[1] == fastpack.FLT_MAX and msg.y == fastpack.FLT_MAX
    codec = new_codec(1, 1)
    Signing(bytes(range(32))).attach(codec, outgoing=True)
    buf = msg.pack(codec)  # signed: pymavlink's own packer
    (back,) = new_codec(255, 190).parse_buffer(buf)
    assert back.latitude == 2**31 - 1
    st = M.MAVLink_statustext_message(6, b"hello", 0, 0)
    assert fastpack.packable(st) is st and st.text == "hello"  # in range: untouched


def test_request_data_stream_is_capped():
    from ppg_sitl.sitl.mavlink.streams import STREAM_MAX_HZ, StreamScheduler

    s = StreamScheduler(min_interval_s=0.0025)
    s.request_data_stream(M.MAV_DATA_STREAM_ALL, 65535, True, 0.0)
    assert s.interval_us(M.MAVLINK_MSG_ID_ATTITUDE) == round(1e6 / STREAM_MAX_HZ)
    assert s.set_interval_us(M.MAVLINK_MSG_ID_ATTITUDE, 2500, 0.0)  # one message: up to 400 Hz
    assert s.interval_us(M.MAVLINK_MSG_ID_ATTITUDE) == 2500
