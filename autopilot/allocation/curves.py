"""Thrust <-> command curves of one thruster, and the PWM encoding of a command.

Conventions (all curves):

* ``command`` is the normalised ESC command ``c`` in [-1, 1], *in the thruster's own sense*:
  ``c > 0`` asks for forward thrust (water in at the thruster's front, the stronger direction of
  a T200), ``c < 0`` for reverse. It maps to the servo pulse ``PWM = 1500 + 400 c`` (us), the
  same linear map ArduSub applies to its motor outputs (``AP_Motors6DOF::calc_thrust_to_pwm``).
  A reversed ESC/propeller (ArduSub ``MOT_n_DIRECTION = -1``) is handled by the thruster layout
  (:mod:`autopilot.allocation.geometry`), not here.
* ``thrust`` is in newtons along the thruster's direction: positive forward, negative reverse.
* ``thrust(command)`` is the forward map, ``command(thrust)`` its inverse; thrusts beyond the
  curve's range are clipped to it. Inside a dead band every command gives zero thrust, and the
  inverse of zero thrust is exactly the neutral command 0 (PWM 1500).
* **Through the dead band the inverse is continuous.** The exact inverse jumps at zero thrust
  from one edge of the dead band to the other (a T200: 1472 to 1528 us), so a demand that
  hovers around zero makes the command alternate between the edges every cycle (seen as
  45-90/1000 of stick travel flipping for tens of cycles after each start). Below the blend
  thrust ``f_b`` (:data:`DEAD_BAND_BLEND`, 1% of the smaller full-scale thrust: 0.4 N for a
  T200 at 16 V) the inverse is the straight line from command 0 to the exact inverse at
  ``+-f_b``. It is continuous and monotone, and exact outside ``(-f_b, f_b)``. Inside that band
  the thruster gives less than demanded (nothing within the dead band itself). The forward map
  ``thrust`` stays the physical one, so the achieved wrench computed from the commands is the
  truth.

Curves are immutable; the functions broadcast over arrays and never mutate their input.
Non-finite inputs never propagate: they read as neutral (0 N, command 0), and
:func:`pwm_from_command` maps them to neutral and flags them.

The arithmetic is one set of compiled scalar kernels (:func:`curve_command`, :func:`curve_thrust`,
``autopilot.jit``) on a curve's parameter row (:attr:`TableCurve.params`,
:attr:`PowerLawCurve.params`; layout :data:`PARAMS_HEAD`): the curves' array methods, the
thruster layout and the output stage's kernels all call them, so a thrust is converted by the same
code everywhere (and, without numba, by the same code as plain Python). The table lookups are
``np.interp``'s arithmetic (:func:`interp`), so the results equal the former NumPy form's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.ardusub.rc import PWM_MAX, PWM_MIN, PWM_NEUTRAL, PWM_PER_UNIT
from autopilot.config import ConfigError, Section
from autopilot.jit import jit

Array = NDArray[np.float64]

# The PWM encoding (PWM_MIN/NEUTRAL/MAX, PWM_PER_UNIT us per unit) is ArduSub's: autopilot.ardusub.rc.
KGF = 9.80665  # N per kilogram-force

DEAD_BAND_BLEND = 0.01
"""The blend thrust through a dead band, as a fraction of the smaller full-scale thrust."""


# --- the kernels ------------------------------------------------------------------------------
# A curve's parameter row (float64): [kind, f_b, c+, c-, a0, a1, a2, a3, n_inv, n_fwd, tables...]
#   kind 0 (table):     a0 = gap, a1 / a2 = the inverse's thrust clamp (N), then
#                       inv_x[n_inv] (shifted thrusts, N), inv_y[n_inv] (PWM us),
#                       fwd_x[n_fwd] (PWM us), fwd_y[n_fwd] (thrust N)
#   kind 1 (power law): a0 = max_forward, a1 = max_reverse (N), a2 = exponent, a3 = dead band
# f_b: the blend thrust through the dead band (N, 0 = none); c+ / c-: the exact commands at +-f_b.
KIND_TABLE = 0
KIND_POWER = 1
_KIND, _FB, _CP, _CM, _A0, _A1, _A2, _A3, _NI, _NF = range(10)
PARAMS_HEAD = 10
"""Index of the first table entry in a curve's parameter row (the fields before it: above)."""


