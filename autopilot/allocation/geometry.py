"""Thruster geometry: where each thruster is, which way it pushes, how hard, and the matrix
that maps thrusts to the body wrench.

Frames and units: positions ``r`` (m) and unit directions ``d`` are in the body FRD frame
(x forward, y starboard, z down) about the body origin the vehicle model uses. ``d`` is the
direction of the force on the vehicle when the thruster makes *forward* thrust (T200: water in
at the cable end), i.e. a positive thrust ``f`` (N) pushes the vehicle with ``f d`` at ``r``.
The wrench is ``[X, Y, Z, K, M, N]`` (N, N, N, N m, N m, N m), with ``[K, M, N] = r x d f``:
positive N turns the nose to starboard (Fossen 2011, eq. 2.2 notation; allocation matrix as in
Fossen 2011, §12.3.1: column i = ``[d_i; r_i x d_i]``).

The ``thrusters:`` section of ``config/vehicles/<name>.yaml`` is a list of mappings::

    - name: t1                     # unique
      motor: 1                     # ArduSub motor number (MOTn, servo output), unique, optional
      position: [0.14, 0.092, 0.0] # m, body FRD
      direction: [-0.7071, 0.7071, 0.0]   # unit (normalised if within 1e-3 of unit length)
      max_forward: 51.5            # N, > 0, at most what the curve gives (default: the curve's)
      max_reverse: 39.9            # N, >= 0 (magnitude)
      motor_direction: 1           # like ArduSub MOT_n_DIRECTION: -1 = ESC/propeller reversed
      curve: {type: t200, voltage: 16.0}

and ``frame:`` names the ArduSub frame (``ardusub: vectored | vectored_6dof | none``). Bad
geometry (zero direction, duplicated thruster, negative limit, unreachable axis) raises
:class:`autopilot.config.ConfigError` naming the thruster and the problem.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.allocation.curves import (
    ThrustCurve,
    curve_command,
    curve_from_section,
    curve_thrust,
    pwm_from_command,
)
from autopilot.ardusub.rc import PWM_NEUTRAL, PWM_PER_UNIT
from autopilot.config import ConfigError, Section
from autopilot.jit import jit

Array = NDArray[np.float64]

#: Wrench axes, in the order of the rows of :func:`wrench_matrix` (body FRD).
AXES: tuple[str, ...] = ("surge", "sway", "heave", "roll", "pitch", "yaw")
AXIS_INDEX: dict[str, int] = {a: i for i, a in enumerate(AXES)}
#: The axes the paper's planar controller commands: tau = [X, Y, N].
PLANAR_AXES: tuple[str, ...] = ("surge", "sway", "yaw")
ARDUSUB_FRAMES: tuple[str, ...] = ("vectored", "vectored_6dof", "none")

_UNIT_TOL = 1e-3
_DUPLICATE_POSITION_M = 1e-3


@jit
def layout_commands(curves: Array, directions: Array, thrusts: Array, out: Array) -> None:
    """ESC commands (normalised, as wired) for thrusts (N): ``out[r, i] = curve_command(curves[i],
    thrusts[r, i]) * directions[i]`` on (m, n) arrays; ``curves`` holds one curve parameter row
    per thruster (:mod:`autopilot.allocation.curves`), ``directions`` MOT_n_DIRECTION."""
    for r in range(thrusts.shape[0]):
        for i in range(thrusts.shape[1]):
            out[r, i] = curve_command(curves[i], thrusts[r, i]) * directions[i]


@jit
def layout_thrusts(curves: Array, directions: Array, commands: Array, out: Array) -> None:
    """Thrusts (N) for ESC commands as wired: ``out[r, i] = curve_thrust(curves[i],
    commands[r, i] * directions[i])`` on (m, n) arrays (the inverse of :func:`layout_commands`)."""
    for r in range(commands.shape[0]):
        for i in range(commands.shape[1]):
            out[r, i] = curve_thrust(curves[i], commands[r, i] * directions[i])


@dataclass(frozen=True)
class Thruster:
    """One fixed thruster (body FRD, SI units; see the module docstring for conventions)."""

    name: str
    position: tuple[float, float, float]
    direction: tuple[float, float, float]
    max_forward: float
    max_reverse: float
    curve: ThrustCurve
    motor: int | None = None
    motor_direction: int = 1

    @property
    def column(self) -> Array:
        """Wrench per newton of thrust, ``[d; r x d]`` (6,), body FRD."""
        d = np.asarray(self.direction)
        return np.concatenate([d, np.cross(np.asarray(self.position), d)])


@dataclass(frozen=True)
class ThrusterLayout:
    """A vehicle's thrusters and the ArduSub frame they are wired as."""

    vehicle: str
    thrusters: tuple[Thruster, ...]
    frame: str = "none"
    source: str = ""
    _curves: Array = field(init=False, repr=False, compare=False)
    _directions: Array = field(init=False, repr=False, compare=False)
    _wrench: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # One curve parameter row per thruster (zero-padded to the longest): the kernels' table.
        rows = [np.asarray(t.curve.params, dtype=float) for t in self.thrusters]
        width = max((r.size for r in rows), default=0)
        curves = np.zeros((len(rows), width))
        for i, r in enumerate(rows):
            curves[i, :r.size] = r
        curves.setflags(write=False)
        object.__setattr__(self, "_curves", curves)
        dirs = np.array([float(t.motor_direction) for t in self.thrusters])
        dirs.setflags(write=False)
        object.__setattr__(self, "_directions", dirs)
        wrench = wrench_matrix(self.thrusters)  # fixed geometry: computed once, read on every cycle
        wrench.setflags(write=False)
        object.__setattr__(self, "_wrench", wrench)

    @property
    def names(self) -> tuple[str, ...]:
        """The thrusters' names, in layout (file) order."""
        return tuple(t.name for t in self.thrusters)

    @property
    def upper(self) -> Array:
        """Per-thruster upper thrust limit (N), shape (n,)."""
        return np.array([t.max_forward for t in self.thrusters])

    @property
    def lower(self) -> Array:
        """Per-thruster lower thrust limit (N, <= 0), shape (n,)."""
        lower: Array = np.array([-t.max_reverse for t in self.thrusters])
        return lower

    @property
    def motor_directions(self) -> Array:
        """ArduSub-like MOT_n_DIRECTION per thruster (+1 / -1), shape (n,)."""
        dirs: Array = self._directions.copy()
        return dirs

    def wrench_matrix(self) -> Array:
        """B (6, n): body FRD wrench [X, Y, Z, K, M, N] per newton on each thruster (read-only,
        computed once: a hot path reads it every cycle)."""
        return self._wrench

    def allocation_matrix(self, axes: Sequence[str] = PLANAR_AXES) -> Array:
        """The rows of :meth:`wrench_matrix` for ``axes`` (names from :data:`AXES`)."""
        return self.wrench_matrix()[[axis_index(a) for a in axes]]

    @property
    def curve_table(self) -> Array:
        """The thrusters' curve parameter rows (n, width), read-only: what the kernels read."""
        return self._curves

    def _convert(self, kernel: object, values: ArrayLike) -> Array:
        a = np.array(values, dtype=float)  # a fresh C-contiguous copy: one kernel signature
        n = len(self.thrusters)
        if a.ndim == 0:  # one value for every thruster
            a = np.full(n, float(a))
        flat = a.reshape(-1, n)
        out = np.empty_like(flat)
        kernel(self._curves, self._directions, flat, out)  # type: ignore[operator]
        return out.reshape(a.shape)

    def thruster_commands(self, thrusts: ArrayLike, *, assume_finite: bool = False) -> Array:
        """Normalised ESC commands (..., n) for thrusts (N, shape (..., n)): each thruster's curve
        inverse, times its ``motor_direction`` (so ``PWM = 1500 + 400 * command`` drives the ESC
        as wired; :func:`layout_commands`). Non-finite thrusts give neutral (``assume_finite``
        is kept for callers and changes nothing)."""
        return self._convert(layout_commands, thrusts)

    def thrusts_from_commands(self, commands: ArrayLike) -> Array:
        """Thrusts (N) that ESC commands (normalised, as wired) produce: the forward model of the
        motors, e.g. for a plant fed with ArduSub's outputs ``(PWM - 1500) / 400``
        (:func:`layout_thrusts`)."""
        return self._convert(layout_thrusts, commands)

    def thrusts_from_pwm(self, pwm: ArrayLike) -> Array:
        """Thrusts (N) for ESC pulse widths (us) per thruster (non-finite pulses = neutral)."""
        p = np.asarray(pwm, dtype=float)
        return self.thrusts_from_commands(np.where(np.isfinite(p), (p - PWM_NEUTRAL) / PWM_PER_UNIT, 0.0))

    def pwm(self, thrusts: ArrayLike) -> NDArray[np.int64]:
        """Integer ESC pulse widths (us, 1100..1900) for thrusts (N); non-finite -> 1500."""
        return pwm_from_command(self.thruster_commands(thrusts))[0]


