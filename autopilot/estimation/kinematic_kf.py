"""Kalman filter on the kinematics: pose ``eta = [x, y, psi]`` in NED (m, m, rad) (paper §4.3).

Process model ``eta_dot = J(psi) nu`` (paper eq. 2, label eq2) with the body FRD velocity ``nu`` taken as a
known input: the dynamic EKF's estimate at the start (``nu0``) and end (``nu1``) of each
sub-step of length ``h``. The mean takes the midpoint step

    eta' = eta + h J(psi + h r_m / 2) nu_m,      nu_m = (nu0 + nu1) / 2

which is second-order accurate. Linearisation: the model is linear in the state for a given
heading, and the only nonlinearity is ``J(psi)``. The filter is the linear KF obtained by
linearising about the current heading estimate: ``F = I + h d(J nu_m)/d psi e_psi^T`` (the
heading error's effect on position); in filterpy's linear form ``x' = F x + B u`` that is
``B = I`` and ``u = eta' - F eta``, so that the mean is the nonlinear step above exactly (the
float path below sets it to ``eta'`` directly: the same up to rounding).

Process noise per sub-step: ``Q = q_eta h / T0 + G (2 tau_c h P_nu) G^T``, ``G = J(psi_m)``:
the paper's pose variances ``q_eta`` added per sample period ``T0``, plus the input's error.
The EKF velocity error is not white (it decorrelates only as DVL/yaw-rate updates arrive); it is
modelled as white noise of the same long-run effect as an exponentially correlated error with
correlation time ``tau_c`` (its integral over ``h >> tau_c`` has variance ``2 tau_c h P_nu``).
``tau_c`` is a tuning value, not a paper value: with the paper's noise and 5 Hz fixes, 0 makes
this KF overconfident (average NEES ~5.5 for 3 states), 0.1 s slightly conservative (~2.7), the
default 0.05 s consistent (~2.9). The cross-covariance of the two filters is ignored: the split
into two filters is the paper's.

Measurements (linear): position ``[x, y]`` (m, NED) and heading ``psi`` (rad). The heading
innovation is wrapped to [-pi, pi) and the heading state is kept in [-pi, pi) (``wrap_angle_float``).

The prediction (``estimation.kernels.kf_predict``, with ``F`` used in its structured form
``I + g e_psi^T``) and filterpy's Joseph-form update (``float_kalman.py``) are compiled kernels
on the filter's block; ``filterpy_filter`` is filterpy's ``KalmanFilter`` over that block
(built on first use). The tests check them against filterpy's ``predict(u, B, F, Q)`` /
``update(z, R, H)`` to 1e-9.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.estimation import kernels
from autopilot.estimation.float_kalman import LinearMeasurementFilter, Rows, Vector
from autopilot.estimation.measurements import MeasurementKind

Array = NDArray[np.float64]

COMPONENTS: dict[MeasurementKind, tuple[int, ...]] = {
    MeasurementKind.POSITION: (0, 1),
    MeasurementKind.HEADING: (2,),
}
"""The pose components (0 x, 1 y, 2 psi) each kind measures: the rows of its ``H``."""

KINEMATIC_KINDS = frozenset(COMPONENTS)


def pose_step_floats(eta: Vector, nu0: Vector, nu1: Vector, h: float) -> Vector:
    """The pose (NED; m, m, rad, heading not wrapped) after ``h`` s with the body FRD velocity
    going linearly from ``nu0`` to ``nu1``: the midpoint step of the module doc (paper eq. 2
    integrated; ``kernels.pose_step``), on floats."""
    return tuple(kernels.pose_step(float(eta[0]), float(eta[1]), float(eta[2]), float(nu0[0]),
                                   float(nu0[1]), float(nu0[2]), float(nu1[0]), float(nu1[1]),
                                   float(nu1[2]), float(h)))


def pose_step(eta: ArrayLike, nu0: ArrayLike, nu1: ArrayLike, h: float) -> Array:
    """``pose_step_floats`` on arrays: the pose (3,) in NED after ``h`` s, a new array."""
    def floats(a: ArrayLike) -> Vector:
        return tuple(np.asarray(a, dtype=float).reshape(3).tolist())
    return np.array(pose_step_floats(floats(eta), floats(nu0), floats(nu1), h))


class KinematicKF(LinearMeasurementFilter):
    """KF on the NED pose; ``process_variance`` = ``q_eta`` (m^2, m^2, rad^2) per ``period`` s.

    The state and covariance live in ``buffer[offset:offset+12]`` (``float_kalman``; a block of
    its own when None), the heading kept in [-pi, pi); the ``*_floats`` methods take and give
    plain floats, the others arrays.
    """

    def __init__(self, process_variance: tuple[float, ...], period: float,
                 velocity_error_correlation_time: float, buffer: Array | None = None,
                 offset: int = 0) -> None:
        self._q_rate = tuple((np.asarray(process_variance, dtype=float) / period).tolist())
        self._tau_c = float(velocity_error_correlation_time)
        self._wrap = True
        self._attach(buffer, offset)
        self.components = COMPONENTS

    def set_state(self, eta: ArrayLike, P: ArrayLike) -> None:
        """Set the NED pose ``eta`` (m, m, rad; heading wrapped) and its covariance ``P`` (3, 3)."""
        super().set_state(eta, P)

    # ---- prediction ---------------------------------------------------------------------------

    def predict_floats(self, h: float, nu0: Vector, nu1: Vector, P_nu: Rows) -> None:
        """Propagate over ``h`` s given the EKF velocity at both ends and its covariance ``P_nu``
        (``kernels.kf_predict``)."""
        Pn = np.asarray(P_nu, dtype=float).reshape(9)
        q0, q1, q2 = self._q_rate
        kernels.kf_predict(self._buf, self._off, Pn, 0, q0, q1, q2, self._tau_c, float(h),
                           float(nu0[0]), float(nu0[1]), float(nu0[2]),
                           float(nu1[0]), float(nu1[1]), float(nu1[2]))

    def predict(self, h: float, nu0: ArrayLike, nu1: ArrayLike, P_nu: ArrayLike) -> None:
        """``predict_floats`` with array-like velocities (3,) and covariance (3, 3)."""
        self.predict_floats(h, tuple(np.asarray(nu0, dtype=float).reshape(3).tolist()),
                            tuple(np.asarray(nu1, dtype=float).reshape(3).tolist()),
                            tuple(map(tuple, np.asarray(P_nu, dtype=float).reshape(3, 3).tolist())))
