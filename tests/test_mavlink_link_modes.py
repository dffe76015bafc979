"""Modes on the wire, the GCS-link failsafe and MAVLink signing.

Units first (the mode service, the mode-map writer, the link monitor with a
fake clock), then the vehicle subprocess over real UDP with a pymavlink
client: the standard-modes messages, DO_SET_MODE in MAVSDK's and MAVProxy's
forms, a GCS whose heartbeat stops, and signed links.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from ppg_sitl.sitl.mavlink.command_protocol import Command
from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.sitl.mavlink.gcs_link import GcsLink
from ppg_sitl.sitl.mavlink.modes import (
    MANUAL,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_MAIN_AUTO,
    FlightMode,
    ModeService,
    decode_do_set_mode,
    write_mavproxy_mode_map,
)
from ppg_sitl.sitl.mavlink.signing import key_from_text
from ppg_sitl.testing.sitl_vehicle import SitlVehicle

CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MISSION = FlightMode("MISSION", PX4_MAIN_AUTO, PX4_AUTO_MISSION, standard=M.MAV_STANDARD_MODE_MISSION)
LOITER = FlightMode("LOITER", PX4_MAIN_AUTO, PX4_AUTO_LOITER, standard=M.MAV_STANDARD_MODE_ORBIT)


class _Owner:
    modes = (MANUAL, MISSION, LOITER)

    def __init__(self):
        self.custom_mode = MANUAL.custom_mode
        self.refuse = set()

    def set_mode(self, mode):
        if mode.name in self.refuse:
            return False
        self.custom_mode = mode.custom_mode
        return True


def _cmd(command, *p):
    p = list(p) + [0.0] * (7 - len(p))
    return Command(command, tuple(float(x) for x in p), (255, 190))


def _service():
    sent, events = [], []
    owner = _Owner()
    return ModeService(owner, sent.append, sent.append, events.append), owner, sent, events


# --------------------------------------------------------------------------- units
def test_do_set_mode_both_layouts_decode_to_the_same_number():
    full = MISSION.custom_mode
    assert full == (4 << 16) | (4 << 24)
    assert decode_do_set_mode(CUSTOM, 4, 4) == full  # MAVSDK: PX4 main / sub
    assert decode_do_set_mode(CUSTOM, full, 0) == full  # MAVProxy with a mode map: the number
    assert decode_do_set_mode(0, 4, 4) is None  # no custom-mode flag
    assert decode_do_set_mode(CUSTOM, float("nan"), 0) is None
    assert decode_do_set_mode(CUSTOM, -1, 0) is None
    assert decode_do_set_mode(CUSTOM, 4, 300) is None


def test_mode_service_switches_refuses_and_reports():
    svc, owner, sent, events = _service()
    svc.poll()
    assert sent and sent[-1].get_type() == "CURRENT_MODE" and sent[-1].custom_mode == MANUAL.custom_mode
    assert svc.cmd_do_set_mode(_cmd(176, CUSTOM, 4, 4)) == M.MAV_RESULT_ACCEPTED
    assert owner.custom_mode == MISSION.custom_mode
    assert sent[-1].get_type() == "CURRENT_MODE" and sent[-1].standard_mode == M.MAV_STANDARD_MODE_MISSION
    assert events == ["Mode MISSION"]
    assert svc.cmd_do_set_standard_mode(_cmd(262, M.MAV_STANDARD_MODE_ORBIT)) == M.MAV_RESULT_ACCEPTED
    assert owner.custom_mode == LOITER.custom_mode
    # a standard mode the vehicle does not have, an unknown number, a refusal
    assert svc.cmd_do_set_standard_mode(_cmd(262, M.MAV_STANDARD_MODE_LAND)) == M.MAV_RESULT_DENIED
    assert svc.cmd_do_set_mode(_cmd(176, CUSTOM, 7 << 16)) == M.MAV_RESULT_DENIED
    owner.refuse.add("MANUAL")
    assert svc.cmd_do_set_mode(_cmd(176, CUSTOM, MANUAL.custom_mode)) == M.MAV_RESULT_DENIED
    assert owner.custom_mode == LOITER.custom_mode
    cur = svc.current_mode_msg()
    assert cur.custom_mode == LOITER.custom_mode and cur.intended_custom_mode == MANUAL.custom_mode


def test_available_modes_all_and_by_index():
    svc, *_ = _service()
    all_ = svc.available_modes(0)
    assert [m.mode_index for m in all_] == [1, 2, 3] and {m.number_modes for m in all_} == {3}
    assert [m.custom_mode for m in all_] == [MANUAL.custom_mode, MISSION.custom_mode, LOITER.custom_mode]
    # custom modes carry a name, standard ones the standard number
    assert all_[0].standard_mode == M.MAV_STANDARD_MODE_NON_STANDARD
    assert all_[0].mode_name.rstrip("\x00") == "MANUAL"
    assert all_[1].standard_mode == M.MAV_STANDARD_MODE_MISSION
    assert svc.available_modes(2)[0].custom_mode == MISSION.custom_mode
    assert svc.available_modes(4) == [] and svc.available_modes(-1) == []
    packed = all_[0].pack(M.MAVLink(None, 1, 1))  # encodes in the development dialect
    assert len(packed) > 12


def test_mode_owner_must_be_consistent():
    class Dup(_Owner):
        modes = (MANUAL, FlightMode("MANUAL2", 1))

    with pytest.raises(ValueError, match="unique"):
        ModeService(Dup(), print, print)


def test_mode_map_is_merged_and_read_by_pymavlink(tmp_path):
    path = tmp_path / ".pymavlink" / "custom_mode_map.json"
    path.parent.mkdir()
    path.write_text(json.dumps({"1": {"0": "OTHER"}}))
    write_mavproxy_mode_map((MANUAL, MISSION), 28, path)
    table = json.loads(path.read_text())
    assert table["1"] == {"0": "OTHER"}
    assert table["28"] == {str(MANUAL.custom_mode): "MANUAL", str(MISSION.custom_mode): "MISSION"}
    # pymavlink itself reads it from $HOME (what MAVProxy's `mode` uses)
    code = ("from pymavlink import mavutil; import json; "
            "print(json.dumps(mavutil.AP_MAV_TYPE_MODE_MAP.get(28)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "HOME": str(tmp_path)}, check=True).stdout
    assert json.loads(out) == {str(MANUAL.custom_mode): "MANUAL", str(MISSION.custom_mode): "MISSION"}
    # a broken file is named, not overwritten
    path.write_text("{not json")
    with pytest.raises(ValueError, match="custom_mode_map.json"):
        write_mavproxy_mode_map((MANUAL,), 28, path)
    assert path.read_text() == "{not json"


def test_mode_map_cli_writes_the_default_path(tmp_path):
    r = subprocess.run([sys.executable, "-m", "ppg_sitl.cli", "mode-map"], capture_output=True, text=True,
                       timeout=120, env={**os.environ, "HOME": str(tmp_path)})
    assert r.returncode == 0, r.stderr
    table = json.loads((tmp_path / ".pymavlink" / "custom_mode_map.json").read_text())
    assert table["28"][str(MANUAL.custom_mode)] == "MANUAL"


class _Hb:
    def __init__(self, typ, sysid=255, compid=190):
        self.type, self._s, self._c = typ, sysid, compid

    def get_srcSystem(self):
        return self._s

    def get_srcComponent(self):
        return self._c


def test_gcs_link_needs_silence_in_both_clocks():
    wall = [100.0]
    changes = []
    link = GcsLink(timeout_s=2.0, on_change=lambda lost, text: changes.append((lost, text)),
                   clock=lambda: wall[0])
    link.poll(50.0)
    assert not link.lost  # never heard a GCS: nothing to lose
    link.heartbeat(0.0, _Hb(M.MAV_TYPE_FIXED_WING))  # another vehicle's heartbeat does not count
    assert link.last_sim is None
    link.heartbeat(0.0, _Hb(M.MAV_TYPE_GCS))
    link.poll(100.0)  # fast-forward: 100 s simulated, 0 s wall
    assert not link.lost
    wall[0] += 3.0
    link.poll(1.0)  # slow motion: 3 s wall, 1 s simulated
    assert not link.lost
    link.poll(3.0)
    assert link.lost and link.failsafe and changes[-1][0] is True and "no heartbeat" in changes[-1][1]
    link.heartbeat(3.5, _Hb(M.MAV_TYPE_GCS))
    assert not link.lost and changes[-1] == (False, "GCS link regained")
    link.enabled = False
    wall[0] += 10
    link.poll(20.0)
    assert link.lost and not link.failsafe


# --------------------------------------------------------------------- subprocess
def _gcs_heartbeat(v):
    v.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)


def test_standard_modes_and_do_set_mode_over_udp():
    with SitlVehicle("--speedup", "1", dialect="development") as v:
        assert v.wait_heartbeat() is not None
        ack = v.command_long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        am = v.recv("AVAILABLE_MODES", 5)
        assert am is not None and am.number_modes == 1 and am.mode_index == 1
        assert am.custom_mode == MANUAL.custom_mode and am.mode_name.rstrip("\x00") == "MANUAL"
        ack = v.command_long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 2)
        assert ack.result == M.MAV_RESULT_DENIED  # there is no second mode
        cur = v.recv("CURRENT_MODE", 5)  # streamed at 0.5 Hz
        assert cur is not None and cur.custom_mode == MANUAL.custom_mode
        # MAVSDK's form (PX4 main mode 1), MAVProxy's form (the full number), then a mode it lacks
        assert v.command_long(M.MAV_CMD_DO_SET_MODE, CUSTOM, 1, 0).result == M.MAV_RESULT_ACCEPTED
        assert v.command_long(M.MAV_CMD_DO_SET_MODE, CUSTOM, MANUAL.custom_mode).result == M.MAV_RESULT_ACCEPTED
        assert v.command_long(M.MAV_CMD_DO_SET_MODE, CUSTOM, 4, 4).result == M.MAV_RESULT_DENIED
        assert (v.command_long(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_MISSION).result
                == M.MAV_RESULT_DENIED)
        v.mav.set_mode_send(v.sysid, CUSTOM, MISSION.custom_mode)  # SET_MODE: no ACK, no change
        hb = v.recv("HEARTBEAT", 3)
        assert hb.custom_mode == MANUAL.custom_mode and hb.base_mode & CUSTOM
        assert v.alive()


def test_gcs_heartbeat_loss_failsafe_and_regain():
    with SitlVehicle("--speedup", "1", "--param", "FS_GCS_TIMEOUT=1.5") as v:
        assert v.wait_heartbeat() is not None
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:  # a GCS beating at 4 Hz: no failsafe
            _gcs_heartbeat(v)
            assert v.recv("STATUSTEXT", 0.25, cond=lambda m: "GCS link" in m.text) is None
        lost = v.recv("STATUSTEXT", 6, cond=lambda m: "GCS link lost" in m.text)
        assert lost is not None and lost.severity == M.MAV_SEVERITY_CRITICAL
        hb = v.recv("HEARTBEAT", 3)
        assert hb.system_status == M.MAV_STATE_CRITICAL
        _gcs_heartbeat(v)
        assert v.recv("STATUSTEXT", 3, cond=lambda m: "GCS link regained" in m.text) is not None
        hb = v.recv("HEARTBEAT", 3, cond=lambda m: m.system_status == M.MAV_STATE_ACTIVE)
        assert hb is not None
        # FS_GCS_ENABLE = 0: a loss is not a failsafe
        assert v.set_param("FS_GCS_ENABLE", 0).param_value == 0
        assert v.recv("STATUSTEXT", 4, cond=lambda m: "GCS link" in m.text) is None
        assert v.recv("HEARTBEAT", 3).system_status == M.MAV_STATE_ACTIVE


def test_signed_link_rejects_unsigned_and_forged_packets():
    key = key_from_text("ppg-sitl test passphrase")
    with SitlVehicle("--speedup", "1", "--signing-key", "ppg-sitl test passphrase") as v:
        hb = v.wait_heartbeat()
        assert hb is not None
        # the vehicle signs (incompatibility flag 0x01 and a 13-byte trailer)
        buf = bytes(hb.get_msgbuf())
        assert buf[2] & 0x01 and len(buf) == 12 + buf[1] + 13
        # an unsigned request is dropped
        assert v.get_param("SIM_WIND_SPD", timeout=2) is None
        # a client with a wrong key is dropped too
        v.conn.setup_signing(key_from_text("wrong"), sign_outgoing=True)
        assert v.get_param("SIM_WIND_SPD", timeout=2) is None
        # the right key: answered, and the vehicle's signatures verify
        v.conn.setup_signing(key, sign_outgoing=True)
        assert v.get_param("SIM_WIND_SPD", timeout=5) is not None
        good0 = v.mav.signing.goodsig_count
        assert v.recv("HEARTBEAT", 3) is not None and v.mav.signing.goodsig_count > good0
        assert v.alive()


def test_setup_signing_from_the_gcs_turns_signing_on_and_off(tmp_path):
    key = key_from_text("set by the gcs")
    with SitlVehicle("--speedup", "1", log_dir=str(tmp_path)) as v:
        assert v.wait_heartbeat() is not None
        assert v.get_param("SIM_WIND_SPD") is not None  # unsigned works before
        ts = int((time.time() - 1420070400) * 1e5)
        v.mav.setup_signing_send(v.sysid, 1, list(key), ts)
        assert v.recv("STATUSTEXT", 3, cond=lambda m: "Signing key set" in m.text) is not None
        assert v.get_param("SIM_WIND_SPD", timeout=2) is None  # now unsigned is dropped
        v.conn.setup_signing(key, sign_outgoing=True)
        assert v.get_param("SIM_WIND_SPD") is not None
        v.mav.setup_signing_send(v.sysid, 1, [0] * 32, 0)
        v.mav.signing.allow_unsigned_callback = lambda mav, msgid: True  # the answer comes unsigned
        assert v.recv("STATUSTEXT", 3, cond=lambda m: "Signing disabled" in m.text) is not None
        v.mav.signing.sign_outgoing = False
        assert v.get_param("SIM_WIND_SPD") is not None  # unsigned works again
        out = v.stop()
    # the key never reaches the tlog
    from pymavlink import mavutil

    tlogs = list(tmp_path.glob("*.tlog"))
    assert tlogs, out
    log = mavutil.mavlink_connection(str(tlogs[0]), dialect="development")
    types = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    assert "SETUP_SIGNING" not in types and "PARAM_VALUE" in types
    assert key not in tlogs[0].read_bytes()
