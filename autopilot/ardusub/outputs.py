"""The output kinds: how the companion hands its allocation to ArduSub (config ``output.kind``,
``uuv-autopilot run --output``). Each kind is one MAVLink message type ArduSub obeys from its GCS
sysid (MANUAL_CONTROL: MAVLink common.xml message 69; RC_CHANNELS_OVERRIDE: message 70); the
channel and PWM facts they rely on are in :mod:`autopilot.ardusub.rc`.
"""

from __future__ import annotations

from autopilot.ardusub.modes import ArduSubMode

MANUAL = "ardusub-manual"
RC = "ardusub-rc"
PASSTHROUGH = "ardusub-passthrough"

#: Every output kind with its meaning, in the order the CLI lists them.
OUTPUT_KINDS: dict[str, str] = {
    MANUAL: "MANUAL_CONTROL x/y/r sticks (+-1000) through ArduSub's mixer and pilot gain",
    RC: "RC_CHANNELS_OVERRIDE ch4/5/6 (yaw, forward, lateral) in 1100..1900 us through the mixer",
    PASSTHROUGH: "per-thruster PWM (us) on RC channels that SERVOn_FUNCTION = RCINn passes through",
}
OUTPUTS: tuple[str, ...] = tuple(OUTPUT_KINDS)
DEFAULT_OUTPUT = MANUAL

#: The vehicle modes each kind is valid in (None: any). The stick kinds are expressed through the
#: inverse of MANUAL's mixer: in STABILIZE or ALT_HOLD ArduSub reads the yaw stick as a rate
#: target and holds attitude itself (ArduSub mode_stabilize.cpp), so they mean something else
#: there. Passthrough bypasses the mixer (SERVOn_FUNCTION = RCINn) and holds in any mode.
VALID_MODES: dict[str, frozenset[ArduSubMode] | None] = {
    MANUAL: frozenset({ArduSubMode.MANUAL}),
    RC: frozenset({ArduSubMode.MANUAL}),
    PASSTHROUGH: None,
}

#: RC channels of the passthrough kind by default (thruster/motor n on the n-th), 1..18.
PASSTHROUGH_CHANNELS_DEFAULT: tuple[int, ...] = (9, 10, 11, 12)

__all__ = ["DEFAULT_OUTPUT", "MANUAL", "OUTPUTS", "OUTPUT_KINDS", "PASSTHROUGH",
           "PASSTHROUGH_CHANNELS_DEFAULT", "RC", "VALID_MODES"]
