"""MAVLink commands a companion sends to ArduSub: stream rates, arm/disarm, mode, text, heartbeat.

Each helper returns one ``pymavlink.dialects.v20.ardupilotmega`` message object, unpacked: the
endpoint (:class:`autopilot.link.transport.MavlinkEndpoint`) packs it with our own ids, sequence
and signature. ArduSub's modes are in :mod:`autopilot.ardusub.modes`. Values come from the
MAVLink common message set and ArduSub (docs/ardusub.md):
SET_MESSAGE_INTERVAL is MAV_CMD 511 (param1 message id, param2 interval in us, -1 disables),
COMPONENT_ARM_DISARM is MAV_CMD 400 (param1 1 arm / 0 disarm, param2 21196 forces),
DO_SET_MODE is MAV_CMD 176 (param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the custom mode).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.ardusub.identity import COMPANION_AUTOPILOT, COMPANION_MAV_TYPE
from autopilot.ardusub.modes import ArduSubMode

FORCE_ARM_MAGIC = 21196  # ArduPilot's param2 that bypasses the pre-arm checks
STATUSTEXT_MAX_BYTES = 50


def message_id(message: int | str) -> int:
    """A MAVLink message id from its id or its name (``"ATTITUDE"``); ValueError if unknown."""
    if isinstance(message, int):
        if message not in mavlink2.mavlink_map:
            raise ValueError(f"unknown MAVLink message id {message}")
        return message
    ident = getattr(mavlink2, f"MAVLINK_MSG_ID_{message.upper()}", None)
    if ident is None:
        raise ValueError(f"unknown MAVLink message {message!r}")
    return int(ident)


def command_long(target_system: int, target_component: int, command: int,
                 *params: float) -> mavlink2.MAVLink_command_long_message:
    """COMMAND_LONG with up to seven params (the rest 0), confirmation 0."""
    if len(params) > 7:
        raise ValueError("COMMAND_LONG has seven params")
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    return mavlink2.MAVLink_command_long_message(target_system, target_component, command, 0, *p)


def request_message_interval(target_system: int, target_component: int, message: int | str,
                             rate_hz: float) -> mavlink2.MAVLink_command_long_message:
    """MAV_CMD_SET_MESSAGE_INTERVAL: ask the vehicle to stream ``message`` at ``rate_hz`` (Hz).

    ``rate_hz <= 0`` stops the stream (interval -1). The interval is sent in microseconds.
    """
    if not math.isfinite(rate_hz):
        raise ValueError(f"rate_hz must be finite, got {rate_hz!r}")
    interval_us = -1.0 if rate_hz <= 0 else round(1e6 / rate_hz)
    return command_long(target_system, target_component, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                        message_id(message), interval_us)


def arm_disarm(target_system: int, target_component: int, arm: bool, *,
               force: bool = False) -> mavlink2.MAVLink_command_long_message:
    """MAV_CMD_COMPONENT_ARM_DISARM: arm (True) or disarm (False); ``force`` skips checks."""
    return command_long(target_system, target_component, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
                        1.0 if arm else 0.0, FORCE_ARM_MAGIC if force else 0.0)


def set_mode(target_system: int, target_component: int,
             mode: ArduSubMode | int) -> mavlink2.MAVLink_command_long_message:
    """MAV_CMD_DO_SET_MODE to an ArduSub custom mode (acknowledged with COMMAND_ACK)."""
    return command_long(target_system, target_component, mavlink2.MAV_CMD_DO_SET_MODE,
                        mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode))


def statustext(text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> mavlink2.MAVLink_statustext_message:
    """STATUSTEXT with ``text`` as ASCII (others replaced by '?'), cut to 50 bytes (the field size)."""
    raw = text.encode("ascii", errors="replace")[:STATUSTEXT_MAX_BYTES]
    return mavlink2.MAVLink_statustext_message(severity, raw)


def heartbeat(system_status: int = mavlink2.MAV_STATE_ACTIVE) -> mavlink2.MAVLink_heartbeat_message:
    """Our 1 Hz HEARTBEAT as an onboard controller (MAV_TYPE_ONBOARD_CONTROLLER, no autopilot)."""
    return mavlink2.MAVLink_heartbeat_message(
        COMPANION_MAV_TYPE, COMPANION_AUTOPILOT, 0, 0, system_status, 3)
