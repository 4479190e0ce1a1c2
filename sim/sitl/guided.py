"""ArduSub's GUIDED mode for the SITL vehicle: SET_POSITION_TARGET_LOCAL_NED velocity and yaw-rate
targets, flown by a model of ArduSub's own velocity and yaw loops into the same mixer as MANUAL.

What is modelled, and where it comes from (ArduPilot tree; facts shared with the companion's
``ardusub-guided`` output in ``autopilot/ardusub/guided.py``):

- **Acceptance** (``ArduSub/GCS_MAVLink_Sub.cpp``, ``handle_message``,
  SET_POSITION_TARGET_LOCAL_NED): only in GUIDED, from **any** sender (no GCS sysid check; the
  vehicle's MAVLink routing still needs target_system = ours or 0), frames LOCAL_NED,
  LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED, BODY_FRD, else dropped. Body-frame velocities are
  rotated to north/east by the heading at receipt (``rotate_body_frame_to_NE``). Position ignored +
  velocity used + acceleration ignored is ``guided_set_velocity``; the yaw state follows
  ``guided_set_yaw_state`` (yaw rate only -> ``AUTO_YAW_RATE`` at ``min(rate, 60 deg/s)``,
  ``AUTO_YAW_SLEW_RATE``, upper clamp only; neither -> heading hold; a yaw -> turn to it at the
  slew rate, relative in BODY_OFFSET_NED).
- **Timeout** (``ArduSub/mode_guided.cpp``, ``guided_vel_control_run``): the velocity target is
  zeroed ``GUIDED_VEL_TIMEOUT_MS`` = 3 s after the last target. The yaw rate is not: it persists
  (ArduSub's trap, kept).
- **Entering GUIDED** (``ModeGuided::init`` -> ``guided_pos_control_start``): position control at
  the stopping point, heading held, until the first velocity target switches to the velocity
  submode (``guided_vel_control_start``: controllers re-initialised, integrators cleared).
  Disarmed, the controllers are re-initialised every step.
- **Horizontal velocity loop** (``libraries/AC_AttitudeControl/AC_PosControl.cpp``,
  ``update_NE_controller``, ArduSub defaults): NE velocity error -> ``AC_PID_2D`` with
  PSC_VELXY_P = 1.0, PSC_VELXY_I = 0.5, PSC_VELXY_D = 0.0, PSC_VELXY_IMAX = 1000 cm/s^2, input
  (error) filter PSC_VELXY_FLTE = 5 Hz, D filter 5 Hz; the integrator is held while the output is
  limited in the direction it would grow. The acceleration target is limited to
  g tan(angle max) and turned into lean angles (``accel_NE_to_lean_angles``: pitch =
  atan(-a_forward/g), roll = atan(a_right cos(pitch)/g)); ``Sub::translate_pos_control_rp``
  (``ArduSub/motors.cpp``) maps them to the forward/lateral mixer inputs as angle / ANGLE_MAX,
  clamped to +-1, with ANGLE_MAX = 45 deg (``DEFAULT_ANGLE_MAX`` 4500 cd, ``ArduSub/config.h``; the
  alt-hold lean limit, about 51 deg at neutral throttle, does not bind). In the position-hold
  submode the velocity target is PSC_POSXY_P = 1.0 times the position error.
- **Yaw** (``libraries/AC_AttitudeControl/AC_AttitudeControl.cpp`` and ``AC_AttitudeControl_Sub.h``
  defaults): the yaw-rate target is slewed by ATC_ACCEL_Y_MAX = 110000 cd/s^2 and integrated into
  the heading target; rate target = feed-forward + sqrt_controller(heading error, ATC_ANG_YAW_P =
  6.0, ATC_ACCEL_Y_MAX); the rate PID (ATC_RAT_YAW_P = 0.18, _I = 0.018, _D = 0, _IMAX = 0.222,
  error filter 5 Hz) gives the yaw mixer input, clamped to +-1.

Simplified: the velocity and heading are the plant's true ones (ArduSub's EKF is not modelled);
the vertical axis is not controlled here (the plant holds depth; vz is ignored); no jerk/accel
shaping of targets other than the yaw accel limit; no ATC_INPUT_TC shaping; in GUIDED the pilot's
sticks are ignored (ArduSub lets a yaw stick take the heading over: not modelled); the
position-hold submode holds the point of entry, not wp_nav's stopping point; position targets
(Guided_WP destinations) and acceleration targets are counted and ignored. ArduSub refuses GUIDED
without a position estimate (``sub.position_ok()``); the SITL always has one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.ardusub.guided import (
    ACC_IGNORE,
    ACCEPTED_FRAMES,
    AUTO_YAW_SLEW_RATE_DEG_S,
    BODY_FRAMES,
    GUIDED_VEL_TIMEOUT_S,
    POS_IGNORE,
    VEL_IGNORE,
    YAW_IGNORE,
    YAW_RATE_IGNORE,
)

Array = NDArray[np.float64]
GRAVITY = 9.80665  # m/s^2, GRAVITY_MSS


@dataclass(frozen=True)
class GuidedGains:
    """ArduSub's defaults for the loops modelled (SI: the cm-based PSC gains are unit-free)."""

    vel_p: float = 1.0              # PSC_VELXY_P, (m/s^2)/(m/s)
    vel_i: float = 0.5              # PSC_VELXY_I, 1/s^2
    vel_d: float = 0.0              # PSC_VELXY_D, s^0
    vel_imax: float = 10.0          # PSC_VELXY_IMAX 1000 cm/s^2 -> m/s^2
    vel_filt_hz: float = 5.0        # PSC_VELXY_FLTE, Hz
    vel_filt_d_hz: float = 5.0      # PSC_VELXY_FLTD, Hz
    pos_p: float = 1.0              # PSC_POSXY_P, 1/s
    angle_max: float = math.radians(45.0)   # ANGLE_MAX default 4500 cd
    yaw_angle_p: float = 6.0        # ATC_ANG_YAW_P (AC_ATC_SUB_ANGLE_P), 1/s
    yaw_accel_max: float = math.radians(1100.0)   # ATC_ACCEL_Y_MAX 110000 cd/s^2 -> rad/s^2
    yaw_rate_p: float = 0.18        # ATC_RAT_YAW_P, mixer units per rad/s
    yaw_rate_i: float = 0.018       # ATC_RAT_YAW_I
    yaw_rate_d: float = 0.0         # ATC_RAT_YAW_D
    yaw_rate_imax: float = 0.222    # ATC_RAT_YAW_IMAX, mixer units
    yaw_filt_hz: float = 5.0        # ATC_RAT_YAW_FLTE, Hz
    yaw_slew_max: float = math.radians(AUTO_YAW_SLEW_RATE_DEG_S)   # rad/s, upper clamp only
    timeout: float = GUIDED_VEL_TIMEOUT_S   # s


