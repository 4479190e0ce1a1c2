"""ArduSub's GUIDED velocity targets: the SET_POSITION_TARGET_LOCAL_NED facts the ``ardusub-guided``
output and the SITL vehicle's GUIDED emulation (``sim/sitl/guided.py``) must agree on.

Sources (ArduPilot tree):

- ``ArduSub/GCS_MAVLink_Sub.cpp`` (``GCS_Mavlink.cpp`` in older releases), ``handle_message``,
  case MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
  - obeyed only in GUIDED (or AUTO's NAV_GUIDED), **from any sender**: unlike MANUAL_CONTROL and
    RC_CHANNELS_OVERRIDE there is no ``sysid_gcs()`` check;
  - frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED (and BODY_FRD in newer
    releases); any other frame is dropped silently;
  - in the three body frames the velocity is turned into north/east by the vehicle's *heading*
    only (``rotate_body_frame_to_NE``) when the message arrives, so (vx, vy) are the horizontal
    body FRD velocity (u, v), and the target is then held in NED;
  - ``vz`` is down (stored as ``-vz`` in ArduPilot's NEU); ``yaw_rate`` rad/s, clockwise seen
    from above (body FRD r); ``yaw`` is relative only in BODY_OFFSET_NED;
  - position ignored, velocity used, acceleration ignored -> ``guided_set_velocity`` (the
    velocity submode); a type_mask bit ignores its whole group (``type_mask & *_IGNORE`` is
    tested as a boolean), so one velocity bit set ignores all three velocity fields.
- ``ArduSub/mode_guided.cpp``: ``GUIDED_VEL_TIMEOUT_MS`` = 3000: the velocity target is zeroed
  3 s after the last update (``guided_vel_control_run``). The yaw rate is **not** timed out: a yaw
  rate target stays until replaced (``set_yaw_rate`` -> ``AUTO_YAW_RATE``, clamped above by
  ``AUTO_YAW_SLEW_RATE`` = 60 deg/s in ``ArduSub/config.h``, with ``MIN`` only, so a negative rate
  is not clamped). A companion must therefore send a zero yaw rate itself when it stops.
- Entering GUIDED needs a position estimate (``ModeGuided::init``: ``sub.position_ok()``): on a
  real vehicle that means a DVL, an underwater GPS or similar, else the mode change is refused.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

#: The frame the ``ardusub-guided`` output sends: body-fixed axes by heading, accepted by every
#: ArduSub release that takes SET_POSITION_TARGET_LOCAL_NED (BODY_FRD only by newer ones).
VELOCITY_FRAME = mavlink2.MAV_FRAME_BODY_OFFSET_NED

#: Frames ArduSub accepts for SET_POSITION_TARGET_LOCAL_NED.
ACCEPTED_FRAMES: frozenset[int] = frozenset({
    mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_OFFSET_NED, mavlink2.MAV_FRAME_BODY_NED,
    mavlink2.MAV_FRAME_BODY_OFFSET_NED, mavlink2.MAV_FRAME_BODY_FRD})
#: Frames whose velocity ArduSub rotates by the heading (body axes).
BODY_FRAMES: frozenset[int] = frozenset({
    mavlink2.MAV_FRAME_BODY_NED, mavlink2.MAV_FRAME_BODY_OFFSET_NED, mavlink2.MAV_FRAME_BODY_FRD})

# type_mask groups (ArduPilot GCS_MAVLink.h MAVLINK_SET_POS_TYPE_MASK_*): a set bit ignores.
POS_IGNORE = 0b111                 # bits 0-2: x, y, z
VEL_IGNORE = 0b111 << 3            # bits 3-5: vx, vy, vz
ACC_IGNORE = 0b111 << 6            # bits 6-8: afx, afy, afz
FORCE = 1 << 9
YAW_IGNORE = 1 << 10
YAW_RATE_IGNORE = 1 << 11

#: Velocity and yaw rate used; position, acceleration and yaw ignored (0x5C7 = 1479).
VELOCITY_YAW_RATE_MASK = POS_IGNORE | ACC_IGNORE | YAW_IGNORE

GUIDED_VEL_TIMEOUT_S = 3.0         # GUIDED_VEL_TIMEOUT_MS, ArduSub/mode_guided.cpp
AUTO_YAW_SLEW_RATE_DEG_S = 60.0    # AUTO_YAW_SLEW_RATE, ArduSub/config.h (upper clamp only)

__all__ = ["ACCEPTED_FRAMES", "ACC_IGNORE", "AUTO_YAW_SLEW_RATE_DEG_S", "BODY_FRAMES", "FORCE",
           "GUIDED_VEL_TIMEOUT_S", "POS_IGNORE", "VELOCITY_FRAME", "VELOCITY_YAW_RATE_MASK",
           "VEL_IGNORE", "YAW_IGNORE", "YAW_RATE_IGNORE"]
