"""The vehicle's MAVLink links: sending on every UDP endpoint, receiving, and routing what came.

:class:`Links` owns the endpoints (GCS, API, ``--out``), the sending codec and
the signing state.  :meth:`Links.emit` frames a message once per distinct
sequence number (sequence numbers count per link: a reply on one link must not
show as a lost packet on the others) and hands the bytes to every endpoint;
:meth:`Links.receive` drains a bounded number of datagrams per step.

:class:`MessageRouter` takes each received message to the protocol that serves
it (parameters, commands, missions, inputs, streams, heartbeats, modes,
signing) after dropping our own looped-back packets and those addressed to
another system or component; a reply goes back on the endpoint the request
came from.  A message that raises is counted as bad: no message stops the
vehicle.
"""

from __future__ import annotations

import logging
import time

from ppg_sitl.sitl.mavlink.dialect import mavlink, new_codec
from ppg_sitl.sitl.mavlink.endpoint import UdpEndpoint
from ppg_sitl.sitl.mavlink.fastpack import Frame, packable
from ppg_sitl.sitl.mavlink.ftp import ftp_nak
from ppg_sitl.sitl.mavlink.signing import Signing

M = mavlink
log = logging.getLogger("ppg_sitl.sitl.process")

MAX_DATAGRAMS_PER_TICK = 24  #: datagrams read per receive call, shared by the endpoints


class Links:
    """The UDP endpoints of one vehicle (``remotes``: the peers' addresses)."""

    def __init__(self, remotes, sysid: int, compid: int, signing_key: bytes | None = None,
                 allow_unsigned: bool = False):
        self.sysid = sysid
        self.compid = compid
        self.codec = new_codec(sysid, compid)
        self.endpoints: list[UdpEndpoint] = [UdpEndpoint(r) for r in remotes]
        self.signing = Signing(signing_key, allow_unsigned)
        self.signing.attach(self.codec, outgoing=True)
        for ep in self.endpoints:
            self.signing.attach(ep.parser)

    def emit(self, msg, endpoints) -> bytes:
        """Send ``msg`` on ``endpoints``; returns the bytes of one of the packets (for the log).

        Links whose counters agree share one packed buffer.  Unsigned packets are framed once and
        re-stamped per link (fastpack); signed ones go through pymavlink's codec, which holds the
        signing state."""
        if self.signing.enabled:
            codec = self.codec
            packable(msg)  # pymavlink's packer raises on a value that does not fit its field

            def pack(seq):
                codec.seq = seq
                return msg.pack(codec)
        else:
            pack = Frame(msg, self.sysid, self.compid).with_seq
        buf = None
        last_seq = -1
        for ep in endpoints:
            seq = ep.tx_seq
            if seq != last_seq:
                buf = pack(seq)
                last_seq = seq
            ep.send(buf)
            ep.tx_seq = (seq + 1) & 0xFF
        if buf is None:
            buf = pack(0)
        return buf

    def receive(self, counts: dict, budget: int = MAX_DATAGRAMS_PER_TICK):
        """``(message, endpoint)`` for what arrived, at most ``budget`` datagrams in all; bad
        datagrams are added to ``counts["bad_packets"]``."""
        per = max(1, budget // max(1, len(self.endpoints)))
        for ep in self.endpoints:
            bad0 = ep.bad_packets
            msgs = ep.receive(per)
            counts["bad_packets"] += ep.bad_packets - bad0
            for m in msgs:
                yield m, ep

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()


class MessageRouter:
    """Routes the messages received by ``process`` (a :class:`~ppg_sitl.sitl.process.VehicleProcess`)."""

    def __init__(self, process):
        self.p = process
        self.reply_ep: UdpEndpoint | None = None  #: the endpoint of the request being served

    def poll(self) -> None:
        """Receive (bounded) and handle what came."""
        p = self.p
        p.mixer.wall = time.monotonic()
        for m, ep in p.links.receive(p.counts):
            try:
                self.handle(m, ep)
            except Exception as exc:  # noqa: BLE001 - never let a message stop the vehicle
                p.counts["bad_packets"] += 1
                log.debug("message %s raised %s", m.get_type(), exc)

    def handle(self, msg, ep: UdpEndpoint | None = None) -> None:
        p = self.p
        p.counts["received"] += 1
        typ = msg.get_type()
        if p.logs.tlog is not None and typ != "SETUP_SIGNING":
            p.logs.packet(p.timestamp_us(), bytes(msg.get_msgbuf()))
        if msg.get_srcSystem() == p.sysid and msg.get_srcComponent() == p.compid:
            return  # our own packet looped back
        ts = getattr(msg, "target_system", None)
        if ts is not None and ts not in (0, p.sysid):
            p.counts["other_system"] += 1
            return
        tc = getattr(msg, "target_component", None)
        if tc is not None and tc not in (0, p.compid) and typ not in ("MISSION_ACK",):
            p.counts["other_system"] += 1
            return
        self.reply_ep = ep
        p.after_ack = None
        try:
            self.dispatch(typ, msg)
        finally:
            self.reply_ep = None
        if p.autopilot is not None and typ != "SETUP_SIGNING":
            p.inbox.append(msg)

    def dispatch(self, typ: str, msg) -> None:
        p = self.p
        t = p.t
        if typ.startswith("PARAM_"):
            p.param_proto.handle(msg)
        elif typ in ("COMMAND_LONG", "COMMAND_INT"):
            p.commands.handle(msg)
            if p.after_ack is not None:
                p.after_ack()
        elif typ.startswith("MISSION_"):
            p.mission_proto.handle(time.monotonic(), msg)  # protocol timeouts run on the wall clock
        elif typ == "RC_CHANNELS_OVERRIDE":
            p.mixer.rc_override(t, msg)
        elif typ == "MANUAL_CONTROL":
            p.mixer.manual_control(t, msg)
        elif typ == "SERVO_OUTPUT_RAW":
            p.mixer.servo_output_raw(t, msg)
        elif typ == "HIL_ACTUATOR_CONTROLS":
            p.mixer.hil_actuator_controls(t, msg)
        elif typ == "REQUEST_DATA_STREAM":
            p.streams.request_data_stream(int(msg.req_stream_id), int(msg.req_message_rate),
                                          bool(msg.start_stop), t)
        elif typ == "FILE_TRANSFER_PROTOCOL":
            nak = ftp_nak(msg)
            if nak is not None:
                p.reply(nak)
        elif typ == "HEARTBEAT":
            p.gcs_link.heartbeat(t, msg)
        elif typ == "SET_MODE":
            p.modes.set_mode_message(msg)
        elif typ == "SETUP_SIGNING":
            p.event(p.links.signing.setup_signing(msg), M.MAV_SEVERITY_NOTICE)
        p.counts["rejected_inputs"] = p.mixer.rejected
