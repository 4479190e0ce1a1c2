"""ArduSub's pilot inputs: the RC channel map, the PWM range, and the MANUAL_CONTROL and
RC_CHANNELS_OVERRIDE ranges. Pulse widths in microseconds (us); sticks in MANUAL_CONTROL units.

Sources:

- RC input channels (1-based): ArduSub ``ArduSub/radio.cpp`` (``Sub::init_rc_in``) and its
  RCMAP defaults: ch1 pitch, ch2 roll, ch3 throttle, ch4 yaw, ch5 forward, ch6 lateral.
- PWM: ArduPilot ``libraries/AP_Motors/AP_Motors6DOF.cpp`` ``calc_thrust_to_pwm``: a motor output
  ``o`` in [-1, 1] becomes ``1500 + 400 o`` us, within 1100..1900 us (the RC input range ArduSub
  assumes too: 1500 us is neutral, 400 us per unit of normalised input).
- MANUAL_CONTROL (MAVLink common.xml, message 69): ``x``, ``y``, ``r`` in -1000..1000, ``z`` in
  0..1000 for ArduSub (``Sub::transform_manual_control_to_rc_override``, 500 = neutral throttle),
  INT16_MAX = "axis invalid". ArduSub scales the sticks by the pilot gain (``JS_GAIN_DEFAULT``
  0.5) into RC overrides: ``1500 + 0.4 gain x`` on ch4-6, ``1500 + 0.8 gain (z - 500)`` on ch3.
- RC_CHANNELS_OVERRIDE (MAVLink common.xml, message 70): 18 channels; ch1-8 UINT16_MAX = ignore,
  0 = release to the RC radio; ch9-18 0 or UINT16_MAX = ignore, UINT16_MAX - 1 = release. An
  override expires after ``RC_OVERRIDE_TIME`` (ArduPilot ``RC_Channels`` parameter, default 3 s).
"""

from __future__ import annotations

# ---------------------------------------------------------------- PWM (us)
PWM_MIN = 1100
PWM_NEUTRAL = 1500
PWM_MAX = 1900
PWM_PER_UNIT = 400  # us per unit of normalised output/input: PWM = 1500 + 400 * value

# ------------------------------------------------------ RC input channels (1-based)
RC_PITCH = 1
RC_ROLL = 2
RC_THROTTLE = 3
RC_YAW = 4
RC_FORWARD = 5
RC_LATERAL = 6

# --------------------------------------------------------- RC_CHANNELS_OVERRIDE
RC_OVERRIDE_CHANNELS = 18         # chan1_raw .. chan18_raw
RC_IGNORE = 65535                 # UINT16_MAX: "ignore this field" (every channel)
RC_RELEASE = 0                    # ch1-8: "release this channel back to the RC radio"
RC_RELEASE_EXTENDED = 65534       # ch9-18: UINT16_MAX - 1 releases (0 there means ignore)
RC_RELEASABLE_LOW = range(1, 9)   # the channels RC_RELEASE applies to
RC_OVERRIDE_TIMEOUT_S = 3.0       # s, ArduPilot RC_OVERRIDE_TIME default

# ----------------------------------------------------------------- MANUAL_CONTROL
MANUAL_XYR_LIMIT = 1000           # x, y, r in -1000..1000
MANUAL_Z_MIN = 0                  # z in 0..1000 for ArduSub ...
MANUAL_Z_MAX = 1000
MANUAL_Z_NEUTRAL = 500            # ... 500 = neutral throttle
MANUAL_AXIS_INVALID = 32767       # INT16_MAX: "this axis is invalid"
PILOT_GAIN_DEFAULT = 0.5          # ArduSub JS_GAIN_DEFAULT: full stick = +-0.5 (200 us)
MANUAL_RPY_SCALE = 0.4            # us per stick unit per unit gain, yaw/forward/lateral (x, y, r)
MANUAL_THROTTLE_SCALE = 0.8       # us per stick unit per unit gain, throttle (z)
