"""Mission upload and download through a lossy link (ppg_sitl.testing.relay: seeded, loopback,
10-30 % of the datagrams dropped each way), with two real clients:

* a pymavlink client that retries as QGroundControl's PlanManager does (1.5 s ack timeout,
  250 ms item-request timeout, 5 retries; MISSION_COUNT is resent only while no item has been
  requested; it never resends an item on its own, it relies on the vehicle re-requesting),
  with a user who presses "upload" again when a transfer fails;
* MAVSDK (mavsdk 4.x, MissionRawAsync) in a child process with hard timeouts, as in
  test_client_mavsdk.py.  Its upload answers every MISSION_REQUEST_INT, a repeated one too; so
  when the vehicle's re-request of the last item crosses that item, the vehicle completes, ACKs,
  and then gets the last item again: answered ACCEPTED as PX4 does (it was DENIED, and a lost
  first ACK then failed a stored upload).  A final ACK that is simply lost still fails MAVSDK's
  upload after its retries (it resends nothing unasked; PX4 behaves the same), and it gives up
  an item after 4 resends: the client retries a failed transfer, and every failure must be a
  timeout, never a refusal.

The vehicle (stand-in sim, real time) sends to the relay on its API port, and to a loss-free
pymavlink client on its GCS port that reads back the stored mission: it must equal the one sent.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import subprocess
import sys
import time

REPORT = "MAVSDK-LOSSY-REPORT "
N_ITEMS = 20
#: MAVSDK gives up an item after 4 resends (its transfer's retries) and fails an upload whose
#: final ACK is lost: measured here over 10 rounds of 20 items, uploads failed first time in
#: 2/1/4 rounds and downloads in 0/1/1 at 10/20/30 % loss each way, so the client, as an app
#: would, tries a failed transfer again, until a wall-clock budget per transfer is spent (a
#: timeout, not a threshold: at 30 % loss on a loaded machine one try took 1-14 s and a round
#: up to 36 s; the vehicle answered within 60 ms throughout, relay included, so the time is
#: MAVSDK's fixed 0.5 s retry timer times the losses, not a slow vehicle)
TRANSFER_BUDGET_S = 90.0
TRY_TIMEOUT_S = 45.0  #: one MAVSDK call (it fails on its own after a few seconds)
#: MAVSDK's TRANSFER_CANCELLED is the vehicle's MISSION_ACK OPERATION_CANCELLED, which it sends
#: only when an upload made no progress for 5 s (its protocol timeout, PX4's figure): a client
#: whose previous try timed out and whose new MISSION_COUNT was lost gets it
TIMEOUT_KINDS = ("TIMEOUT", "TRANSFER_CANCELLED")


def is_timeout(exc: BaseException) -> bool:
    """MAVSDK's own timeout kinds, or our per-try limit (asyncio's TimeoutError)."""
    return isinstance(exc, asyncio.TimeoutError) or any(k in str(exc) for k in TIMEOUT_KINDS)


def child_timeout_s(rounds: int) -> float:
    """The MAVSDK child's own limit: every transfer's budget, its last try and the start-up."""
    return rounds * 2 * (TRANSFER_BUDGET_S + TRY_TIMEOUT_S) + 60.0


def mission_items(n: int = N_ITEMS, salt: int = 0) -> list[dict]:
    """``n`` distinct waypoints (MISSION_ITEM_INT fields); param4 (yaw) NaN = unset, as QGC sends."""
    out = []
    for i in range(n):
        out.append(dict(seq=i, frame=6, command=16, current=int(i == 0), autocontinue=1,
                        param1=float(i % 3), param2=5.0 + i, param3=0.0, param4=math.nan,
                        x=465000000 + 1000 * i + salt, y=75000000 - 700 * i, z=100.0 + 2 * i + salt,
                        mission_type=0))
    return out


def same_item(a: dict, b: dict) -> bool:
    for k in ("seq", "frame", "command", "autocontinue", "x", "y", "mission_type"):
        if int(a[k]) != int(b[k]):
            return False
    for k in ("param1", "param2", "param3", "param4", "z"):
        x, y = float(a[k]), float(b[k])
        if not (x == y or (math.isnan(x) and math.isnan(y))):
            return False
    return True


# ---------------------------------------------------------------------------- MAVSDK (child)
async def _mavsdk_client(port: int, rounds: int) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync

    out: dict = {"rounds": []}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    mavsdk = Mavsdk(cfg)
    try:
        await asyncio.wait_for(mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}"), 10)
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        if system is None:
            out["error"] = "no autopilot in 30 s"
            return out
        mis = MissionRawAsync(system)
        for r in range(rounds):
            items = mission_items(salt=r + 1)
            res: dict = {"upload_errors": [], "download_errors": [], "sent": items}
            t0 = time.monotonic()
            res["upload_tries_s"], res["download_tries_s"] = [], []
            while time.monotonic() - t0 < TRANSFER_BUDGET_S:  # an app retries a failed transfer
                t1 = time.monotonic()
                try:
                    await asyncio.wait_for(mis.upload_mission([MissionItem(**it) for it in items]),
                                           TRY_TIMEOUT_S)
                    res["upload"] = "ok"
                    break
                except Exception as exc:  # noqa: BLE001 - recorded for the test to judge
                    res["upload_errors"].append(f"{type(exc).__name__}: {exc}")
                    if not is_timeout(exc):
                        break  # a refusal is not retried (the test fails on it)
                finally:
                    res["upload_tries_s"].append(round(time.monotonic() - t1, 2))
            res["upload_s"] = round(time.monotonic() - t0, 2)
            t0 = time.monotonic()
            while time.monotonic() - t0 < TRANSFER_BUDGET_S:
                t1 = time.monotonic()
                try:
                    got = await asyncio.wait_for(mis.download_mission(), TRY_TIMEOUT_S)
                    res["download"] = [{k: getattr(g, k) for k in items[0]} for g in got]
                    break
                except Exception as exc:  # noqa: BLE001
                    res["download_errors"].append(f"{type(exc).__name__}: {exc}")
                    if not is_timeout(exc):
                        break
                finally:
                    res["download_tries_s"].append(round(time.monotonic() - t1, 2))
            res["download_s"] = round(time.monotonic() - t0, 2)
            out["rounds"].append(res)
        return out
    finally:
        print(REPORT + json.dumps(out), flush=True)
        mavsdk.destroy()


if __name__ == "__main__":
    n_rounds = int(sys.argv[2])
    asyncio.run(asyncio.wait_for(_mavsdk_client(int(sys.argv[1]), n_rounds),
                                 child_timeout_s(n_rounds)))
    sys.exit(0)


# ---------------------------------------------------------------------------- the tests
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from ppg_sitl.sitl.mavlink.dialect import mavlink as M  # noqa: E402
from ppg_sitl.testing.relay import LossyRelay  # noqa: E402
from ppg_sitl.testing.sitl_vehicle import SitlVehicle, free_udp_port  # noqa: E402
from tests.optional_deps import require_module  # noqa: E402


class QgcLikeClient:
    """QGroundControl's PlanManager write and read sequences, over pymavlink."""

    ACK_TIMEOUT_S = 1.5
    ITEM_TIMEOUT_S = 0.25
    MAX_RETRY = 5

    def __init__(self, port: int, sysid: int = 1):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                               source_component=190, dialect="common")
        self.sysid = sysid
        self.error_acks: list[int] = []  #: MISSION_ACK results other than ACCEPTED, ever

    def close(self):
        self.conn.close()

    def _recv(self, types, deadline):
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(type=types, blocking=True, timeout=left)
            if m is not None and m.get_srcSystem() == self.sysid and getattr(m, "mission_type", 0) == 0:
                return m

    def upload(self, items: list[dict]) -> tuple[bool, str]:
        mav = self.conn.mav
        n = len(items)
        to_write = set(range(n))
        retry = 0
        mav.mission_count_send(self.sysid, 1, n, 0)
        deadline = time.monotonic() + self.ACK_TIMEOUT_S
        while True:
            m = self._recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], deadline)
            if m is None:
                if not to_write:
                    return False, "vehicle failed to send final ack"
                if 0 in to_write:  # MISSION_COUNT unanswered: try again
                    retry += 1
                    if retry > self.MAX_RETRY:
                        return False, "mission count: maximum retries exceeded"
                    mav.mission_count_send(self.sysid, 1, n, 0)
                    deadline = time.monotonic() + self.ACK_TIMEOUT_S
                    continue
                return False, "vehicle did not request all items"
            if m.get_type() == "MISSION_ACK":
                if m.type != M.MAV_MISSION_ACCEPTED:
                    self.error_acks.append(m.type)
                    return False, f"vehicle error {m.type}"
                return (True, "") if not to_write else (False, "accepted before every item was sent")
            if m.seq >= n:
                return False, f"requested item {m.seq} out of range"
            to_write.discard(m.seq)
            it = items[m.seq]
            mav.mission_item_int_send(self.sysid, 1, it["seq"], it["frame"], it["command"], int(m.seq == 0),
                                      it["autocontinue"], it["param1"], it["param2"], it["param3"],
                                      it["param4"], it["x"], it["y"], it["z"], 0)
            deadline = time.monotonic() + self.ACK_TIMEOUT_S

    def download(self) -> list | None:
        mav = self.conn.mav
        retry = 0
        while True:  # REQUEST_LIST until a MISSION_COUNT comes
            mav.mission_request_list_send(self.sysid, 1, 0)
            m = self._recv(["MISSION_COUNT"], time.monotonic() + self.ACK_TIMEOUT_S)
            if m is not None:
                break
            retry += 1
            if retry > self.MAX_RETRY:
                return None
        to_read = list(range(m.count))
        got: dict[int, object] = {}
        retry = 0
        while to_read:
            mav.mission_request_int_send(self.sysid, 1, to_read[0], 0)
            deadline = time.monotonic() + self.ITEM_TIMEOUT_S
            while True:
                it = self._recv(["MISSION_ITEM_INT"], deadline)
                if it is None:
                    retry += 1
                    if retry > self.MAX_RETRY:
                        return None
                    break  # request it again
                if it.seq in to_read:
                    to_read.remove(it.seq)
                    got[it.seq] = it
                    retry = 0
                    break
                deadline = time.monotonic() + self.ITEM_TIMEOUT_S  # not requested: timer put back
        mav.mission_ack_send(self.sysid, 1, M.MAV_MISSION_ACCEPTED, 0)
        return [got[k].to_dict() for k in sorted(got)]