@jit
def interp(x: float, p: Array, ix: int, iy: int, m: int) -> float:
    """``np.interp(x, p[ix:ix+m], p[iy:iy+m])`` for strictly increasing points, with NumPy's
    arithmetic (``compiled_base.c``): the end values outside, the point's value on a point,
    else ``slope * (x - x_j) + y_j``; NaN gives NaN."""
    if x != x:
        return x
    left: float = p[iy]
    if x < p[ix]:
        return left
    last = m - 1
    right: float = p[iy + last]
    if x >= p[ix + last]:
        return right
    lo = 0
    hi = last
    while hi - lo > 1:  # invariant p[ix+lo] <= x < p[ix+hi]
        mid = (lo + hi) // 2
        if p[ix + mid] <= x:
            lo = mid
        else:
            hi = mid
    xj: float = p[ix + lo]
    yj: float = p[iy + lo]
    if xj == x:
        return yj
    slope: float = (p[iy + lo + 1] - yj) / (p[ix + lo + 1] - xj)
    y = slope * (x - xj) + yj
    if y != y:  # NumPy's fallback for a non-finite slope
        y = slope * (x - p[ix + lo + 1]) + p[iy + lo + 1]
        if y != y and yj == p[iy + lo + 1]:
            y = yj
    return y


@jit
def _power(x: float, e: float) -> float:
    """``x ** e`` as NumPy's array power computes it for the exponents it special-cases
    (2: square, 1: identity, 0.5: sqrt), ``**`` otherwise."""
    if e == 2.0:
        return x * x
    if e == 1.0:
        return x
    if e == 0.5:
        return math.sqrt(x)
    r: float = x ** e
    return r


@jit
def _exact_command(p: Array, f: float) -> float:
    """The curve's exact inverse at thrust ``f`` (N, finite): the command in [-1, 1]."""
    if p[_KIND] == KIND_TABLE:
        f = min(max(f, p[_A1]), p[_A2])
        n_inv = int(p[_NI])
        gap: float = p[_A0] if f > 0.0 else 0.0
        x = f + gap  # the forward branch sits a gap to the right
        pwm = interp(x, p, PARAMS_HEAD, PARAMS_HEAD + n_inv, n_inv)
        if f == 0.0:
            return 0.0
        return (pwm - PWM_NEUTRAL) * (1.0 / PWM_PER_UNIT)
    max_forward: float = p[_A0]
    max_reverse: float = p[_A1]
    band: float = p[_A3]
    f = min(max(f, -max_reverse), max_forward)
    full = max_forward if f > 0.0 else max(max_reverse, 1e-300)
    c = band + (1.0 - band) * _power(abs(f) / full, 1.0 / p[_A2])
    if f > 0.0:
        return c
    if f < 0.0:
        return -c
    return 0.0


@jit
def curve_command(p: Array, f: float) -> float:
    """Normalised command (in the thruster's own sense, [-1, 1]) for the thrust ``f`` (N) of the
    curve ``p``: the exact inverse, the straight lines from 0 to it at ``+-f_b`` inside the
    blend band (module docstring); a non-finite ``f`` reads as 0 N, and 0 N gives exactly 0."""
    if not math.isfinite(f):
        f = 0.0
    c = _exact_command(p, f)
    f_b = p[_FB]
    if f_b > 0.0 and abs(f) < f_b:
        frac = f * (1.0 / f_b)
        ramp: float = p[_CP] * frac if f >= 0.0 else -p[_CM] * frac
        return ramp
    return c


@jit
def curve_thrust(p: Array, c: float) -> float:
    """Thrust (N) of the curve ``p`` at the normalised command ``c`` (clipped to [-1, 1]; a
    non-finite command reads as 0): table interpolation at ``1500 + 400 c`` us, or the power law
    ``F sign(c) ((|c| - b) / (1 - b))^p``."""
    if not math.isfinite(c):
        c = 0.0
    c = min(max(c, -1.0), 1.0)
    if p[_KIND] == KIND_TABLE:
        n_inv = int(p[_NI])
        n_fwd = int(p[_NF])
        start = PARAMS_HEAD + 2 * n_inv
        return interp(PWM_NEUTRAL + PWM_PER_UNIT * c, p, start, start + n_fwd, n_fwd)
    band = p[_A3]
    mag = _power(min(max((abs(c) - band) / (1.0 - band), 0.0), 1.0), p[_A2])
    thrust: float = p[_A0] * mag if c > 0.0 else -p[_A1] * mag
    return thrust