@dataclass
class GuidedCounters:
    """What SET_POSITION_TARGET_LOCAL_NED did (since boot)."""

    accepted: int = 0
    not_guided: int = 0
    bad_frame: int = 0
    not_emulated: int = 0
    bad_field: int = 0
    timeouts: int = 0

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _alpha(dt: float, hz: float) -> float:
    """ArduPilot's low-pass filter alpha (``calc_lowpass_alpha_dt``)."""
    if hz <= 0.0 or dt <= 0.0:
        return 1.0
    rc = 1.0 / (2.0 * math.pi * hz)
    return dt / (dt + rc)


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """ArduPilot's ``sqrt_controller`` (AP_Math/control.cpp): linear within second_ord_lim/p^2,
    square-root beyond, never overshooting in one step."""
    if second_ord_lim <= 0.0 or p == 0.0:
        rate = error * p
    else:
        linear = second_ord_lim / (p * p)
        if error > linear:
            rate = math.sqrt(2.0 * second_ord_lim * (error - linear / 2.0))
        elif error < -linear:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - linear / 2.0))
        else:
            rate = error * p
    if dt > 0.0:
        bound = abs(error) / dt
        rate = min(max(rate, -bound), bound)
    return rate


@dataclass
class _Pid2D:
    """``AC_PID_2D``: filtered error, filtered derivative, integrator held against the limit."""

    error: Array = field(default_factory=lambda: np.zeros(2))
    derivative: Array = field(default_factory=lambda: np.zeros(2))
    integrator: Array = field(default_factory=lambda: np.zeros(2))
    fresh: bool = True

    def reset(self) -> None:
        self.error[:] = 0.0
        self.derivative[:] = 0.0
        self.integrator[:] = 0.0
        self.fresh = True

    def update(self, target: Array, measurement: Array, dt: float, limit: Array, g: GuidedGains) -> Array:
        if self.fresh:
            self.fresh = False
            self.error = target - measurement
            self.derivative[:] = 0.0
        else:
            last = self.error.copy()
            self.error = self.error + ((target - measurement) - self.error) * _alpha(dt, g.vel_filt_hz)
            if dt > 0.0:
                self.derivative += ((self.error - last) / dt - self.derivative) * _alpha(dt, g.vel_filt_d_hz)
        delta = self.error * g.vel_i * dt
        if float(limit @ limit) > 0.0 and float(delta @ limit) > 0.0:
            delta = np.zeros(2)
        self.integrator = self.integrator + delta
        norm = float(np.hypot(*self.integrator))
        if norm > g.vel_imax:
            self.integrator *= g.vel_imax / norm
        return self.error * g.vel_p + self.integrator + self.derivative * g.vel_d


