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

Depth (docs/control-law.md, heave channel; config ``control.depth``):

- ``4dof`` (MANUAL): ``ardusub-manual`` also sends the heave law's force Z as the throttle stick
  (MANUAL_CONTROL z): the minimum-norm vertical thrusts for Z, their ESC commands through the
  thrust curves, ArduSub's throttle factors inverted, the stick through the pilot gain
  (``autopilot.ardusub.sticks``); the achieved heave force is what ArduSub's mix of the sent z
  produces.
- ``depth-hold`` (ALT_HOLD, :class:`DepthHoldOutput`): surge/sway forces as forward/lateral sticks
  (as MANUAL), the kinematic law's r_c as a yaw-rate stick and the heave law's climb rate
  (-w_c) as a throttle stick, both through ArduSub's stick scaling (``autopilot.ardusub.sticks``).

Speed (issue 12): a stage's arithmetic for one cycle (the mixer inverse, the pilot gain and the
direction-keeping stick scale, the throttle for a heave force, the message's integers and
resolution, ArduSub's mix of what is sent, the thrust curves and the achieved wrench) is one
compiled kernel (:func:`mixer_stage_kernel`, :func:`passthrough_kernel`; ``autopilot.jit``) on
tables built with the stage; the Python ``setpoint`` only calls it, builds the message from its
integers (the same MANUAL_CONTROL / RC_CHANNELS_OVERRIDE ``autopilot.link.encode`` builds from
those sticks) and packs the :class:`Setpoint`. ArduSub's stick functions
(``autopilot.ardusub.sticks``) are tabulated once per stage over every MANUAL_CONTROL integer, and
their inverses are searched in the kernel on those tables (the same bisection and tie rule as
``sticks._search``, so the same integers).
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
    MIX_DIR,
    ArduSubMixer,
    MixerInputs,
    mix_kernel,
    mixer_for_layout,
)
from autopilot.allocation.curves import curve_command, curve_thrust
from autopilot.ardusub import outputs, rc
from autopilot.ardusub import sticks as sticks_module
from autopilot.ardusub.modes import ArduSubMode
from autopilot.control.heave import HeaveModel
from autopilot.jit import jit
from autopilot.link import encode
from autopilot.state import Command
from autopilot.vehicle import VehicleModel

Array = NDArray[np.float64]

# --- the kernels ------------------------------------------------------------------------------
# A stage's per-thruster table ``A`` (one row per thruster, layout order), columns:
#   [inverse (3): the mixer's horizontal inverse, commands -> forward, lateral, yaw |
#    Z row of the wrench matrix | lo, hi (N) | MOT_n_DIRECTION | ArduSub motor index (MOTn - 1;
#    -1 = not on the mixer) | B_c column (k: the controlled axes' wrench rows) | curve row]
_A_INV = 0
_A_Z = 3
_A_LO = 4
_A_HI = 5
_A_DIR = 6
_A_MOTOR = 7
_A_BC = 8
# A stage's mixer table ``M``: the mixer's kernel table (n_motors rows: factors, direction,
# coupling; ``autopilot.allocation.ardusub``) and a last row of the stage's constants:
_M_GAIN, _M_QUANTUM, _M_FVC, _M_FRAME, _M_RC, _M_K = range(6)


@jit
def stick_search(table: Array, first: int, wanted: float) -> tuple[int, float, bool]:
    """``autopilot.ardusub.sticks._search`` on a tabulated stick function: ``table[i]`` is the
    image of the integer ``first + i`` (monotone non-decreasing). The integer whose image is
    closest to ``wanted`` (the lower one on a tie), its image, and whether ``wanted`` lies
    beyond the table's ends (by more than 1e-12)."""
    last = table.shape[0] - 1
    f_lo: float = table[0]
    f_hi: float = table[last]
    if wanted <= f_lo:
        return first, f_lo, wanted < f_lo - 1e-12
    if wanted >= f_hi:
        return first + last, f_hi, wanted > f_hi + 1e-12
    a = 0
    b = last
    while b - a > 1:  # invariant table[a] < wanted <= table[b]
        m = (a + b) // 2
        if table[m] < wanted:
            a = m
        else:
            b = m
    best = a if abs(table[a] - wanted) <= abs(table[b] - wanted) else b
    achieved: float = table[best]
    return first + best, achieved, False


