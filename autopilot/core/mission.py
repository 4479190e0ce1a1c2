"""A mission: a reference path flown from the moment the controller engages.

The path is sampled on the vehicle's clock, with mission time ``t - t_engage`` (s). In the
``relative`` frame the path's origin and north axis are placed at the pose at engage (NED); in
``absolute`` it is flown as given. After a finite path's ``duration`` the mission holds its last
point: the final pose, with zero velocity and acceleration, and (for a path with depth,
``autopilot.guidance.depth``) its last depth with zero rate. Depth is absolute (NED down) in both
frames: ``relative`` moves the horizontal path only.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from autopilot.guidance import ReferencePath
from autopilot.state import DepthReference, Reference

FRAMES = ("absolute", "relative")


class Mission:
    """A reference path (NED) flown from engage, in the ``absolute`` or ``relative`` frame."""

    def __init__(self, path: ReferencePath, frame: str = "absolute") -> None:
        if frame not in FRAMES:
            raise ValueError(f"mission frame {frame!r}: expected one of {FRAMES}")
        self.base = path
        self.frame = frame
        self._path: ReferencePath | None = None
        self.t_engage: float | None = None

    @property
    def engaged(self) -> bool:
        """True once ``engage`` has been called."""
        return self._path is not None

    def engage(self, eta0: ArrayLike, t: float) -> None:
        """Start (or restart) the mission at vehicle time t (s) from pose eta0 (NED, m, m, rad;
        used by the ``relative`` frame only). A non-finite t raises ValueError."""
        t_engage = float(t)
        if not math.isfinite(t_engage):
            raise ValueError(f"mission engage time must be a finite number of seconds, got {t!r}")
        self._path = self.base.relative_to(eta0) if self.frame == "relative" else self.base
        self.t_engage = t_engage

    def reset(self) -> None:
        """Forget the engage: the next ``engage`` starts the mission from its beginning."""
        self._path = None
        self.t_engage = None

    def mission_time(self, t: float) -> float:
        """Seconds since engage at vehicle time t (s), never negative."""
        if self.t_engage is None:
            raise RuntimeError("mission not engaged")
        return max(0.0, t - self.t_engage)

    def finished(self, t: float) -> bool:
        """True once the path's ``duration`` (s) has been flown (never for an endless path)."""
        return self.mission_time(t) >= self.base.duration

    def progress(self, t: float) -> float:
        """Fraction of a finite path flown (0..1) at vehicle time t (s); for an endless path, a
        saw-tooth 0..1 that restarts every 60 s of mission time."""
        tm = self.mission_time(t)
        if math.isfinite(self.base.duration) and self.base.duration > 0:
            return min(1.0, tm / self.base.duration)
        return (tm % 60.0) / 60.0

    def reference(self, t: float) -> Reference:
        """The reference at vehicle time t (s): NED pose and its derivatives."""
        path = self._path
        if path is None or self.t_engage is None:
            raise RuntimeError("mission not engaged")
        tm = t - self.t_engage
        if not tm > 0.0:  # mission_time's max(0.0, t - t_engage), a NaN and -0.0 included
            tm = 0.0
        duration = self.base.duration
        if tm >= duration:
            end = path.sample(duration)
            depth = None if end.depth is None else DepthReference(end.depth.z)
            return Reference(end.eta, np.zeros(3), np.zeros(3), tm, depth)
        return path.sample(tm)