def axis_index(name: str) -> int:
    """Row of the wrench for an axis name (``surge``, ``sway``, ``heave``, ``roll``, ``pitch``,
    ``yaw``); anything else raises ValueError."""
    try:
        return AXIS_INDEX[name]
    except KeyError:
        raise ValueError(f"unknown axis {name!r}; expected one of {', '.join(AXES)}") from None


def wrench_matrix(thrusters: Sequence[Thruster]) -> Array:
    """B (6, n), column i = ``[d_i; r_i x d_i]`` (Fossen 2011, §12.3.1), body FRD."""
    if not thrusters:
        return np.zeros((6, 0))
    return np.stack([t.column for t in thrusters], axis=1)


def check_reachable(layout: ThrusterLayout, axes: Sequence[str]) -> None:
    """Raise ConfigError unless every axis in ``axes`` can be commanded independently
    (the reduced allocation matrix has full row rank)."""
    B = layout.allocation_matrix(axes)
    where = "thrusters"
    if B.shape[1] == 0:
        raise ConfigError(layout.source, where, "no thrusters: no axis can be reached")
    for i, axis in enumerate(axes):
        if np.all(np.abs(B[i]) < 1e-9):
            raise ConfigError(layout.source, where,
                              f"no thruster produces {axis} (thrusters: {', '.join(layout.names)}); "
                              f"the controlled axes {list(axes)} are not all reachable")
    if np.linalg.matrix_rank(B, tol=1e-9 * max(1.0, float(np.abs(B).max()))) < len(axes):
        raise ConfigError(layout.source, where,
                          f"axes {list(axes)} cannot be commanded independently with thrusters "
                          f"{', '.join(layout.names)} (allocation matrix is rank deficient)")


