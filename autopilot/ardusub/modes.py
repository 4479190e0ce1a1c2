"""ArduSub flight modes: the numbers ArduSub puts in HEARTBEAT ``custom_mode`` and accepts in
MAV_CMD_DO_SET_MODE param2 / SET_MODE ``custom_mode`` (unitless enumeration).

Source: ArduPilot ``ArduSub/mode.h``, ``enum class Mode::Number`` (0 STABILIZE, 1 ACRO,
2 ALT_HOLD, 3 AUTO, 4 GUIDED, 7 CIRCLE, 9 SURFACE, 16 POSHOLD, 19 MANUAL; ArduSub also defines
20 MOTOR_DETECT and 21 SURFTRAK, left out here: the companion never asks for them and the SITL
does not fly them). The guided flag: ``ArduSub/GCS_MAVLink_Sub.cpp``,
``GCS_MAVLINK_Sub::base_mode`` sets MAV_MODE_FLAG_GUIDED_ENABLED in AUTO, GUIDED, CIRCLE and
POSHOLD.
"""

from __future__ import annotations

import enum


class ArduSubMode(enum.IntEnum):
    """ArduSub flight modes: the HEARTBEAT ``custom_mode`` values (ArduSub mode.h)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    CIRCLE = 7
    SURFACE = 9
    POSHOLD = 16
    MANUAL = 19


#: Modes whose HEARTBEAT ``base_mode`` carries MAV_MODE_FLAG_GUIDED_ENABLED.
GUIDED_FLAG_MODES: frozenset[ArduSubMode] = frozenset(
    {ArduSubMode.AUTO, ArduSubMode.GUIDED, ArduSubMode.CIRCLE, ArduSubMode.POSHOLD})


def is_ardusub_mode(custom_mode: int) -> bool:
    """Whether ``custom_mode`` is one of :class:`ArduSubMode`."""
    return custom_mode in ArduSubMode._value2member_map_


def ardusub_mode_name(custom_mode: int) -> str:
    """The mode's name, or ``MODE_<n>`` for a number ArduSub does not define."""
    try:
        return ArduSubMode(custom_mode).name
    except ValueError:
        return f"MODE_{custom_mode}"


__all__ = ["GUIDED_FLAG_MODES", "ArduSubMode", "ardusub_mode_name", "is_ardusub_mode"]
