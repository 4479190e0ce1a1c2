"""The typed values that flow between the pieces of the core (docs/architecture.md, data flow).

All arrays are float64 with a trailing axis of 3; any leading axes are a batch of independent
vehicles (shape ``(N, 3)`` steps N vehicles in one call). Frames: ``eta`` is the pose in NED
``[x (m, north), y (m, east), psi (rad, yaw from north)]``; ``nu`` the body FRD velocity
``[u (m/s), v (m/s), r (rad/s)]``; ``tau`` the body wrench ``[X (N), Y (N), N (N m)]``.
"""

from __future__ import annotations

from collections.abc import ItemsView, Iterator, KeysView, Mapping, ValuesView
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from autopilot.vehicle.model import ned_to_body

Array = NDArray[np.float64]


class NonFiniteInputError(ValueError):
    """A controller or estimator was handed NaN or infinite values."""


def require_finite(name: str, value: Array) -> Array:
    """Return ``value`` as a float array, or raise NonFiniteInputError naming it."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise NonFiniteInputError(f"{name} contains NaN or infinite values: {arr!r}")
    return arr


@dataclass(frozen=True)
class Estimate:
    """What the controller knows of the vehicle at time ``t`` (s, vehicle clock).

    ``nu_dot`` is the body acceleration (m/s^2, m/s^2, rad/s^2) from the estimator's model
    prediction (docs/control-law.md: e_dot comes from it, never from a raw difference); ``None`` when the
    source has none, and the dynamic law then uses its configured fallback.
    """

    eta: Array
    nu: Array
    nu_dot: Array | None = None
    t: float = 0.0


@dataclass(frozen=True)
class DepthReference:
    """The desired depth at one time: ``z`` (m, NED down, 0 at the surface), ``z_dot`` (m/s) and
    ``z_ddot`` (m/s^2), its first two time derivatives (docs/control-law.md, heave channel)."""

    z: float
    z_dot: float = 0.0
    z_ddot: float = 0.0


@dataclass(frozen=True)
class Reference:
    """The desired motion at time ``t``: pose and its first two time derivatives in NED.

    ``depth`` is the optional heave channel's reference (None: the path has no depth; the planar
    channel ``eta = [x, y, psi]`` is unchanged either way)."""

    eta: Array
    eta_dot: Array
    eta_ddot: Array
    t: float = 0.0
    depth: DepthReference | None = None

    @property
    def body_velocity(self) -> Array:
        """V_r = J(psi_r)^T eta_r_dot (docs/control-law.md, Reference)."""
        return ned_to_body(self.eta[..., 2], self.eta_dot)

    @property
    def body_acceleration(self) -> Array:
        """V_r_dot = J^T eta_r_ddot + (dJ^T/dt) eta_r_dot, with dJ^T/dt from psi_r_dot."""
        psi = self.eta[..., 2]
        rdot = self.eta_dot[..., 2]
        c, s = np.cos(psi), np.sin(psi)
        xd, yd = self.eta_dot[..., 0], self.eta_dot[..., 1]
        base = ned_to_body(psi, self.eta_ddot)
        extra = np.stack([rdot * (-s * xd + c * yd), rdot * (-c * xd - s * yd),
                          np.zeros_like(psi)], axis=-1)
        return base + extra


class BlockInternals(Mapping[str, Array]):
    """A law's internals as views of the rows of its output block: ``self[name]`` is
    ``block[rows[name]]``, shape (..., 3). The views are made on first use (a step's internals
    are mostly not read one by one: the offline runner logs the block itself), then kept. A
    read-only mapping; the block belongs to the step that made it (no later step writes it)."""

    __slots__ = ("_block", "_rows", "_views")

    def __init__(self, block: Array, rows: Mapping[str, int]) -> None:
        self._block = block
        self._rows = rows
        self._views: dict[str, Array] | None = None

    def _made(self) -> dict[str, Array]:
        views = self._views
        if views is None:
            block = self._block
            views = self._views = {key: block[row] for key, row in self._rows.items()}
        return views

    def __getitem__(self, key: str) -> Array:
        return self._made()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._rows)

    def __len__(self) -> int:
        return len(self._rows)

    def __contains__(self, key: object) -> bool:
        return key in self._rows

    def keys(self) -> KeysView[str]:
        return self._rows.keys()

    def items(self) -> ItemsView[str, Array]:
        return self._made().items()

    def values(self) -> ValuesView[Array]:
        return self._made().values()

    def __repr__(self) -> str:
        return f"BlockInternals({self._made()!r})"


@dataclass(frozen=True)
class Command:
    """A controller's output for one step.

    ``velocity`` is V_c (body FRD), ``tau`` the body wrench to apply (after the soft start),
    ``internals`` the law's inner signals for telemetry and plots (e.g. ``"L_kin"`` the
    kinematic shunting outputs, ``"S"`` the sliding surface, ``"L_dyn"``), each ``(..., 3)``.

    A law that writes its outputs into one block (``autopilot.control.HybridController``: the
    ``(ROWS, ..., 3)`` block of autopilot/control/law_kernels.py) also hands out ``block`` and
    ``rows``, the row of the block each internal is (``internals[name]`` is
    ``block[rows[name]]``), so that a caller can copy every internal at once; ``rows`` is the
    same object from step to step while the law's internals keep their names. Both None for
    any other law. The block is this step's own: no later step writes into it.
    """

    velocity: Array
    tau: Array
    internals: Mapping[str, Array] = field(default_factory=dict)
    heave: HeaveCommand | None = None
    """The heave channel's command when the reference has depth and a heave law flies it."""
    block: Array | None = None
    rows: Mapping[str, int] | None = None

    @classmethod
    def of_block(cls, velocity: Array, tau: Array, block: Array, rows: Mapping[str, int]) -> Command:
        """The command of a law's output block (internals ``BlockInternals(block, rows)``), built
        without the frozen ``__init__``'s per-field ``object.__setattr__`` (the hot path's)."""
        cmd = object.__new__(cls)
        cmd.__dict__.update(velocity=velocity, tau=tau, internals=BlockInternals(block, rows),
                            heave=None, block=block, rows=rows)
        return cmd


@dataclass(frozen=True)
class HeaveCommand:
    """The heave channel's output for one step (docs/control-law.md, heave channel): ``w_c`` the
    commanded heave velocity (m/s, NED down = body FRD z for level attitude), ``w_c_dot``
    (m/s^2), ``Z`` the heave force (N, body FRD z, positive down, soft-started), ``climb_rate`` the
    climb-rate target (m/s, positive *up* = -w_c, ArduSub's sign), ``internals`` for telemetry."""

    w_c: float
    w_c_dot: float
    Z: float
    internals: dict[str, float] = field(default_factory=dict)

    @property
    def climb_rate(self) -> float:
        """-w_c: the climb rate (m/s, up positive) a depth-holding ArduSub takes as its target."""
        return -self.w_c
