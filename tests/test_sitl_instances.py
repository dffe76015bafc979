"""Several vehicles on one ground station: --instance sets the system id and the API port; --out adds
an endpoint; each vehicle answers only what is addressed to it (or broadcast)."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from ppg_sitl.sitl.mavlink.dialect import mavlink as M
from ppg_sitl.testing.sitl_vehicle import free_udp_port

pytestmark = pytest.mark.slow  # vehicle subprocesses over UDP


def _listener(port):
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                      dialect="common")


def _port_free(port):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


WAIT_S = 90.0  # a timeout only: two cold starts on a loaded machine (numba cache compile ~25 s each)


def _heartbeats(conn, want, n_each=2, timeout=WAIT_S, acks=None):
    """Heartbeats per system id until every id in ``want`` has sent ``n_each`` (1 Hz simulated:
    each vehicle's clock ran >= n_each - 1 s meanwhile) or ``timeout`` wall seconds went by.
    COMMAND_ACKs seen on the way are appended to ``acks`` (their source system ids)."""
    seen = {}
    end = time.monotonic() + timeout
    while time.monotonic() < end and any(seen.get(i, 0) < n_each for i in want):
        m = conn.recv_match(type=["HEARTBEAT", "COMMAND_ACK"], blocking=True, timeout=0.2)
        if m is None:
            continue
        if m.get_type() == "COMMAND_ACK":
            if acks is not None:
                acks.append(m.get_srcSystem())
            continue
        seen[m.get_srcSystem()] = seen.get(m.get_srcSystem(), 0) + 1
    return seen


def test_two_instances_share_a_gcs_and_have_their_own_api_ports():
    n0, n1 = 7, 8  # API ports 14547, 14548
    if not (_port_free(14540 + n0) and _port_free(14540 + n1)):
        pytest.skip("API ports 14547/14548 in use on this machine")
    gcs_port, out_port = free_udp_port(), free_udp_port()
    gcs, out = _listener(gcs_port), _listener(out_port)
    api0, api1 = _listener(14540 + n0), _listener(14540 + n1)
    procs = []
    try:
        for n, extra in ((n0, ["--out", f"127.0.0.1:{out_port}"]), (n1, [])):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "ppg_sitl.cli", "run", "--no-autopilot", "--no-tlog", "--instance", str(n),
                 "--gcs-port", str(gcs_port), *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
        seen = _heartbeats(gcs, {n0 + 1, n1 + 1})
        assert set(seen) == {n0 + 1, n1 + 1}, seen  # both vehicles on the one GCS port, ids N+1
        # each API port and --out carry one vehicle only: 3 heartbeats of it (>= 2 s of both
        # vehicles' clocks, which run together at x1) and none of the other
        assert set(_heartbeats(api0, {n0 + 1}, 3)) == {n0 + 1}
        assert set(_heartbeats(api1, {n1 + 1}, 3)) == {n1 + 1}
        assert set(_heartbeats(out, {n0 + 1}, 3)) == {n0 + 1}  # --out only on the first
        # a command to system n1+1 on the shared link (pymavlink sends it to both vehicles) is
        # answered by that vehicle alone
        while gcs.recv_match(blocking=False) is not None:
            pass
        gcs.mav.command_long_send(n1 + 1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                  0, 0, 0, 0, 0, 0)
        # counted, not timed: the ACK, then 3 more heartbeats from each vehicle (both received the
        # command at once and have stepped >= 2 simulated seconds since: any answer would be here)
        acks = []
        end = time.monotonic() + WAIT_S
        while not acks and time.monotonic() < end:
            m = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
            if m is not None:
                acks.append(m.get_srcSystem())
        _heartbeats(gcs, {n0 + 1, n1 + 1}, 3, acks=acks)
        assert acks == [n1 + 1]
        assert all(p.poll() is None for p in procs)
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        for c in (gcs, out, api0, api1):
            c.close()