@jit
def mixer_inputs_kernel(A: Array, commands: Array, out: Array) -> None:
    """[forward, lateral, yaw] in [-1, 1] whose ArduSub mix reproduces the ESC ``commands``
    (layout order): the precomputed inverse of the mixer in output space (``express_allocation``,
    ``autopilot.allocation.ardusub``), clipped."""
    n = commands.shape[0]
    for r in range(3):
        acc = 0.0
        for i in range(n):
            acc += A[i, _A_INV + r] * commands[i]
        out[r] = min(max(acc, -1.0), 1.0)


@jit
def thrusts_of_mix(A: Array, M: Array, roll: float, pitch: float, yaw: float, throttle: float, forward: float,
                   lateral: float, motors: Array, thrusts: Array) -> None:
    """Thrust per thruster (N, layout order) that ArduSub's mix of the inputs produces: the
    mixer's motor outputs (:func:`mix_kernel`, into the scratch ``motors``), each thruster's
    output as wired (0 off the mixer) through its thrust curve."""
    nm = M.shape[0] - 1
    K = M[nm]
    mix_kernel(M[:nm], K[_M_FVC], int(K[_M_FRAME]), roll, pitch, yaw, throttle, forward, lateral, motors)
    curve = _A_BC + int(K[_M_K])
    for i in range(thrusts.shape[0]):
        m = int(A[i, _A_MOTOR])
        c = motors[m] if m >= 0 else 0.0
        thrusts[i] = curve_thrust(A[i, curve:], c * A[i, _A_DIR])


@jit
def throttle_for_heave_kernel(A: Array, M: Array, Z: float) -> float:
    """The motor library's throttle input (positive up; unclipped) whose mix gives the heave force
    ``Z`` (N, body FRD z, positive down): the minimum-norm vertical thrusts for Z, their ESC
    commands through the thrust curves, ArduSub's throttle factors inverted (the mean over the
    motors that have one), times how far past the limits the thrusts were (>= 1)."""
    n = A.shape[0]
    nm = M.shape[0] - 1
    curve = _A_BC + int(M[nm, _M_K])
    norm = 0.0
    for i in range(n):
        norm += A[i, _A_Z] * A[i, _A_Z]
    if norm <= 0.0 or not math.isfinite(Z):
        return 0.0
    per = Z / norm
    over = -math.inf
    for i in range(n):
        f = A[i, _A_Z] * per
        if f > 0.0:
            over = max(over, f / max(A[i, _A_HI], 1e-12))
        elif f < 0.0:
            over = max(over, f / min(A[i, _A_LO], -1e-12))
        else:
            over = max(over, 0.0)
    total = 0.0
    used = 0
    for j in range(nm):  # motor order, as ArduSub's mean over its motors
        factor = M[j, MIX_DIR] * M[j, 3]  # MOT_n_DIRECTION times the throttle factor
        if factor == 0.0:
            continue
        out = 0.0
        for i in range(n):
            if int(A[i, _A_MOTOR]) == j:
                f = min(max(A[i, _A_Z] * per, A[i, _A_LO]), A[i, _A_HI])
                out = curve_command(A[i, curve:], f) * A[i, _A_DIR]
        total += out / factor
        used += 1
    throttle = total / used if used > 0 else 0.0
    return throttle * max(1.0, over)


@jit
def _message_int(v: float, rc_message: bool) -> int:
    """A stick ``v`` in [-1, 1] as its message integer, as ``autopilot.link.encode`` rounds it:
    the RC override's PWM ``round(1500 + 400 v)`` us in 1100..1900, or MANUAL_CONTROL's
    ``round(1000 v)`` in +-1000."""
    if rc_message:
        return min(max(round(rc.PWM_NEUTRAL + rc.PWM_PER_UNIT * v), rc.PWM_MIN), rc.PWM_MAX)
    return min(max(round(v * rc.MANUAL_XYR_LIMIT), -rc.MANUAL_XYR_LIMIT), rc.MANUAL_XYR_LIMIT)