@jit
def curve_commands(p: Array, f: Array, out: Array) -> None:
    """``out[i] = curve_command(p, f[i])`` (1-D arrays)."""
    for i in range(f.shape[0]):
        out[i] = curve_command(p, f[i])


@jit
def curve_thrusts(p: Array, c: Array, out: Array) -> None:
    """``out[i] = curve_thrust(p, c[i])`` (1-D arrays)."""
    for i in range(c.shape[0]):
        out[i] = curve_thrust(p, c[i])


def _flat(x: ArrayLike) -> tuple[Array, tuple[int, ...]]:
    """A fresh C-contiguous float64 1-D copy of ``x`` and its shape (one kernel signature)."""
    a = np.array(x, dtype=float)
    return a.reshape(-1), a.shape


def _apply(kernel: object, p: Array, x: ArrayLike) -> Array:
    flat, shape = _flat(x)
    out = np.empty_like(flat)
    kernel(p, flat, out)  # type: ignore[operator]
    return out.reshape(shape)


def _params_row(kind: int, f_b: float, a: tuple[float, float, float, float],
                tables: tuple[Array, ...] = (), n_inv: int = 0, n_fwd: int = 0) -> Array:
    head = np.array([float(kind), f_b, 0.0, 0.0, *a, float(n_inv), float(n_fwd)])
    row = np.concatenate([head, *tables]) if tables else head
    if f_b > 0.0:  # the exact commands at +-f_b, by the kernel itself
        row[_CP] = _exact_command(row, f_b)
        row[_CM] = _exact_command(row, -f_b)
    return row


def _frozen_row(row: Array) -> Array:
    row.setflags(write=False)
    return row


# --- Blue Robotics T200 data ------------------------------------------------------------------
# Bollard thrust (kgf) against PWM (us) at 16 V, Basic ESC R3, sampled from Blue Robotics'
# "T200 Public Performance Data 10-20 V" (September 2019) as quoted in public code (e.g. the
# `pts_16v_t200` table used by several open ROV simulators). Dead band 1472-1528 us.
_T200_16V_PWM = (1100.0, 1184.0, 1308.0, 1472.0, 1528.0, 1624.0, 1728.0, 1840.0, 1864.0, 1900.0)
_T200_16V_KGF = (-4.07, -2.94, -1.35, 0.0, 0.0, 0.87, 2.22, 4.25, 4.71, 5.25)
# Maximum forward / reverse thrust (kgf) against supply voltage: 12 V and 20 V from the T200
# product page specification table (bluerobotics.com, T200 "Technical Details"), 14 V as quoted
# in public code from the same data sheet (4.52 / 3.52 kgf), 16 V from the table above.
_T200_MAX_KGF_BY_VOLTAGE = (
    (12.0, 3.71, 2.92),
    (14.0, 4.52, 3.52),
    (16.0, 5.25, 4.07),
    (20.0, 6.70, 5.05),
)
T200_VOLTAGE_RANGE = (12.0, 20.0)


@runtime_checkable
class ThrustCurve(Protocol):
    """What the allocator needs from a curve (see the module docstring for the conventions)."""

    @property
    def max_forward(self) -> float:
        """Thrust at command +1 (N, > 0)."""
        ...

    @property
    def max_reverse(self) -> float:
        """Magnitude of the thrust at command -1 (N, >= 0)."""
        ...

    def thrust(self, command: ArrayLike) -> Array:
        """Thrust (N) for normalised commands in [-1, 1] (clipped to that range)."""
        ...

    def command(self, thrust: ArrayLike, *, assume_finite: bool = False) -> Array:
        """Normalised command in [-1, 1] that gives ``thrust`` (N), clipped to the curve's range.
        Non-finite thrusts give 0 (``assume_finite``: kept for callers; it changes nothing)."""
        ...

    @property
    def params(self) -> Array:
        """The kernel parameter row of :func:`curve_command` / :func:`curve_thrust`."""
        ...


def _clean(x: ArrayLike) -> Array:
    """Float array with non-finite entries replaced by 0 (neutral); never raises."""
    a = np.asarray(x, dtype=float)
    return np.where(np.isfinite(a), a, 0.0)


