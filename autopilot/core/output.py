"""Output stages: allocated thrusts -> the MAVLink messages ArduSub turns into motor PWM.

One class per output kind (config ``output.kind``), built by name in ``OUTPUT_STAGES``. Each
``setpoint(result)`` returns the message to send and the body wrench (N, N, N m; body FRD) that
ArduSub will actually produce from it, which the dynamic law's anti-windup and the estimator's
process model use.

- ``ardusub-manual``: the allocation's motor outputs are expressed as ArduSub mixer inputs
  (forward, lateral, yaw; ``express_allocation``: exact inverse of the vectored mixer in output
  space, so the thrust curve's nonlinearity is already compensated), then divided by ArduSub's
  pilot gain (MANUAL_CONTROL full stick = ``pilot_gain``); if a stick would pass +-1000 all three
  are scaled by the same factor, so the direction of the commanded wrench is kept.
- ``ardusub-rc``: the same inputs on RC_CHANNELS_OVERRIDE ch4/5/6 (no pilot gain there).
- ``ardusub-passthrough``: each thruster's PWM straight on its RC channel (SERVOn_FUNCTION =
  RCINn on the vehicle); the thrust curve is compensated by the allocator itself.
- ``ardusub-guided`` (:class:`GuidedOutput`): no allocation is sent; the kinematic law's V_c goes
  to ArduSub's GUIDED velocity loop as SET_POSITION_TARGET_LOCAL_NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.allocation import AllocationResult, Allocator
from autopilot.allocation.ardusub import (
    HORIZONTAL_INPUTS,
    INPUTS,
    ArduSubMixer,
    MixerInputs,
    mixer_for_layout,
)
from autopilot.ardusub import outputs, rc
from autopilot.link import encode
from autopilot.state import Command
from autopilot.vehicle import VehicleModel

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Setpoint:
    """One cycle's output: the message, the wrench it will produce, and the values sent
    (normalised sticks in [-1, 1] or PWM in us, per channel).

    ``scaled``: the stage scaled the sticks down to fit full deflection; ``saturated``: the
    actuators cannot give the commanded wrench (the allocation hit a thruster limit, or the
    sticks were scaled). Only then is the shortfall a saturation for the law's anti-windup: the
    small differences the message's resolution makes are not."""

    message: mavlink2.MAVLink_message | None
    achieved_tau: Array
    values: tuple[float, ...]
    thrusts: Array
    scaled: bool = False
    allocation: AllocationResult | None = None
    saturated: bool = False


class _OutputStage:
    """What every stage shares: ``setpoint(result)`` and a neutral setpoint computed once (the
    loop sends it every cycle while disengaged, so it is not rebuilt each time)."""

    _neutral: Setpoint | None = None

    def setpoint(self, result: AllocationResult | None) -> Setpoint:
        raise NotImplementedError

    def neutral(self) -> Setpoint:
        """The setpoint of zero thrust: zero body wrench (arrays read-only, shared)."""
        if self._neutral is None:
            sp = self.setpoint(None)
            for arr in (sp.achieved_tau, sp.thrusts):
                arr.setflags(write=False)
            self._neutral = sp
        return self._neutral


