"""ArduSub's pilot-stick handling in its stabilised modes (STABILIZE, ALT_HOLD) and in MANUAL:
MANUAL_CONTROL -> RC channel PWM -> control values -> yaw-rate and climb-rate targets.

Everything here is a pure function of the stick and ArduSub's parameters (:class:`StickParams`,
ArduSub's names and defaults), so the service (``depth-hold`` output) and the SITL vehicle can
both use it. Units: PWM in us, yaw rate in rad/s (body FRD z, clockwise seen from above), climb
rate in m/s (positive *up*, ArduSub's sign; NED z_dot = -climb).

Sources (ArduPilot repository):

- ``ArduSub/joystick.cpp`` (``Sub::transform_manual_control_to_rc_override``): MANUAL_CONTROL
  ``z`` in 0..1000 -> ch3 = ``1500 + (z - 500) 0.8 gain JS_THR_GAIN`` us; ``r`` in +-1000 ->
  ch4 = ``1500 + 0.4 gain r`` us; each constrained to 1100..1900 and stored as an integer
  (C float-to-int conversion: truncation).
- ``ArduSub/radio.cpp`` (``Sub::init_rc_in``): the throttle channel is a *range* channel 0..1000
  (``set_range(1000)``), the yaw channel an *angle* channel +-4500 (``set_angle``,
  ``ROLL_PITCH_INPUT_MAX``); default dead zones 30 us (throttle), 40 us (yaw).
- ``libraries/RC_Channel/RC_Channel.cpp``: ``pwm_to_range_dz``: control = 1000 (pwm - (min + dz))
  / (max - (min + dz)) above ``min + dz``, else 0 (the range channel's dead zone is at the
  *bottom*); ``get_control_mid``: the same map at ``(min + max) / 2`` (480 with the defaults);
  ``pwm_to_angle_dz_trim(dz, trim)``: 4500 (pwm - (trim +- dz)) / (max - (trim + dz)) outside
  ``trim +- dz``, else 0 (integer division). RCn_MIN/TRIM/MAX defaults 1100/1500/1900 us.
- ``ArduSub/mode_althold.cpp`` (``ModeAlthold::run_pre``, ``control_depth``) and
  ``ArduSub/mode_stabilize.cpp``: yaw input = ``pwm_to_angle_dz_trim(RC4_DZ * gain, trim)``,
  target yaw rate = ``get_pilot_desired_yaw_rate(yaw input)``; a zero rate holds the heading.
  The climb rate is ``get_pilot_desired_climb_rate(throttle control)`` constrained to
  ``[-PILOT_SPEED_DN, PILOT_SPEED_UP]``; zero holds the depth.
- ``ArduSub/Attitude.cpp``: ``get_pilot_desired_yaw_rate(angle) = angle * ACRO_YAW_P``
  (cdeg/s); ``get_pilot_desired_climb_rate``: dead band ``THR_DZ`` around the mid control
  value, below it ``speed_dn (c - (mid - dz)) / (mid - dz)``, above it
  ``PILOT_SPEED_UP (c - (mid + dz)) / (1000 - (mid + dz))`` (cm/s); ``get_pilot_speed_dn``:
  ``PILOT_SPEED_DN`` or, when 0, ``PILOT_SPEED_UP``.
- ``ArduSub/config.h`` and ``ArduSub/Parameters.cpp``: defaults ``THR_DZ`` 100 (control units,
  though documented as us), ``PILOT_SPEED_UP`` 500 cm/s (``PILOT_VELZ_MAX``), ``PILOT_SPEED_DN``
  0, ``ACRO_YAW_P`` 3.375, ``JS_GAIN_DEFAULT`` 0.5, ``JS_THR_GAIN`` 1.0.
- In MANUAL (``ArduSub/mode_manual.cpp``) the throttle channel goes to the mixer as
  ``norm_input`` = ``(pwm - 1500) / 400``, the motor library's bidirectional throttle.

The inverses (:func:`manual_z_for_throttle`, :func:`manual_z_for_climb_rate`,
:func:`manual_r_for_yaw_rate`) pick the MANUAL_CONTROL integer whose ArduSub image is closest to
the wanted value, and say when the wanted value lies beyond full stick.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from autopilot.ardusub.rc import (
    MANUAL_RPY_SCALE,
    MANUAL_THROTTLE_SCALE,
    MANUAL_XYR_LIMIT,
    MANUAL_Z_MAX,
    MANUAL_Z_MIN,
    MANUAL_Z_NEUTRAL,
    PILOT_GAIN_DEFAULT,
    PWM_MAX,
    PWM_MIN,
    PWM_NEUTRAL,
    PWM_PER_UNIT,
)

THROTTLE_RANGE = 1000        # the throttle channel's control range 0..1000 (radio.cpp)
YAW_ANGLE_MAX = 4500         # the yaw channel's angle range +-4500 (ROLL_PITCH_INPUT_MAX)
RC_THROTTLE_DZ_DEFAULT = 30  # us, RC3_DZ default (radio.cpp)
RC_YAW_DZ_DEFAULT = 40       # us, RC4_DZ default (radio.cpp)
THR_DZ_DEFAULT = 100         # control units (config.h THR_DZ_DEFAULT)
PILOT_SPEED_UP_DEFAULT = 500.0   # cm/s (config.h PILOT_VELZ_MAX)
PILOT_SPEED_DN_DEFAULT = 0.0     # cm/s: 0 = use PILOT_SPEED_UP
ACRO_YAW_P_DEFAULT = 3.375   # cdeg/s per cdeg of yaw stick angle (config.h ACRO_YAW_P)
JS_THR_GAIN_DEFAULT = 1.0    # Parameters.cpp JS_THR_GAIN


@dataclass(frozen=True)
class StickParams:
    """The ArduSub parameters the stick handling reads, by their ArduSub names (units as there):
    ``gain`` the pilot (joystick) gain in (0, 1]; ``thr_gain`` JS_THR_GAIN; ``pilot_speed_up`` /
    ``pilot_speed_dn`` cm/s (dn 0 = up); ``thr_dz`` control units; ``acro_yaw_p``; the RC dead
    zones ``rc3_dz`` / ``rc4_dz`` in us; RC min/trim/max in us."""

    gain: float = PILOT_GAIN_DEFAULT
    thr_gain: float = JS_THR_GAIN_DEFAULT
    pilot_speed_up: float = PILOT_SPEED_UP_DEFAULT
    pilot_speed_dn: float = PILOT_SPEED_DN_DEFAULT
    thr_dz: int = THR_DZ_DEFAULT
    acro_yaw_p: float = ACRO_YAW_P_DEFAULT
    rc3_dz: int = RC_THROTTLE_DZ_DEFAULT
    rc4_dz: int = RC_YAW_DZ_DEFAULT
    radio_min: int = PWM_MIN
    radio_trim: int = PWM_NEUTRAL
    radio_max: int = PWM_MAX

    def __post_init__(self) -> None:
        for name in ("gain", "thr_gain", "pilot_speed_up", "acro_yaw_p"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(float(self.pilot_speed_dn)) and self.pilot_speed_dn >= 0.0):
            raise ValueError(f"pilot_speed_dn must be a finite number >= 0, got {self.pilot_speed_dn!r}")
        if not 0 <= self.thr_dz <= 400:
            raise ValueError(f"thr_dz must be in 0..400 (ArduSub constrains it so), got {self.thr_dz!r}")
        if not (self.radio_min < self.radio_trim < self.radio_max):
            raise ValueError("RC min < trim < max expected")

    @property
    def speed_dn(self) -> float:
        """The descent speed limit (cm/s): :func:`pilot_speed_dn`."""
        return pilot_speed_dn(self.pilot_speed_up, self.pilot_speed_dn)


def pilot_speed_dn(speed_up: float, speed_dn: float) -> float:
    """``Sub::get_pilot_speed_dn``: the descent speed limit (cm/s), PILOT_SPEED_DN, or
    PILOT_SPEED_UP when that is 0."""
    return abs(speed_dn) if speed_dn != 0 else abs(speed_up)


def _trunc_pwm(value: float) -> int:
    """ArduSub's ``constrain_int16`` of a float pulse: truncated, within 1100..1900 us."""
    return max(PWM_MIN, min(PWM_MAX, int(value)))