class GuidedControl:
    """One vehicle's GUIDED state: targets, submode, the velocity and yaw loops (see module doc).

    ``on_target`` takes a SET_POSITION_TARGET_LOCAL_NED, ``update`` steps the loops once per
    physics step, ``axes`` replaces the pilot's [roll, pitch, yaw, throttle, forward, lateral]
    mixer inputs while in GUIDED."""

    def __init__(self, gains: GuidedGains | None = None) -> None:
        self.gains = gains or GuidedGains()
        self.counters = GuidedCounters()
        self.submode = "hold"            # "hold" (Guided_WP at the entry point) | "velocity"
        self.yaw_mode = "hold"           # "hold" | "rate" | "heading"
        self.vel_target = np.zeros(2)    # m/s, NED north/east (the stored target)
        self.yaw_rate_target = 0.0       # rad/s (AUTO_YAW_RATE's slew), clockwise from above
        self.yaw_goal = 0.0              # rad, heading to turn to in "heading" mode
        self.last_target_t: float | None = None
        self._active = False
        self._hold_pos = np.zeros(2)
        self._pid = _Pid2D()
        self._limit = np.zeros(2)
        self._heading_target = 0.0
        self._yaw_ff = 0.0
        self._yaw_err = 0.0
        self._yaw_i = 0.0
        self._yaw_fresh = True
        self.outputs = np.zeros(3)       # [yaw, forward, lateral] mixer inputs in [-1, 1]

    # ------------------------------------------------------------------ inputs
    def on_target(self, msg: mavlink.MAVLink_message, *, t: float, heading: float,
                  in_guided: bool) -> bool:
        """Take one SET_POSITION_TARGET_LOCAL_NED (already routed to us); True if used."""
        c = self.counters
        if not in_guided:
            c.not_guided += 1
            return False
        if msg.coordinate_frame not in ACCEPTED_FRAMES:
            c.bad_frame += 1
            return False
        mask = int(msg.type_mask)
        pos_ignore, vel_ignore = bool(mask & POS_IGNORE), bool(mask & VEL_IGNORE)
        acc_ignore = bool(mask & ACC_IGNORE)
        if not (pos_ignore and not vel_ignore and acc_ignore):
            c.not_emulated += 1     # position or acceleration targets: ArduSub flies them, we don't
            return False
        values = (msg.vx, msg.vy, msg.yaw, msg.yaw_rate)
        if not all(math.isfinite(float(v)) for v in values):
            c.bad_field += 1
            return False
        vel = np.array([float(msg.vx), float(msg.vy)])
        if msg.coordinate_frame in BODY_FRAMES:
            cs, sn = math.cos(heading), math.sin(heading)
            vel = np.array([cs * vel[0] - sn * vel[1], sn * vel[0] + cs * vel[1]])
        if self.submode != "velocity":       # guided_vel_control_start
            self.submode = "velocity"
            self._reset_horizontal()
            self.yaw_mode = "hold"
        use_yaw, use_rate = not mask & YAW_IGNORE, not mask & YAW_RATE_IGNORE
        rate = float(msg.yaw_rate)
        if use_yaw:
            relative = msg.coordinate_frame == mavlink.MAV_FRAME_BODY_OFFSET_NED
            self.yaw_goal = _wrap_pi(float(msg.yaw) + (heading if relative else 0.0))
            self.yaw_mode = "heading"
            self.yaw_rate_target = (min(abs(rate), self.gains.yaw_slew_max) if use_rate and rate != 0.0
                                    else self.gains.yaw_slew_max)
        elif use_rate:
            self.yaw_mode = "rate"
            self.yaw_rate_target = min(rate, self.gains.yaw_slew_max)   # ArduSub: MIN only
        else:
            self.yaw_mode = "hold"
            self.yaw_rate_target = 0.0
        self.vel_target = vel
        self.last_target_t = t
        c.accepted += 1
        return True

    def _reset_horizontal(self) -> None:
        self._pid.reset()
        self._limit = np.zeros(2)

    def _reset_yaw(self, heading: float) -> None:
        self._heading_target = heading
        self._yaw_ff = 0.0
        self._yaw_err = 0.0
        self._yaw_i = 0.0
        self._yaw_fresh = True

    def _enter(self, eta: Array) -> None:
        """ModeGuided::init -> guided_pos_control_start: hold here, heading held."""
        self.submode = "hold"
        self.yaw_mode = "hold"
        self.vel_target = np.zeros(2)
        self.yaw_rate_target = 0.0
        self.last_target_t = None
        self._hold_pos = np.array([float(eta[0]), float(eta[1])])
        self._reset_horizontal()
        self._reset_yaw(float(eta[2]))

    # ------------------------------------------------------------------- loops
    @property
    def velocity_timed_out(self) -> bool:
        """The last velocity target was zeroed by the 3 s timeout."""
        return self.submode == "velocity" and not np.any(self.vel_target) and self.last_target_t is not None

    def update(self, dt: float, *, active: bool, armed: bool, t: float, eta: Array, nu: Array) -> None:
        """One step of the loops (``active``: the vehicle is in GUIDED)."""
        if not active:
            self._active = False
            self.outputs = np.zeros(3)
            return
        if not self._active:
            self._active = True
            self._enter(eta)
        psi = float(eta[2])
        if not armed:   # disarmed: the controllers are re-initialised, nothing is output
            self._hold_pos = np.array([float(eta[0]), float(eta[1])])
            self._reset_horizontal()
            self._reset_yaw(psi)
            self.outputs = np.zeros(3)
            return
        g = self.gains
        cs, sn = math.cos(psi), math.sin(psi)
        vel_ne = np.array([cs * nu[0] - sn * nu[1], sn * nu[0] + cs * nu[1]])
        if self.submode == "velocity":
            if (self.last_target_t is not None and t - self.last_target_t > g.timeout
                    and np.any(self.vel_target)):
                self.vel_target = np.zeros(2)
                self.counters.timeouts += 1
            target = self.vel_target
        else:
            target = g.pos_p * (self._hold_pos - np.array([float(eta[0]), float(eta[1])]))
        accel = self._pid.update(target, vel_ne, dt, self._limit, g)
        accel_max = GRAVITY * math.tan(g.angle_max)
        norm = float(np.hypot(*accel))
        if norm > accel_max:
            self._limit = accel.copy()
            accel = accel * (accel_max / norm)
        else:
            self._limit = np.zeros(2)
        a_fwd = accel[0] * cs + accel[1] * sn
        a_right = -accel[0] * sn + accel[1] * cs
        pitch = math.atan(-a_fwd / GRAVITY)
        roll = math.atan(a_right * math.cos(pitch) / GRAVITY)
        forward = min(max(-pitch / g.angle_max, -1.0), 1.0)
        lateral = min(max(roll / g.angle_max, -1.0), 1.0)
        yaw = self._yaw_step(dt, psi, float(nu[2]))
        self.outputs = np.array([yaw, forward, lateral])

    def _yaw_step(self, dt: float, psi: float, r: float) -> float:
        g = self.gains
        if self.yaw_mode == "rate":
            desired = self.yaw_rate_target
        elif self.yaw_mode == "heading":
            err = _wrap_pi(self.yaw_goal - self._heading_target)
            if dt <= 0.0:
                desired = 0.0
            elif abs(err) <= self.yaw_rate_target * dt:
                desired = err / dt
            else:
                desired = math.copysign(self.yaw_rate_target, err)
        else:
            desired = 0.0
        dv = g.yaw_accel_max * dt
        self._yaw_ff += min(max(desired - self._yaw_ff, -dv), dv)
        self._heading_target = _wrap_pi(self._heading_target + self._yaw_ff * dt)
        rate_target = self._yaw_ff + sqrt_controller(_wrap_pi(self._heading_target - psi), g.yaw_angle_p,
                                                     g.yaw_accel_max, dt)
        e = rate_target - r
        if self._yaw_fresh:
            self._yaw_fresh = False
            self._yaw_err = e
        else:
            self._yaw_err += (e - self._yaw_err) * _alpha(dt, g.yaw_filt_hz)
        out = g.yaw_rate_p * self._yaw_err + self._yaw_i
        saturated = abs(out) >= 1.0 and out * self._yaw_err > 0.0
        if not saturated:
            self._yaw_i = min(max(self._yaw_i + g.yaw_rate_i * self._yaw_err * dt, -g.yaw_rate_imax),
                              g.yaw_rate_imax)
        return min(max(g.yaw_rate_p * self._yaw_err + self._yaw_i, -1.0), 1.0)

    def axes(self) -> Array:
        """The mixer inputs [roll, pitch, yaw, throttle, forward, lateral] in GUIDED: yaw, forward
        and lateral from the loops; roll, pitch and throttle neutral (attitude and depth are held
        by ArduSub's own controllers, and by the plant here)."""
        out = np.zeros(6)
        out[2], out[4], out[5] = self.outputs
        return out


__all__ = ["GuidedControl", "GuidedCounters", "GuidedGains", "sqrt_controller"]
