"""Typed, time-stamped measurements: what the link hands to the estimator.

Each measurement carries its own time stamp ``t`` (s, on the vehicle's clock, e.g. MAVLink
``time_boot_ms / 1000``), its kind, and its value in SI units and named frames:

- ``POSITION``: ``[x, y]`` in NED (m), e.g. from LOCAL_POSITION_NED or an acoustic fix.
- ``HEADING``: ``[psi]`` (rad, yaw from north), e.g. from ATTITUDE.
- ``BODY_VELOCITY``: ``[u, v]`` in body FRD (m/s), e.g. from a DVL via ODOMETRY.
- ``YAW_RATE``: ``[r]`` (rad/s), e.g. from ATTITUDE.yawspeed.

``variance`` optionally overrides the configured measurement variance (per component).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


class MeasurementKind(enum.Enum):
    """What a measurement measures (module doc: components, units and frames)."""

    POSITION = "position"
    HEADING = "heading"
    BODY_VELOCITY = "body_velocity"
    YAW_RATE = "yaw_rate"

    # Enum's own __hash__ is a Python function (hash of the name); kinds key the estimator's
    # dicts on the hot path. Members are singletons compared by identity, so the identity hash
    # is consistent with equality (set order was never fixed: str hashes are salted per process).
    __hash__ = object.__hash__

    @property
    def size(self) -> int:
        """Number of components: 2 for POSITION and BODY_VELOCITY, 1 for HEADING and YAW_RATE."""
        return 2 if self in (MeasurementKind.POSITION, MeasurementKind.BODY_VELOCITY) else 1


@dataclass(frozen=True, init=False)
class Measurement:
    """One time-stamped measurement: ``t`` (s, vehicle clock), ``value`` and optional per-component
    ``variance`` in the SI units and frame of its ``kind`` (module doc), ``source`` a free label."""

    kind: MeasurementKind
    t: float
    value: NDArray[np.float64]
    variance: NDArray[np.float64] | None = None
    source: str = ""

    def __init__(self, kind: MeasurementKind, t: float, value: NDArray[np.float64],
                 variance: NDArray[np.float64] | None = None, source: str = "") -> None:
        # What the generated frozen __init__ does (one object.__setattr__ per field), at half the
        # cost: several measurements are built per control cycle. Still frozen afterwards.
        d = self.__dict__
        d["kind"], d["t"], d["value"], d["variance"], d["source"] = kind, t, value, variance, source

    @staticmethod
    def of(kind: MeasurementKind, t: float, *value: float, variance: tuple[float, ...] | None = None,
           source: str = "") -> Measurement:
        """Build a measurement from plain floats (no validation: the estimator validates)."""
        return Measurement(kind, float(t), np.asarray(value, dtype=float),
                           None if variance is None else np.asarray(variance, dtype=float), source)