def _stored(v: SitlVehicle) -> list[dict]:
    """The vehicle's mission, read over the loss-free GCS link."""
    v.drain()
    v.mav.mission_request_list_send(v.sysid, 1, 0)
    mc = v.recv("MISSION_COUNT", 5, cond=lambda m: m.mission_type == 0)
    assert mc is not None
    out = []
    for seq in range(mc.count):
        v.mav.mission_request_int_send(v.sysid, 1, seq, 0)
        it = v.recv("MISSION_ITEM_INT", 5, cond=lambda m, s=seq: m.seq == s)
        assert it is not None, seq
        out.append(it.to_dict())
    v.mav.mission_ack_send(v.sysid, 1, M.MAV_MISSION_ACCEPTED, 0)
    return out


def _assert_same(got: list[dict], sent: list[dict]):
    assert len(got) == len(sent)
    for g, s in zip(got, sent, strict=True):
        assert same_item(g, s), (g, s)


@pytest.fixture(scope="module")
def _shared_vehicle():
    """One vehicle for the module (a start-up costs 5-20 s): its API link goes through a relay
    whose loss and seed each test sets; the client side is always the same port."""
    client_port = free_udp_port()
    relay = LossyRelay(("127.0.0.1", client_port), 0.0, 0.0).start()
    v = SitlVehicle("--api-port", str(relay.vehicle_port), "--start-agl", "3000", "--speedup", "1",
                    sim="fake")
    try:
        assert v.wait_heartbeat(120), v.stop()
        yield v, relay, client_port
    finally:
        v.stop()
        relay.close()


