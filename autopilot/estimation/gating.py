"""Innovation gating: reject a measurement that the filter's model cannot explain.

A measurement ``z`` with prediction ``h(x)``, innovation ``y = z - h(x)`` and innovation
covariance ``S = H P H^T + R`` is consistent with the filter when the squared Mahalanobis
distance ``d2 = y^T S^-1 y`` is below a chi-square quantile for ``dim(z)`` degrees of freedom
(Bar-Shalom, Li & Kirubarajan 2001, *Estimation with Applications to Tracking and Navigation*,
§5.4.2, validation gate). A single wild value is then rejected; a value that stays away is
taken as a real change of the state, and the estimator re-initialises that part of the state
(see ``estimator.py``), only when the evidence agrees: ``max_consecutive_rejections``
measurements in a row, spanning at least ``min_reinit_time`` s of vehicle time, each consistent
with the previous one (:func:`consistent`). A burst of spoofed fixes is a count, not a time; a
fuzzed one is not consistent.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from autopilot.estimation import kernels
from autopilot.estimation.measurements import MeasurementKind


def chi_square_threshold(probability: float, dof: int) -> float:
    """The gate d2 below which a consistent innovation falls with ``probability`` (0 < p < 1)
    (for choosing a gate; SciPy is imported here, off every process's start)."""
    if not 0.0 < probability < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {probability}")
    from scipy.stats import chi2

    return float(chi2.ppf(probability, dof))


def squared_distance(y: Sequence[float], S: Sequence[Sequence[float]]) -> float:
    """``y^T S^-1 y`` of a 1- or 2-component innovation ``y`` (floats) and its covariance rows ``S``.

    Closed forms (``estimation.kernels.squared_distance``, the estimator's hot path); ``inf`` when
    ``S`` is not positive definite or the result is not finite, so that a broken covariance never
    lets a measurement through the gate.
    """
    if len(y) == 1:
        return float(kernels.squared_distance(1, float(y[0]), 0.0, float(S[0][0]), 0.0, 0.0, 0.0))
    if len(y) == 2:
        return float(kernels.squared_distance(2, float(y[0]), float(y[1]), float(S[0][0]),
                                              float(S[0][1]), float(S[1][0]), float(S[1][1])))
    raise ValueError(f"squared_distance: 1 or 2 components, got {len(y)}")


def mahalanobis_squared(innovation: ArrayLike, covariance: ArrayLike) -> float:
    """``y^T S^-1 y`` for an innovation ``y`` (k,) or (k, 1) and its covariance ``S`` (k, k).

    Returns ``inf`` when ``S`` is singular or the result is not finite, so that a broken
    covariance never lets a measurement through the gate.
    """
    y = np.asarray(innovation, dtype=float).reshape(-1).tolist()
    s = np.asarray(covariance, dtype=float)
    if 1 <= len(y) <= 2:  # closed forms for the 1- and 2-dimensional measurements (the common case)
        return squared_distance(y, s.reshape(len(y), len(y)).tolist())
    try:
        d2 = float(np.asarray(y) @ np.linalg.solve(s, np.asarray(y)))
    except np.linalg.LinAlgError:
        return math.inf
    return d2 if math.isfinite(d2) and d2 >= 0.0 else math.inf


def passes_gate(innovation: ArrayLike, covariance: ArrayLike, threshold: float) -> tuple[bool, float]:
    """(inside the gate, d2): inside when ``d2 <= threshold``."""
    d2 = mahalanobis_squared(innovation, covariance)
    return d2 <= threshold, d2


MAX_RATE: dict[MeasurementKind, float] = {
    MeasurementKind.POSITION: 2.0,       # m/s: how fast a position fix may move along a streak
    MeasurementKind.HEADING: 1.5,        # rad/s
    MeasurementKind.BODY_VELOCITY: 2.0,  # m/s^2
    MeasurementKind.YAW_RATE: 2.0,       # rad/s^2
}
"""How fast a real quantity of each kind can change between two fixes of one streak (a UUV)."""


def consistent(kind: MeasurementKind, z: Sequence[float], previous: Sequence[float], dt: float,
               variance: Sequence[float]) -> bool:
    """Two gated fixes of ``kind`` dt s apart tell of the same state: each component differs by
    less than 4 sigma of their difference (``variance``: one fix's) plus what the state can move
    in dt (:data:`MAX_RATE`). Heading differences are wrapped."""
    allowance = MAX_RATE[kind] * abs(dt)
    for a, b, var in zip(z, previous, variance, strict=True):
        d = a - b
        if kind is MeasurementKind.HEADING:
            d = math.remainder(d, 2.0 * math.pi)
        if abs(d) > 4.0 * math.sqrt(2.0 * var) + allowance:
            return False
    return True


@dataclass(frozen=True)
class RejectionStreaks:
    """The gated measurements of each kind in a row: how many, since when (s, vehicle clock) and
    the last value (immutable; ``after`` returns a new one)."""

    counts: dict[MeasurementKind, int] = field(default_factory=dict)
    since: dict[MeasurementKind, float] = field(default_factory=dict)
    last: dict[MeasurementKind, tuple[float, tuple[float, ...]]] = field(default_factory=dict)

    def of(self, kind: MeasurementKind) -> int:
        """The current streak of gated measurements of ``kind`` (0 if none)."""
        return self.counts.get(kind, 0)

    def span(self, kind: MeasurementKind, t: float) -> float:
        """Vehicle seconds from the streak's first measurement to t (0 without a streak)."""
        return t - self.since[kind] if self.of(kind) else 0.0

    def after(self, kind: MeasurementKind, rejected: bool, t: float = 0.0,
              z: Sequence[float] = ()) -> RejectionStreaks:
        """The streaks after one more measurement of ``kind`` at t: +1 if rejected (the first of a
        streak stamps its start), else back to 0."""
        counts, since, last = dict(self.counts), dict(self.since), dict(self.last)
        if rejected:
            counts[kind] = self.of(kind) + 1
            if counts[kind] == 1:
                since[kind] = t
            last[kind] = (t, tuple(z))
        else:
            counts[kind] = 0
            since.pop(kind, None)
            last.pop(kind, None)
        return RejectionStreaks(counts, since, last)

    def restart(self, kind: MeasurementKind, t: float, z: Sequence[float]) -> RejectionStreaks:
        """A new streak of one, at this measurement (the previous one was not consistent)."""
        return RejectionStreaks({**self.counts, kind: 1}, {**self.since, kind: t},
                                {**self.last, kind: (t, tuple(z))})
