"""ArduSub's own motor mixer (AP_Motors6DOF) as a model, and its inverse.

Source: ArduPilot ``libraries/AP_Motors/AP_Motors6DOF.cpp`` (``setup_motors``,
``output_armed_stabilizing_vectored``, ``output_armed_stabilizing_vectored_6dof``,
``calc_thrust_to_pwm``). Factors per motor, in the order (roll, pitch, yaw, throttle, forward,
lateral); positive inputs mean roll right, pitch up, yaw right (nose to starboard), up, forward,
right (so forward/lateral/yaw are body FRD +X/+Y/+N, but throttle +1 is *up*, body -Z)::

    vectored (FRAME_CONFIG 1, BlueROV2)      vectored_6dof (FRAME_CONFIG 2, BlueROV2 Heavy)
    M1 ( 0,  0, +1,  0, -1, +1)              M1-M4 as vectored
    M2 ( 0,  0, -1,  0, -1, -1)              M5 (+1, -1, 0, -1, 0, 0)
    M3 ( 0,  0, -1,  0, +1, +1)              M6 (-1, -1, 0, -1, 0, 0)
    M4 ( 0,  0, +1,  0, +1, -1)              M7 (+1, +1, 0, -1, 0, 0)
    M5 (+1,  0,  0, -1,  0,  0)              M8 (-1, +1, 0, -1, 0, 0)
    M6 (-1,  0,  0, -1,  0,  0)

Per motor, output = clamp(MOT_n_DIRECTION * mix, -1, 1) and PWM = 1500 + 400 * output (clamped
1100..1900; all 1500 when disarmed). ``vectored`` mixes linearly, except the forward/vertical
decoupling: while throttle is non-zero the "rear" thrusters' share of forward is limited to
``1 - MOT_FV_CPLNG_K |throttle|`` (M1/M2 when going backwards, M3/M4 when going forwards).
``vectored_6dof`` normalises the roll/pitch/throttle mix and the yaw/forward/lateral mix each by
its largest magnitude when that exceeds 1. ArduSub applies *no thrust curve*: the map from
inputs to PWM is linear.

How the thrust curve's nonlinearity is handled (``express_allocation``): the allocator turns the
desired thrusts into the PWM each thruster's curve needs (dead band and forward/reverse asymmetry
included), i.e. into motor outputs ``(PWM - 1500) / 400``; the mixer is then inverted *in output
space*, where it is linear. When the outputs lie in the mixer's range, ArduSub reproduces exactly
those PWMs, so the thrusts (and the wrench) are the ones the allocation asked for. The mixer has
fewer inputs than motors (3 for 4 horizontal thrusters), so the inverse is a least-squares fit
and the part of the outputs ArduSub cannot produce is returned as a per-motor ``residual``;
asymmetric curves, unequal lever arms (the BlueROV2's front and rear thrusters are 0.14 m and
0.15 m from the origin) and the dead band make it small but non-zero. Mapping thrusts linearly
to inputs instead would put the dead band and asymmetry straight into the achieved wrench.

The inputs here are the motor library's ``[-1, 1]`` inputs (``throttle`` bidirectional, 0 =
neutral, i.e. ArduSub's ``(throttle_in - 0.5) * 2``). How MAVLink messages reach them (RC
override 1100-1900 us, MANUAL_CONTROL with the pilot gain, RC dead zones, the attitude
controller's yaw in stabilised modes) is the link layer's business.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.allocation.allocator import AllocationResult
from autopilot.allocation.geometry import ThrusterLayout
from autopilot.ardusub.rc import PWM_MAX, PWM_MIN, PWM_NEUTRAL, PWM_PER_UNIT
from autopilot.jit import jit

Array = NDArray[np.float64]

#: Mixer inputs, in the column order of :data:`FRAME_FACTORS`.
INPUTS: tuple[str, ...] = ("roll", "pitch", "yaw", "throttle", "forward", "lateral")
HORIZONTAL_INPUTS: tuple[str, ...] = ("forward", "lateral", "yaw")

_HORIZONTAL = (
    (0.0, 0.0, 1.0, 0.0, -1.0, 1.0),
    (0.0, 0.0, -1.0, 0.0, -1.0, -1.0),
    (0.0, 0.0, -1.0, 0.0, 1.0, 1.0),
    (0.0, 0.0, 1.0, 0.0, 1.0, -1.0),
)
FRAME_FACTORS: dict[str, tuple[tuple[float, ...], ...]] = {
    "vectored": (*_HORIZONTAL, (1.0, 0.0, 0.0, -1.0, 0.0, 0.0), (-1.0, 0.0, 0.0, -1.0, 0.0, 0.0)),
    "vectored_6dof": (
        *_HORIZONTAL,
        (1.0, -1.0, 0.0, -1.0, 0.0, 0.0),
        (-1.0, -1.0, 0.0, -1.0, 0.0, 0.0),
        (1.0, 1.0, 0.0, -1.0, 0.0, 0.0),
        (-1.0, 1.0, 0.0, -1.0, 0.0, 0.0),
    ),
}
# output_armed_stabilizing_vectored: which motors are "rear" for forward (-1) / backward (+1).
_FORWARD_COUPLING_DIRECTION = np.array([-1, -1, 1, 1, 0, 0], dtype=float)

# Columns of a mixer's kernel table (one row per motor): the six factors, MOT_n_DIRECTION, and the
# forward/vertical coupling direction (the vectored frame's "rear" motors; 0 elsewhere).
MIX_DIR = 6
MIX_COUPLING = 7
FRAME_VECTORED = 0
FRAME_VECTORED_6DOF = 1


@jit
def _input(v: float) -> float:
    """A mixer input clipped to [-1, 1]; a non-finite one reads as 0."""
    return min(max(v, -1.0), 1.0) if math.isfinite(v) else 0.0


@jit
def mix_kernel(table: Array, fv_coupling: float, frame: int, roll: float, pitch: float, yaw: float,
               throttle: float, forward: float, lateral: float, out: Array) -> None:
    """AP_Motors6DOF's motor outputs (normalised, [-1, 1], index i = motor i+1) for the inputs
    (each clipped to [-1, 1]; a non-finite input reads as 0), with ``table`` (n_motors, 8) =
    factors, MOT_n_DIRECTION, coupling direction:

    - vectored (``output_armed_stabilizing_vectored``): linear, the rear thrusters' share of
      forward limited to ``1 - MOT_FV_CPLNG_K |throttle|``;
    - vectored_6dof (``output_armed_stabilizing_vectored_6dof``): the roll/pitch/throttle and
      yaw/forward/lateral mixes each normalised by its largest magnitude above 1;

    then ``clamp(MOT_n_DIRECTION * mix, -1, 1)``."""
    roll, pitch, yaw = _input(roll), _input(pitch), _input(yaw)
    throttle, forward, lateral = _input(throttle), _input(forward), _input(lateral)
    n = table.shape[0]
    if frame == FRAME_VECTORED:
        limit = max(0.0, 1.0 - fv_coupling * abs(throttle))
        limited = min(max(forward, -limit), limit)
        for i in range(n):
            cd = table[i, MIX_COUPLING]
            rear = cd != 0.0 and (cd < 0.0) == (forward < 0.0) and forward != 0.0
            fwd = limited if rear else forward
            mix = ((roll * table[i, 0] + pitch * table[i, 1]) + yaw * table[i, 2]) + (
                (throttle * table[i, 3] + fwd * table[i, 4]) + lateral * table[i, 5])
            out[i] = min(max(table[i, MIX_DIR] * mix, -1.0), 1.0)
        return
    peak_rpt = 1.0
    peak_yfl = 1.0
    for i in range(n):
        rpt = (roll * table[i, 0] + pitch * table[i, 1]) + throttle * table[i, 3]
        yfl = (yaw * table[i, 2] + forward * table[i, 4]) + lateral * table[i, 5]
        peak_rpt = max(peak_rpt, abs(rpt))
        peak_yfl = max(peak_yfl, abs(yfl))
    for i in range(n):
        rpt = (roll * table[i, 0] + pitch * table[i, 1]) + throttle * table[i, 3]
        yfl = (yaw * table[i, 2] + forward * table[i, 4]) + lateral * table[i, 5]
        out[i] = min(max(table[i, MIX_DIR] * (rpt / peak_rpt + yfl / peak_yfl), -1.0), 1.0)


def calc_thrust_to_pwm(outputs: ArrayLike) -> NDArray[np.int64]:
    """AP_Motors6DOF::calc_thrust_to_pwm: motor outputs in [-1, 1] -> integer PWM (us),
    ``1500 + 400 * output`` within 1100..1900 (the facts in :mod:`autopilot.ardusub.rc`)."""
    o = np.asarray(outputs, dtype=float)
    pwm = np.rint(PWM_NEUTRAL + PWM_PER_UNIT * np.where(np.isfinite(o), o, 0.0))
    clipped: NDArray[np.int64] = np.clip(pwm, PWM_MIN, PWM_MAX).astype(np.int64)
    return clipped


@dataclass(frozen=True)
class MixerInputs:
    """ArduSub motor-library inputs, each in [-1, 1] (see the module docstring for signs)."""

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    throttle: float = 0.0
    forward: float = 0.0
    lateral: float = 0.0

    def as_array(self) -> Array:
        """[roll, pitch, yaw, throttle, forward, lateral]."""
        return np.array([self.roll, self.pitch, self.yaw, self.throttle, self.forward, self.lateral],
                        dtype=float)

    @classmethod
    def from_array(cls, values: ArrayLike) -> MixerInputs:
        """From [roll, pitch, yaw, throttle, forward, lateral] (normalised, 6 values)."""
        v = np.asarray(values, dtype=float).reshape(6)
        return cls(*(float(x) for x in v))


@dataclass(frozen=True)
class MixerSolution:
    """Mixer inputs found for requested motor outputs, what ArduSub will then output, and the
    per-motor ``residual`` = requested - produced (0 = ArduSub reproduces the request)."""

    inputs: MixerInputs
    outputs: Array
    residual: Array

    @property
    def max_residual(self) -> float:
        """Largest |requested - produced| motor output (normalised; 0 = exact)."""
        return float(np.max(np.abs(self.residual))) if self.residual.size else 0.0

    @property
    def pwm(self) -> NDArray[np.int64]:
        """The pulse widths (us) ArduSub will send for these inputs."""
        return calc_thrust_to_pwm(self.outputs)


@dataclass(frozen=True)
class ArduSubMixer:
    """AP_Motors6DOF for one frame. ``motor_directions[i]`` is MOT_{i+1}_DIRECTION (+1/-1);
    ``forward_vertical_coupling`` is MOT_FV_CPLNG_K (vectored frame only, ArduSub default 1.0)."""

    frame: str
    motor_directions: tuple[int, ...] | None = None
    forward_vertical_coupling: float = 1.0
    # Derived in __post_init__ (not constructor arguments).
    _factors: Array = field(init=False, repr=False, compare=False)
    _dirs: Array = field(init=False, repr=False, compare=False)
    _table: Array = field(init=False, repr=False, compare=False)
    _frame_code: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.frame not in FRAME_FACTORS:
            raise ValueError(f"unknown ArduSub frame {self.frame!r}; known: {', '.join(FRAME_FACTORS)}")
        n = len(FRAME_FACTORS[self.frame])
        dirs = self.motor_directions if self.motor_directions is not None else (1,) * n
        if len(dirs) != n or any(d not in (1, -1) for d in dirs):
            raise ValueError(f"{self.frame}: motor_directions must be {n} values of +1 or -1, got {dirs!r}")
        object.__setattr__(self, "motor_directions", tuple(int(d) for d in dirs))
        factors = np.array(FRAME_FACTORS[self.frame], dtype=float)
        factors.setflags(write=False)
        object.__setattr__(self, "_factors", factors)
        directions = np.array(self.motor_directions, dtype=float)
        directions.setflags(write=False)
        object.__setattr__(self, "_dirs", directions)
        vectored = self.frame == "vectored"
        coupling = _FORWARD_COUPLING_DIRECTION if vectored else np.zeros(n)
        table = np.ascontiguousarray(np.column_stack([factors, directions, coupling]), dtype=float)
        object.__setattr__(self, "_table", table)
        object.__setattr__(self, "_frame_code", FRAME_VECTORED if vectored else FRAME_VECTORED_6DOF)
        self.outputs(MixerInputs())  # compile (or load) the kernel now, never inside a cycle

    @property
    def factors(self) -> Array:
        """(n_motors, 6) factor matrix, columns :data:`INPUTS`."""
        return np.array(FRAME_FACTORS[self.frame], dtype=float)

    @property
    def n_motors(self) -> int:
        """Number of motors of the frame."""
        return len(FRAME_FACTORS[self.frame])

    def _pseudo_inverse(self, cols: tuple[int, ...]) -> tuple[Array, NDArray[np.bool_]]:
        """Moore-Penrose inverse of the factor columns ``cols`` on the motors they drive (cached)."""
        cache: dict[tuple[int, ...], tuple[Array, NDArray[np.bool_]]] = self.__dict__.setdefault("_pinv", {})
        if cols not in cache:
            Fs = self._factors[:, list(cols)]
            rows = np.any(Fs != 0.0, axis=1)
            cache[cols] = (cast(Array, np.linalg.pinv(Fs[rows])), rows)  # float64 in, float64 out
        return cache[cols]

    def _directions(self) -> Array:
        return self._dirs

    @property
    def kernel_table(self) -> Array:
        """(n_motors, 8) factors, MOT_n_DIRECTION and coupling direction: :func:`mix_kernel`'s
        table (private to the kernels; do not modify)."""
        return self._table

    @property
    def frame_code(self) -> int:
        """:data:`FRAME_VECTORED` or :data:`FRAME_VECTORED_6DOF`, for :func:`mix_kernel`."""
        return self._frame_code

    def outputs(self, inputs: MixerInputs) -> Array:
        """Motor outputs in [-1, 1] (index i = motor i+1) for ``inputs`` (clipped to [-1, 1]):
        :func:`mix_kernel`."""
        out = np.empty(self._table.shape[0])
        mix_kernel(self._table, float(self.forward_vertical_coupling), self._frame_code,
                   float(inputs.roll), float(inputs.pitch), float(inputs.yaw), float(inputs.throttle),
                   float(inputs.forward), float(inputs.lateral), out)
        return out

    def pwm(self, inputs: MixerInputs) -> NDArray[np.int64]:
        """PWM (us, integers 1100..1900) per motor: ``1500 + 400 * output``."""
        return calc_thrust_to_pwm(self.outputs(inputs))

    def inverse(self, outputs: ArrayLike, solve_for: Sequence[str] | None = None,
                given: MixerInputs | None = None) -> MixerSolution:
        """Inputs whose mix best reproduces the requested motor ``outputs`` (index i = motor i+1).

        Least squares over the inputs in ``solve_for`` (default: every input with a non-zero
        factor in this frame; :data:`HORIZONTAL_INPUTS` for the horizontal thrusters only), on the
        motors those inputs drive, with the other inputs held at ``given``. Exact (residual 0)
        when the requested outputs are a mix the frame can produce within its limits. Non-finite
        outputs are read as neutral.
        """
        req = np.clip(np.nan_to_num(np.asarray(outputs, dtype=float), nan=0.0, posinf=1.0, neginf=-1.0),
                      -1.0, 1.0)
        if req.shape != (self.n_motors,):
            raise ValueError(f"{self.frame}: expected {self.n_motors} motor outputs, got shape {req.shape}")
        F = self._factors
        base = (given or MixerInputs()).as_array()
        if solve_for is None:
            cols = [j for j in range(6) if np.any(F[:, j] != 0.0)]
        else:
            unknown = [s for s in solve_for if s not in INPUTS]
            if unknown:
                raise ValueError(f"unknown mixer input(s) {unknown}; expected among {', '.join(INPUTS)}")
            cols = [INPUTS.index(s) for s in solve_for]
        pinv, rows = self._pseudo_inverse(tuple(cols))
        others = [j for j in range(6) if j not in cols]
        mix_wanted = self._directions() * req - F[:, others] @ base[others]
        x = pinv @ mix_wanted[rows]
        full = base.copy()
        full[cols] = np.clip(x, -1.0, 1.0)
        inputs = MixerInputs.from_array(full)
        produced = self.outputs(inputs)
        return MixerSolution(inputs, produced, req - produced)


def mixer_for_layout(layout: ThrusterLayout, forward_vertical_coupling: float = 1.0) -> ArduSubMixer:
    """The mixer of a layout's ArduSub frame, with MOT_n_DIRECTION from its thrusters.

    Every motor of the frame must be one of the layout's thrusters (by ``motor`` number)."""
    if layout.frame not in FRAME_FACTORS:
        raise ValueError(f"vehicle {layout.vehicle!r} has no ArduSub frame (frame: {layout.frame})")
    n = len(FRAME_FACTORS[layout.frame])
    by_motor = {t.motor: t for t in layout.thrusters if t.motor is not None}
    missing = [m for m in range(1, n + 1) if m not in by_motor]
    if missing:
        raise ValueError(f"vehicle {layout.vehicle!r}: frame {layout.frame} needs motors 1..{n}; "
                         f"no thruster has motor number(s) {missing}")
    dirs = tuple(by_motor[m].motor_direction for m in range(1, n + 1))
    return ArduSubMixer(layout.frame, dirs, forward_vertical_coupling)


def motor_outputs(layout: ThrusterLayout, commands: ArrayLike, n_motors: int) -> Array:
    """Reorder per-thruster ESC commands (layout order) into ArduSub motor order (index = MOTn-1)."""
    c = np.asarray(commands, dtype=float)
    out = np.zeros(n_motors)
    for i, t in enumerate(layout.thrusters):
        if t.motor is not None and t.motor <= n_motors:
            out[t.motor - 1] = c[i]
    return out


def express_allocation(result: AllocationResult, layout: ThrusterLayout, mixer: ArduSubMixer,
                       solve_for: Sequence[str] | None = None) -> MixerSolution:
    """The ArduSub inputs that reproduce an allocation's motor outputs (see module docstring).

    The outputs are the allocation's ESC commands ``(PWM - 1500) / 400``, which already contain
    each curve's inverse, so ArduSub's linear mixer is inverted where it is exact; the residual
    says what it cannot reproduce."""
    return mixer.inverse(motor_outputs(layout, result.commands, mixer.n_motors), solve_for)
