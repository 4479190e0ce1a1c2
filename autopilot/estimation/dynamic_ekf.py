"""Extended Kalman filter on the dynamics: body FRD velocity ``nu = [u, v, r]`` (paper §4.3).

Process model: the vehicle model (paper eq. 1, decoupled eq. 3-5; Fossen form ``M nu_dot = tau - C(nu) nu -
D(nu) nu``, ``VehicleModel.acceleration``) driven by the applied body wrench ``tau``
(N, N, N m), held over each sub-step. The mean is propagated with one classical RK4 step of
length ``h``; the covariance with ``F`` the exact Jacobian of that RK4 step (the variational
equation stepped on the same stages, ``A = model.acceleration_jacobian``), and ``Q = q_nu h / T0``
(the paper's velocity variances ``q_nu`` added per sample period ``T0``).

Measurements (linear in the state): DVL body velocity ``[u, v]`` (m/s) and yaw rate ``r`` (rad/s).

The arithmetic is compiled (``estimation.kernels.ekf_predict`` on the model's kernels,
``autopilot.vehicle.kernels``: acceleration, Jacobian, RK4 step and its transition matrix; the
estimator's only copy of the dynamics), and filterpy's Joseph-form update
(``float_kalman.py``). ``filterpy_filter`` is filterpy's ``ExtendedKalmanFilter`` over the
filter's block (built on first use). Its ``predict()`` is linear (``x = F x``; docs/ardusub.md,
Dependencies), which is why the mean is the RK4 step computed here. The same step on the numpy
``VehicleModel`` lives in tests/reference_models.py, the reference the kernels are tested against.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.estimation import kernels
from autopilot.estimation.float_kalman import LinearMeasurementFilter, Rows, Vector
from autopilot.estimation.measurements import MeasurementKind
from autopilot.vehicle import kernels as model_kernels
from autopilot.vehicle.model import VehicleModel

Array = NDArray[np.float64]

COMPONENTS: dict[MeasurementKind, tuple[int, ...]] = {
    MeasurementKind.BODY_VELOCITY: (0, 1),
    MeasurementKind.YAW_RATE: (2,),
}
"""The velocity components (0 u, 1 v, 2 r) each kind measures: the rows of its ``H``."""

DYNAMIC_KINDS = frozenset(COMPONENTS)


@dataclass(frozen=True, slots=True)
class FloatModel:
    """The 3-DOF model's coefficients as floats, and its kernels on Python floats.

    ``m11, m22, m33`` the diagonal of M (kg, kg, kg m^2), ``d_*`` the linear and ``q_*`` the
    quadratic damping magnitudes of surge, sway, yaw; ``coupled`` adds the Coriolis terms;
    ``params`` the same as the kernels' parameter array (``autopilot.vehicle.kernels``). Each
    method calls the kernel of the same name (the single implementation of the dynamics):
    ``acceleration`` (the model, Fossen 2011 eq. 6.2), ``hydrodynamic``, ``jacobian`` (its
    derivative), ``rk4`` (one step of it) and ``rk4_with_transition`` (that step and its exact
    Jacobian). tests/test_estimation_ekf.py checks them against the numpy ``VehicleModel`` and
    tests/reference_models.py (acceleration bit for bit, the rest to 1e-13).
    """

    m11: float
    m22: float
    m33: float
    d_u: float
    d_v: float
    d_r: float
    q_u: float
    q_v: float
    q_r: float
    coupled: bool
    params: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", np.array(
            [self.m11, self.m22, self.m33, self.d_u, self.d_v, self.d_r, self.q_u, self.q_v,
             self.q_r, 1.0 if self.coupled else 0.0], dtype=np.float64))

    @staticmethod
    def of(model: VehicleModel) -> FloatModel:
        """The float coefficients of ``model`` (same SI units)."""
        m11, m22, m33 = model.inertia.tolist()
        (d_u, d_v, d_r), (q_u, q_v, q_r) = model.linear_damping, model.quadratic_damping
        return FloatModel(m11, m22, m33, float(d_u), float(d_v), float(d_r),
                          float(q_u), float(q_v), float(q_r), bool(model.coupled))

    def acceleration(self, nu: Vector, tau: Vector) -> Vector:
        """``nu_dot = M^-1 (tau - C(nu) nu - D(nu) nu)`` (m/s^2, m/s^2, rad/s^2), body FRD, for
        the wrench ``tau`` (N, N, N m): bit-for-bit ``VehicleModel.acceleration``."""
        return tuple(model_kernels.acceleration(self.params, float(nu[0]), float(nu[1]), float(nu[2]),
                                                float(tau[0]), float(tau[1]), float(tau[2])))

    def hydrodynamic(self, nu: Vector) -> Vector:
        """``C(nu) nu + D(nu) nu`` (N, N, N m): ``VehicleModel.hydrodynamic_force``'s values."""
        return tuple(model_kernels.hydrodynamic(self.params, float(nu[0]), float(nu[1]), float(nu[2])))

    def jacobian(self, nu: Vector) -> Rows:
        """``A = d nu_dot / d nu`` (rows, 1/s), as ``VehicleModel.acceleration_jacobian``."""
        a = model_kernels.jacobian(self.params, float(nu[0]), float(nu[1]), float(nu[2]))
        return (a[0:3], a[3:6], a[6:9])

    def rk4(self, nu: Vector, tau: Vector, h: float) -> Vector:
        """nu after ``h`` s of ``M nu_dot = tau - C nu - D nu``: one classical RK4 step, tau held."""
        return tuple(model_kernels.rk4(self.params, float(nu[0]), float(nu[1]), float(nu[2]),
                                       float(tau[0]), float(tau[1]), float(tau[2]), float(h)))

    def rk4_with_transition(self, nu: Vector, tau: Vector, h: float) -> tuple[Vector, Rows]:
        """``(nu_next, F)``: the ``rk4`` step and its exact Jacobian ``F = d nu_next / d nu`` (rows),
        the variational equation stepped on the same stages (``vehicle.kernels.rk4_with_transition``)."""
        f = model_kernels.rk4_with_transition(self.params, float(nu[0]), float(nu[1]), float(nu[2]),
                                              float(tau[0]), float(tau[1]), float(tau[2]), float(h))
        return f[0:3], (f[3:6], f[6:9], f[9:12])