@pytest.fixture
def lossy_vehicle(_shared_vehicle):
    """make(loss, seed) -> (vehicle, relay, client port): the relay now drops ``loss`` each way
    (seeded; counts from zero); the vehicle must be alive afterwards."""
    v, relay, client_port = _shared_vehicle

    def make(loss: float, seed: int):
        assert v.alive()
        relay.set_loss(loss, loss, seed)
        return v, relay, client_port

    yield make
    relay.set_loss(0.0, 0.0)


@pytest.mark.slow  # a vehicle subprocess; ~30 s each
@pytest.mark.parametrize("loss, seed", [(0.2, 2), (0.1, 1), (0.3, 3)])
def test_qgc_like_client_uploads_and_downloads_through_a_lossy_link(lossy_vehicle, loss, seed):
    v, relay, port = lossy_vehicle(loss, seed)
    client = QgcLikeClient(port)
    try:
        attempts = []
        for r in range(2):  # two missions in a row, each until the client reports success
            sent = mission_items(salt=r)
            for _ in range(8):  # the user presses "upload" again after a failure
                ok, why = client.upload(sent)
                attempts.append(why or "ok")
                if ok:
                    break
            assert ok, attempts
            _assert_same(_stored(v), sent)
            got = None
            for _ in range(10):  # at 30 % loss QGC's read fails about one time in two (measured)
                got = client.download()
                if got is not None:
                    break
            assert got is not None
            _assert_same(got, sent)
        # the vehicle never refused: every failure was a lost datagram the client gave up on
        assert client.error_acks == [], (client.error_acks, attempts)
        assert relay.counts["up_dropped"] > 0 and relay.counts["down_dropped"] > 0
        assert v.alive()
    finally:
        client.close()


