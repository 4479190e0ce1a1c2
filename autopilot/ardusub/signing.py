"""MAVLink 2 message signing, and the one fix of pymavlink's signature check both ends use.

Source: MAVLink message signing (mavlink.io, "Message Signing"): a 32-byte secret key; the
13-byte signature block is link id (1 byte), timestamp (48 bits, units of 10 us since
2015-01-01 00:00:00 UTC) and the first 48 bits of SHA-256(key + packet without those 6 bytes).
Replay rule: per stream (link id, source system, source component) timestamps must increase; a
new stream is accepted when at most one minute behind the receiver's own timestamp. The key of a
passphrase is its SHA-256, as MAVProxy's ``signing setup``.

The fix: pymavlink 2.4's generated ``MAVLink.check_signature`` records a stream's timestamp
*before* it verifies the signature, so one forged packet with a far-future timestamp would make
every genuine packet of that stream look like a replay. :func:`check_signature` verifies the
signature first and applies the same replay rule; :class:`SafeSigningMAVLink` is pymavlink's
``MAVLink`` using it (the service's endpoint and the SITL vehicle both parse with it).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Collection
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

SIGNING_EPOCH_UNIX_S = 1420070400      # 2015-01-01 00:00:00 UTC as a Unix time (s)
TIMESTAMP_UNITS_PER_S = 100_000        # signing timestamps count 10 us units
NEW_STREAM_MAX_LAG = 60 * TIMESTAMP_UNITS_PER_S   # a new stream may be 1 min behind our clock
KEY_BYTES = 32


def signing_timestamp(unix_time_s: float) -> int:
    """The signing timestamp (10 us units since 2015-01-01 UTC, >= 0) of a Unix time (s)."""
    return int(max(unix_time_s - SIGNING_EPOCH_UNIX_S, 0.0) * TIMESTAMP_UNITS_PER_S)


def signing_timestamp_now() -> int:
    """The signing timestamp of now (wall clock)."""
    return signing_timestamp(time.time())


def signing_key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte MAVLink 2 signing key of a passphrase: SHA-256, as MAVProxy's ``signing setup``."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def check_signature(mav: mavlink2.MAVLink, msgbuf: bytearray, src_system: int,
                    src_component: int) -> bool:
    """Whether a signed packet (``msgbuf``, signature included) is genuine and not a replay.

    The signature is verified *before* the stream's timestamp is touched, so a bad packet never
    moves the replay window; then the spec's replay rule. Accepting records the stream's
    timestamp and advances ``mav.signing.timestamp`` to it when it is ahead.
    """
    signing = mav.signing
    assert signing.secret_key is not None
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if digest != bytes(msgbuf[-6:]):
        return False
    tlow, thigh = mav.mav_sign_unpacker.unpack(msgbuf[-12:-6])
    timestamp = tlow + (thigh << 32)
    stream_key = (msgbuf[-13], src_system, src_component)
    last = signing.stream_timestamps.get(stream_key)
    if last is not None and timestamp <= last:
        return False
    if last is None and timestamp + NEW_STREAM_MAX_LAG < signing.timestamp:
        return False
    signing.stream_timestamps[stream_key] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


class SafeSigningMAVLink(mavlink2.MAVLink):  # type: ignore[misc]  # pymavlink is untyped (Any)
    """pymavlink's MAVLink (ardupilotmega dialect, MAVLink 2) with :func:`check_signature`."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        return check_signature(self, msgbuf, srcSystem, srcComponent)


def setup_signing(mav: Any, key: bytes, *, timestamp: int, link_id: int = 0,
                  sign_outgoing: bool = True, allow_unsigned: Collection[int] | None = None) -> None:
    """Turn signing on for a pymavlink ``MAVLink``: the ``MAVLinkSigning`` fields set as
    ``mavutil.mavfile.setup_signing`` does. ``timestamp``: our starting signing timestamp;
    ``allow_unsigned``: message ids accepted unsigned (None: no callback at all, pymavlink refuses
    every unsigned packet)."""
    if len(key) != KEY_BYTES:
        raise ValueError(f"signing key must be {KEY_BYTES} bytes, got {len(key)}")
    signing = mav.signing
    signing.secret_key = key
    signing.sign_outgoing = sign_outgoing
    signing.link_id = link_id
    signing.timestamp = timestamp
    if allow_unsigned is not None:
        allowed = frozenset(allow_unsigned)
        signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allowed
    else:
        signing.allow_unsigned_callback = None


__all__ = ["NEW_STREAM_MAX_LAG", "SIGNING_EPOCH_UNIX_S", "TIMESTAMP_UNITS_PER_S",
           "SafeSigningMAVLink", "check_signature", "setup_signing", "signing_key_from_passphrase",
           "signing_timestamp", "signing_timestamp_now"]
