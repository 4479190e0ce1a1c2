"""What the estimator's two 3-state filters share: their storage and the measurement API.

The estimator's two filters (``kinematic_kf.py``: NED pose; ``dynamic_ekf.py``: body FRD
velocity; paper §4.3) keep the state ``x`` (3) and covariance ``P`` (3 x 3) in a block of 12
float64 values of an array (``estimation.kernels``: ``x = buf[o:o+3]``, ``P = buf[o+3:o+12]``
row-major). A ``StateEstimator`` hands both filters blocks of one array, the one its compiled
kernels work on; a filter built alone has its own. The algebra is in ``estimation.kernels``
(compiled with numba, ``autopilot.jit``), written out for 3 states and 1- or 2-component
measurements ``z = H x + v``, ``H`` rows of the identity:

- prediction ``P' = F P F^T + Q`` (in the filters' ``predict``);
- the innovation ``y = z - H x``, ``S = H P H^T + R`` (``kernels.innovation``);
- filterpy's update in Joseph form: ``K = P H^T S^-1``, ``x' = x + K y``,
  ``P' = (I - K H) P (I - K H)^T + K R K^T`` (``kernels.joseph_update``).

Each filter's ``filterpy_filter`` is a filterpy object (``KalmanFilter`` / ``ExtendedKalmanFilter``)
over the same block, its ``x`` and ``P`` properties reading and writing it (:class:`LazyStateArrays`),
so filterpy's own methods and any caller see ordinary arrays. It is built on first use: importing
filterpy imports SciPy's stats (about 0.5 s of every process's start), and the service's hot
path never needs the object. The tests compare the filters against filterpy's ``predict`` /
``update`` on random runs (to 1e-9).

Units are those of the filter using them. Matrices handed out as floats are row tuples (``Rows``).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.estimation import kernels
from autopilot.estimation.measurements import MeasurementKind
from autopilot.vehicle.kernels import wrap_angle

Array = NDArray[np.float64]
Vector = tuple[float, ...]
Rows = tuple[tuple[float, ...], ...]
"""A small matrix as a tuple of rows of floats (``ndarray.tolist()``, in tuples)."""

_IDENTITY_BLOCK = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])


class LazyStateArrays:
    """Mixin for a filterpy filter (listed before it): its ``x`` (3, 1) and ``P`` (3, 3) are
    properties over a filter block (module doc) of ``_buf`` from ``_off``. Reading builds a new
    array (a copy: an array mutated in place after reading is not seen, assign a new one);
    assigning writes the block (filterpy's ``predict``/``update``, or a caller)."""

    _buf: Array | None = None
    _off: int = 0

    def _block(self) -> Array:
        if self._buf is None:  # filterpy's __init__ assigns x and P before a block is attached
            self._buf, self._off = _IDENTITY_BLOCK.copy(), 0
        return self._buf

    @property
    def x(self) -> Array:
        buf, o = self._block(), self._off
        a: Array = buf[o:o + 3].reshape(3, 1).copy()
        return a

    @x.setter
    def x(self, value: ArrayLike) -> None:
        buf, o = self._block(), self._off
        buf[o:o + 3] = np.asarray(value, dtype=float).reshape(3)

    @property
    def P(self) -> Array:
        buf, o = self._block(), self._off
        a: Array = buf[o + 3:o + 12].reshape(3, 3).copy()
        return a

    @P.setter
    def P(self, value: ArrayLike) -> None:
        buf, o = self._block(), self._off
        buf[o + 3:o + 12] = np.asarray(value, dtype=float).reshape(9)


@functools.cache
def lazy_filterpy_class(name: str) -> type:
    """filterpy's ``name`` (``KalmanFilter`` or ``ExtendedKalmanFilter``) with ``x`` and ``P``
    over a filter block (:class:`LazyStateArrays` first); filterpy is imported here, once."""
    from filterpy import kalman

    base = getattr(kalman, name)
    return type(f"Block{name}", (LazyStateArrays, base),
                {"__doc__": f"filterpy's ``{name}`` with ``x`` and ``P`` over a filter block."})


def _rows(a: ArrayLike, n: int) -> Rows:
    return tuple(map(tuple, np.asarray(a, dtype=float).reshape(n, n).tolist()))


class LinearMeasurementFilter:
    """What the pose KF and the velocity EKF share: a filter block (module doc) in ``_buf`` from
    ``_off``, linear measurements of some of its 3 components (``components[kind]``), the float
    and array APIs over the kernels, and filterpy's view of it (:attr:`filterpy_filter`).
    Subclasses call ``_attach``, name their filterpy class (``FILTERPY_CLASS``) and set
    ``components`` and ``_wrap`` (True: component 2 is an angle kept in [-pi, pi), and a
    1-component innovation is wrapped)."""

    FILTERPY_CLASS = "KalmanFilter"
    _buf: Array
    _off: int
    _wrap: bool = False
    _filterpy: Any = None
    components: Mapping[MeasurementKind, tuple[int, ...]]

    def _attach(self, buffer: Array | None, offset: int) -> None:
        """Keep the state in ``buffer[offset:offset+12]`` (a new block when None), starting as
        filterpy's filters do: ``x`` = 0, ``P`` = I."""
        if buffer is None:
            buffer, offset = np.empty(kernels.BLOCK_SIZE), 0
        if buffer.dtype != np.float64 or not buffer.flags.c_contiguous or buffer.ndim != 1:
            raise ValueError("a filter block lives in a C-contiguous 1-D float64 array")
        buffer[offset:offset + kernels.BLOCK_SIZE] = _IDENTITY_BLOCK
        self._buf, self._off = buffer, offset

    @property
    def filterpy_filter(self) -> Any:
        """The filterpy filter (``FILTERPY_CLASS``, 3 states, 2-component measurements) whose ``x``
        (3, 1) and ``P`` (3, 3) are this filter's block: reading gives copies, assigning (or
        filterpy's own ``predict`` / ``update``) writes the state. Built on first use (module doc)."""
        if self._filterpy is None:
            f = lazy_filterpy_class(self.FILTERPY_CLASS)(dim_x=3, dim_z=2)
            f._buf, f._off = self._buf, self._off   # after filterpy's __init__ set its own x, P
            self._filterpy = f
        return self._filterpy

    def _index(self, kind: MeasurementKind) -> tuple[int, int, int]:
        """(i, j, n): the components of ``kind`` (j = -1 for one) and their number."""
        c = self.components[kind]
        return (c[0], -1, 1) if len(c) == 1 else (c[0], c[1], 2)

    def _store(self, x: Vector, P: Rows) -> None:
        """Set the block to ``x`` (component 2 wrapped if ``_wrap``) and ``P``."""
        buf, o = self._buf, self._off
        buf[o:o + 3] = x
        if self._wrap:
            buf[o + 2] = wrap_angle(float(buf[o + 2]))
        buf[o + 3:o + 12] = np.asarray(P, dtype=float).reshape(9)

    def set_state(self, x: ArrayLike, P: ArrayLike) -> None:
        """Start from ``x`` (3) with covariance ``P`` (3, 3) (units and frame: see the subclass)."""
        self._store(tuple(np.asarray(x, dtype=float).reshape(3).tolist()), _rows(P, 3))

    def floats(self) -> tuple[Vector, Rows]:
        """The estimate and its covariance as floats (a tuple and rows)."""
        return self.mean_floats(), self.covariance_floats()

    def mean_floats(self) -> Vector:
        """The estimate (3 floats; units and frame: see the subclass)."""
        o = self._off
        return tuple(self._buf[o:o + 3].tolist())

    def covariance_floats(self) -> Rows:
        """The covariance as rows."""
        o = self._off
        return _rows(self._buf[o + 3:o + 12], 3)

    @property
    def x(self) -> Array:
        """The estimate (3,), a copy."""
        o = self._off
        x: Array = self._buf[o:o + 3].copy()
        return x

    @property
    def P(self) -> Array:
        """The covariance (3, 3), a copy."""
        o = self._off
        P: Array = self._buf[o + 3:o + 12].reshape(3, 3).copy()
        return P

    def innovation_floats(self, kind: MeasurementKind, z: Vector, R: Rows) -> tuple[Vector, Rows]:
        """(y = z - H x, S = H P H^T + R) of a measurement of ``kind`` (a wrapped heading
        innovation for the pose KF)."""
        i, j, n = self._index(kind)
        if n == 1:
            y0, _, s00, _, _, _ = kernels.innovation(self._buf, self._off, i, j, 1, float(z[0]), 0.0,
                                                     float(R[0][0]), 0.0, 0.0, 0.0, self._wrap)
            return (y0,), ((s00,),)
        y0, y1, s00, s01, s10, s11 = kernels.innovation(
            self._buf, self._off, i, j, 2, float(z[0]), float(z[1]), float(R[0][0]), float(R[0][1]),
            float(R[1][0]), float(R[1][1]), self._wrap)
        return (y0, y1), ((s00, s01), (s10, s11))

    def update_floats(self, kind: MeasurementKind, y: Vector, S: Rows, R: Rows) -> None:
        """filterpy's Kalman update (Joseph form) given the innovation ``(y, S)`` of
        ``innovation_floats``."""
        i, j, n = self._index(kind)
        if n == 1:
            kernels.joseph_update(self._buf, self._off, i, j, 1, float(y[0]), 0.0, float(S[0][0]),
                                  0.0, 0.0, 0.0, float(R[0][0]), 0.0, 0.0, 0.0, self._wrap)
            return
        kernels.joseph_update(self._buf, self._off, i, j, 2, float(y[0]), float(y[1]),
                              float(S[0][0]), float(S[0][1]), float(S[1][0]), float(S[1][1]),
                              float(R[0][0]), float(R[0][1]), float(R[1][0]), float(R[1][1]),
                              self._wrap)

    def reinitialise_floats(self, kind: MeasurementKind, z: Vector, R: Rows) -> None:
        """Set the measured components to ``z`` with covariance ``R``; their cross-covariances to 0."""
        i, j, n = self._index(kind)
        z1 = float(z[1]) if n == 2 else 0.0
        r01, r10, r11 = ((float(R[0][1]), float(R[1][0]), float(R[1][1])) if n == 2
                         else (0.0, 0.0, 0.0))
        kernels.reinitialise(self._buf, self._off, i, j, n, float(z[0]), z1, float(R[0][0]), r01,
                             r10, r11, self._wrap)

    def _measurement(self, kind: MeasurementKind, z: ArrayLike, R: ArrayLike) -> tuple[Vector, Rows]:
        n = len(self.components[kind])
        return tuple(np.asarray(z, dtype=float).reshape(n).tolist()), _rows(R, n)

    def innovation(self, kind: MeasurementKind, z: ArrayLike, R: ArrayLike) -> tuple[Array, Array]:
        """(y, S) of a measurement of ``kind``, as arrays."""
        y, S = self.innovation_floats(kind, *self._measurement(kind, z, R))
        return np.array(y), np.array(S)

    def update(self, kind: MeasurementKind, z: ArrayLike, R: ArrayLike) -> None:
        """filterpy's Kalman update (Joseph form) with the measurement ``z`` of ``kind``."""
        zf, Rf = self._measurement(kind, z, R)
        y, S = self.innovation_floats(kind, zf, Rf)
        self.update_floats(kind, y, S, Rf)

    def reinitialise(self, kind: MeasurementKind, z: ArrayLike, R: ArrayLike) -> None:
        """Set the measured components to ``z`` with variance ``R``; their cross-covariances to 0."""
        self.reinitialise_floats(kind, *self._measurement(kind, z, R))
