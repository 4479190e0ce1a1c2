"""Reference forms of the dynamics, for tests only: the EKF's RK4 step on the numpy model.

The estimator runs the compiled model kernels ``autopilot.vehicle.kernels`` (its only copy of
the dynamics, also behind ``autopilot.estimation.dynamic_ekf.FloatModel``); the plant and batch
runs the vectorised ``autopilot.vehicle.model.VehicleModel``.
These functions are the estimator's step written on ``VehicleModel`` with numpy, the reference
tests/test_estimation_ekf.py checks ``FloatModel`` against (to ~1e-13) and tests use as truth.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autopilot.vehicle.model import VehicleModel

Array = NDArray[np.float64]


def velocity_rk4(model: VehicleModel, nu: Array, tau: Array, h: float) -> Array:
    """nu after ``h`` s of ``M nu_dot = tau - C nu - D nu`` (one RK4 step, tau held); a new array."""
    f = model.acceleration
    k1 = f(nu, tau)
    k2 = f(nu + 0.5 * h * k1, tau)
    k3 = f(nu + 0.5 * h * k2, tau)
    k4 = f(nu + h * k3, tau)
    return nu + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def velocity_rk4_with_transition(model: VehicleModel, nu: Array, tau: Array,
                                 h: float) -> tuple[Array, Array]:
    """(nu after ``h`` s, F = d nu_next / d nu): one RK4 step and its exact Jacobian.

    F is the RK4 step of the variational equation ``Phi_dot = A(nu(t)) Phi`` taken on the same
    stages, ``A = model.acceleration_jacobian``: the Jacobian of the discrete map the mean uses.
    """
    f, jac = model.acceleration, model.acceleration_jacobian
    eye = np.eye(3)
    n2 = nu + 0.5 * h * (k1 := f(nu, tau))
    d1 = jac(nu)
    n3 = nu + 0.5 * h * (k2 := f(n2, tau))
    d2 = jac(n2) @ (eye + 0.5 * h * d1)
    n4 = nu + h * (k3 := f(n3, tau))
    d3 = jac(n3) @ (eye + 0.5 * h * d2)
    k4 = f(n4, tau)
    d4 = jac(n4) @ (eye + h * d3)
    nu_next = nu + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return nu_next, eye + (h / 6.0) * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