class DynamicEKF(LinearMeasurementFilter):
    """EKF on body FRD velocity ``[u (m/s), v (m/s), r (rad/s)]`` driven by the body wrench.

    ``process_variance`` is ``q_nu`` ((m/s)^2, (m/s)^2, (rad/s)^2) added per ``period`` seconds.
    The state and covariance live in ``buffer[offset:offset+12]`` (``float_kalman``; a block of
    its own when None); the ``*_floats`` methods take and give plain floats, the others arrays.
    """

    FILTERPY_CLASS = "ExtendedKalmanFilter"

    def __init__(self, model: VehicleModel, process_variance: tuple[float, ...],
                 period: float, buffer: Array | None = None, offset: int = 0) -> None:
        self.model = model
        self.float_model = FloatModel.of(model)
        self.params = model_kernels.model_params(model)
        self._q_rate = tuple((np.asarray(process_variance, dtype=float) / period).tolist())
        self._wrap = False
        self._attach(buffer, offset)
        self.components = COMPONENTS

    # ---- prediction ---------------------------------------------------------------------------

    def predict_floats(self, h: float, tau: Vector) -> None:
        """Propagate mean and covariance over ``h`` s with ``tau`` (N, N, N m) held (one RK4 sub-step).

        Overflow (a wild input) gives inf/nan, not an exception: the estimator checks and resets.
        """
        q0, q1, q2 = self._q_rate
        kernels.ekf_predict(self._buf, self._off, self.params, q0, q1, q2, float(h),
                            float(tau[0]), float(tau[1]), float(tau[2]))

    def predict(self, h: float, tau: ArrayLike) -> None:
        """``predict_floats`` with ``tau`` any array-like of 3 numbers."""
        self.predict_floats(h, tuple(np.asarray(tau, dtype=float).reshape(3).tolist()))

    # ---- measurements -------------------------------------------------------------------------
