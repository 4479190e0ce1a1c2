"""SETUP_SIGNING on the SITL vehicle: install (or clear) the MAVLink 2 signing key at run time.

As ArduPilot's ``GCS_MAVLINK::handle_setup_signing`` (``libraries/GCS_MAVLink/GCS_Signing.cpp``,
ArduPilot/ardupilot): the message's ``secret_key`` and ``initial_timestamp`` are stored and
activated at once (``load_signing_key``), outgoing packets are signed from then on, and the
signing timestamp starts one minute past the stored one (``key.timestamp + 60UL * 100UL *
1000UL``); a key of all zeros with a zero timestamp turns signing off. Newer releases refuse it
while armed (the text "Won't setup signing when armed"), and so does the SITL.

Like ArduPilot, the SITL has no ACK for SETUP_SIGNING: the sender sees the key work when the
vehicle's packets arrive signed with it. Once a key is set, an unsigned SETUP_SIGNING is refused
by the parser like any unsigned packet: re-keying takes a message signed with the old key.
(ArduPilot accepts unsigned packets on its channel 0, USB; the SITL has no such channel.)
"""

from __future__ import annotations

from typing import Any

from autopilot.ardusub.signing import TIMESTAMP_UNITS_PER_S, setup_signing

KEY_BYTES = 32
RESTART_LEAD = 60 * TIMESTAMP_UNITS_PER_S   # ArduPilot starts 1 min past the stored timestamp
ARMED_TEXT = "Won't setup signing when armed"


def handle_setup_signing(mav: Any, msg: Any, *, armed: bool, now_timestamp: int) -> str | None:
    """Apply a SETUP_SIGNING ``msg`` to the vehicle's pymavlink ``mav``. Returns a STATUSTEXT to
    send (a refusal) or None. ``now_timestamp``: the vehicle's signing clock now (10 us units)."""
    if armed:
        return ARMED_TEXT
    key = bytes(msg.secret_key)
    if len(key) != KEY_BYTES:
        return "Bad signing key length"
    timestamp = int(msg.initial_timestamp)
    if timestamp == 0 and not any(key):
        mav.signing.secret_key = None
        mav.signing.sign_outgoing = False
        mav.signing.allow_unsigned_callback = None
        return None
    setup_signing(mav, key, link_id=0, timestamp=max(timestamp + RESTART_LEAD, now_timestamp))
    mav.signing.stream_timestamps = {}
    return None


__all__ = ["ARMED_TEXT", "handle_setup_signing"]