@dataclass(frozen=True)
class TableCurve:
    """A monotone piecewise-linear thrust curve through measured (PWM us, thrust N) points.

    The points must rise in PWM from 1100 to 1900 us, be non-decreasing in thrust, and contain a
    zero-thrust segment ``[dead_low, dead_high]`` around 1500 us (the dead band; it may be the
    single point 1500). The inverse runs on the strictly increasing forward and reverse branches,
    so ``thrust(command(f)) == f`` for every ``f`` in range and ``command(0) == 0`` exactly.
    """

    pwm_points: tuple[float, ...]
    thrust_points: tuple[float, ...]
    label: str = "table"
    _fwd: tuple[Array, Array] = field(init=False, repr=False, compare=False)
    _rev: tuple[Array, Array] = field(init=False, repr=False, compare=False)
    _params: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pwm = np.asarray(self.pwm_points, dtype=float)
        f = np.asarray(self.thrust_points, dtype=float)
        if pwm.ndim != 1 or pwm.shape != f.shape or pwm.size < 3:
            raise ValueError(f"{self.label}: need matching lists of >= 3 PWM and thrust points")
        if not (np.all(np.isfinite(pwm)) and np.all(np.isfinite(f))):
            raise ValueError(f"{self.label}: points must be finite")
        if pwm[0] != PWM_MIN or pwm[-1] != PWM_MAX or np.any(np.diff(pwm) <= 0):
            raise ValueError(f"{self.label}: PWM points must rise strictly from 1100 to 1900 us")
        if np.any(np.diff(f) < 0) or not (f[0] < 0.0 < f[-1] or (f[0] == 0.0 < f[-1])):
            raise ValueError(f"{self.label}: thrust must be non-decreasing, <= 0 at 1100 and > 0 at 1900")
        zero = np.flatnonzero(f == 0.0)
        if zero.size == 0:
            raise ValueError(f"{self.label}: the table needs a zero-thrust point (dead band) at 1500 us")
        lo, hi = int(zero[0]), int(zero[-1])
        if not (pwm[lo] <= PWM_NEUTRAL <= pwm[hi]):
            raise ValueError(f"{self.label}: the zero-thrust band must contain 1500 us")
        fwd_f, fwd_p = f[hi:], pwm[hi:]
        rev_f, rev_p = f[: lo + 1], pwm[: lo + 1]
        if np.any(np.diff(fwd_f) <= 0) or (rev_f.size > 1 and np.any(np.diff(rev_f) <= 0)):
            raise ValueError(f"{self.label}: thrust must rise strictly outside the dead band")
        object.__setattr__(self, "_fwd", (fwd_f, fwd_p))
        object.__setattr__(self, "_rev", (rev_f, rev_p))
        # One monotone table for the inverse: the forward branch is shifted right by a gap so
        # that thrust 0+ maps to the top of the dead band and 0- to its bottom (0 is special-cased).
        gap = 1.0 + float(fwd_f[-1] - rev_f[0])
        inv_x = np.concatenate([rev_f, fwd_f + gap])
        inv_y = np.concatenate([rev_p, fwd_p])
        banded = float(pwm[hi] - pwm[lo]) > 0.0
        f_b = DEAD_BAND_BLEND * min(float(fwd_f[-1]), float(-rev_f[0]) or float(fwd_f[-1])) if banded else 0.0
        row = _params_row(KIND_TABLE, f_b, (gap, float(inv_x[0]), float(inv_x[-1]) - gap, 0.0),
                          (inv_x, inv_y, pwm, f), inv_x.size, pwm.size)
        object.__setattr__(self, "_params", _frozen_row(row))

    @property
    def params(self) -> Array:
        """The curve's kernel parameter row (read-only; layout in the module's kernel section)."""
        return self._params

    @property
    def max_forward(self) -> float:
        """Thrust at 1900 us (N, > 0)."""
        return float(self.thrust_points[-1])

    @property
    def max_reverse(self) -> float:
        """Magnitude of the thrust at 1100 us (N, >= 0)."""
        return float(-self.thrust_points[0])

    @property
    def dead_band_us(self) -> tuple[float, float]:
        """The PWM interval (us) that gives zero thrust."""
        return float(self._rev[1][-1]), float(self._fwd[1][0])

    def thrust(self, command: ArrayLike) -> Array:
        """Thrust (N) for normalised commands (``ThrustCurve.thrust``), by table interpolation
        (:func:`curve_thrust`)."""
        return _apply(curve_thrusts, self._params, command)

    @property
    def blend_thrust(self) -> float:
        """The blend thrust ``f_b`` through the dead band (N; 0 without a dead band)."""
        return float(self._params[_FB])

    def command(self, thrust: ArrayLike, *, assume_finite: bool = False) -> Array:
        """Normalised command for ``thrust`` (N) (``ThrustCurve.command``, :func:`curve_command`);
        0 N gives exactly 0, continuous through the dead band (module docstring). Non-finite
        thrusts read as 0 N (``assume_finite`` is accepted for the protocol; it changes nothing)."""
        return _apply(curve_commands, self._params, thrust)


