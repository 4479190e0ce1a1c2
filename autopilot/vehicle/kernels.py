"""The 3-DOF vehicle model (``autopilot.vehicle.model.VehicleModel``) as compiled scalar kernels.

The kernels take the model as one parameter array, ``params = model_params(model)``:
``(m11, m22, m33, d_u, d_v, d_r, q_u, q_v, q_r, coupled)`` (kg, kg, kg m^2; linear damping
N s/m, N s/m, N m s; quadratic damping N s^2/m^2, N s^2/m^2, N m s^2; ``coupled`` 1.0 adds the
Coriolis terms, 0.0 drops them), and a body FRD velocity ``(u, v, r)`` (m/s, m/s, rad/s) as three
floats. They perform the same operations in the same order as ``VehicleModel`` (Fossen 2011,
eq. 6.2, 3-DOF; with C = 0 the paper's eq. 3-5), so the values are equal (autopilot/jit.py).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from autopilot.jit import jit
from autopilot.vehicle.model import VehicleModel

Array = NDArray[np.float64]

N_PARAMS = 10

_TWO_PI = 2.0 * math.pi


@jit
def wrap_angle(a: float) -> float:
    """``a`` (rad) wrapped to [-pi, pi): the operations of ``model.wrap_angle_float`` (Python's
    float ``%``, which numba reproduces), so equal values; a non-finite angle gives nan."""
    w = (a + math.pi) % _TWO_PI - math.pi
    return -math.pi if w == math.pi else w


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


@jit
def damping_slopes(params: Array, u: float, v: float, r: float) -> tuple[float, float, float]:
    """The damping part of the diagonal of ``A = d nu_dot / d nu``, ``-(d + 2 q |nu|) / m`` per
    axis (1/s): all of A for the decoupled model."""
    return (-(params[3] + 2.0 * params[6] * abs(u)) / params[0],
            -(params[4] + 2.0 * params[7] * abs(v)) / params[1],
            -(params[5] + 2.0 * params[8] * abs(r)) / params[2])


@jit
def jacobian(params: Array, u: float, v: float,
             r: float) -> tuple[float, float, float, float, float, float, float, float, float]:
    """``A = d nu_dot / d nu`` (1/s, row-major 9-tuple) at the body FRD velocity (u, v, r), as
    ``VehicleModel.acceleration_jacobian`` (the derivative of ``acceleration``)."""
    j00, j11, j22 = damping_slopes(params, u, v, r)
    if params[9] == 0.0:
        return j00, 0.0, 0.0, 0.0, j11, 0.0, 0.0, 0.0, j22
    m11, m22, m33 = params[0], params[1], params[2]
    dm = -(m22 - m11)
    return (j00, m22 * r / m11, m22 * v / m11,
            -m11 * r / m22, j11, -m11 * u / m22,
            dm * v / m33, dm * u / m33, j22)


@jit
def rk4_points(params: Array, u: float, v: float, r: float, X: float, Y: float, N: float,
               h: float) -> tuple[float, float, float, float, float, float, float, float, float,
                                  float, float, float]:
    """One classical RK4 step of ``M nu_dot = tau - C nu - D nu`` over ``h`` s, ``tau = (X, Y, N)``
    (N, N, N m) held: ``(nu_next, n2, n3, n4)`` flattened, the new body FRD velocity and the
    points of the stages 2-4 (m/s, m/s, rad/s)."""
    half = 0.5 * h
    a1, b1, c1 = acceleration(params, u, v, r, X, Y, N)
    u2, v2, r2 = u + half * a1, v + half * b1, r + half * c1
    a2, b2, c2 = acceleration(params, u2, v2, r2, X, Y, N)
    u3, v3, r3 = u + half * a2, v + half * b2, r + half * c2
    a3, b3, c3 = acceleration(params, u3, v3, r3, X, Y, N)
    u4, v4, r4 = u + h * a3, v + h * b3, r + h * c3
    a4, b4, c4 = acceleration(params, u4, v4, r4, X, Y, N)
    w = h / 6.0
    return (u + w * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            v + w * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
            r + w * (c1 + 2.0 * c2 + 2.0 * c3 + c4),
            u2, v2, r2, u3, v3, r3, u4, v4, r4)


@jit
def rk4(params: Array, u: float, v: float, r: float, X: float, Y: float, N: float,
        h: float) -> tuple[float, float, float]:
    """The body FRD velocity (m/s, m/s, rad/s) after one RK4 step of ``h`` s with the wrench
    ``(X, Y, N)`` (N, N, N m) held (``rk4_points``)."""
    p = rk4_points(params, u, v, r, X, Y, N, h)
    return p[0], p[1], p[2]


@jit
def rk4_pose(params: Array, x: float, y: float, psi: float, u: float, v: float, r: float,
             X: float, Y: float, N: float, h: float
             ) -> tuple[float, float, float, float, float, float]:
    """One classical RK4 step of the whole 3-DOF state over ``h`` s, the wrench ``(X, Y, N)``
    (N, N, N m) held: ``eta_dot = J(psi) nu`` (paper eq. 2) on the NED pose ``(x, y, psi)``
    (m, m, rad) beside ``rk4_points``' body FRD velocity ``(u, v, r)`` (m/s, m/s, rad/s), with
    the operations of ``VehicleModel.rk4_step`` in its order (equal states, bit for bit).
    Returns the next ``(x, y, psi, u, v, r)``."""
    p = rk4_points(params, u, v, r, X, Y, N, h)
    u2, v2, r2, u3, v3, r3, u4, v4, r4 = p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11]
    half = 0.5 * h
    c, s = math.cos(psi), math.sin(psi)
    a1x, a1y = c * u - s * v, s * u + c * v
    psi2 = psi + half * r
    c, s = math.cos(psi2), math.sin(psi2)
    a2x, a2y = c * u2 - s * v2, s * u2 + c * v2
    psi3 = psi + half * r2
    c, s = math.cos(psi3), math.sin(psi3)
    a3x, a3y = c * u3 - s * v3, s * u3 + c * v3
    psi4 = psi + h * r3
    c, s = math.cos(psi4), math.sin(psi4)
    a4x, a4y = c * u4 - s * v4, s * u4 + c * v4
    w = h / 6.0
    return (x + w * (a1x + 2.0 * a2x + 2.0 * a3x + a4x),
            y + w * (a1y + 2.0 * a2y + 2.0 * a3y + a4y),
            psi + w * (r + 2.0 * r2 + 2.0 * r3 + r4),
            p[0], p[1], p[2])


@jit
def _stage(j: tuple[float, float, float, float, float, float, float, float, float], s: float,
           d: tuple[float, float, float, float, float, float, float, float, float]
           ) -> tuple[float, float, float, float, float, float, float, float, float]:
    """``A (I + s D)``, row-major 3 x 3: a stage of the variational RK4 step."""
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = j
    d00, d01, d02, d10, d11, d12, d20, d21, d22 = d
    b00, b01, b02 = 1.0 + s * d00, s * d01, s * d02
    b10, b11, b12 = s * d10, 1.0 + s * d11, s * d12
    b20, b21, b22 = s * d20, s * d21, 1.0 + s * d22
    return (j00 * b00 + j01 * b10 + j02 * b20, j00 * b01 + j01 * b11 + j02 * b21,
            j00 * b02 + j01 * b12 + j02 * b22,
            j10 * b00 + j11 * b10 + j12 * b20, j10 * b01 + j11 * b11 + j12 * b21,
            j10 * b02 + j11 * b12 + j12 * b22,
            j20 * b00 + j21 * b10 + j22 * b20, j20 * b01 + j21 * b11 + j22 * b21,
            j20 * b02 + j21 * b12 + j22 * b22)


@jit
def rk4_with_transition(params: Array, u: float, v: float, r: float, X: float, Y: float,
                        N: float, h: float) -> tuple[float, float, float, float, float, float,
                                                     float, float, float, float, float, float]:
    """``(nu_next, F)`` flattened (12 floats): the ``rk4`` step and its exact Jacobian
    ``F = d nu_next / d nu`` (row-major), docs/estimator.md.

    F is the RK4 step of the variational equation ``Phi_dot = A(nu(t)) Phi`` on the same stages
    (``D_1 = A(n_1)``, ``D_k = A(n_k) (I + s_k D_{k-1})``): the Jacobian of the discrete map the
    mean uses, not of the continuous flow. For the decoupled model A is diagonal, and so is F.
    """
    p = rk4_points(params, u, v, r, X, Y, N, h)
    half = 0.5 * h
    w = h / 6.0
    if params[9] == 0.0:
        a0, a1, a2 = damping_slopes(params, u, v, r)
        e0, e1, e2 = damping_slopes(params, p[3], p[4], p[5])
        b0, b1, b2 = e0 * (1.0 + half * a0), e1 * (1.0 + half * a1), e2 * (1.0 + half * a2)
        e0, e1, e2 = damping_slopes(params, p[6], p[7], p[8])
        c0, c1, c2 = e0 * (1.0 + half * b0), e1 * (1.0 + half * b1), e2 * (1.0 + half * b2)
        e0, e1, e2 = damping_slopes(params, p[9], p[10], p[11])
        d0, d1, d2 = e0 * (1.0 + h * c0), e1 * (1.0 + h * c1), e2 * (1.0 + h * c2)
        return (p[0], p[1], p[2],
                1.0 + w * (a0 + 2.0 * b0 + 2.0 * c0 + d0), 0.0, 0.0,
                0.0, 1.0 + w * (a1 + 2.0 * b1 + 2.0 * c1 + d1), 0.0,
                0.0, 0.0, 1.0 + w * (a2 + 2.0 * b2 + 2.0 * c2 + d2))
    D1 = jacobian(params, u, v, r)
    D2 = _stage(jacobian(params, p[3], p[4], p[5]), half, D1)
    D3 = _stage(jacobian(params, p[6], p[7], p[8]), half, D2)
    D4 = _stage(jacobian(params, p[9], p[10], p[11]), h, D3)
    return (p[0], p[1], p[2],
            1.0 + w * (D1[0] + 2.0 * D2[0] + 2.0 * D3[0] + D4[0]),
            0.0 + w * (D1[1] + 2.0 * D2[1] + 2.0 * D3[1] + D4[1]),
            0.0 + w * (D1[2] + 2.0 * D2[2] + 2.0 * D3[2] + D4[2]),
            0.0 + w * (D1[3] + 2.0 * D2[3] + 2.0 * D3[3] + D4[3]),
            1.0 + w * (D1[4] + 2.0 * D2[4] + 2.0 * D3[4] + D4[4]),
            0.0 + w * (D1[5] + 2.0 * D2[5] + 2.0 * D3[5] + D4[5]),
            0.0 + w * (D1[6] + 2.0 * D2[6] + 2.0 * D3[6] + D4[6]),
            0.0 + w * (D1[7] + 2.0 * D2[7] + 2.0 * D3[7] + D4[7]),
            1.0 + w * (D1[8] + 2.0 * D2[8] + 2.0 * D3[8] + D4[8]))


def _warm() -> None:
    wrap_angle(4.0)
    p = np.ones(N_PARAMS)
    acceleration(p, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0)
    rk4(p, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0, 0.01)
    rk4_pose(p, 1.0, 2.0, 0.5, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0, 0.01)
    rk4_with_transition(p, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0, 0.01)
    p[9] = 0.0
    rk4_with_transition(p, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0, 0.01)


_warm()
