"""A landed or stopped vehicle goes on serving every protocol (issue 9 section 5, "silence after
a stop"): heartbeats, the whole parameter list, mission uploads with their re-requests and
timeouts, commands.  Against a real ``ppg-sitl run`` subprocess, stopped by touchdown (the
model, ``--start-agl 5``) and by leaving the model's domain (a stand-in that fails at 1 s).
"""

from __future__ import annotations

import math
import struct
import time

import pytest

from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.testing.fakesim import FakeSimulation
from ppg_sitl.testing.sitl_vehicle import SitlVehicle

FAIL_AT_S = 1.0


class _FailingSim(FakeSimulation):
    """The kinematic stand-in, leaving its domain at FAIL_AT_S (state NaN, status failed)."""

    def step(self):
        super().step()
        if self.status == "flying" and self.t >= FAIL_AT_S:
            self.status, self.status_text = "failed", "test: left the domain on purpose"
            self.pos[:] = math.nan


def failing_sim(vehicle, home, seed, start_agl_m):
    """``--sim tests.test_stopped_vehicle:failing_sim``."""
    return _FailingSim(vehicle, home=home, seed=seed, ground_depth_m=start_agl_m)


def _wait_text(v: SitlVehicle, word: str, timeout: float = 60.0) -> str:
    m = v.recv("STATUSTEXT", timeout, cond=lambda m: word in m.text)
    assert m is not None, f"no STATUSTEXT with {word!r}; output:\n{v.stop()}"
    return m.text


def _all_params(v: SitlVehicle, timeout: float = 30.0) -> tuple[int, set]:
    v.drain()
    v.mav.param_request_list_send(v.sysid, 1)
    first = v.recv("PARAM_VALUE", timeout)
    assert first is not None, "no PARAM_VALUE after PARAM_REQUEST_LIST"
    count, seen = first.param_count, {first.param_index}
    deadline = time.monotonic() + timeout
    while len(seen) < count and time.monotonic() < deadline:
        m = v.recv("PARAM_VALUE", 2.0)
        if m is not None:
            seen.add(m.param_index)
    return count, seen


def _upload_with_a_missed_request(v: SitlVehicle) -> None:
    """Two items; the first request is ignored, so the vehicle must re-request it (its timer)."""
    v.drain()
    v.mav.mission_count_send(v.sysid, 1, 2, M.MAV_MISSION_TYPE_MISSION)
    r0 = v.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST"], 10.0)
    assert r0 is not None and r0.seq == 0
    again = v.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST"], 10.0)  # re-requested, not answered
    assert again is not None and again.seq == 0
    lat, lon = 473977420, 85455940
    for seq in (0, 1):
        if seq:
            r = v.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST"], 10.0, cond=lambda m: m.seq == 1)
            assert r is not None
        v.mav.mission_item_int_send(v.sysid, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                    M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 10, 0, math.nan,
                                    lat + 1000 * seq, lon, 100.0, M.MAV_MISSION_TYPE_MISSION)
    ack = v.recv("MISSION_ACK", 10.0)
    assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
    v.mav.mission_request_list_send(v.sysid, 1, M.MAV_MISSION_TYPE_MISSION)
    cnt = v.recv("MISSION_COUNT", 10.0)
    assert cnt is not None and cnt.count == 2


def _serves_everything(v: SitlVehicle) -> None:
    assert v.recv("HEARTBEAT", 10.0) is not None
    count, seen = _all_params(v)
    assert count > 50 and len(seen) == count, (count, len(seen))
    _upload_with_a_missed_request(v)
    ack = v.command_long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=10.0)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert v.recv("AUTOPILOT_VERSION", 10.0) is not None
    ack = v.set_interval(M.MAVLINK_MSG_ID_SYS_STATUS, 5.0)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    hb = v.recv("HEARTBEAT", 10.0)
    assert hb is not None
    assert v.alive()


@pytest.mark.slow
def test_landed_vehicle_serves_every_protocol():
    with SitlVehicle("--start-agl", "5", "--speedup", "4") as v:
        assert v.wait_heartbeat() is not None
        _wait_text(v, "Touchdown")
        _serves_everything(v)
        st = v.recv("EXTENDED_SYS_STATE", 10.0)
        assert st is not None and st.landed_state == M.MAV_LANDED_STATE_ON_GROUND


@pytest.mark.slow
def test_vehicle_stopped_out_of_domain_serves_every_protocol():
    with SitlVehicle("--speedup", "2", sim="tests.test_stopped_vehicle:failing_sim") as v:
        assert v.wait_heartbeat() is not None
        _wait_text(v, "Simulation failed")  # (the rest of the text comes in a second chunk)
        _serves_everything(v)
        hb = v.recv("HEARTBEAT", 10.0)
        assert hb.system_status == M.MAV_STATE_EMERGENCY
        # and no flight state from a stopped vehicle (it has none)
        types = {m.get_type() for m in v.collect(1.5)}
        assert "HEARTBEAT" in types
        assert not types & {"ATTITUDE", "GLOBAL_POSITION_INT", "HIGHRES_IMU", "VFR_HUD"}, types


def _process(tmp_path, **kw):
    from ppg_sitl.sitl.process import SitlConfig, VehicleProcess
    from ppg_sitl.testing.fakesim import FAKE

    cfg = SitlConfig(sim=FAKE, gcs=None, api=("127.0.0.1", 0), autopilot=None, speedup=math.inf,
                     log_dir=str(tmp_path), **kw)
    p = VehicleProcess(cfg)
    sent = []
    p.links.emit = lambda msg, eps, _e=p.links.emit: (sent.append(msg), _e(msg, eps))[1]
    return p, sent


def test_failing_encoder_packer_or_tlog_does_not_stop_the_vehicle(tmp_path, caplog):
    """An encoder that raises, a message that will not pack, a telemetry log that cannot be
    written: each is counted and logged, and the vehicle steps on, sending the rest."""
    p, sent = _process(tmp_path, tlog=True)

    def boom():
        raise OverflowError("an encoder that raises")

    def unpackable(msg, eps, _e=p.links.emit):
        if msg.get_type() == "HOME_POSITION":
            raise struct.error("argument out of range")  # what an int32 overflow raised in packing
        return _e(msg, eps)

    p.telemetry.encoders[M.MAVLINK_MSG_ID_SYSTEM_TIME] = boom
    p.links.emit = unpackable
    with caplog.at_level("WARNING", logger="ppg_sitl.sitl.process"):
        for _ in range(800):
            p.step()
    assert p.counts["service_errors"] >= 2
    assert "telemetry 2 raised OverflowError" in caplog.text  # SYSTEM_TIME
    assert "sending HOME_POSITION raised error" in caplog.text
    p.links.emit = unpackable.__defaults__[0]  # packing works again
    p.logs.tlog._f.close()  # writes now raise ValueError (as a full disk raises OSError)
    for _ in range(400):
        p.step()
    assert p.tlog is None  # the log stopped; the vehicle did not
    texts = [m.text for m in sent if m.get_type() == "STATUSTEXT"]
    assert any("Telemetry log stopped" in t for t in texts)
    n = len(sent)
    for _ in range(400):
        p.step()
    assert "HEARTBEAT" in {m.get_type() for m in sent[n:]}  # still talking
    assert p.k == 1600 and not p.failed
    p.close()