def t200_max_thrust(voltage: float) -> tuple[float, float]:
    """T200 maximum (forward, reverse) thrust in N at a supply voltage (12-20 V), interpolated
    linearly between the published maxima (see ``_T200_MAX_KGF_BY_VOLTAGE``)."""
    lo, hi = T200_VOLTAGE_RANGE
    if not (math.isfinite(voltage) and lo <= voltage <= hi):
        raise ValueError(f"T200 data covers {lo:g}-{hi:g} V; got {voltage!r}")
    v, fwd, rev = (np.array(col) for col in zip(*_T200_MAX_KGF_BY_VOLTAGE, strict=True))
    return float(np.interp(voltage, v, fwd)) * KGF, float(np.interp(voltage, v, rev)) * KGF


def t200_curve(voltage: float = 16.0) -> TableCurve:
    """Blue Robotics T200 (Basic ESC) thrust curve at ``voltage`` (12-20 V).

    The measured 16 V curve (PWM us -> kgf, dead band 1472-1528 us) is scaled branch by branch so
    that its forward and reverse maxima match the published maxima at ``voltage``: the shape of
    the curve is assumed not to change with voltage (the dead band does not, in the data sheet).
    Asymmetric: at 16 V about 51.5 N forward (1900 us) and 39.9 N reverse (1100 us).
    """
    fwd16, rev16 = t200_max_thrust(16.0)
    fwd, rev = t200_max_thrust(voltage)
    kgf = np.asarray(_T200_16V_KGF) * KGF
    scaled = np.where(kgf > 0, kgf * (fwd / fwd16), kgf * (rev / rev16))
    return TableCurve(_T200_16V_PWM, tuple(float(x) for x in scaled), label=f"t200@{voltage:g}V")


@dataclass(frozen=True)
class PowerLawCurve:
    """Thrust proportional to ``|n|^p`` of the shaft speed n, with n proportional to the command
    outside an optional dead band: ``f = F sign(c) ((|c| - b) / (1 - b))^p`` for ``|c| > b``.

    ``p = 2`` is the usual propeller model ``f = k |n| n`` (Fossen 2011, §6.7, bollard pull);
    ``p = 1`` is linear. ``F`` is ``max_forward`` for ``c > 0`` and ``max_reverse`` for ``c < 0``.
    """

    max_forward: float
    max_reverse: float
    exponent: float = 2.0
    dead_band: float = 0.0  # fraction of full command, [0, 1)
    _params: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_forward) and self.max_forward > 0):
            raise ValueError(f"max_forward must be > 0 N, got {self.max_forward!r}")
        if not (math.isfinite(self.max_reverse) and self.max_reverse >= 0):
            raise ValueError(f"max_reverse must be >= 0 N, got {self.max_reverse!r}")
        if not (math.isfinite(self.exponent) and self.exponent > 0):
            raise ValueError(f"exponent must be > 0, got {self.exponent!r}")
        if not (0.0 <= self.dead_band < 1.0):
            raise ValueError(f"dead_band must be in [0, 1), got {self.dead_band!r}")
        f_b = DEAD_BAND_BLEND * min(self.max_forward, self.max_reverse or self.max_forward) \
            if self.dead_band > 0.0 else 0.0
        row = _params_row(KIND_POWER, f_b, (float(self.max_forward), float(self.max_reverse),
                                            float(self.exponent), float(self.dead_band)))
        object.__setattr__(self, "_params", _frozen_row(row))

    @property
    def params(self) -> Array:
        """The curve's kernel parameter row (read-only; layout in the module's kernel section)."""
        return self._params

    def thrust(self, command: ArrayLike) -> Array:
        """Thrust (N) for normalised commands (``ThrustCurve.thrust``, :func:`curve_thrust`)."""
        return _apply(curve_thrusts, self._params, command)

    @property
    def blend_thrust(self) -> float:
        """The blend thrust ``f_b`` through the dead band (N; 0 without a dead band)."""
        return float(self._params[_FB])

    def command(self, thrust: ArrayLike, *, assume_finite: bool = False) -> Array:
        """Normalised command for ``thrust`` (N) (``ThrustCurve.command``, :func:`curve_command`),
        the curve's inverse, continuous through a dead band (module docstring); non-finite
        thrusts read as 0 N (``assume_finite`` changes nothing)."""
        return _apply(curve_commands, self._params, thrust)