@jit
def manual_axis_mix(i: int, gain: float) -> float:
    """ArduSub's mixer input (``norm_input``, [-1, 1]) for MANUAL_CONTROL x, y or r = ``i``
    (+-1000) at the pilot ``gain``: the RC override ``constrain_int16(i 0.4 gain + 1500)``, a float
    truncated to whole microseconds (``autopilot.ardusub.sticks.axis_pwm``, joystick.cpp), then
    ``(pwm - 1500) / 400``. At the gain 0.5 a microsecond is 5 stick units, and truncation drops
    up to one: a bias of half a microsecond, which a model without it leaves in its wrench."""
    pwm = int(i * rc.MANUAL_RPY_SCALE * gain + rc.PWM_NEUTRAL)
    pwm = min(max(pwm, rc.PWM_MIN), rc.PWM_MAX)
    return (pwm - rc.PWM_NEUTRAL) / rc.PWM_PER_UNIT


@jit
def mixer_stage_kernel(commands: Array, ok: bool, heave: bool, Z: float, A: Array, M: Array, z_table: Array,
                       out: Array) -> tuple[bool, bool, int, int, int, int]:
    """One MANUAL_CONTROL / RC override setpoint (module docstring) for an allocation's ESC
    ``commands`` (``ok``: usable; else neutral sticks) and, when ``heave``, the heave force ``Z``
    (N, body FRD z) as the throttle stick: the mixer inputs (:func:`mixer_inputs_kernel`)
    divided by the pilot gain, all three scaled by one factor if one passes full deflection
    (the wrench's direction kept); the throttle input for Z (:func:`throttle_for_heave_kernel`)
    as the closest MANUAL_CONTROL z on ``z_table`` (:func:`stick_search`); the message integers
    (MANUAL_CONTROL x, y, r in +-1000, or the RC channels' PWM in us); the sticks at the message's
    resolution and ArduSub's mix of them (the PWM it receives, or the whole-microsecond override
    it makes of MANUAL_CONTROL's at the gain: :func:`manual_axis_mix`) as thrusts and the achieved wrench
    (N, N m, body FRD, on the k controlled axes) and heave force (N).

    ``out`` = [sent forward, lateral, yaw | thrusts (n) | achieved (k) | heave (1) | scratch
    (n_motors)]. Returns (scaled, limited, x, y, r, z): x, y, r the message's integers for
    forward, lateral, yaw; z the MANUAL_CONTROL throttle (500 = neutral)."""
    n = commands.shape[0]
    nm = M.shape[0] - 1
    gain = M[nm, _M_GAIN]
    quantum = M[nm, _M_QUANTUM]
    k = int(M[nm, _M_K])
    x = out[0:3]
    scaled = False
    if ok:
        mixer_inputs_kernel(A, commands, x)
        peak = 0.0
        finite = True
        for r in range(3):
            x[r] = x[r] / gain
            finite = finite and math.isfinite(x[r])
            peak = max(peak, abs(x[r]))
        if not finite:  # never from an allocation; a NaN makes the whole message neutral
            for r in range(3):
                x[r] = 0.0
        elif peak > 1.0:
            for r in range(3):
                x[r] = x[r] / peak
            scaled = True
    else:
        for r in range(3):
            x[r] = 0.0
    z = rc.MANUAL_Z_NEUTRAL
    throttle = 0.0
    limited = False
    if heave and ok:
        wanted = throttle_for_heave_kernel(A, M, Z)
        if math.isfinite(wanted) and wanted != 0.0:
            z, throttle, limited = stick_search(z_table, rc.MANUAL_Z_MIN, wanted)
        else:
            throttle = z_table[rc.MANUAL_Z_NEUTRAL - rc.MANUAL_Z_MIN]
    rc_message = M[nm, _M_RC] != 0.0
    i_forward = _message_int(x[0], rc_message)
    i_lateral = _message_int(x[1], rc_message)
    i_yaw = _message_int(x[2], rc_message)
    for r in range(3):
        x[r] = round(x[r] / quantum) * quantum  # the sticks the message carries
    if rc_message:   # ArduSub mixes the PWM it receives
        forward, lateral, yaw = x[0] * gain, x[1] * gain, x[2] * gain
    else:            # ... or the whole-microsecond RC override it makes of MANUAL_CONTROL
        forward = manual_axis_mix(i_forward, gain)
        lateral = manual_axis_mix(i_lateral, gain)
        yaw = manual_axis_mix(i_yaw, gain)
    thrusts = out[3:3 + n]
    thrusts_of_mix(A, M, 0.0, 0.0, yaw, throttle, forward, lateral, out[4 + n + k:], thrusts)
    for j in range(k):
        acc = 0.0
        for i in range(n):
            acc += A[i, _A_BC + j] * thrusts[i]
        out[3 + n + j] = acc
    acc = 0.0
    for i in range(n):
        acc += A[i, _A_Z] * thrusts[i]
    out[3 + n + k] = acc
    return scaled, limited, i_forward, i_lateral, i_yaw, z


