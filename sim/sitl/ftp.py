"""The SITL vehicle's MAVFTP (FILE_TRANSFER_PROTOCOL): a server with no files.

ArduSub serves files over MAVFTP, among them ``@PARAM/param.pck`` (the whole parameter table in
one download), which MAVProxy and QGroundControl try before PARAM_REQUEST_LIST. The SITL has no
filesystem, so it answers every request the way ArduPilot's ``GCS_FTP`` (libraries/GCS_MAVLink/
GCS_FTP.cpp) answers one on a path that does not exist. A client then falls back to
PARAM_REQUEST_LIST at once instead of waiting for its FTP time-out (MAVProxy's
``mavproxy_param.py`` does so on the failed open).

The reply layout is GCS_FTP's ``send_reply``/``setup_reply``: addressed to the sender's sysid and
compid, ``seq = request seq + 1``, same session, ``req_opcode`` = the request's opcode, and for a
NAK ``opcode = 129`` with the error code in ``data[0]`` (``size = 1``). The answers:

- ``None``, ``TerminateSession``, ``ResetSessions``: ACK (nothing to close).
- ``OpenFileRO``, ``ListDirectory``, ``CalcFileCRC32``, ``RemoveFile``, ``RemoveDirectory``,
  ``Rename``, ``OpenFileWO``: NAK FileNotFound (the stat/open/opendir fails with ENOENT, which
  ``GCS_FTP::error`` turns into FileNotFound).
- ``ReadFile``, ``BurstReadFile``, ``WriteFile`` (no file open): NAK FileNotFound.
- ``CreateFile``, ``CreateDirectory``: NAK FailErrno with errno EROFS (a read-only filesystem).
- Anything else (``TruncateFile``, unknown opcodes): NAK Fail ("Unsupported FTP").
- ``Ack``/``Nack`` sent to the vehicle: eaten, no reply.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink

# Opcodes and errors (GCS_FTP.h FTP_OP / FTP_ERROR; MAVLink FTP spec).
OP_NONE, OP_TERMINATE_SESSION, OP_RESET_SESSIONS, OP_LIST_DIRECTORY, OP_OPEN_FILE_RO = 0, 1, 2, 3, 4
OP_READ_FILE, OP_CREATE_FILE, OP_WRITE_FILE, OP_REMOVE_FILE, OP_CREATE_DIRECTORY = 5, 6, 7, 8, 9
OP_REMOVE_DIRECTORY, OP_OPEN_FILE_WO, OP_TRUNCATE_FILE, OP_RENAME, OP_CALC_FILE_CRC32 = 10, 11, 12, 13, 14
OP_BURST_READ_FILE = 15
OP_ACK, OP_NAK = 128, 129
ERR_FAIL, ERR_FAIL_ERRNO, ERR_FILE_NOT_FOUND = 1, 2, 10
EROFS = 30
PAYLOAD_LEN = 251
HEADER = struct.Struct("<HBBBBBxI")   # seq, session, opcode, size, req_opcode, burst_complete, pad, offset

_ACKED = frozenset({OP_NONE, OP_TERMINATE_SESSION, OP_RESET_SESSIONS})
_NOT_FOUND = frozenset({OP_OPEN_FILE_RO, OP_LIST_DIRECTORY, OP_CALC_FILE_CRC32, OP_REMOVE_FILE,
                        OP_REMOVE_DIRECTORY, OP_RENAME, OP_OPEN_FILE_WO, OP_READ_FILE,
                        OP_BURST_READ_FILE, OP_WRITE_FILE})
_READ_ONLY = frozenset({OP_CREATE_FILE, OP_CREATE_DIRECTORY})


def reply_payload(request: bytes | bytearray | list[int]) -> bytes | None:
    """The reply payload (251 bytes) to one request payload, or None when none is due."""
    data = bytes(request)[:PAYLOAD_LEN].ljust(PAYLOAD_LEN, b"\0")
    seq, session, opcode, _size, _req, _burst, offset = HEADER.unpack_from(data)
    if opcode in (OP_ACK, OP_NAK):
        return None
    body = b""
    if opcode in _ACKED:
        reply_op = OP_ACK
    elif opcode in _NOT_FOUND:
        reply_op, body = OP_NAK, bytes([ERR_FILE_NOT_FOUND])
    elif opcode in _READ_ONLY:
        reply_op, body = OP_NAK, bytes([ERR_FAIL_ERRNO, EROFS])
    else:
        reply_op, body = OP_NAK, bytes([ERR_FAIL])
    reply_offset = offset if opcode == OP_LIST_DIRECTORY else 0
    header = HEADER.pack((seq + 1) & 0xFFFF, session, reply_op, len(body), opcode, 0, reply_offset)
    return (header + body).ljust(PAYLOAD_LEN, b"\0")


def answer(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> None:
    """Send the reply to one FILE_TRANSFER_PROTOCOL message, if one is due."""
    payload = reply_payload(msg.payload)
    if payload is not None:
        mav.send(mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                   list(payload)))


__all__ = ["ERR_FAIL", "ERR_FILE_NOT_FOUND", "OP_ACK", "OP_NAK", "answer", "reply_payload"]