class _MixerOutput(_OutputStage):
    """Shared by the MANUAL_CONTROL and RC override stages: both drive ArduSub's mixer.

    ``gain`` is the factor ArduSub applies to the sticks before its mixer (1 here; the
    MANUAL_CONTROL stage sets its pilot gain)."""

    gain = 1.0
    quantum = 1.0 / rc.PWM_PER_UNIT
    """The resolution of a sent stick (normalised units): 1 us of PWM for an RC override."""

    def __init__(self, allocator: Allocator, target_system: int, target_component: int = 1) -> None:
        self.allocator = allocator
        self.layout = allocator.layout
        self.mixer: ArduSubMixer = mixer_for_layout(self.layout)
        self.target_system = target_system
        self.target_component = target_component
        self._matrix = allocator.allocation_matrix
        n_motors = self.mixer.n_motors
        # to_motor: layout-order ESC commands -> ArduSub motor order (index = MOTn - 1).
        to_motor = np.zeros((n_motors, len(self.layout.thrusters)))
        for i, t in enumerate(self.layout.thrusters):
            if t.motor is not None and t.motor <= n_motors:
                to_motor[t.motor - 1, i] = 1.0
        self._to_layout = to_motor.T.copy()
        # The horizontal inverse of the mixer is linear (the pseudo-inverse of its forward,
        # lateral and yaw columns on the motors they drive): precompute it as one matrix from
        # layout-order commands to [forward, lateral, yaw]; equal to ``express_allocation``.
        dirs = np.asarray(self.mixer.motor_directions, dtype=float)
        cols = [INPUTS.index(name) for name in HORIZONTAL_INPUTS]
        factors = self.mixer.factors[:, cols]
        rows = np.any(factors != 0.0, axis=1)
        self._inverse = np.linalg.pinv(factors[rows]) @ (dirs[rows, None] * to_motor[rows])

    def _thrusts_from_inputs(self, inputs: MixerInputs) -> Array:
        """Thrust per thruster (N, layout order) that ArduSub's mix of ``inputs`` produces."""
        return self.layout.thrusts_from_commands(self._to_layout @ self.mixer.outputs(inputs))

    def mixer_inputs(self, result: AllocationResult) -> Array:
        """[forward, lateral, yaw] in [-1, 1] whose ArduSub mix reproduces the allocation's
        motor outputs (the precomputed form of ``express_allocation``)."""
        return np.clip(self._inverse @ result.commands, -1.0, 1.0)

    def sticks(self, result: AllocationResult) -> tuple[Array, bool]:
        """Forward, lateral, yaw in [-1, 1] as sent (after the pilot gain), and whether scaled."""
        x = self.mixer_inputs(result) / self.gain
        peak = float(np.max(np.abs(x)))
        if peak > 1.0:
            return x / peak, True
        return x, False

    def _encode(self, sticks: Array) -> mavlink2.MAVLink_message:
        raise NotImplementedError

    def setpoint(self, result: AllocationResult | None) -> Setpoint:
        """The message for ``result`` and the body FRD wrench (N, N, N m) ArduSub's mix of it
        produces; neutral sticks (zero wrench) when there is no usable allocation."""
        if result is None or not result.ok:
            sticks, scaled = np.zeros(3), False
        else:
            sticks, scaled = self.sticks(result)
        msg = self._encode(sticks)
        # ArduSub mixes what it receives: the sticks at the message's resolution.
        sent = np.round(sticks / self.quantum) * self.quantum
        f, lat, yaw = (float(v) * self.gain for v in sent)
        thrusts = self._thrusts_from_inputs(MixerInputs(yaw=yaw, forward=f, lateral=lat))
        saturated = scaled or (result is not None and result.ok and result.saturated)
        return Setpoint(msg, self._matrix @ thrusts, tuple(float(v) for v in sent), thrusts, scaled,
                        allocation=result, saturated=saturated)


class ManualControlOutput(_MixerOutput):
    """MANUAL_CONTROL x/y/r: mixer inputs divided by ArduSub's pilot gain (0 < gain <= 1)."""

    def __init__(self, allocator: Allocator, target_system: int, target_component: int = 1,
                 pilot_gain: float = rc.PILOT_GAIN_DEFAULT) -> None:
        gain = float(pilot_gain)
        if not (math.isfinite(gain) and 0.0 < gain <= 1.0):
            raise ValueError(f"pilot_gain must be a number in (0, 1], got {pilot_gain!r}")
        super().__init__(allocator, target_system, target_component)
        self.gain = gain

    quantum = 1.0 / rc.MANUAL_XYR_LIMIT
    """MANUAL_CONTROL carries x, y, r as integers in +-1000."""

    def _encode(self, sticks: Array) -> mavlink2.MAVLink_message:
        return encode.manual_control(self.target_system, *(float(v) for v in sticks)).message


class RcOverrideOutput(_MixerOutput):
    """RC_CHANNELS_OVERRIDE ch4/5/6 (yaw, forward, lateral); ArduSub applies no pilot gain there."""

    def _encode(self, sticks: Array) -> mavlink2.MAVLink_message:
        return encode.rc_override(self.target_system, self.target_component,
                                  *(float(v) for v in sticks)).message


class PassthroughOutput(_OutputStage):
    """Per-thruster PWM on RC channels (motor n on ``channels[n-1]``)."""

    def __init__(self, allocator: Allocator, target_system: int, target_component: int = 1,
                 channels: tuple[int, ...] = outputs.PASSTHROUGH_CHANNELS_DEFAULT) -> None:
        self.allocator = allocator
        motors = [t.motor for t in allocator.layout.thrusters]
        numbered = [m for m in motors if m is not None]
        if len(numbered) < len(motors) or max(numbered) > len(channels):
            raise ValueError(f"passthrough needs an RC channel for every thruster's motor; "
                             f"motors {motors}, channels {list(channels)}")
        self._channel_of = [channels[m - 1] for m in numbered]
        self.layout = encode.PassthroughLayout(tuple(self._channel_of))
        self.target_system = target_system
        self.target_component = target_component

    def setpoint(self, result: AllocationResult | None) -> Setpoint:
        """The PWM message (us per channel) for ``result`` and its body FRD wrench (N, N, N m);
        neutral PWM (zero wrench) when there is no usable allocation."""
        if result is None or not result.ok:
            pwm = [rc.PWM_NEUTRAL] * len(self._channel_of)
            achieved = np.zeros(3)
            thrusts = np.zeros(len(self._channel_of))
        else:
            pwm = [int(p) for p in result.pwm]
            # what the thrusters make of the integer pulses (the dead-band blend, rounding)
            thrusts = self.allocator.layout.thrusts_from_pwm(np.asarray(pwm, dtype=float))
            achieved = self.allocator.allocation_matrix @ thrusts
        enc = encode.passthrough_pwm(self.target_system, self.target_component, self.layout, pwm)
        saturated = result is not None and result.ok and result.saturated
        return Setpoint(enc.message, achieved, tuple(float(p) for p in pwm), thrusts, allocation=result,
                        saturated=saturated)