@jit
def passthrough_kernel(pwm: NDArray[np.int64], ok: bool, A: Array, channels: NDArray[np.int64], out: Array,
                       raw: NDArray[np.int64]) -> None:
    """What the thrusters make of integer pulses ``pwm`` (us; neutral when not ``ok``): the
    thrust (N) of each, ``out[:n]``, through its curve at ``(PWM - 1500) / 400`` as wired, and
    the achieved wrench on the k controlled axes (body FRD), ``out[n:]`` (k = its length); each
    pulse, within 1100..1900 us, on its RC channel (1-based ``channels``) of the override's
    ``raw`` channels (the others left as given)."""
    n = pwm.shape[0]
    k = out.shape[0] - n
    curve = _A_BC + k
    for i in range(n):
        p = pwm[i] if ok else rc.PWM_NEUTRAL
        raw[channels[i] - 1] = min(max(p, rc.PWM_MIN), rc.PWM_MAX)
        c = (p - rc.PWM_NEUTRAL) / rc.PWM_PER_UNIT
        out[i] = curve_thrust(A[i, curve:], c * A[i, _A_DIR])
    for j in range(k):
        acc = 0.0
        for i in range(n):
            acc += A[i, _A_BC + j] * out[i]
        out[n + j] = acc


def _stage_table(allocator: Allocator, inverse: Array | None, motor_of: list[int]) -> Array:
    """The per-thruster table ``A`` of a stage (columns ``_A_*``)."""
    layout = allocator.layout
    n = len(layout.thrusters)
    inv = np.zeros((3, n)) if inverse is None else inverse
    Bc = layout.allocation_matrix(allocator.axes)
    return np.ascontiguousarray(np.column_stack([
        inv.T, layout.wrench_matrix()[2], layout.lower, layout.upper, layout.motor_directions,
        np.asarray(motor_of, dtype=float), Bc.T, layout.curve_table]), dtype=float)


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
    achieved_heave: float = 0.0
    """The heave force (N, body FRD z, positive down) the actuators will produce (0: no heave
    channel, or neutral throttle)."""
    achieved_heave_rate: float | None = None
    """``depth-hold``: the heave velocity (m/s, NED down) ArduSub takes from the sent throttle
    stick (its depth target moves at it); None for the other outputs."""

    @classmethod
    def _of(cls, message: mavlink2.MAVLink_message | None, achieved_tau: Array, values: tuple[float, ...],
            thrusts: Array, scaled: bool, allocation: AllocationResult | None, saturated: bool,
            achieved_heave: float) -> Setpoint:
        """A setpoint from the stage's checked values without the frozen ``__init__``'s per-field
        ``object.__setattr__``: the hot path's constructor."""
        sp = object.__new__(cls)
        sp.__dict__.update(message=message, achieved_tau=achieved_tau, values=values, thrusts=thrusts,
                           scaled=scaled, allocation=allocation, saturated=saturated,
                           achieved_heave=achieved_heave, achieved_heave_rate=None)
        return sp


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
        motor_of = [t.motor - 1 if t.motor is not None and t.motor <= n_motors else -1
                    for t in self.layout.thrusters]
        self._A = _stage_table(allocator, self._inverse, motor_of)
        self._n = len(self.layout.thrusters)
        self._k = len(allocator.axes)
        self._zero_commands = np.zeros(self._n)
        self._zero_commands.setflags(write=False)
        self._out_len = 4 + self._n + self._k + n_motors
        self._z_table = np.zeros(1)
        self._M = np.zeros((n_motors + 1, 8))
        self._prepare()

    def _prepare(self) -> None:
        """The constants and the throttle table from the gain (again when a subclass sets its
        gain), then every kernel compiled (or loaded) now, never inside a cycle."""
        K = np.zeros(8)
        K[_M_GAIN] = self.gain
        K[_M_QUANTUM] = self.quantum
        K[_M_FVC] = self.mixer.forward_vertical_coupling
        K[_M_FRAME] = self.mixer.frame_code
        K[_M_RC] = 1.0 if self._rc_message else 0.0
        K[_M_K] = self._k
        self._M = np.ascontiguousarray(np.vstack([self.mixer.kernel_table, K]), dtype=float)
        params = self._stick_params
        self._z_table = np.array([sticks_module.manual_throttle(z, params)
                                  for z in range(rc.MANUAL_Z_MIN, rc.MANUAL_Z_MAX + 1)], dtype=float)
        self._neutral = None
        zero = self.allocator.allocate(np.zeros(len(self.allocator.axes)))
        writable = np.array(zero.commands)  # both kinds of array a caller may hand in
        for commands in (zero.commands, writable):
            mixer_stage_kernel(commands, True, True, 1.0, self._A, self._M, self._z_table,
                               np.empty(self._out_len))
            mixer_inputs_kernel(self._A, commands, np.empty(3))

    _rc_message = True
    """The message: RC_CHANNELS_OVERRIDE (its integers are PWM) or MANUAL_CONTROL (False)."""

    def _thrusts_from_inputs(self, inputs: MixerInputs) -> Array:
        """Thrust per thruster (N, layout order) that ArduSub's mix of ``inputs`` produces."""
        thrusts = np.empty(self._n)
        thrusts_of_mix(self._A, self._M, float(inputs.roll),
                       float(inputs.pitch), float(inputs.yaw), float(inputs.throttle), float(inputs.forward),
                       float(inputs.lateral), np.empty(self.mixer.n_motors), thrusts)
        return thrusts

    def mixer_inputs(self, result: AllocationResult) -> Array:
        """[forward, lateral, yaw] in [-1, 1] whose ArduSub mix reproduces the allocation's
        motor outputs (the precomputed form of ``express_allocation``; :func:`mixer_inputs_kernel`)."""
        out = np.empty(3)
        mixer_inputs_kernel(self._A, result.commands, out)
        return out

    def sticks(self, result: AllocationResult) -> tuple[Array, bool]:
        """Forward, lateral, yaw in [-1, 1] as sent (after the pilot gain), and whether scaled."""
        x = self.mixer_inputs(result) / self.gain
        peak = float(np.max(np.abs(x)))
        if peak > 1.0:
            return x / peak, True
        return x, False

    def _heave_row(self) -> Array:
        row: Array = self.layout.wrench_matrix()[2]
        return row

    def throttle_for_heave(self, Z: float) -> float:
        """The motor library's throttle input (positive up; unclipped) whose mix gives the heave
        force Z (N, body FRD z, positive down): the minimum-norm vertical thrusts for Z, their ESC
        commands through the thrust curves, then ArduSub's throttle factors inverted
        (:func:`throttle_for_heave_kernel`)."""
        return float(throttle_for_heave_kernel(self._A, self._M, float(Z)))

    def setpoint(self, result: AllocationResult | None, heave: float | None = None) -> Setpoint:
        """The message for ``result`` (and the heave force ``heave``, N body FRD z, as the
        throttle stick when given) and the body FRD wrench (N, N, N m) ArduSub's mix of it
        produces; neutral sticks (zero wrench) when there is no usable allocation
        (:func:`mixer_stage_kernel`)."""
        ok = result is not None and result.ok
        commands = result.commands if result is not None else self._zero_commands
        out = np.empty(self._out_len)
        scaled, limited, x, y, r, z = mixer_stage_kernel(
            commands, ok, heave is not None, 0.0 if heave is None else float(heave), self._A, self._M,
            self._z_table, out)
        n, k = self._n, self._k
        values = tuple(out[:3].tolist())
        if heave is not None:
            values += ((z - rc.MANUAL_Z_NEUTRAL) / rc.MANUAL_Z_NEUTRAL,)
        saturated = scaled or limited or (ok and result is not None and result.saturated)
        return Setpoint._of(self._message(x, y, r, z), out[3 + n:3 + n + k], values, out[3:3 + n], scaled,
                            result, saturated, float(out[3 + n + k]))

    @property
    def _stick_params(self) -> sticks_module.StickParams:
        return sticks_module.StickParams(gain=self.gain)

    def _message(self, x: int, y: int, r: int, z: int) -> mavlink2.MAVLink_message:
        """RC_CHANNELS_OVERRIDE ch5/ch6/ch4 = ``x``/``y``/``r`` (PWM us, in range); no throttle."""
        if z != rc.MANUAL_Z_NEUTRAL:
            raise ValueError(f"{type(self).__name__} sends no throttle: the heave channel needs "
                             "ardusub-manual")
        return encode.rc_override_pwm(self.target_system, self.target_component, x, y, r)


