"""ArduSub's stabilised modes in the SITL: STABILIZE, ALT_HOLD and SURFACE (docs/ardusub.md).

A model of what ArduSub's mode code and controllers do with the pilot's RC channels, written from
ArduPilot's source (files cited per piece; defaults as shipped). Inputs: the live RC channel
pulses (us) and the true 6-DOF state (the SITL's sensors are perfect here: ArduSub's EKF and
its filters are left out). Output: the motor library's inputs ``[roll, pitch, yaw, throttle,
forward, lateral]`` in [-1, 1] for AP_Motors6DOF (``autopilot.allocation.ardusub``; throttle
bidirectional, +1 = up). MANUAL (``ArduSub/mode_manual.cpp``) needs no controller: its sticks
go straight to the mixer (``SitlVehicle.pilot_axes``).

Frames: NED and body FRD; depth z positive down, ArduSub's altitude ``-z`` (cm in its code).

- Sticks (``ArduSub/mode_stabilize.cpp``, ``mode_althold.cpp``, ``Attitude.cpp``): roll and pitch
  channels (1, 2) -> lean angles, ``(pwm - 1500) / 400 * 45 deg`` (ROLL_PITCH_INPUT_MAX 4500 cdeg,
  ANGLE_MAX 45 deg); yaw channel (4) -> ``pwm_to_angle_dz_trim`` with the dead zone RC4_DZ
  (40 us, ArduSub ``radio.cpp`` default_dead_zones) times the pilot gain, scaled to +-4500 and
  times ACRO_YAW_P (3.375, ``config.h``) = a yaw-rate target in cdeg/s; forward and lateral
  (5, 6) straight to the mixer (``norm_input``).
- Heading: a non-zero yaw-rate target moves the attitude target's yaw at that rate and keeps
  ``last_pilot_heading`` = the current yaw; for 250 ms after the stick centres the target rate is
  0 (the vehicle slows down), then the controller holds ``last_pilot_heading`` (the heading once
  the yaw rate has settled).
- Attitude controller (``libraries/AC_AttitudeControl/AC_AttitudeControl_Sub.{h,cpp}``): angle P
  (ATC_ANG_*_P 6.0, ``AC_ATC_SUB_ANGLE_P``) on the Euler-angle error, turned into a body-rate target
  with T(Theta)^-1 (Fossen eq. 2.29), plus the yaw rate as feed-forward (accel-limited by
  ATC_ACCEL_Y_MAX 110000 cdeg/s^2); rate PIDs on the body rates: roll and pitch P 0.135, I 0.090,
  D 0.0036, IMAX 0.444, filter 30 Hz; yaw P 0.180, I 0.018, D 0, IMAX 0.222, filter 5 Hz (the
  filter on the error, as AC_PID's FLTE). Outputs clamped to [-1, 1]. ArduSub's quaternion error,
  square-root shaping (ATC_INPUT_TC) and rate limits are left out.
- Throttle in STABILIZE: the throttle channel straight through (``set_throttle_out(norm_input)``:
  (pwm - 1500) / 400 bidirectional).
- Depth in ALT_HOLD (``mode_althold.cpp`` control_depth, ``Attitude.cpp``
  get_pilot_desired_climb_rate): throttle channel -> control_in 0..1000 over 1130..1900 us
  (``pwm_to_range_dz`` with RC3_DZ 30 us at the bottom, so the centred stick is 480); dead band
  THR_DZ (100) around that mid: zero climb rate there, else PILOT_SPEED_UP / PILOT_SPEED_DN
  (500 cm/s, config.h PILOT_VELZ_MAX; DN 0 = UP) times the stick outside the band. The stick
  arithmetic is ``autopilot.ardusub.sticks``, the same module the service's ALT_HOLD output inverts.
  At the surface with no climb input the target is held at SURFACE_DEPTH (-10 cm).
- Position controller z (``libraries/AC_AttitudeControl/AC_PosControl.cpp``, Copter/Sub defaults):
  the desired climb rate is slewed at PILOT_ACCEL_Z (100 cm/s^2) and integrated into the altitude
  target (``set_pos_target_z_from_climb_rate``); pos P 1.0 (PSC_POSZ_P) -> velocity target (+ the
  desired rate as feed-forward), limited to the pilot speeds; vel P 5.0 (PSC_VELZ_P) -> acceleration
  target; accel PID P 0.5, I 1.0, D 0, IMAX 800, filter 20 Hz (PSC_ACCZ_*) on the measured vertical
  acceleration -> ``throttle = 0.5 (hover, neutral for a sub) + 0.001 * output`` in 0..1. The
  altitude target is kept within 1 m of the vehicle (ArduSub's leash / error limit; a
  simplification). The jerk-limited shaping of newer AC_PosControl is left out.
- SURFACE (``mode_surface.cpp``): ALT_HOLD's controllers with the climb rate WPNAV_SPEED_UP
  (250 cm/s, AC_WPNav default) within the pilot's up speed, yaw stick a rate (no heading hold);
  when ``at_surface`` (depth above SURFACE_DEPTH + 5 cm, i.e. z < 0.15 m:
  ``surface_bottom_detector.cpp``) it switches to ALT_HOLD (ModeReason SURFACE_COMPLETE).
- GUIDED (``mode_guided.cpp``): the horizontal velocity and yaw loops are ``sim/sitl/guided.py``'s;
  here only the depth at entry held (climb rate 0: velocity targets' vz are not used) and roll
  and pitch kept level (``hold_depth_and_level``).
- Disarmed: controllers relaxed (integrators cleared, heading = current).

Deterministic: time and state are explicit (``update(..., dt)``); no clock, no randomness.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from autopilot.ardusub.modes import ArduSubMode
from autopilot.ardusub.rc import PWM_MAX, PWM_MIN, PWM_NEUTRAL, PWM_PER_UNIT
from autopilot.ardusub.sticks import (
    ACRO_YAW_P_DEFAULT,
    PILOT_SPEED_DN_DEFAULT,
    PILOT_SPEED_UP_DEFAULT,
    THR_DZ_DEFAULT,
    YAW_ANGLE_MAX,
    StickParams,
    climb_rate_cms,
    pilot_speed_dn,
    throttle_control,
    yaw_angle,
)
from autopilot.vehicle.model import wrap_angle_float

STABILISED_MODES = frozenset({ArduSubMode.STABILIZE, ArduSubMode.ALT_HOLD, ArduSubMode.SURFACE})
"""The modes this module flies (MANUAL and GUIDED's horizontal loops are elsewhere; GUIDED's depth
and roll/pitch hold is :meth:`StabilisedModes.hold_depth_and_level`)."""

CDEG = math.pi / 18000.0        # rad per centidegree
YAW_HOLD_DELAY_S = 0.25         # mode_althold.cpp / mode_stabilize.cpp: 250 ms to slow down
ANGLE_INPUT_MAX_CDEG = 4500.0   # config.h ROLL_PITCH_INPUT_MAX, DEFAULT_ANGLE_MAX
HOVER_THROTTLE = 0.5            # a sub's neutral throttle (motors.get_throttle_hover)
POS_ERROR_LIMIT_M = 1.0         # altitude target kept within this of the vehicle (see module doc)


@dataclass(frozen=True)
class PidGains:
    """One AC_PID: output = P e_f + I-term (clamped to +-imax) + D de_f/dt; e_f the error through a
    first-order low-pass at ``filt_hz``."""

    p: float
    i: float
    d: float
    imax: float
    filt_hz: float


@dataclass(frozen=True)
class ArduSubGains:
    """ArduSub's defaults (module doc for the sources). Units as ArduSub's parameters: angles'
    P in 1/s; rates in rad/s -> motor input; climb rates cm/s, accelerations cm/s^2."""

    angle_p: float = 6.0                       # ATC_ANG_RLL_P/PIT_P/YAW_P (AC_ATC_SUB_ANGLE_P)
    accel_yaw_max_cdss: float = 110000.0       # ATC_ACCEL_Y_MAX (AC_ATC_SUB_ACCEL_Y_MAX)
    rate_rp: PidGains = PidGains(0.135, 0.090, 0.0036, 0.444, 30.0)   # ATC_RAT_RLL_*/PIT_*
    rate_yaw: PidGains = PidGains(0.180, 0.018, 0.0, 0.222, 5.0)      # ATC_RAT_YAW_*
    acro_yaw_p: float = ACRO_YAW_P_DEFAULT     # ACRO_YAW_P (config.h)
    pos_z_p: float = 1.0                       # PSC_POSZ_P
    vel_z_p: float = 5.0                       # PSC_VELZ_P
    accel_z: PidGains = PidGains(0.5, 1.0, 0.0, 800.0, 20.0)          # PSC_ACCZ_* (output x 0.001)
    pilot_speed_up: float = PILOT_SPEED_UP_DEFAULT   # PILOT_SPEED_UP cm/s (PILOT_VELZ_MAX)
    pilot_speed_dn: float = PILOT_SPEED_DN_DEFAULT   # PILOT_SPEED_DN cm/s (0: same as up)
    pilot_accel_z: float = 100.0               # PILOT_ACCEL_Z cm/s^2
    throttle_deadzone: float = THR_DZ_DEFAULT  # THR_DZ (control_in units, 0..1000)
    surface_depth_cm: float = -10.0            # SURFACE_DEPTH (cm, altitude)
    wpnav_speed_up: float = 250.0              # WPNAV_SPEED_UP cm/s (SURFACE's climb rate)
    throttle_gain: float = 1.0                 # JS_THR_GAIN (joystick.cpp's throttleScale factor)

    @property
    def speed_dn(self) -> float:
        """Sub::get_pilot_speed_dn (cm/s), as ``autopilot.ardusub.sticks.StickParams.speed_dn``."""
        return pilot_speed_dn(self.pilot_speed_up, self.pilot_speed_dn)


GAIN_PARAMS: dict[str, str] = {
    "PILOT_SPEED_UP": "pilot_speed_up", "PILOT_SPEED_DN": "pilot_speed_dn",
    "PILOT_ACCEL_Z": "pilot_accel_z", "THR_DZ": "throttle_deadzone", "ACRO_YAW_P": "acro_yaw_p",
    "WPNAV_SPEED_UP": "wpnav_speed_up", "SURFACE_DEPTH": "surface_depth_cm",
    "JS_THR_GAIN": "throttle_gain",
}
"""ArduSub parameter -> the ``ArduSubGains`` field it sets (sim/sitl/ardusub_params.py)."""


def gains_from_params(params: Mapping[str, float], base: ArduSubGains | None = None) -> ArduSubGains:
    """``base`` (default: ArduSub's defaults) with the values of :data:`GAIN_PARAMS` in ``params``."""
    values: dict[str, Any] = {field_: float(params[name]) for name, field_ in GAIN_PARAMS.items()
                              if name in params}
    return dataclasses.replace(base or ArduSubGains(), **values)


@dataclass
class _Pid:
    gains: PidGains
    integrator: float = 0.0
    error: float | None = None   # filtered error

    def reset(self) -> None:
        self.integrator = 0.0
        self.error = None

    def update(self, error: float, dt: float, scale: float = 1.0) -> float:
        g = self.gains
        if self.error is None:
            self.error = error
            derivative = 0.0
        else:
            alpha = dt / (dt + 1.0 / (2.0 * math.pi * g.filt_hz))
            previous = self.error
            self.error = previous + alpha * (error - previous)
            derivative = (self.error - previous) / dt
        self.integrator = min(max(self.integrator + g.i * self.error * dt, -g.imax), g.imax)
        return (g.p * self.error + self.integrator + g.d * derivative) * scale


@dataclass(frozen=True)
class Attitude:
    """What the controllers read: NED position z (m, down), its rate (m/s), ZYX Euler angles
    (rad) and body FRD rates p, q, r (rad/s)."""

    z: float
    z_rate: float
    phi: float
    theta: float
    psi: float
    p: float
    q: float
    r: float


@dataclass
class StabilisedModes:
    """ArduSub's STABILIZE / ALT_HOLD / SURFACE controllers (module doc). Call :meth:`enter` on a
    mode change and :meth:`update` once per control step."""

    gains: ArduSubGains = field(default_factory=ArduSubGains)
    pilot_gain: float = 0.5
    _rate: tuple[_Pid, _Pid, _Pid] = field(init=False)
    _accel: _Pid = field(init=False)
    _yaw_target: float = 0.0
    _yaw_rate_ff: float = 0.0
    _heading: float = 0.0
    _last_yaw_input_t: float = -math.inf
    _alt_target_cm: float = 0.0
    _climb_desired: float = 0.0
    _last_climb_cm: float | None = None
    throttle: float = HOVER_THROTTLE
    """The last throttle output (0..1, 0.5 neutral)."""
    _stick_key: tuple[ArduSubGains, float] | None = None
    _stick_params: StickParams | None = None

    def __post_init__(self) -> None:
        g = self.gains
        self._rate = (_Pid(g.rate_rp), _Pid(g.rate_rp), _Pid(g.rate_yaw))
        self._accel = _Pid(g.accel_z)

    # ------------------------------------------------------------ mode changes
    def enter(self, mode: int, att: Attitude) -> None:
        """A mode's init(): heading and altitude targets from the current state; the accel
        integrator keeps the current throttle (AC_PosControl::init_z_controller)."""
        self._heading = att.psi
        self._yaw_target = att.psi
        self._yaw_rate_ff = 0.0
        self._last_yaw_input_t = -math.inf
        self._alt_target_cm = -att.z * 100.0
        self._climb_desired = -att.z_rate * 100.0 if mode == ArduSubMode.SURFACE else 0.0
        self._climb_desired = max(min(self._climb_desired, self.gains.pilot_speed_up), -self.gains.speed_dn)
        self._accel.reset()
        imax = self.gains.accel_z.imax
        self._accel.integrator = min(max((self.throttle - HOVER_THROTTLE) * 1000.0, -imax), imax)

    def relax(self, att: Attitude) -> None:
        """Disarmed: integrators cleared, targets at the current state (relax_attitude_controllers)."""
        for pid in self._rate:
            pid.reset()
        self._accel.reset()
        self.throttle = HOVER_THROTTLE
        self._heading = self._yaw_target = att.psi
        self._alt_target_cm = -att.z * 100.0
        self._last_climb_cm = None

    # ----------------------------------------------------------------- sticks
    @staticmethod
    def _norm(pwm: float) -> float:
        return (min(max(pwm, PWM_MIN), PWM_MAX) - PWM_NEUTRAL) / PWM_PER_UNIT

    def stick_params(self) -> StickParams:
        """The stick handling's parameters from the current gains and pilot gain (cached)."""
        key = (self.gains, self.pilot_gain)
        if self._stick_key != key:
            g = self.gains
            self._stick_params = StickParams(gain=self.pilot_gain, thr_gain=g.throttle_gain,
                                             pilot_speed_up=g.pilot_speed_up,
                                             pilot_speed_dn=g.pilot_speed_dn,
                                             thr_dz=round(min(max(g.throttle_deadzone, 0.0), 400.0)),
                                             acro_yaw_p=g.acro_yaw_p)
            self._stick_key = key
        assert self._stick_params is not None
        return self._stick_params

    def yaw_input(self, pwm: float) -> float:
        """The yaw stick angle (+-4500) for the yaw channel's pulse (us): ArduSub's
        ``pwm_to_angle_dz_trim`` with RC4_DZ times the pilot gain (``autopilot.ardusub.sticks``)."""
        return float(yaw_angle(int(pwm), self.stick_params()))

    def climb_rate(self, throttle_pwm: float, failsafe: bool = False) -> float:
        """Sub::get_pilot_desired_climb_rate (cm/s, up) for the throttle pulse (us): RC3's bottom
        dead zone, the THR_DZ band round the stick's mid (480) and PILOT_SPEED_UP/DN, as ArduSub
        (``autopilot.ardusub.sticks``, shared with the service's ALT_HOLD output)."""
        if failsafe:
            return 0.0
        p = self.stick_params()
        return climb_rate_cms(throttle_control(int(throttle_pwm), p), p)

    # ----------------------------------------------------------------- update
    def update(self, mode: int, rc: Callable[[int], float], att: Attitude, t: float, dt: float,
               failsafe: bool = False) -> tuple[list[float], int | None]:
        """One control step: the mixer inputs [roll, pitch, yaw, throttle, forward, lateral] and
        the mode to switch to (SURFACE -> ALT_HOLD at the surface) or None. ``rc(ch)`` is channel
        ``ch``'s pulse (us, 1500 when no input)."""
        g = self.gains
        roll_t = self._norm(rc(2)) * ANGLE_INPUT_MAX_CDEG * CDEG
        pitch_t = self._norm(rc(1)) * ANGLE_INPUT_MAX_CDEG * CDEG
        if mode == ArduSubMode.SURFACE:
            yaw_rate = self._norm(rc(4)) * YAW_ANGLE_MAX * g.acro_yaw_p * CDEG   # get_control_in
        else:
            yaw_rate = self.yaw_input(rc(4)) * g.acro_yaw_p * CDEG
        self._heading_control(mode, yaw_rate, att, t, dt)
        roll, pitch, yaw = self._attitude(roll_t, pitch_t, att, dt)
        switch: int | None = None
        if mode == ArduSubMode.STABILIZE:
            throttle = self._norm(rc(3))
            self.throttle = HOVER_THROTTLE + throttle / 2.0
            self._last_climb_cm = -att.z_rate * 100.0
        else:
            at_surface = -att.z * 100.0 > g.surface_depth_cm - 5.0
            if mode == ArduSubMode.SURFACE:
                if at_surface:
                    switch = int(ArduSubMode.ALT_HOLD)
                climb = max(min(abs(g.wpnav_speed_up), g.pilot_speed_up), 1.0)
            else:
                climb = self.climb_rate(rc(3), failsafe)
                if abs(climb) < 0.05 and at_surface:
                    self._alt_target_cm = min(self._alt_target_cm, g.surface_depth_cm)
            throttle = self._depth(climb, att, dt)
        return [roll, pitch, yaw, throttle, self._norm(rc(5)), self._norm(rc(6))], switch

    def hold_depth_and_level(self, att: Attitude, dt: float) -> tuple[float, float, float]:
        """GUIDED's vertical and roll/pitch part (``ArduSub/mode_guided.cpp``: the z position
        controller holds the depth at entry when the target's vz is 0, the attitude controller
        keeps roll and pitch level): mixer inputs (roll, pitch, throttle). Yaw, forward and
        lateral are GUIDED's own loops (``sim/sitl/guided.py``)."""
        self._yaw_target, self._yaw_rate_ff = att.psi, 0.0   # the yaw output is not used
        roll, pitch, _ = self._attitude(0.0, 0.0, att, dt)
        return roll, pitch, self._depth(0.0, att, dt)

    def _heading_control(self, mode: int, yaw_rate: float, att: Attitude, t: float, dt: float) -> None:
        accel_max = self.gains.accel_yaw_max_cdss * CDEG
        if mode == ArduSubMode.SURFACE or yaw_rate != 0.0:
            target_rate = yaw_rate
            self._heading = att.psi
            if yaw_rate != 0.0:
                self._last_yaw_input_t = t
        elif t < self._last_yaw_input_t + YAW_HOLD_DELAY_S:
            target_rate = 0.0
            self._heading = att.psi
        else:   # hold the heading the vehicle had once its yaw rate settled
            self._yaw_rate_ff = 0.0
            self._yaw_target = self._heading
            return
        step = accel_max * dt   # input shaping: the rate target's acceleration is limited
        self._yaw_rate_ff += min(max(target_rate - self._yaw_rate_ff, -step), step)
        self._yaw_target = wrap_angle_float(self._yaw_target + self._yaw_rate_ff * dt)

    def _attitude(self, roll_t: float, pitch_t: float, att: Attitude,
                  dt: float) -> tuple[float, float, float]:
        kp = self.gains.angle_p
        e_phi = wrap_angle_float(roll_t - att.phi)
        e_theta = pitch_t - att.theta
        e_psi = wrap_angle_float(self._yaw_target - att.psi)
        # Euler-rate targets -> body rates: omega = T(Theta)^-1 Theta_dot (Fossen eq. 2.29)
        d_phi, d_theta, d_psi = kp * e_phi, kp * e_theta, kp * e_psi + self._yaw_rate_ff
        sf, cf = math.sin(att.phi), math.cos(att.phi)
        st, ct = math.sin(att.theta), math.cos(att.theta)
        p_t = d_phi - st * d_psi
        q_t = cf * d_theta + sf * ct * d_psi
        r_t = -sf * d_theta + cf * ct * d_psi
        out = [pid.update(target - rate, dt) for pid, target, rate in
               zip(self._rate, (p_t, q_t, r_t), (att.p, att.q, att.r), strict=True)]
        return (min(max(out[0], -1.0), 1.0), min(max(out[1], -1.0), 1.0), min(max(out[2], -1.0), 1.0))

    def _depth(self, climb_cm: float, att: Attitude, dt: float) -> float:
        """AC_PosControl z: climb-rate target -> throttle, bidirectional [-1, 1] (module doc)."""
        g = self.gains
        step = g.pilot_accel_z * dt
        self._climb_desired += min(max(climb_cm - self._climb_desired, -step), step)
        alt = -att.z * 100.0
        climb = -att.z_rate * 100.0
        self._alt_target_cm += self._climb_desired * dt
        limit = POS_ERROR_LIMIT_M * 100.0
        self._alt_target_cm = min(max(self._alt_target_cm, alt - limit), alt + limit)
        vel_target = g.pos_z_p * (self._alt_target_cm - alt) + self._climb_desired
        vel_target = min(max(vel_target, -g.speed_dn), g.pilot_speed_up)
        accel_target = g.vel_z_p * (vel_target - climb)
        accel = 0.0 if self._last_climb_cm is None else (climb - self._last_climb_cm) / dt
        self._last_climb_cm = climb
        out = self._accel.update(accel_target - accel, dt)
        self.throttle = min(max(HOVER_THROTTLE + 0.001 * out, 0.0), 1.0)
        return 2.0 * (self.throttle - HOVER_THROTTLE)


__all__ = ["GAIN_PARAMS", "STABILISED_MODES", "ArduSubGains", "Attitude", "PidGains", "StabilisedModes",
           "gains_from_params"]
