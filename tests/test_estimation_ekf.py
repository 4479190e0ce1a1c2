"""The dynamic EKF (body FRD velocity, vehicle model process): propagation, Jacobian, updates, NEES."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter
from reference_models import velocity_rk4, velocity_rk4_with_transition
from scipy.stats import chi2

from autopilot.estimation.dynamic_ekf import DynamicEKF, FloatModel
from autopilot.estimation.measurements import MeasurementKind
from autopilot.vehicle.model import load_vehicle

K = MeasurementKind


@pytest.mark.parametrize("vehicle", ["paper_uuv", "bluerov2_heavy"])
def test_mean_propagation_is_the_vehicle_models_rk4(vehicle: str) -> None:
    model = load_vehicle(vehicle)
    nu, tau = np.array([0.4, -0.2, 0.3]), np.array([10.0, -4.0, 0.5])
    state = model.rk4_step(np.concatenate([[1.0, 2.0, 0.7], nu]), tau, 0.02)
    np.testing.assert_allclose(velocity_rk4(model, nu, tau, 0.02), state[3:], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("vehicle", ["paper_uuv", "bluerov2_heavy"])
def test_transition_matches_the_derivative_of_the_propagation(vehicle: str) -> None:
    """F is the Jacobian of the one-step map (coupled model included)."""
    model = load_vehicle(vehicle)
    nu, tau, h, eps = np.array([0.5, 0.2, -0.3]), np.array([5.0, 2.0, 0.1]), 0.02, 1e-6
    numeric = np.column_stack([
        (velocity_rk4(model, nu + eps * e, tau, h) - velocity_rk4(model, nu - eps * e, tau, h)) / (2 * eps)
        for e in np.eye(3)
    ])
    nu_next, F = velocity_rk4_with_transition(model, nu, tau, h)
    np.testing.assert_allclose(nu_next, velocity_rk4(model, nu, tau, h), rtol=1e-14)
    assert np.max(np.abs(F - numeric)) < 1e-8
    assert np.max(np.abs(F - np.eye(3))) > 1e-3  # the test would notice F = I


def make_ekf(model_name: str = "paper_uuv") -> DynamicEKF:
    ekf = DynamicEKF(load_vehicle(model_name), (1e-3, 1e-3, 1e-4), 0.01)
    ekf.set_state(np.zeros(3), np.diag([1.0, 1.0, 0.25]))
    return ekf


def test_predict_adds_the_configured_process_noise_per_period() -> None:
    ekf = make_ekf()
    ekf.set_state(np.zeros(3), np.zeros((3, 3)))
    ekf.predict(0.01, np.zeros(3))
    np.testing.assert_allclose(np.diag(ekf.P), [1e-3, 1e-3, 1e-4], rtol=1e-12)
    ekf.predict(0.04, np.zeros(3))
    # damping shrinks the first part a little, the 4 periods of noise add on
    assert np.diag(ekf.P) == pytest.approx([5e-3, 5e-3, 5e-4], rel=0.02)


def test_dvl_update_pulls_the_estimate_and_shrinks_the_variance() -> None:
    ekf = make_ekf()
    R = np.diag([1e-2, 1e-2])
    y, S = ekf.innovation(K.BODY_VELOCITY, np.array([0.5, -0.1]), R)
    np.testing.assert_allclose(y, [0.5, -0.1])
    np.testing.assert_allclose(S, np.diag([1.01, 1.01]))
    ekf.update(K.BODY_VELOCITY, np.array([0.5, -0.1]), R)
    np.testing.assert_allclose(ekf.x[:2], np.array([0.5, -0.1]) / 1.01, rtol=1e-9)
    assert ekf.x[2] == 0.0
    assert ekf.P[0, 0] == pytest.approx(1e-2 / 1.01)
    assert ekf.P[2, 2] == 0.25
    ekf.update(K.YAW_RATE, np.array([0.2]), np.array([[1e-3]]))
    assert ekf.x[2] == pytest.approx(0.2 * 0.25 / 0.251)


def test_reinitialise_sets_only_the_measured_part() -> None:
    ekf = make_ekf()
    ekf.update(K.BODY_VELOCITY, np.array([0.5, 0.0]), np.diag([1e-2, 1e-2]))
    ekf.reinitialise(K.YAW_RATE, np.array([0.7]), np.array([[1e-3]]))
    assert ekf.x[2] == 0.7
    assert ekf.P[2, 2] == 1e-3
    np.testing.assert_array_equal(ekf.P[2, :2], 0.0)
    assert ekf.x[0] == pytest.approx(0.5 / 1.01)


def test_ekf_alone_is_consistent_on_the_coupled_bluerov2_model() -> None:
    """Truth: the coupled BlueROV2 Heavy velocity dynamics with process noise; DVL 5 Hz, yaw rate 50 Hz."""
    model = load_vehicle("bluerov2_heavy")
    q, r_dvl, r_rate = np.array([1e-4, 1e-4, 1e-4]), 1e-3, 1e-3
    ekf = DynamicEKF(model, tuple(q), 0.01)
    ekf.set_state(np.zeros(3), np.diag([1.0, 1.0, 1.0]))
    rng = np.random.default_rng(2)
    nu, nees = np.zeros(3), []
    for k in range(1, 5001):  # 100 s; the truth steps at 0.01 s, the filter at 0.02 s
        t = k * 0.02
        tau = np.array([30.0 * np.sin(0.2 * t), 20.0 * np.cos(0.15 * t), 2.0 * np.sin(0.3 * t)])
        ekf.predict(0.02, tau)
        for _ in range(2):
            nu = velocity_rk4(model, nu, tau, 0.01) + rng.normal(0.0, np.sqrt(q))
        ekf.update(K.YAW_RATE, nu[2:] + rng.normal(0.0, np.sqrt(r_rate), 1), np.array([[r_rate]]))
        if k % 10 == 0:
            ekf.update(K.BODY_VELOCITY, nu[:2] + rng.normal(0.0, np.sqrt(r_dvl), 2), np.diag([r_dvl] * 2))
        if k > 500 and k % 50 == 12:  # 1 s apart: longer than the error correlation time
            e = nu - ekf.x
            nees.append(e @ np.linalg.solve(ekf.P, e))
    n = len(nees)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * n) / n
    assert lo < np.mean(nees) < hi, (np.mean(nees), lo, hi)


# ---- the float hot path against the numpy model and filterpy ----------------------------------

VEHICLES = ["paper_uuv", "bluerov2", "bluerov2_heavy"]


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_float_model_is_the_vehicle_models_acceleration_and_jacobian(vehicle: str) -> None:
    model = load_vehicle(vehicle)
    fm = FloatModel.of(model)
    rng = np.random.default_rng(7)
    for _ in range(200):
        nu, tau = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 20.0, 3)
        np.testing.assert_array_equal(fm.acceleration(tuple(nu), tuple(tau)), model.acceleration(nu, tau))
        np.testing.assert_allclose(fm.jacobian(tuple(nu)), model.acceleration_jacobian(nu),
                                   rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_float_rk4_and_transition_match_the_numpy_step(vehicle: str) -> None:
    model = load_vehicle(vehicle)
    fm = FloatModel.of(model)
    rng = np.random.default_rng(8)
    for _ in range(100):
        nu, tau, h = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 20.0, 3), rng.uniform(0.001, 0.05)
        np.testing.assert_array_equal(fm.rk4(tuple(nu), tuple(tau), h), velocity_rk4(model, nu, tau, h))
        nu_next, F = fm.rk4_with_transition(tuple(nu), tuple(tau), h)
        ref_next, ref_F = velocity_rk4_with_transition(model, nu, tau, h)
        np.testing.assert_allclose(nu_next, ref_next, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(F, ref_F, rtol=1e-13, atol=1e-15)


class _LinearisedEKF(ExtendedKalmanFilter):
    """filterpy's EKF whose ``predict_x`` takes the RK4 step computed beforehand (the original design)."""

    x_next: np.ndarray

    def predict_x(self, u: object = 0) -> None:
        self.x = self.x_next