@pytest.mark.slow  # a vehicle subprocess and MAVSDK; ~40 s each
@pytest.mark.parametrize("loss, seed", [(0.2, 5), (0.3, 6), (0.1, 4)])
def test_mavsdk_uploads_and_downloads_through_a_lossy_link(lossy_vehicle, tmp_path, loss, seed):
    require_module("mavsdk", "mavsdk")  # a skip locally, a failure under CI
    v, relay, port = lossy_vehicle(loss, seed)
    rounds = 3
    env = dict(os.environ, HOME=str(tmp_path))
    try:
        cp = subprocess.run([sys.executable, __file__, str(port), str(rounds)], capture_output=True,
                            text=True, timeout=child_timeout_s(rounds) + 60, env=env, cwd=tmp_path)
        stdout, stderr = cp.stdout, cp.stderr
    except subprocess.TimeoutExpired as exc:
        stdout = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        stderr = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
    lines = [ln for ln in stdout.splitlines() if ln.startswith(REPORT)]
    assert lines, f"no report from the MAVSDK child:\n{stdout[-3000:]}\n{stderr[-3000:]}"
    rep = json.loads(lines[-1][len(REPORT):])
    assert "error" not in rep, rep
    assert len(rep["rounds"]) == rounds
    for res in rep["rounds"]:
        brief = {k: res.get(k) for k in ("upload_errors", "upload_s", "download_errors", "download_s")}
        # a transfer may time out (MAVSDK ran out of retries on a lost datagram), never be refused:
        # before the fix the duplicate last item after a lost final ACK was answered DENIED
        for err in res["upload_errors"] + res["download_errors"]:
            assert err.startswith("TimeoutError") or any(k in err for k in TIMEOUT_KINDS), brief
        assert res.get("upload") == "ok", brief
        assert "download" in res, brief
        _assert_same(res["download"], res["sent"])
    print("MAVSDK tries per round (upload, download) and their seconds:",
          [(r["upload_tries_s"], r["download_tries_s"]) for r in rep["rounds"]])
    _assert_same(_stored(v), rep["rounds"][-1]["sent"])
    assert relay.counts["up_dropped"] > 0 and relay.counts["down_dropped"] > 0
    assert v.alive()
