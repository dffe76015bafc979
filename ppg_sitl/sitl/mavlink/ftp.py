"""MAVLink FTP: the vehicle serves no files, and says so at once.

MAVProxy (and QGC for component metadata) first ask for files over
FILE_TRANSFER_PROTOCOL; an unanswered request is retried for seconds before
the client falls back to the parameter protocol.  Every request gets a NAK:
FileNotFound for the open/create opcodes, UnknownCommand for the rest.
Payload layout (MAVLink FTP): seq u16, session u8, opcode u8, size u8,
req_opcode u8, burst_complete u8, padding u8, offset u32, data[239].
"""

from __future__ import annotations

from ppg_sitl.sitl.mavlink.dialect import mavlink

M = mavlink

OP_NAK, OP_ACK = 129, 128
OPS_OPEN = (4, 6, 7)  #: OpenFileRO, CreateFile, OpenFileWO
ERR_UNKNOWN_COMMAND, ERR_FILE_NOT_FOUND = 7, 10


def ftp_nak(msg):
    """The FILE_TRANSFER_PROTOCOL NAK answering ``msg``, or None (not a request)."""
    p = bytes(msg.payload)
    if len(p) < 12:
        return None
    seq = p[0] | (p[1] << 8)
    session, opcode = p[2], p[3]
    if opcode in (OP_ACK, OP_NAK):
        return None  # an answer, not a request
    out = bytearray(251)
    nseq = (seq + 1) & 0xFFFF
    out[0], out[1], out[2], out[3], out[4], out[5] = nseq & 0xFF, nseq >> 8, session, OP_NAK, 1, opcode
    out[12] = ERR_FILE_NOT_FOUND if opcode in OPS_OPEN else ERR_UNKNOWN_COMMAND
    return M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(), list(out))