OutputStage = ManualControlOutput | RcOverrideOutput | PassthroughOutput

OUTPUT_STAGES: dict[str, type] = {
    outputs.MANUAL: ManualControlOutput,
    outputs.RC: RcOverrideOutput,
    outputs.PASSTHROUGH: PassthroughOutput,
}
"""One class per output kind; ``ardusub-guided`` (``GuidedOutput``, below) is added after its class."""


def build_output(kind: str, allocator: Allocator, target_system: int, *,
                 pilot_gain: float = rc.PILOT_GAIN_DEFAULT,
                 channels: tuple[int, ...] = outputs.PASSTHROUGH_CHANNELS_DEFAULT) -> OutputStage:
    """The output stage ``kind`` (a key of ``OUTPUT_STAGES``). ``pilot_gain`` is used by
    ``ardusub-manual`` only and ``channels`` by ``ardusub-passthrough`` only (config keys shared
    by all kinds); an unknown kind raises ValueError."""
    if kind not in OUTPUT_STAGES:
        raise ValueError(f"output kind {kind!r}: expected one of {', '.join(OUTPUT_STAGES)}")
    if kind == outputs.GUIDED:
        raise ValueError(f"{kind} sends velocity targets, not an allocation: use build_output_model")
    if kind == outputs.PASSTHROUGH:
        return PassthroughOutput(allocator, target_system, channels=channels)
    if kind == outputs.MANUAL:
        return ManualControlOutput(allocator, target_system, pilot_gain=pilot_gain)
    return RcOverrideOutput(allocator, target_system)


# --- output models: what the core's ``Autopilot`` turns its wrench command into ---------------

class OutputModel(Protocol):
    """The last stage of the core: a body FRD wrench command (N, N, N m) -> a :class:`Setpoint`
    whose ``achieved_tau`` is the wrench the actuators will really produce (it feeds the law's
    anti-windup and the estimator's process input)."""

    kind: str
    valid_modes: frozenset[int] | None
    """The vehicle flight modes (ArduSub custom_mode) the output means what it says in; None: any."""

    def command(self, command: Command) -> Setpoint:
        """The setpoint for the law's ``command`` (its wrench ``tau``, body FRD N, N, N m, and its
        velocity ``V_c``, body FRD; both finite, checked by the caller)."""
        ...

    def neutral(self) -> Setpoint:
        """The setpoint of zero thrust."""
        ...


class IdealActuator:
    """The paper's actuator (§4 applies tau directly): the achieved wrench is the command.

    No message, no thrusters; works on a batch (``tau`` of shape ``(..., 3)``)."""

    kind = "ideal"
    valid_modes: frozenset[int] | None = None

    def __init__(self) -> None:
        zero = np.zeros(3)
        zero.setflags(write=False)
        self._neutral = Setpoint(None, zero, (), np.zeros(0))

    def command(self, command: Command) -> Setpoint:
        """Achieved = commanded, exactly."""
        return Setpoint(None, np.asarray(command.tau, dtype=float), (), np.zeros(0))

    def neutral(self) -> Setpoint:
        """Zero wrench."""
        return self._neutral


class AllocatedOutput:
    """A vehicle's real output path: thruster allocation (limits, thrust curves; the direction
    of the wrench kept when it saturates) then an ArduSub output stage (mixer inverse, pilot
    gain, the message's resolution). One vehicle."""

    def __init__(self, allocator: Allocator, stage: OutputStage, kind: str) -> None:
        self.allocator = allocator
        self.stage = stage
        self.kind = kind
        modes = outputs.VALID_MODES.get(kind)
        self.valid_modes: frozenset[int] | None = None if modes is None else frozenset(int(m) for m in modes)

    def command(self, command: Command) -> Setpoint:
        """Allocate the law's wrench and express it as the stage's message; ``achieved_tau`` is
        what ArduSub's mix of that message produces."""
        return self.stage.setpoint(self.allocator.allocate(command.tau))

    def neutral(self) -> Setpoint:
        """The stage's neutral setpoint (computed once)."""
        return self.stage.neutral()