# --------------------------------------------------------------- MANUAL_CONTROL -> PWM
def throttle_pwm(z: int, p: StickParams) -> int:
    """ch3 (us) for MANUAL_CONTROL ``z`` (0..1000, 500 neutral): ArduSub's
    ``constrain_int16(z * throttleScale + throttleBase, 1100, 1900)``, throttleScale = 0.8 x the
    pilot gain x JS_THR_GAIN and ``int16_t throttleBase = 1500 - 500 throttleScale`` (truncated)."""
    scale = MANUAL_THROTTLE_SCALE * p.gain * p.thr_gain
    return _trunc_pwm(z * scale + int(PWM_NEUTRAL - MANUAL_Z_NEUTRAL * scale))


def axis_pwm(value: int, p: StickParams) -> int:
    """ch4 / ch5 / ch6 (us) for MANUAL_CONTROL ``r`` / ``x`` / ``y`` (+-1000): ArduSub's
    ``constrain_int16(v * rpyScale + rpyCenter, 1100, 1900)``, rpyScale = 0.4 x the pilot gain."""
    return _trunc_pwm(value * MANUAL_RPY_SCALE * p.gain + PWM_NEUTRAL)


# --------------------------------------------------------------- PWM -> control values
def throttle_control(pwm: int, p: StickParams) -> int:
    """``pwm_to_range_dz``: the throttle channel's control value 0..1000 for ``pwm`` (us)."""
    r_in = max(p.radio_min, min(p.radio_max, int(pwm)))
    low = p.radio_min + p.rc3_dz
    if r_in > low:
        return (THROTTLE_RANGE * (r_in - low)) // (p.radio_max - low)
    return 0