class ReferenceEKF:
    """The EKF on filterpy's own predict/update, F and x_next from the numpy RK4 step: the reference."""

    def __init__(self, model, q_rate: np.ndarray) -> None:
        self.model, self.q_rate = model, q_rate
        self.f = _LinearisedEKF(dim_x=3, dim_z=2)

    def predict(self, h: float, tau: np.ndarray) -> None:
        nu_next, self.f.F = velocity_rk4_with_transition(self.model, self.f.x[:, 0], tau, h)
        self.f.x_next = nu_next[:, None]
        self.f.Q = np.diag(self.q_rate * h)
        self.f.predict()

    def update(self, H: np.ndarray, z: np.ndarray, R: np.ndarray) -> None:
        self.f.update(z.reshape(-1, 1), lambda _x: H, lambda x: H @ x, R=R)
        self.f.P = 0.5 * (self.f.P + self.f.P.T)


@pytest.mark.parametrize("vehicle", ["paper_uuv", "bluerov2"])
def test_ekf_matches_filterpy_predict_and_update_on_a_random_run(vehicle: str) -> None:
    """The float prediction and Joseph update equal filterpy's to 1e-9 over 2000 random steps."""
    model = load_vehicle(vehicle)
    ekf = DynamicEKF(model, (1e-3, 1e-3, 1e-4), 0.01)
    ref = ReferenceEKF(model, np.array([1e-3, 1e-3, 1e-4]) / 0.01)
    x0, P0 = np.array([0.2, -0.1, 0.05]), np.diag([1.0, 1.0, 0.25])
    ekf.set_state(x0, P0)
    ref.f.x, ref.f.P = x0.reshape(3, 1).copy(), P0.copy()
    rng = np.random.default_rng(9)
    H = {K.BODY_VELOCITY: np.eye(3)[:2], K.YAW_RATE: np.eye(3)[2:]}
    for k in range(2000):
        h, tau = rng.uniform(0.001, 0.05), rng.normal(0.0, 10.0, 3)
        ekf.predict(h, tau)
        ref.predict(h, tau)
        kind = K.BODY_VELOCITY if rng.random() < 0.5 else K.YAW_RATE
        n = kind.size
        z = ref.f.x[H[kind].argmax(axis=1), 0] + rng.normal(0.0, 0.1, n)
        R = np.diag(rng.uniform(1e-4, 1e-1, n))
        if k % 97 == 0:
            ekf.reinitialise(kind, z, R)
            idx = H[kind].argmax(axis=1)
            ref.f.x[idx, 0] = z
            ref.f.P[idx, :] = 0.0
            ref.f.P[:, idx] = 0.0
            ref.f.P[np.ix_(idx, idx)] = R
        elif rng.random() < 0.7:
            ekf.update(kind, z, R)
            ref.update(H[kind], z, R)
        np.testing.assert_allclose(ekf.x, ref.f.x[:, 0], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ekf.P, ref.f.P, rtol=1e-9, atol=1e-12)
    assert isinstance(ekf.filterpy_filter, ExtendedKalmanFilter)  # the state lives in filterpy's filter
    np.testing.assert_array_equal(ekf.filterpy_filter.x[:, 0], ekf.x)
