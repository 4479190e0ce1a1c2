"""The shunting model of bioinspired neural dynamics (paper eq. 6-7; docs/control-law.md).

    L_dot = -A L + (B - L) f(e) - (D + L) g(e),   f(e) = max(e, 0),  g(e) = max(-e, 0)

With the input e held over a step h the ODE is linear in L, so the exact step integrates it:
``a = A + f + g``, ``L* = (B f - D g) / a``, ``L <- L* + (L - L*) exp(-a h)``. The result stays
inside [-D, B] for every h >= 0 and every finite e (an explicit Euler step does not once
``a h > 1``).

The equations are written once, as scalar kernels (``shunting_exact``, ``shunting_derivative``,
``shunting_fixed_point``; compiled by autopilot/jit.py, the same code as plain Python without
numba): the control laws' kernels (autopilot/control/law_kernels.py) and the heave channel call
them per neuron. ``shunting_step``, ``shunting_rate`` and ``shunting_equilibrium`` are their
broadcasting array forms (any shapes that broadcast; scalars in, a float out), which loop the
same kernels over the elements.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.jit import jit

Array = NDArray[np.float64]


@jit
def _drive(e: float, A: float) -> tuple[float, float, float]:
    """``(f(e), g(e), a = A + f + g)`` for the input e (NaN kept, as numpy's maximum)."""
    f = max(e, 0.0)   # branch-free (a select), NaN kept
    g = max(-e, 0.0)
    return f, g, A + f + g


@jit
def shunting_fixed_point(e: float, A: float, B: float, D: float) -> float:
    """The fixed point ``L* = (B f(e) - D g(e)) / (A + f(e) + g(e))`` for a constant input e."""
    f, g, a = _drive(e, A)
    return (B * f - D * g) / a


@jit
def shunting_exact(L: float, e: float, A: float, B: float, D: float, h: float) -> float:
    """The exact step of length h (s) from activity L with e held: ``L* + (L - L*) exp(-a h)``,
    clipped to [-D, B] only to remove the last-ulp excursions of floating point (mathematically
    the step never leaves that interval). A (1/s), B, D > 0."""
    f, g, a = _drive(e, A)
    star = (B * f - D * g) / a
    out = (L - star) * math.exp(a * -h) + star
    return min(max(out, -D), B)  # clip to [-D, B]


@jit
def shunting_derivative(L: float, e: float, A: float, B: float, D: float) -> float:
    """``L_dot`` of the shunting model (paper eq. 6) at activity L and input e."""
    f, g, _ = _drive(e, A)
    return -A * L + (B - L) * f - (D + L) * g


@jit
def _step_many(L: Array, e: Array, A: Array, B: Array, D: Array, h: float, out: Array) -> None:
    for i in range(out.shape[0]):
        out[i] = shunting_exact(L[i], e[i], A[i], B[i], D[i], h)


@jit
def _rate_many(L: Array, e: Array, A: Array, B: Array, D: Array, out: Array) -> None:
    for i in range(out.shape[0]):
        out[i] = shunting_derivative(L[i], e[i], A[i], B[i], D[i])


@jit
def _fixed_point_many(e: Array, A: Array, B: Array, D: Array, out: Array) -> None:
    for i in range(out.shape[0]):
        out[i] = shunting_fixed_point(e[i], A[i], B[i], D[i])


def _elementwise(kernel: Callable[..., None], args: tuple[ArrayLike, ...], *scalars: float) -> Array:
    """``kernel`` over the broadcast of ``args`` (flat, C-ordered, writable float64 copies, so the
    compiled kernel always sees one type); a float for all-scalar inputs."""
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in args))
    shape = arrays[0].shape
    flat = [np.array(a, dtype=np.float64, order="C").reshape(-1) for a in arrays]
    out = np.empty(flat[0].shape[0])
    kernel(*flat, *scalars, out)
    if not shape:
        return float(out[0])  # type: ignore[return-value]
    result: Array = out.reshape(shape)
    return result


def shunting_step(L: ArrayLike, e: ArrayLike, A: ArrayLike, B: ArrayLike, D: ArrayLike,
                  h: float) -> Array:
    """:func:`shunting_exact` of every neuron (the arguments broadcast); returns the new L.
    Inputs are never modified."""
    return _elementwise(_step_many, (L, e, A, B, D), float(h))


def shunting_rate(L: ArrayLike, e: ArrayLike, A: ArrayLike, B: ArrayLike, D: ArrayLike) -> Array:
    """:func:`shunting_derivative` (L_dot, paper eq. 6) of every neuron (the arguments broadcast)."""
    return _elementwise(_rate_many, (L, e, A, B, D))


def shunting_equilibrium(e: ArrayLike, A: ArrayLike, B: ArrayLike, D: ArrayLike) -> Array:
    """:func:`shunting_fixed_point` (L*) of every neuron (the arguments broadcast)."""
    return _elementwise(_fixed_point_many, (e, A, B, D))


def _warm() -> None:
    one = np.ones(1)
    _step_many(one, one, one, one, one, 0.1, np.empty(1))
    _rate_many(one, one, one, one, one, np.empty(1))
    _fixed_point_many(one, one, one, one, np.empty(1))
    shunting_exact(0.1, 0.2, 1.0, 1.0, 1.0, 0.01)
    shunting_derivative(0.1, 0.2, 1.0, 1.0, 1.0)


_warm()