def throttle_control_mid(p: StickParams) -> int:
    """``get_control_mid``: the control value of the centred throttle stick (480 by default)."""
    r_in = (p.radio_min + p.radio_max) // 2
    low = p.radio_min + p.rc3_dz
    return (THROTTLE_RANGE * (r_in - low)) // (p.radio_max - low)


def _c_div(a: int, b: int) -> int:
    """C integer division (truncates toward zero)."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def yaw_angle(pwm: int, p: StickParams) -> int:
    """``pwm_to_angle_dz_trim(RC4_DZ * gain, trim)``: the yaw stick angle (+-4500) for ``pwm``."""
    dz = int(p.rc4_dz * p.gain)
    high, low = p.radio_trim + dz, p.radio_trim - dz
    r_in = max(p.radio_min, min(p.radio_max, int(pwm)))
    if r_in > high and p.radio_max != high:
        return _c_div(YAW_ANGLE_MAX * (r_in - high), p.radio_max - high)
    if r_in < low and low != p.radio_min:
        return _c_div(YAW_ANGLE_MAX * (r_in - low), low - p.radio_min)
    return 0


# --------------------------------------------------------------- control values -> targets
def climb_rate_cms(control: float, p: StickParams) -> float:
    """``get_pilot_desired_climb_rate`` then the ALT_HOLD limits: cm/s, positive up."""
    mid = throttle_control_mid(p)
    top, bottom = mid + p.thr_dz, mid - p.thr_dz
    c = min(max(float(control), 0.0), float(THROTTLE_RANGE))
    if c < bottom:
        rate = p.speed_dn * (c - bottom) / bottom
    elif c > top:
        rate = p.pilot_speed_up * (c - top) / (THROTTLE_RANGE - top)
    else:
        rate = 0.0
    return min(max(rate, -p.speed_dn), p.pilot_speed_up)


def yaw_rate_rad(angle: float, p: StickParams) -> float:
    """``get_pilot_desired_yaw_rate``: the yaw-rate target (rad/s) for a yaw stick angle."""
    return math.radians(float(angle) * p.acro_yaw_p / 100.0)


def climb_rate_for_manual_z(z: int, p: StickParams) -> float:
    """ALT_HOLD: the climb-rate target (m/s, positive up) ArduSub takes from MANUAL_CONTROL z."""
    return climb_rate_cms(throttle_control(throttle_pwm(z, p), p), p) / 100.0


def yaw_rate_for_manual_r(r: int, p: StickParams) -> float:
    """STABILIZE / ALT_HOLD: the yaw-rate target (rad/s) ArduSub takes from MANUAL_CONTROL r."""
    return yaw_rate_rad(yaw_angle(axis_pwm(r, p), p), p)


def manual_throttle(z: int, p: StickParams) -> float:
    """MANUAL: the motor library's throttle input in [-1, 1] (positive up) from MANUAL_CONTROL z."""
    return (throttle_pwm(z, p) - PWM_NEUTRAL) / PWM_PER_UNIT


