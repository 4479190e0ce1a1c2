"""The 3-DOF vehicle model (``autopilot.vehicle.model.VehicleModel``) as compiled scalar kernels.

The kernels take the model as one parameter array, ``params = model_params(model)``:
``(m11, m22, m33, d_u, d_v, d_r, q_u, q_v, q_r, coupled)`` (kg, kg, kg m^2; linear damping
N s/m, N s/m, N m s; quadratic damping N s^2/m^2, N s^2/m^2, N m s^2; ``coupled`` 1.0 adds the
Coriolis terms, 0.0 drops them), and a body FRD velocity ``(u, v, r)`` (m/s, m/s, rad/s) as three
floats. They perform the same operations in the same order as ``VehicleModel`` (Fossen 2011,
eq. 6.2, 3-DOF; with C = 0 the paper's eq. 3-5), so the values are equal (autopilot/jit.py).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autopilot.jit import jit
from autopilot.vehicle.model import VehicleModel

Array = NDArray[np.float64]

N_PARAMS = 10


def model_params(model: VehicleModel) -> Array:
    """``model``'s coefficients as the kernels' parameter array (module docstring; SI units)."""
    m11, m22, m33 = model.inertia.tolist()
    (d_u, d_v, d_r), (q_u, q_v, q_r) = model.linear_damping, model.quadratic_damping
    return np.array([m11, m22, m33, d_u, d_v, d_r, q_u, q_v, q_r, 1.0 if model.coupled else 0.0],
                    dtype=np.float64)


@jit
def hydrodynamic(params: Array, u: float, v: float, r: float) -> tuple[float, float, float]:
    """``C(nu) nu + D(nu) nu`` (N, N, N m) at the body FRD velocity (u, v, r): what the wrench must
    supply to hold that velocity (``VehicleModel.hydrodynamic_force``)."""
    du = (params[3] + params[6] * abs(u)) * u
    dv = (params[4] + params[7] * abs(v)) * v
    dr = (params[5] + params[8] * abs(r)) * r
    if params[9] != 0.0:
        m11, m22 = params[0], params[1]
        du = -m22 * v * r + du
        dv = m11 * u * r + dv
        dr = (m22 - m11) * u * v + dr
    return du, dv, dr


@jit
def acceleration(params: Array, u: float, v: float, r: float, X: float, Y: float,
                 N: float) -> tuple[float, float, float]:
    """``nu_dot = M^-1 (tau - C(nu) nu - D(nu) nu)`` (m/s^2, m/s^2, rad/s^2), body FRD, for the
    wrench ``tau = (X, Y, N)`` (N, N, N m) at the velocity (u, v, r) (``VehicleModel.acceleration``)."""
    du, dv, dr = hydrodynamic(params, u, v, r)
    return (X - du) / params[0], (Y - dv) / params[1], (N - dr) / params[2]


def _warm() -> None:
    p = np.ones(N_PARAMS)
    acceleration(p, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0)


_warm()