def build_output_model(kind: str, allocator: Allocator | None, target_system: int = 1, *,
                       pilot_gain: float = rc.PILOT_GAIN_DEFAULT,
                       channels: tuple[int, ...] = outputs.PASSTHROUGH_CHANNELS_DEFAULT,
                       model: VehicleModel | None = None) -> OutputModel:
    """``"ideal"`` (no allocator needed) or an ArduSub output kind over ``allocator``
    (``ardusub-guided`` uses ``model`` and ``allocator`` only for its achieved-wrench estimate)."""
    if kind == IdealActuator.kind:
        return IdealActuator()
    if kind == outputs.GUIDED:
        return GuidedOutput(target_system, allocator=allocator, model=model)
    if allocator is None:
        raise ValueError(f"output kind {kind!r} needs the vehicle's thruster allocation")
    stage = build_output(kind, allocator, target_system, pilot_gain=pilot_gain, channels=channels)
    return AllocatedOutput(allocator, stage, kind)


class GuidedOutput:
    """``ardusub-guided``: the kinematic law's V_c (body FRD u, v, r) as a GUIDED velocity and
    yaw-rate target (SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_BODY_OFFSET_NED; see
    :mod:`autopilot.ardusub.guided`). ArduSub's own velocity and attitude loops make the wrench,
    so the dynamic law's tau is not sent.

    The achieved wrench is not observable here: ArduSub's loop makes it. ``achieved_tau`` is the
    model's estimate of it, the steady-state wrench of V_c: ``C(V_c) V_c + D(V_c) V_c``, what
    ArduSub's loop must produce once the vehicle flies at V_c, limited by the thruster allocation
    when an allocator is given (zeros without a ``model``). Why not the others:

    - the dynamic law's tau is a stiff loop's transient that ArduSub does not fly (its loop is
      far slower): fed to the EKF, it predicts accelerations the vehicle never has (tens of
      rad/s^2 in yaw on a BlueROV2's small inertia) and the velocity measurements get gated;
    - zeros predict a coasting vehicle that is in fact driven.

    With it the EKF predicts nu relaxing to V_c at the damping rate, and the dynamic law (computed,
    logged, never sent) sees a shortfall and freezes its integral (conditional anti-windup), so it
    stays bounded. It is finite always. ``values`` are the (u, v, r) sent, at float32 resolution.
    """

    kind = outputs.GUIDED

    def __init__(self, target_system: int, target_component: int = 1,
                 allocator: Allocator | None = None, model: VehicleModel | None = None) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.allocator = allocator
        self.model = model
        modes = outputs.VALID_MODES[outputs.GUIDED]
        self.valid_modes: frozenset[int] | None = None if modes is None else frozenset(int(m) for m in modes)
        n = 0 if allocator is None else len(allocator.layout.thrusters)
        zero = np.zeros(3)
        zero.setflags(write=False)
        thrusts = np.zeros(n)
        thrusts.setflags(write=False)
        self._neutral = self._setpoint(0.0, 0.0, 0.0, zero, thrusts, None)

    def _setpoint(self, u: float, v: float, r: float, achieved: Array, thrusts: Array,
                  allocation: AllocationResult | None) -> Setpoint:
        enc = encode.velocity_target(self.target_system, self.target_component, u, v, r)
        sent = tuple(float(np.float32(x)) for x in (enc.message.vx, enc.message.vy, enc.message.yaw_rate))
        return Setpoint(enc.message, achieved, sent, thrusts, allocation=allocation)

    def command(self, command: Command) -> Setpoint:
        """V_c as the velocity / yaw-rate target; the achieved wrench as in the class doc."""
        velocity = np.asarray(command.velocity, dtype=float).reshape(-1)[:3]
        u, v, r = (float(x) for x in velocity)
        allocation: AllocationResult | None = None
        thrusts = self._neutral.thrusts
        achieved = np.zeros(3)
        if self.model is not None and np.all(np.isfinite(velocity)):
            hold = np.asarray(self.model.hydrodynamic_force(velocity), dtype=float)
            if self.allocator is not None and np.all(np.isfinite(hold)):
                allocation = self.allocator.allocate(hold)
                hold = np.asarray(allocation.wrench, dtype=float)
                thrusts = np.asarray(allocation.thrusts, dtype=float)
                if not allocation.ok:
                    hold = np.zeros(3)
            if np.all(np.isfinite(hold)):
                achieved = hold
        return self._setpoint(u, v, r, achieved, thrusts, allocation)

    def neutral(self) -> Setpoint:
        """Zero velocity and zero yaw rate: ArduSub holds still (computed once)."""
        return self._neutral


OUTPUT_STAGES[outputs.GUIDED] = GuidedOutput