# --------------------------------------------------------------- inverses
@dataclass(frozen=True)
class StickChoice:
    """A MANUAL_CONTROL value chosen for a wanted target: the integer ``value`` to send, what
    ArduSub makes of it (``achieved``, in the target's units) and whether the wanted target lay
    beyond full stick (``limited``)."""

    value: int
    achieved: float
    limited: bool


def _search(fn: Callable[[int], float], lo: int, hi: int, wanted: float) -> StickChoice:
    """The integer in lo..hi whose monotone non-decreasing image fn(v) is closest to ``wanted``."""
    f_lo, f_hi = fn(lo), fn(hi)
    if wanted <= f_lo:
        return StickChoice(lo, f_lo, wanted < f_lo - 1e-12)
    if wanted >= f_hi:
        return StickChoice(hi, f_hi, wanted > f_hi + 1e-12)
    a, b = lo, hi
    while b - a > 1:  # invariant f(a) < wanted <= f(b)
        m = (a + b) // 2
        if fn(m) < wanted:
            a = m
        else:
            b = m
    fa, fb = fn(a), fn(b)
    best = a if abs(fa - wanted) <= abs(fb - wanted) else b
    return StickChoice(best, fn(best), False)


def manual_z_for_climb_rate(climb: float, p: StickParams) -> StickChoice:
    """ALT_HOLD: the MANUAL_CONTROL z (0..1000) for a climb rate (m/s, positive up); 0 gives 500
    (inside the dead band ArduSub holds depth). A non-finite ``climb`` gives neutral."""
    c = float(climb)
    if not math.isfinite(c) or c == 0.0:
        return StickChoice(MANUAL_Z_NEUTRAL, climb_rate_for_manual_z(MANUAL_Z_NEUTRAL, p), False)
    return _search(lambda z: climb_rate_for_manual_z(z, p), MANUAL_Z_MIN, MANUAL_Z_MAX, c)


def manual_r_for_yaw_rate(rate: float, p: StickParams) -> StickChoice:
    """STABILIZE / ALT_HOLD: the MANUAL_CONTROL r (+-1000) for a yaw rate (rad/s); 0 gives 0
    (heading held). A non-finite ``rate`` gives neutral."""
    w = float(rate)
    if not math.isfinite(w) or w == 0.0:
        return StickChoice(0, 0.0, False)
    return _search(lambda r: yaw_rate_for_manual_r(r, p), -MANUAL_XYR_LIMIT, MANUAL_XYR_LIMIT, w)


def manual_z_for_throttle(throttle: float, p: StickParams) -> StickChoice:
    """MANUAL: the MANUAL_CONTROL z (0..1000) whose ch3 gives the motor throttle input
    ``throttle`` (in [-1, 1], positive up) most closely. A non-finite value gives neutral."""
    t = float(throttle)
    if not math.isfinite(t) or t == 0.0:
        return StickChoice(MANUAL_Z_NEUTRAL, manual_throttle(MANUAL_Z_NEUTRAL, p), False)
    return _search(lambda z: manual_throttle(z, p), MANUAL_Z_MIN, MANUAL_Z_MAX, t)


__all__ = [
    "ACRO_YAW_P_DEFAULT",
    "PILOT_SPEED_DN_DEFAULT",
    "PILOT_SPEED_UP_DEFAULT",
    "THR_DZ_DEFAULT",
    "StickChoice",
    "StickParams",
    "axis_pwm",
    "climb_rate_cms",
    "climb_rate_for_manual_z",
    "manual_r_for_yaw_rate",
    "manual_throttle",
    "manual_z_for_climb_rate",
    "manual_z_for_throttle",
    "pilot_speed_dn",
    "throttle_control",
    "throttle_control_mid",
    "throttle_pwm",
    "yaw_angle",
    "yaw_rate_for_manual_r",
    "yaw_rate_rad",
]