def quadratic_curve(max_forward: float, max_reverse: float, dead_band: float = 0.0) -> PowerLawCurve:
    """``f = k |n| n`` thruster (thrust quadratic in the command), asymmetric full-scale thrusts."""
    return PowerLawCurve(max_forward, max_reverse, 2.0, dead_band)


def linear_curve(max_forward: float, max_reverse: float, dead_band: float = 0.0) -> PowerLawCurve:
    """Thrust proportional to the command (what ArduSub itself assumes), asymmetric full scales."""
    return PowerLawCurve(max_forward, max_reverse, 1.0, dead_band)


def pwm_from_command(command: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Servo pulse widths (integer us, always in 1100..1900) for normalised commands.

    ``PWM = round(1500 + 400 c)`` clipped to 1100..1900. Non-finite commands (NaN, inf) give the
    neutral 1500 and ``valid = False`` in the second array; nothing non-finite is ever returned.
    """
    c = np.asarray(command, dtype=float)
    valid = np.isfinite(c)
    safe = np.minimum(np.maximum(np.where(valid, c, 0.0), -1.0), 1.0)
    # |safe| <= 1, so 1500 + 400 * safe is already within 1100..1900 before rounding.
    pwm = np.rint(PWM_NEUTRAL + PWM_PER_UNIT * safe).astype(np.int64)
    return pwm, valid


def pwm_from_valid_command(command: Array) -> NDArray[np.int64]:
    """:func:`pwm_from_command` for commands already known finite and in [-1, 1] (fast path)."""
    return np.rint(PWM_NEUTRAL + PWM_PER_UNIT * command).astype(np.int64)


def command_from_pwm(pwm: ArrayLike) -> Array:
    """Normalised command ``(PWM - 1500) / 400`` for pulse widths (us), clipped to [-1, 1];
    non-finite pulses read as neutral (0)."""
    return np.clip((_clean(np.asarray(pwm, dtype=float) - PWM_NEUTRAL)) / PWM_PER_UNIT, -1.0, 1.0)


CURVE_TYPES = ("t200", "quadratic", "linear", "table")


def curve_from_section(sec: Section) -> ThrustCurve:
    """Build a curve from a validated config mapping (one thruster's ``curve:``).

    ``{type: t200, voltage: 16}``, ``{type: quadratic | linear, max_forward: N, max_reverse: N,
    dead_band: 0.0}`` or ``{type: table, pwm: [...us], thrust: [...N]}``. Errors name the key.
    """
    kind = sec.take_str("type", choices=CURVE_TYPES)
    try:
        if kind == "t200":
            lo, hi = T200_VOLTAGE_RANGE
            curve: ThrustCurve = t200_curve(sec.take_float("voltage", 16.0, min=lo, max=hi))
        elif kind in ("quadratic", "linear"):
            fwd = sec.take_float("max_forward", positive=True)
            rev = sec.take_float("max_reverse", min=0.0)
            band = sec.take_float("dead_band", 0.0, min=0.0, max=0.99)
            curve = (quadratic_curve if kind == "quadratic" else linear_curve)(fwd, rev, band)
        else:
            pwm = sec.take_vector("pwm")
            thrust = sec.take_vector("thrust")
            curve = TableCurve(pwm, thrust, label=sec.prefix)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise sec.error("type", str(exc)) from exc
    sec.done()
    return curve