def _take_triple(sec: Section, key: str) -> tuple[float, float, float]:
    v = sec.take_vector(key, length=3)
    return (v[0], v[1], v[2])


def thruster_from_section(sec: Section, index: int) -> Thruster:
    """One thruster from its mapping; every error names the thruster and the key."""
    name = sec.take_str("name") if sec.has("name") else f"#{index + 1}"
    label = f"thruster {name!r}"
    try:
        position = _take_triple(sec, "position")
        raw_dir = _take_triple(sec, "direction")
        norm = math.sqrt(sum(x * x for x in raw_dir))
        if norm < 1e-9:
            raise sec.error("direction", f"{label}: zero direction vector; give a unit vector (body FRD)")
        if abs(norm - 1.0) > _UNIT_TOL:
            raise sec.error("direction", f"{label}: direction {list(raw_dir)} has length {norm:.4f}; "
                                         "expected a unit vector")
        direction = (raw_dir[0] / norm, raw_dir[1] / norm, raw_dir[2] / norm)
        curve = curve_from_section(sec.take_section("curve"))
        max_forward = sec.take_float("max_forward", curve.max_forward)
        max_reverse = sec.take_float("max_reverse", curve.max_reverse)
        for key, value in (("max_forward", max_forward), ("max_reverse", max_reverse)):
            if value < 0:
                raise sec.error(key, f"{label}: negative thrust limit {value:g} N; limits are "
                                     "magnitudes (max_forward > 0, max_reverse >= 0)")
        if max_forward == 0:
            raise sec.error("max_forward", f"{label}: max_forward must be > 0 N")
        tol = 1e-6 * max(1.0, curve.max_forward)
        if max_forward > curve.max_forward + tol:
            raise sec.error("max_forward", f"{label}: {max_forward:g} N exceeds what its curve gives "
                                           f"({curve.max_forward:.2f} N)")
        if max_reverse > curve.max_reverse + tol:
            raise sec.error("max_reverse", f"{label}: {max_reverse:g} N exceeds what its curve gives "
                                           f"({curve.max_reverse:.2f} N)")
        motor = sec.take_int("motor", None, min=1, max=16) if sec.has("motor") else None
        motor_direction = sec.take_int("motor_direction", 1)
        if motor_direction not in (1, -1):
            raise sec.error("motor_direction", f"{label}: expected 1 (normal) or -1 (reversed), "
                                               f"got {motor_direction!r}")
        sec.done()
    except ConfigError as exc:
        if label in exc.problem:
            raise
        raise ConfigError(exc.source, exc.key, f"{label}: {exc.problem}") from exc
    return Thruster(name, position, direction, max_forward, max_reverse, curve, motor, motor_direction)


