"""Input checks shared by the control laws: finite values, a usable time step, a fixed batch shape.

They run before a law touches its state, so a rejected step leaves the law exactly as it was.
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.state import Estimate, NonFiniteInputError, Reference

Array = NDArray[np.float64]


def finite_array(name: str, value: ArrayLike) -> Array:
    """``value`` as a float array with a trailing axis of 3; NaN/inf raise NonFiniteInputError."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have a trailing axis of 3, got shape {arr.shape}")
    # One vehicle: three Python floats are checked faster than a numpy reduction.
    finite = all(map(math.isfinite, arr.tolist())) if arr.ndim == 1 else bool(np.isfinite(arr).all())
    if not finite:
        raise NonFiniteInputError(f"{name} contains NaN or infinite values: {arr!r}")
    return arr


def check_dt(dt: float) -> float:
    """The control period (s): finite and > 0, else a clear error."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)):
        raise TypeError(f"dt must be a number of seconds, got {dt!r}")
    dt = float(dt)
    if not math.isfinite(dt):
        raise NonFiniteInputError(f"dt is not finite: {dt!r}")
    if dt <= 0.0:
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    return dt


def check_estimate(estimate: Estimate, *, with_acceleration: bool) -> None:
    """Reject an estimate with NaN/inf pose, velocity or (if used) acceleration."""
    finite_array("estimate.eta", estimate.eta)
    finite_array("estimate.nu", estimate.nu)
    if with_acceleration and estimate.nu_dot is not None:
        finite_array("estimate.nu_dot", estimate.nu_dot)


def check_reference(reference: Reference) -> None:
    """Reject a reference with NaN/inf pose or derivatives."""
    finite_array("reference.eta", reference.eta)
    finite_array("reference.eta_dot", reference.eta_dot)
    finite_array("reference.eta_ddot", reference.eta_ddot)


def check_batch_shape(law: str, expected: tuple[int, ...] | None, got: tuple[int, ...]) -> None:
    """A law's state is shaped by its first step; a later step must keep that batch shape."""
    if expected is not None and expected != got:
        raise ValueError(f"{law}: batch shape changed from {expected} to {got}; call reset() first")


def positive_number(name: str, value: float) -> float:
    """A gain that must be a finite number > 0."""
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return value


def positive_vector(name: str, value: object) -> Array:
    """A per-axis gain [surge, sway, yaw] (a scalar is broadcast): 3 finite numbers > 0, read-only."""
    arr = np.array(np.broadcast_to(np.asarray(value, dtype=float), (3,)))
    if not (np.all(np.isfinite(arr)) and np.all(arr > 0.0)):
        raise ValueError(f"{name} must be 3 finite numbers > 0, got {value!r}")
    arr.setflags(write=False)
    return arr


class KernelParameter:
    """A law's scalar option that lives in its kernel parameter array (``array``, an attribute
    of the law such as ``_kp``, at ``index``): read back as a float, checked finite and > 0 (or
    >= 0 with ``allow_zero``) when set; ``unit`` (e.g. ``" s"``) goes into the error message."""

    def __init__(self, array: str, index: int, doc: str, *, allow_zero: bool = False,
                 unit: str = "") -> None:
        self.array, self.index, self.allow_zero, self.unit = array, index, allow_zero, unit
        self.__doc__ = doc
        self.name = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, objtype: type | None = None) -> KernelParameter: ...
    @overload
    def __get__(self, obj: object, objtype: type | None = None) -> float: ...

    def __get__(self, obj: object | None, objtype: type | None = None) -> KernelParameter | float:
        if obj is None:
            return self
        params: Array = getattr(obj, self.array)
        return float(params[self.index])

    def __set__(self, obj: object, value: float) -> None:
        v = float(value)
        ok = math.isfinite(v) and (v >= 0.0 if self.allow_zero else v > 0.0)
        if not ok:
            bound = ">= 0" if self.allow_zero else "> 0"
            raise ValueError(f"{self.name} must be a finite number {bound}{self.unit}, got {value!r}")
        params: Array = getattr(obj, self.array)
        params[self.index] = v