class ManualControlOutput(_MixerOutput):
    """MANUAL_CONTROL x/y/r: mixer inputs divided by ArduSub's pilot gain (0 < gain <= 1)."""

    def __init__(self, allocator: Allocator, target_system: int, target_component: int = 1,
                 pilot_gain: float = rc.PILOT_GAIN_DEFAULT) -> None:
        gain = float(pilot_gain)
        if not (math.isfinite(gain) and 0.0 < gain <= 1.0):
            raise ValueError(f"pilot_gain must be a number in (0, 1], got {pilot_gain!r}")
        self.gain = gain
        super().__init__(allocator, target_system, target_component)

    quantum = 1.0 / rc.MANUAL_XYR_LIMIT
    """MANUAL_CONTROL carries x, y, r as integers in +-1000."""

    _rc_message = False

    def _message(self, x: int, y: int, r: int, z: int) -> mavlink2.MAVLink_message:
        """MANUAL_CONTROL from the kernel's integers (in range by construction; x forward,
        y lateral, r yaw, z throttle)."""
        return encode.manual_control_sticks(self.target_system, x, y, z, r)


class RcOverrideOutput(_MixerOutput):
    """RC_CHANNELS_OVERRIDE ch4/5/6 (yaw, forward, lateral); ArduSub applies no pilot gain there."""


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
        self._A = _stage_table(allocator, None, [-1] * len(motors))
        self._n = len(motors)
        self._k = len(allocator.axes)
        self._neutral_pwm = np.full(self._n, rc.PWM_NEUTRAL, dtype=np.int64)
        self._channels = np.array(self._channel_of, dtype=np.int64)
        self._raw = np.full(rc.RC_OVERRIDE_CHANNELS, rc.RC_IGNORE, dtype=np.int64)
        zero = allocator.allocate(np.zeros(len(allocator.axes)))
        for pwm in (zero.pwm, self._neutral_pwm):  # compile (or load) now, never inside a cycle
            passthrough_kernel(pwm, True, self._A, self._channels, np.empty(self._n + self._k),
                               self._raw.copy())

    def setpoint(self, result: AllocationResult | None) -> Setpoint:
        """The PWM message (us per channel) for ``result`` and its body FRD wrench (N, N, N m);
        neutral PWM (zero wrench) when there is no usable allocation (:func:`passthrough_kernel`)."""
        ok = result is not None and result.ok
        pwm = result.pwm if ok and result is not None else self._neutral_pwm
        out = np.empty(self._n + self._k)
        raw = self._raw.copy()
        # what the thrusters make of the integer pulses (the dead-band blend, rounding)
        passthrough_kernel(pwm, ok, self._A, self._channels, out, raw)
        msg = mavlink2.MAVLink_rc_channels_override_message(self.target_system, self.target_component,
                                                            *raw.tolist())
        saturated = ok and result is not None and result.saturated
        return Setpoint._of(msg, out[self._n:], tuple(map(float, pwm.tolist())), out[:self._n], False, result,
                            saturated, 0.0)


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
        """Achieved = commanded, exactly (the heave force too, when there is one)."""
        heave = 0.0 if command.heave is None else float(command.heave.Z)
        return Setpoint(None, np.asarray(command.tau, dtype=float), (), np.zeros(0), achieved_heave=heave)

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
        what ArduSub's mix of that message produces. A heave command (``4dof``) goes as the
        throttle stick of ``ardusub-manual`` (module docstring)."""
        allocation = self.allocator.allocate(command.tau)
        if command.heave is not None and isinstance(self.stage, _MixerOutput):
            return self.stage.setpoint(allocation, heave=command.heave.Z)
        return self.stage.setpoint(allocation)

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


class DepthHoldOutput:
    """``depth-hold``: MANUAL_CONTROL for ArduSub's ALT_HOLD (valid in ALT_HOLD only).

    - x, y: the law's surge/sway forces (allocated with zero yaw moment) as forward/lateral sticks,
      exactly as ``ardusub-manual`` (ALT_HOLD passes them to the mixer as MANUAL does,
      ``ArduSub/mode_althold.cpp`` ``run_post``);
    - r: the kinematic law's yaw rate r_c (rad/s) as the yaw stick whose ArduSub rate target is
      closest (``autopilot.ardusub.sticks.manual_r_for_yaw_rate``); 0 holds the heading;
    - z: the heave law's climb rate -w_c (m/s, up) as the throttle stick
      (``manual_z_for_climb_rate``); 0 (or no heave command) holds the depth.

    ArduSub's attitude and depth loops make the yaw moment and the heave force, so they are not
    observable here: ``achieved_tau[2]`` is the model's steady yaw moment at the rate sent and
    ``achieved_heave`` the heave model's force at the heave velocity sent (as ``GuidedOutput``
    estimates its wrench). ``saturated`` when a stick is beyond full deflection (sticks scaled,
    or a rate past ArduSub's limits).
    """

    kind = "depth-hold"

    def __init__(self, allocator: Allocator, target_system: int, *, pilot_gain: float = rc.PILOT_GAIN_DEFAULT,
                 stick_params: sticks_module.StickParams | None = None, model: VehicleModel | None = None,
                 heave_model: HeaveModel | None = None) -> None:
        self.stage = ManualControlOutput(allocator, target_system, pilot_gain=pilot_gain)
        self.allocator = allocator
        self.params = stick_params if stick_params is not None else sticks_module.StickParams(gain=pilot_gain)
        if abs(self.params.gain - self.stage.gain) > 1e-12:
            raise ValueError("depth-hold: the stick parameters' gain must be the pilot gain")
        self.model = model
        self.heave_model = heave_model
        self.valid_modes: frozenset[int] | None = frozenset({int(ArduSubMode.ALT_HOLD)})
        # ArduSub's yaw-rate and climb-rate targets of every MANUAL_CONTROL r and z, searched by
        # stick_search (the same choices as sticks.manual_r_for_yaw_rate / manual_z_for_climb_rate)
        p = self.params
        self._r_table = np.array([sticks_module.yaw_rate_for_manual_r(r, p)
                                  for r in range(-rc.MANUAL_XYR_LIMIT, rc.MANUAL_XYR_LIMIT + 1)], dtype=float)
        self._climb_table = np.array([sticks_module.climb_rate_for_manual_z(z, p)
                                      for z in range(rc.MANUAL_Z_MIN, rc.MANUAL_Z_MAX + 1)], dtype=float)
        self._yaw_stick(0.1)  # compile (or load) the search now, never inside a cycle
        self._neutral = self._build(np.zeros(3), 0, rc.MANUAL_Z_NEUTRAL, 0.0, 0.0, None, False)

    def _yaw_stick(self, rate: float) -> sticks_module.StickChoice:
        """``sticks.manual_r_for_yaw_rate`` on the table: the r (+-1000) for a yaw rate (rad/s)."""
        w = float(rate)
        if not math.isfinite(w) or w == 0.0:
            return sticks_module.StickChoice(0, 0.0, False)
        return sticks_module.StickChoice(*stick_search(self._r_table, -rc.MANUAL_XYR_LIMIT, w))

    def _climb_stick(self, climb: float) -> sticks_module.StickChoice:
        """``sticks.manual_z_for_climb_rate`` on the table: the z (0..1000) for a climb rate (m/s, up)."""
        c = float(climb)
        if not math.isfinite(c) or c == 0.0:
            neutral = rc.MANUAL_Z_NEUTRAL
            achieved = float(self._climb_table[neutral - rc.MANUAL_Z_MIN])
            return sticks_module.StickChoice(neutral, achieved, False)
        return sticks_module.StickChoice(*stick_search(self._climb_table, rc.MANUAL_Z_MIN, c))

    def _build(self, xy: Array, r: int, z: int, yaw_rate: float, climb: float,
               allocation: AllocationResult | None, saturated: bool) -> Setpoint:
        sent = np.round(xy / self.stage.quantum) * self.stage.quantum
        msg = encode.manual_control(self.stage.target_system, float(sent[0]), float(sent[1]),
                                    r / rc.MANUAL_XYR_LIMIT, z=z).message
        f, lat = (float(v) * self.stage.gain for v in sent[:2])
        thrusts = self.stage._thrusts_from_inputs(MixerInputs(forward=f, lateral=lat))
        achieved = np.array(self.stage._matrix @ thrusts, dtype=float)
        achieved[2] = 0.0
        if self.model is not None and yaw_rate != 0.0:
            hold = np.asarray(self.model.hydrodynamic_force(np.array([0.0, 0.0, yaw_rate])), dtype=float)
            achieved[2] = float(hold[2]) if math.isfinite(float(hold[2])) else 0.0
        heave = 0.0
        if self.heave_model is not None:
            heave = self.heave_model.hydrostatic_and_damping(-climb)
        values = (float(sent[0]), float(sent[1]), r / rc.MANUAL_XYR_LIMIT,
                  (z - rc.MANUAL_Z_NEUTRAL) / rc.MANUAL_Z_NEUTRAL)
        return Setpoint(msg, achieved, values, thrusts, allocation=allocation, saturated=saturated,
                        achieved_heave=heave, achieved_heave_rate=-climb)

    def command(self, command: Command) -> Setpoint:
        """The four sticks for the law's command (class docstring)."""
        tau = np.asarray(command.tau, dtype=float).reshape(-1)[:3]
        allocation = self.allocator.allocate(np.array([tau[0], tau[1], 0.0]))
        x = self.stage.mixer_inputs(allocation)[:2] / self.stage.gain if allocation.ok else np.zeros(2)
        peak = float(np.max(np.abs(x))) if x.size else 0.0
        scaled = peak > 1.0
        if scaled:
            x = x / peak
        r_c = float(np.asarray(command.velocity, dtype=float).reshape(-1)[2])
        yaw = self._yaw_stick(r_c)
        climb_wanted = 0.0 if command.heave is None else command.heave.climb_rate
        climb = self._climb_stick(climb_wanted)
        saturated = scaled or yaw.limited or climb.limited or (allocation.ok and allocation.saturated)
        return self._build(np.array([x[0], x[1], 0.0]), yaw.value, climb.value, yaw.achieved,
                           climb.achieved, allocation, saturated)

    def neutral(self) -> Setpoint:
        """Every stick centred: ArduSub holds heading and depth (computed once)."""
        return self._neutral
