"""The output kinds: how the companion hands its allocation to ArduSub (config ``output.kind``,
``uuv-autopilot run --output``). Each kind is one MAVLink message type ArduSub obeys from its GCS
sysid (MANUAL_CONTROL: MAVLink common.xml message 69; RC_CHANNELS_OVERRIDE: message 70); the
channel and PWM facts they rely on are in :mod:`autopilot.ardusub.rc`.

``ardusub-guided`` is the exception: SET_POSITION_TARGET_LOCAL_NED (message 84), which ArduSub
takes in GUIDED from any sender (``ArduSub/GCS_MAVLink_Sub.cpp``, ``handle_message``: no GCS
sysid check), so the service sends it as the vehicle's own companion (its sysid, component 191)
and leaves the GCS sysid to the pilot's ground station (:data:`COMPANION_SYSID_KINDS`).
"""

from __future__ import annotations

from autopilot.ardusub.modes import ArduSubMode

MANUAL = "ardusub-manual"
RC = "ardusub-rc"
PASSTHROUGH = "ardusub-passthrough"
GUIDED = "ardusub-guided"

#: Every output kind with its meaning, in the order the CLI lists them.
OUTPUT_KINDS: dict[str, str] = {
    MANUAL: "MANUAL_CONTROL x/y/r sticks (+-1000) through ArduSub's mixer and pilot gain",
    RC: "RC_CHANNELS_OVERRIDE ch4/5/6 (yaw, forward, lateral) in 1100..1900 us through the mixer",
    PASSTHROUGH: "per-thruster PWM (us) on RC channels that SERVOn_FUNCTION = RCINn passes through",
    GUIDED: "V_c as SET_POSITION_TARGET_LOCAL_NED body velocity + yaw rate in GUIDED (ArduSub's own "
            "loops make the wrench); sent as the vehicle's companion (its sysid, component 191)",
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
    GUIDED: frozenset({ArduSubMode.GUIDED}),
}

#: The flight mode each kind asks for at start when ``output.mode`` is not given.
START_MODES: dict[str, ArduSubMode] = {
    MANUAL: ArduSubMode.MANUAL,
    RC: ArduSubMode.MANUAL,
    PASSTHROUGH: ArduSubMode.MANUAL,
    GUIDED: ArduSubMode.GUIDED,
}

#: Kinds sent as the vehicle's own system id (a companion on the vehicle), not as the GCS sysid:
#: their message is obeyed from any sender, so they need not (and should not) pose as the
#: pilot's ground station. ``mavlink.source_system`` defaults to ``mavlink.vehicle_sysid`` for them.
COMPANION_SYSID_KINDS: frozenset[str] = frozenset({GUIDED})

#: RC channels of the passthrough kind by default (thruster/motor n on the n-th), 1..18.
PASSTHROUGH_CHANNELS_DEFAULT: tuple[int, ...] = (9, 10, 11, 12)

__all__ = ["COMPANION_SYSID_KINDS", "DEFAULT_OUTPUT", "GUIDED", "MANUAL", "OUTPUTS", "OUTPUT_KINDS",
           "PASSTHROUGH", "PASSTHROUGH_CHANNELS_DEFAULT", "RC", "START_MODES", "VALID_MODES"]
