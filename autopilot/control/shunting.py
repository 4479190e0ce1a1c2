"""The shunting model of bioinspired neural dynamics (paper eq. 6-7; docs/control-law.md).

    L_dot = -A L + (B - L) f(e) - (D + L) g(e),   f(e) = max(e, 0),  g(e) = max(-e, 0)

With the input e held over a step h the ODE is linear in L, so ``shunting_step`` integrates it
exactly: ``a = A + f + g``, ``L* = (B f - D g) / a``, ``L <- L* + (L - L*) exp(-a h)``. The
result stays inside [-D, B] for every h >= 0 and every finite e (an explicit Euler step does not
once ``a h > 1``). Everything broadcasts, so one call steps any number of neurons.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def shunting_rate(L: ArrayLike, e: ArrayLike, A: ArrayLike, B: ArrayLike, D: ArrayLike) -> Array:
    """L_dot of the shunting model (paper eq. 6) for activity L and input e."""
    L = np.asarray(L, dtype=float)
    e = np.asarray(e, dtype=float)
    f = np.maximum(e, 0.0)
    g = np.maximum(-e, 0.0)
    rate: Array = -np.asarray(A) * L + (np.asarray(B) - L) * f - (np.asarray(D) + L) * g
    return rate


def shunting_equilibrium(e: ArrayLike, A: ArrayLike, B: ArrayLike, D: ArrayLike) -> Array:
    """The fixed point L* = (B f(e) - D g(e)) / (A + |e|) for a constant input e."""
    e = np.asarray(e, dtype=float)
    f = np.maximum(e, 0.0)
    g = np.maximum(-e, 0.0)
    L_star: Array = (np.asarray(B) * f - np.asarray(D) * g) / (np.asarray(A) + f + g)
    return L_star


def shunting_step(L: ArrayLike, e: ArrayLike, A: ArrayLike, B: ArrayLike, D: ArrayLike,
                  h: float) -> Array:
    """Exact step of length h (s) of the shunting model with e held constant; returns new L.

    A, B, D > 0 (per neuron or broadcast). Output is clipped to [-D, B] only to remove the
    last-ulp excursions of floating point; mathematically the step never leaves that interval.
    """
    L = np.asarray(L, dtype=float)
    e = np.asarray(e, dtype=float)
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    D = np.asarray(D, dtype=float)
    f = np.maximum(e, 0.0)
    g = np.maximum(-e, 0.0)
    a = A + f + g
    L_star = (B * f - D * g) / a
    out = L_star + (L - L_star) * np.exp(-a * h)
    clipped: Array = np.clip(out, -D, B)
    return clipped
