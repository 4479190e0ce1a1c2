"""Reference paths in time: the paper's straight line and circle (§4.1-4.2), and the change of
frame that expresses a path relative to the pose the vehicle had at engage.

A path's ``sample(t)`` gives the NED reference pose ``[x (m), y (m), psi (rad)]`` and its first two
time derivatives at time t (s since the path started) as an ``autopilot.state.Reference``; the
kinematic law derives V_r = J(psi_r)^T eta_r_dot from it (paper §3.2, eq. jac). Headings are continuous
(not wrapped), so psi_r_dot is the true yaw rate.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import ArrayLike

from autopilot.state import DepthReference, Reference

SampleValues = tuple[float, float, float, float, float, float, float, float, float]
"""A sample's nine values: x, y, psi (m, m, rad), their rates and their accelerations (NED)."""


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return value


def _point(name: str, value: ArrayLike) -> tuple[float, float]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 2 finite numbers [north, east], got {value!r}")
    return float(arr[0]), float(arr[1])


def _reference(t: float, x: float, y: float, psi: float, xd: float, yd: float, psid: float,
               xdd: float, ydd: float, psidd: float, depth: DepthReference | None = None) -> Reference:
    return Reference(np.array((x, y, psi)), np.array((xd, yd, psid)), np.array((xdd, ydd, psidd)), t,
                     depth)


class ReferencePath(ABC):
    """A reference trajectory in NED. ``duration`` (s) is ``inf`` for one that never ends."""

    duration: float = math.inf

    @abstractmethod
    def sample(self, t: float) -> Reference:
        """The reference (NED pose and its first two derivatives) at time t (s)."""

    def relative_to(self, eta0: ArrayLike) -> RelativePath:
        """This path with its own origin and north axis placed at pose ``eta0 = [x, y, psi]`` (NED
        m, m, rad): a mission defined relative to where the vehicle was at engage."""
        return RelativePath(self, eta0)


class RelativePath(ReferencePath):
    """``base`` seen from pose eta0: p = p0 + R(psi0) p_base, psi = psi0 + psi_base (NED)."""

    def __init__(self, base: ReferencePath, eta0: ArrayLike) -> None:
        eta0 = np.asarray(eta0, dtype=float)
        if eta0.shape != (3,) or not np.all(np.isfinite(eta0)):
            raise ValueError(f"eta0 must be 3 finite numbers [x, y, psi], got {eta0!r}")
        self.base = base
        self.origin = (float(eta0[0]), float(eta0[1]), float(eta0[2]))
        self.duration = base.duration
        self._c, self._s = math.cos(self.origin[2]), math.sin(self.origin[2])

    def sample(self, t: float) -> Reference:
        """The base path's reference at t (s), rotated by psi0 and moved to the origin (NED)."""
        ref = self.base.sample(t)
        c, s = self._c, self._s
        x0, y0, psi0 = self.origin
        (x, y, psi), (xd, yd, psid), (xdd, ydd, psidd) = (ref.eta.tolist(), ref.eta_dot.tolist(),
                                                          ref.eta_ddot.tolist())
        return _reference(t, x0 + c * x - s * y, y0 + s * x + c * y, psi0 + psi,
                          c * xd - s * yd, s * xd + c * yd, psid,
                          c * xdd - s * ydd, s * xdd + c * ydd, psidd, ref.depth)


class StraightLine(ReferencePath):
    """Constant NED velocity from ``start`` with a fixed heading (paper §4.1):
    x = x0 + v_n t, y = y0 + v_e t, psi = heading. ``start`` (m), ``velocity_ned`` (m/s),
    ``heading`` (rad, from north)."""

    def __init__(self, start: ArrayLike, velocity_ned: ArrayLike, heading: float) -> None:
        self.start = _point("start", start)
        self.velocity_ned = _point("velocity_ned", velocity_ned)
        self.heading = _finite("heading", heading)

    def sample(self, t: float) -> Reference:
        """NED pose (m, m, rad), velocity (m/s, rad/s) and zero acceleration at t (s)."""
        return _reference(t, *self.sample_values(t))

    def sample_values(self, t: float) -> SampleValues:
        """``sample(t)``'s nine values as floats: the NED pose, its velocity and acceleration."""
        (x0, y0), (vn, ve) = self.start, self.velocity_ned
        return x0 + vn * t, y0 + ve * t, self.heading, vn, ve, 0.0, 0.0, 0.0, 0.0


class Circle(ReferencePath):
    """A circle at constant angular speed (paper §4.2), NED:
    x = c_n + R cos(omega t + phase), y = c_e + R sin(omega t + phase),
    psi = heading + heading_rate t. ``center`` (m), ``radius`` (m), ``omega`` (rad/s, > 0
    clockwise seen from above in NED), ``phase`` (rad), ``heading`` (rad), ``heading_rate`` (rad/s).
    """

    def __init__(self, center: ArrayLike, radius: float, omega: float, heading_rate: float,
                 phase: float = 0.0, heading: float = 0.0) -> None:
        self.center = _point("center", center)
        self.radius = _finite("radius", radius)
        if self.radius <= 0.0:
            raise ValueError(f"radius must be > 0 m, got {radius!r}")
        self.omega = _finite("omega", omega)
        self.heading_rate = _finite("heading_rate", heading_rate)
        self.phase = _finite("phase", phase)
        self.heading = _finite("heading", heading)

    def sample(self, t: float) -> Reference:
        """NED pose (m, m, rad), velocity (m/s, rad/s) and acceleration (m/s^2) at t (s)."""
        return _reference(t, *self.sample_values(t))

    def sample_values(self, t: float) -> SampleValues:
        """``sample(t)``'s nine values as floats: the NED pose, its velocity and acceleration."""
        (cn, ce), R, w = self.center, self.radius, self.omega
        a = w * t + self.phase
        ca, sa = math.cos(a), math.sin(a)
        return (cn + R * ca, ce + R * sa, self.heading + self.heading_rate * t,
                -R * w * sa, R * w * ca, self.heading_rate,
                -R * w * w * ca, -R * w * w * sa, 0.0)


def paper_straight() -> StraightLine:
    """The paper's straight path: x = 3 + 0.4 t, y = 0.4 t (m), psi = 45 deg."""
    return StraightLine((3.0, 0.0), (0.4, 0.4), math.radians(45.0))


def paper_circle() -> Circle:
    """The paper's circle: x = 5 cos 0.1t, y = 7 + 5 sin 0.1t (m), psi = 0.1 t (rad): the vehicle
    moves sideways round it (u_r = 0, v_r = 0.5 m/s, r_r = 0.1 rad/s)."""
    return Circle((0.0, 7.0), 5.0, 0.1, 0.1)
