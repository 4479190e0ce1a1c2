"""The output kinds: how the companion hands its allocation to ArduSub (config ``output.kind``,
``uuv-autopilot run --output``). Each kind is one MAVLink message type ArduSub obeys from its GCS
sysid (MANUAL_CONTROL: MAVLink common.xml message 69; RC_CHANNELS_OVERRIDE: message 70); the
channel and PWM facts they rely on are in :mod:`autopilot.ardusub.rc`.
"""

from __future__ import annotations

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

#: RC channels of the passthrough kind by default (thruster/motor n on the n-th), 1..18.
PASSTHROUGH_CHANNELS_DEFAULT: tuple[int, ...] = (9, 10, 11, 12)

__all__ = ["DEFAULT_OUTPUT", "MANUAL", "OUTPUTS", "OUTPUT_KINDS", "PASSTHROUGH",
           "PASSTHROUGH_CHANNELS_DEFAULT", "RC"]
