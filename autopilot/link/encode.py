"""Setpoints -> MAVLink output messages for ArduSub, finite and in range by construction.

Three outputs (config ``output``), each taking normalized commands in [-1, 1] in body FRD
(``forward`` +x, ``lateral`` +y to starboard, ``yaw`` +z rate, clockwise seen from above):

- ``ardusub-manual``: MANUAL_CONTROL, ``x`` forward, ``y`` lateral, ``r`` yaw in -1000..1000
  (integers), ``z`` = 500 (ArduSub's neutral throttle), buttons 0 (docs/ardusub.md).
- ``ardusub-rc``: RC_CHANNELS_OVERRIDE, ch4 yaw, ch5 forward, ch6 lateral as
  1500 + 400 * value us (1100..1900); every other channel UINT16_MAX ("ignore this field"), or 0
  on ch4-6 to release them to the pilot (:func:`rc_release`).
- ``ardusub-passthrough``: per-motor PWM (us) on configured RC channels for motors set to
  RCINn passthrough (:class:`PassthroughLayout`); unused channels UINT16_MAX.

The output kinds are named in :mod:`autopilot.ardusub.outputs`, the channel map, PWM range and
MANUAL_CONTROL ranges in :mod:`autopilot.ardusub.rc`. A value above the range is clamped
(``clamped`` flag). Any non-finite input makes the whole message neutral (``nonfinite`` flag): a
NaN upstream means the command cannot be trusted in any axis.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.ardusub.guided import VELOCITY_FRAME, VELOCITY_YAW_RATE_MASK
from autopilot.ardusub.rc import (
    MANUAL_XYR_LIMIT,
    MANUAL_Z_MAX,
    MANUAL_Z_MIN,
    MANUAL_Z_NEUTRAL,
    PWM_MAX,
    PWM_MIN,
    PWM_NEUTRAL,
    PWM_PER_UNIT,
    RC_FORWARD,
    RC_IGNORE,
    RC_LATERAL,
    RC_OVERRIDE_CHANNELS,
    RC_RELEASABLE_LOW,
    RC_RELEASE,
    RC_YAW,
)


@dataclass(frozen=True)
class Encoded:
    """One output message and what encoding had to do to keep it valid."""

    message: mavlink2.MAVLink_message
    clamped: bool = False
    nonfinite: bool = False


def _normalized(values: Sequence[float]) -> tuple[list[float], bool, bool]:
    """Clamp to [-1, 1]; all zeros and ``nonfinite`` if any value is NaN or infinite."""
    vals = [float(v) for v in values]
    if not all(math.isfinite(v) for v in vals):
        return [0.0] * len(vals), False, True
    clamped = any(abs(v) > 1.0 for v in vals)
    return [min(1.0, max(-1.0, v)) for v in vals], clamped, False


def _stick(v: float) -> int:
    return max(-MANUAL_XYR_LIMIT, min(MANUAL_XYR_LIMIT, round(v * MANUAL_XYR_LIMIT)))


def _pwm(v: float) -> int:
    return max(PWM_MIN, min(PWM_MAX, round(PWM_NEUTRAL + PWM_PER_UNIT * v)))


def manual_control(target_system: int, forward: float, lateral: float, yaw: float,
                   z: int = MANUAL_Z_NEUTRAL) -> Encoded:
    """MANUAL_CONTROL from normalized forward/lateral/yaw in [-1, 1] (x, y, r in +-1000) and the
    throttle stick ``z`` (an integer in 0..1000, 500 neutral: ArduSub's; clamped)."""
    (f, lat, r), clamped, nonfinite = _normalized((forward, lateral, yaw))
    zi = int(z) if isinstance(z, int) and not isinstance(z, bool) else MANUAL_Z_NEUTRAL
    z_sent = MANUAL_Z_NEUTRAL if nonfinite else max(MANUAL_Z_MIN, min(MANUAL_Z_MAX, zi))
    msg = manual_control_sticks(target_system, _stick(f), _stick(lat), z_sent, _stick(r))
    return Encoded(msg, clamped or z_sent != zi, nonfinite)


def manual_control_sticks(target_system: int, x: int, y: int, z: int,
                          r: int) -> mavlink2.MAVLink_manual_control_message:
    """MANUAL_CONTROL from integer sticks already in range: x forward, y lateral, r yaw in
    +-1000, z throttle in 0..1000 (the output stage's kernels compute them so)."""
    return mavlink2.MAVLink_manual_control_message(target_system, x, y, z, r, 0)


def manual_control_neutral(target_system: int) -> mavlink2.MAVLink_manual_control_message:
    """MANUAL_CONTROL with every stick centred (x = y = r = 0, z = 500)."""
    return manual_control(target_system, 0.0, 0.0, 0.0).message


def _override(target_system: int, target_component: int,
              channels: dict[int, int]) -> mavlink2.MAVLink_rc_channels_override_message:
    raw = [RC_IGNORE] * RC_OVERRIDE_CHANNELS
    for ch, value in channels.items():
        raw[ch - 1] = value
    return mavlink2.MAVLink_rc_channels_override_message(target_system, target_component, *raw)


def rc_override_pwm(target_system: int, target_component: int, forward: int, lateral: int,
                    yaw: int) -> mavlink2.MAVLink_rc_channels_override_message:
    """RC_CHANNELS_OVERRIDE of ch5/ch6/ch4 from pulses already in range (us); every other
    channel ignored."""
    raw = [RC_IGNORE] * RC_OVERRIDE_CHANNELS
    raw[RC_YAW - 1], raw[RC_FORWARD - 1], raw[RC_LATERAL - 1] = yaw, forward, lateral
    return mavlink2.MAVLink_rc_channels_override_message(target_system, target_component, *raw)


def rc_override(target_system: int, target_component: int, forward: float, lateral: float,
                yaw: float) -> Encoded:
    """RC_CHANNELS_OVERRIDE from normalized forward/lateral/yaw: ch5/ch6/ch4 in 1100..1900 us."""
    (f, lat, r), clamped, nonfinite = _normalized((forward, lateral, yaw))
    msg = rc_override_pwm(target_system, target_component, _pwm(f), _pwm(lat), _pwm(r))
    return Encoded(msg, clamped, nonfinite)


def rc_override_neutral(target_system: int,
                        target_component: int) -> mavlink2.MAVLink_rc_channels_override_message:
    """RC_CHANNELS_OVERRIDE holding yaw/forward/lateral at 1500 us (neutral, still overridden)."""
    return rc_override(target_system, target_component, 0.0, 0.0, 0.0).message


def rc_release(target_system: int, target_component: int,
               channels: Sequence[int] = (RC_YAW, RC_FORWARD, RC_LATERAL),
               ) -> mavlink2.MAVLink_rc_channels_override_message:
    """RC_CHANNELS_OVERRIDE giving ``channels`` (1..8) back to the RC radio (value 0)."""
    for ch in channels:
        if ch not in RC_RELEASABLE_LOW:
            raise ValueError(f"only channels 1..8 can be released, got {ch}")
    return _override(target_system, target_component, dict.fromkeys(channels, RC_RELEASE))


@dataclass(frozen=True)
class PassthroughLayout:
    """Which RC channel (1..18) drives each thruster set to RCINn passthrough, in thruster order."""

    channels: tuple[int, ...]

    def __post_init__(self) -> None:
        if not self.channels:
            raise ValueError("passthrough needs at least one channel")
        if len(set(self.channels)) != len(self.channels):
            raise ValueError(f"passthrough channels repeat: {self.channels}")
        bad = [c for c in self.channels if not 1 <= c <= RC_OVERRIDE_CHANNELS]
        if bad:
            raise ValueError(f"passthrough channels must be 1..{RC_OVERRIDE_CHANNELS}, got {bad}")


def passthrough_pwm(target_system: int, target_component: int, layout: PassthroughLayout,
                    pwm_us: Sequence[float]) -> Encoded:
    """RC_CHANNELS_OVERRIDE carrying one PWM (us) per thruster, rounded and clamped to 1100..1900.

    Non-finite input -> every thruster at 1500 us (stopped), ``nonfinite`` set. A length that does
    not match the layout is a caller bug: ValueError.
    """
    if len(pwm_us) != len(layout.channels):
        raise ValueError(f"{len(pwm_us)} PWM values for {len(layout.channels)} channels")
    vals = [float(v) for v in pwm_us]
    nonfinite = not all(math.isfinite(v) for v in vals)
    if nonfinite:
        vals = [float(PWM_NEUTRAL)] * len(vals)
    clamped = any(v < PWM_MIN or v > PWM_MAX for v in vals)
    pwm = {ch: max(PWM_MIN, min(PWM_MAX, round(v))) for ch, v in zip(layout.channels, vals, strict=True)}
    return Encoded(_override(target_system, target_component, pwm), clamped, nonfinite)


def passthrough_neutral(target_system: int, target_component: int,
                        layout: PassthroughLayout) -> mavlink2.MAVLink_rc_channels_override_message:
    """Every passthrough thruster at 1500 us (stopped)."""
    return passthrough_pwm(target_system, target_component, layout,
                           [float(PWM_NEUTRAL)] * len(layout.channels)).message


def velocity_target(target_system: int, target_component: int, u: float, v: float,
                    yaw_rate: float) -> Encoded:
    """SET_POSITION_TARGET_LOCAL_NED for ArduSub's GUIDED velocity submode (``ardusub-guided``):
    body FRD velocity ``u`` forward, ``v`` starboard (m/s) and yaw rate ``yaw_rate`` (rad/s,
    clockwise seen from above) in MAV_FRAME_BODY_OFFSET_NED, vz = 0 (depth held by ArduSub);
    type_mask uses velocity and yaw rate, ignores position, acceleration and yaw
    (:mod:`autopilot.ardusub.guided`). Non-finite input -> all zero (hold still), ``nonfinite``
    set; time_boot_ms 0 (ArduSub ignores it)."""
    vals = [float(u), float(v), float(yaw_rate)]
    nonfinite = not all(math.isfinite(x) for x in vals)
    if nonfinite:
        vals = [0.0, 0.0, 0.0]
    msg = mavlink2.MAVLink_set_position_target_local_ned_message(
        0, target_system, target_component, VELOCITY_FRAME, VELOCITY_YAW_RATE_MASK,
        0.0, 0.0, 0.0, vals[0], vals[1], 0.0, 0.0, 0.0, 0.0, 0.0, vals[2])
    return Encoded(msg, False, nonfinite)