def layout_from_mapping(data: dict[str, Any], source: str) -> ThrusterLayout:
    """The ``thrusters`` and ``frame`` sections of a vehicle file (other sections are ignored:
    they belong to the vehicle model). Duplicate names, motor numbers or positions are errors."""
    root = Section({k: data[k] for k in ("thrusters", "frame", "name") if k in data}, source)
    vehicle = str(root.take_raw("name", ""))
    items = root.take_list("thrusters")
    frame_sec = root.take_section("frame", {})
    frame = frame_sec.take_str("ardusub", "none", choices=ARDUSUB_FRAMES)
    frame_sec.take_raw("source", "")
    frame_sec.done()
    thrusters: list[Thruster] = []
    for i, item in enumerate(items):
        t = thruster_from_section(Section(item, source, f"thrusters[{i}]"), i)
        for other in thrusters:
            key = f"thrusters[{i}]"
            if other.name == t.name:
                raise ConfigError(source, key, f"thruster {t.name!r}: duplicated thruster name")
            if t.motor is not None and other.motor == t.motor:
                raise ConfigError(source, key, f"thruster {t.name!r}: duplicated ArduSub motor "
                                               f"number {t.motor} (also {other.name!r})")
            if np.linalg.norm(np.subtract(t.position, other.position)) < _DUPLICATE_POSITION_M:
                raise ConfigError(source, key, f"thruster {t.name!r}: duplicated thruster at the "
                                               f"position of {other.name!r} {list(t.position)}")
        thrusters.append(t)
    if not thrusters:
        raise ConfigError(source, "thrusters", "no thrusters listed")
    return ThrusterLayout(vehicle, tuple(thrusters), frame, source)


def load_layout(vehicle_name: str) -> ThrusterLayout:
    """Thruster layout of a bundled vehicle (``config/vehicles/<name>.yaml``)."""
    from autopilot.vehicle.model import load_vehicle_yaml

    data, source = load_vehicle_yaml(vehicle_name)
    if "thrusters" not in data:
        raise ConfigError(source, "thrusters", "required section is missing")
    return layout_from_mapping(data, source)
