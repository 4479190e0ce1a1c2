"""The kinematic KF (NED pose driven by the body velocity through J(psi)): motion, wrap, NEES."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ROOT
from filterpy.kalman import KalmanFilter
from scipy.stats import chi2

from autopilot.estimation.gating import (
    RejectionStreaks,
    chi_square_threshold,
    mahalanobis_squared,
    squared_distance,
)
from autopilot.estimation.kinematic_kf import KinematicKF, pose_step, pose_step_floats
from autopilot.estimation.measurements import MeasurementKind
from autopilot.vehicle.model import load_vehicle, wrap_angle, wrap_angle_float

K = MeasurementKind


def make_kf(psi: float = 0.0) -> KinematicKF:
    kf = KinematicKF((1e-5, 1e-5, 1e-6), 0.01, velocity_error_correlation_time=0.05)
    kf.set_state(np.array([0.0, 0.0, psi]), np.diag([1e-4, 1e-4, 1e-5]))
    return kf


def test_pose_step_follows_the_model_kinematics_while_turning() -> None:
    model = load_vehicle("paper_uuv")
    state = np.array([1.0, -2.0, 0.5, 0.8, 0.3, 0.4])
    tau = model.hydrodynamic_force(state[3:])  # holds the velocity constant
    eta = state[:3]
    for _ in range(100):  # 5 s in 0.05 s steps, constant body velocity
        eta = pose_step(eta, state[3:], state[3:], 0.05)
    truth = state
    for _ in range(500):
        truth = model.rk4_step(truth, tau, 0.01)
    np.testing.assert_allclose(truth[3:], state[3:], atol=1e-9)
    np.testing.assert_allclose(eta, truth[:3], atol=2e-4)
    assert np.linalg.norm(eta[:2] - state[:2]) > 2.0  # it really moved


def test_heading_error_couples_into_position_covariance() -> None:
    kf = make_kf(psi=0.0)
    kf.predict(0.1, np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.zeros((3, 3)))
    P = kf.P
    # moving north at 1 m/s: a heading error becomes an east (y) error
    assert P[1, 2] == pytest.approx(0.1 * 1e-5, rel=1e-6)
    assert P[0, 2] == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_allclose(kf.x, [0.1, 0.0, 0.0])


def test_velocity_input_uncertainty_widens_the_pose_covariance() -> None:
    a, b = make_kf(), make_kf()
    nu = np.array([0.5, 0.0, 0.0])
    a.predict(0.2, nu, nu, np.zeros((3, 3)))
    b.predict(0.2, nu, nu, np.diag([1e-2, 1e-2, 1e-3]))
    assert np.all(np.diag(b.P) > np.diag(a.P))
    np.testing.assert_allclose(np.diag(a.P), [1e-4 + 2e-4, 1e-4 + 2e-4, 1e-5 + 2e-5], rtol=1e-3)


@pytest.mark.parametrize(("estimate", "measured"), [(3.13, -3.13), (-3.13, 3.13), (np.pi, -np.pi + 1e-3)])
def test_heading_innovation_across_pi_is_wrapped(estimate: float, measured: float) -> None:
    kf = make_kf(psi=estimate)
    R = np.array([[1e-5]])
    y, _ = kf.innovation(K.HEADING, np.array([measured]), R)
    assert abs(y[0]) < 0.03
    kf.update(K.HEADING, np.array([measured]), R)
    psi = kf.x[2]
    assert -np.pi <= psi < np.pi
    expected = wrap_angle(estimate + 0.5 * wrap_angle(measured - estimate))  # equal variances: midway
    assert abs(wrap_angle(psi - expected)) < 1e-9


def test_heading_state_stays_wrapped_while_turning() -> None:
    kf = make_kf(psi=3.0)
    nu = np.array([0.0, 0.0, 1.0])
    for _ in range(10):
        kf.predict(0.05, nu, nu, np.zeros((3, 3)))
    assert kf.x[2] == pytest.approx(wrap_angle(3.5))


def test_kf_alone_is_consistent_with_a_known_velocity() -> None:
    """Truth: pose random walk (paper's q) around a turning path; fixes 5 Hz, heading 10 Hz."""
    rng = np.random.default_rng(4)
    q = np.array([1e-5, 1e-5, 1e-6])
    r_pos, r_head = np.diag([1e-4, 1e-4]), np.array([[1e-5]])
    kf = make_kf()
    eta, nees = np.zeros(3), []
    nu = np.array([0.6, 0.2, 0.15])
    for k in range(1, 12001):
        kf.predict(0.01, nu, nu, np.zeros((3, 3)))
        eta = pose_step(eta, nu, nu, 0.01) + rng.normal(0.0, np.sqrt(q))
        if k % 20 == 0:
            kf.update(K.POSITION, eta[:2] + rng.normal(0.0, 1e-2, 2), r_pos)
        if k % 10 == 5:
            kf.update(K.HEADING, wrap_angle(eta[2:] + rng.normal(0.0, np.sqrt(1e-5), 1)), r_head)
        if k % 50 == 13:
            e = eta - kf.x
            e[2] = wrap_angle(e[2])
            nees.append(e @ np.linalg.solve(kf.P, e))
    n = len(nees)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * n) / n
    assert lo < np.mean(nees) < hi, (np.mean(nees), lo, hi)


def test_gate_helpers() -> None:
    assert chi_square_threshold(0.9999, 2) == pytest.approx(18.42, abs=0.01)
    assert mahalanobis_squared(np.array([2.0, 0.0]), np.diag([4.0, 1.0])) == pytest.approx(1.0)
    assert mahalanobis_squared(np.array([1.0]), np.array([[0.0]])) == float("inf")
    streaks = RejectionStreaks().after(K.POSITION, True).after(K.POSITION, True)
    assert streaks.of(K.POSITION) == 2 and streaks.of(K.HEADING) == 0
    assert streaks.after(K.POSITION, False).of(K.POSITION) == 0
    assert streaks.of(K.POSITION) == 2  # immutable


def test_one_wrap_convention_in_both_forms() -> None:
    """``wrap_angle`` (numpy) and ``wrap_angle_float`` agree bit for bit, on [-pi, pi)."""
    rng = np.random.default_rng(3)
    angles = [-7.0, -np.pi, -3.0, 0.0, 3.0, np.pi, 3.2, 7.0, 4 * np.pi + 0.1, 3 * np.pi, -5 * np.pi,
              np.nextafter(-np.pi, -4.0), np.nextafter(np.pi, 4.0), 1e-300, -1e-300,
              *rng.uniform(-50.0, 50.0, 200)]
    wrapped = wrap_angle(np.array(angles))
    for a, w in zip(angles, wrapped, strict=True):
        assert wrap_angle_float(float(a)) == w
        assert -np.pi <= w < np.pi
        assert abs(math.remainder(a - w, 2 * np.pi)) < 1e-12
    assert wrap_angle_float(np.pi) == wrap_angle(np.pi) == -np.pi
    assert math.isnan(wrap_angle_float(math.inf)) and math.isnan(wrap_angle_float(math.nan))


# ---- the float hot path against filterpy ------------------------------------------------------


def reference_pose_step(eta: np.ndarray, nu0: np.ndarray, nu1: np.ndarray, h: float) -> np.ndarray:
    """The midpoint step in numpy (the original implementation)."""
    nu_m = 0.5 * (nu0 + nu1)
    psi_m = eta[2] + 0.5 * h * nu_m[2]
    c, s = np.cos(psi_m), np.sin(psi_m)
    return eta + h * np.array([c * nu_m[0] - s * nu_m[1], s * nu_m[0] + c * nu_m[1], nu_m[2]])


class ReferenceKF:
    """The pose KF on filterpy's own ``predict(u, B, F, Q)`` and ``update(z, R, H)``: the reference."""

    def __init__(self, q_rate: np.ndarray, tau_c: float) -> None:
        self.q_rate, self.tau_c = q_rate, tau_c
        self.f = KalmanFilter(dim_x=3, dim_z=2)

    def predict(self, h: float, nu0: np.ndarray, nu1: np.ndarray, P_nu: np.ndarray) -> None:
        eta = self.f.x[:, 0]
        eta_next = reference_pose_step(eta, nu0, nu1, h)
        nu_m = 0.5 * (nu0 + nu1)
        psi_m = eta[2] + 0.5 * h * nu_m[2]
        c, s = np.cos(psi_m), np.sin(psi_m)
        F = np.eye(3)
        F[0, 2] = h * (-s * nu_m[0] - c * nu_m[1])
        F[1, 2] = h * (c * nu_m[0] - s * nu_m[1])
        G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        Q = np.diag(self.q_rate * h) + (2.0 * self.tau_c * h) * (G @ P_nu @ G.T)
        self.f.predict(u=(eta_next - F @ eta)[:, None], B=np.eye(3), F=F, Q=Q)
        self.f.x[2, 0] = wrap_angle_float(float(self.f.x[2, 0]))

    def update(self, kind: MeasurementKind, z: np.ndarray, R: np.ndarray) -> None:
        H = {K.POSITION: np.eye(3)[:2], K.HEADING: np.eye(3)[2:]}[kind]
        if kind is K.HEADING:  # z moved to within pi of the estimate: filterpy's y is then wrapped
            psi = float(self.f.x[2, 0])
            z = np.array([psi + wrap_angle_float(float(z[0]) - psi)])
        self.f.update(z.reshape(-1, 1), R=R, H=H)
        self.f.P = 0.5 * (self.f.P + self.f.P.T)
        self.f.x[2, 0] = wrap_angle_float(float(self.f.x[2, 0]))


def test_pose_step_floats_match_the_numpy_step() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        eta, nu0, nu1 = rng.normal(0.0, 3.0, 3), rng.normal(0.0, 1.0, 3), rng.normal(0.0, 1.0, 3)
        h = rng.uniform(0.001, 0.05)
        np.testing.assert_allclose(pose_step_floats(tuple(eta), tuple(nu0), tuple(nu1), h),
                                   reference_pose_step(eta, nu0, nu1, h), rtol=1e-14, atol=1e-15)
    assert all(np.isnan(pose_step_floats((0.0, 0.0, np.inf), (1.0, 0.0, 0.0), (1.0, 0.0, 0.0), 0.1)[:2]))


def test_kf_matches_filterpy_predict_and_update_on_a_random_run() -> None:
    """The float prediction and Joseph update equal filterpy's to 1e-9 over 2000 random steps,
    the heading crossing +-pi many times."""
    kf = make_kf(psi=3.0)
    ref = ReferenceKF(np.array([1e-5, 1e-5, 1e-6]) / 0.01, 0.05)
    ref.f.x, ref.f.P = kf.x.reshape(3, 1), kf.P
    rng = np.random.default_rng(6)
    for _ in range(2000):
        h = rng.uniform(0.001, 0.05)
        nu0 = np.array([0.5, 0.2, 1.5]) + rng.normal(0.0, 0.3, 3)
        nu1 = nu0 + rng.normal(0.0, 0.05, 3)
        A = rng.normal(0.0, 0.1, (3, 3))
        P_nu = A @ A.T + np.diag([1e-3, 1e-3, 1e-4])
        kf.predict(h, nu0, nu1, P_nu)
        ref.predict(h, nu0, nu1, P_nu)
        kind = K.POSITION if rng.random() < 0.5 else K.HEADING
        if kind is K.POSITION:
            z = ref.f.x[:2, 0] + rng.normal(0.0, 0.01, 2)
        else:
            z = wrap_angle(ref.f.x[2:, 0] + rng.normal(0.0, 0.01, 1))
        R = np.diag(rng.uniform(1e-5, 1e-2, kind.size))
        if rng.random() < 0.7:
            kf.update(kind, z, R)
            ref.update(kind, z, R)
        np.testing.assert_allclose(kf.x, ref.f.x[:, 0], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(kf.P, ref.f.P, rtol=1e-9, atol=1e-15)
        assert -np.pi <= kf.x[2] < np.pi
    assert isinstance(kf.filterpy_filter, KalmanFilter)  # the state lives in filterpy's filter
    np.testing.assert_array_equal(kf.filterpy_filter.x[:, 0], kf.x)


def test_float_gate_distance_matches_the_matrix_form() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 2):
        for _ in range(100):
            A = rng.normal(0.0, 1.0, (n, n))
            S, y = A @ A.T + 0.1 * np.eye(n), rng.normal(0.0, 1.0, n)
            assert squared_distance(tuple(y), tuple(map(tuple, S))) == pytest.approx(
                float(y @ np.linalg.solve(S, y)), rel=1e-12)
    assert squared_distance((1.0, 1.0), ((1.0, 2.0), (2.0, 1.0))) == float("inf")  # not positive definite


def test_filter_arrays_built_on_read_and_assignments_seen():
    """The float hot path stores floats in the filterpy filter; its x and P arrays are built
    when read, and arrays assigned to the filter from outside are what the floats read next."""
    kf = KinematicKF((1e-5, 1e-5, 1e-6), 0.01, 0.05)
    kf.set_state([1.0, 2.0, 0.3], np.diag([0.1, 0.2, 0.3]))
    kf.predict_floats(0.01, (0.5, 0.0, 0.1), (0.5, 0.0, 0.1), ((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)))
    x, P = kf.floats()
    np.testing.assert_array_equal(kf.filterpy_filter.x[:, 0], x)
    np.testing.assert_array_equal(kf.filterpy_filter.P, np.array(P))
    kf.filterpy_filter.x = np.array([[3.0], [4.0], [0.5]])
    kf.filterpy_filter.P = np.eye(3) * 2.0
    assert kf.floats() == ((3.0, 4.0, 0.5), ((2.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 2.0)))


def test_the_service_core_flies_without_importing_filterpy() -> None:
    """filterpy (and SciPy's stats, ~0.5 s of start-up) is imported only when a filter's
    ``filterpy_filter`` is asked for: the service's core is built and fuses and steps without it."""
    import subprocess
    import sys

    script = (
        "import sys\n"
        "from autopilot.service.config import load_service_config\n"
        "from autopilot.service.wiring import build_autopilot\n"
        "from autopilot.estimation import Measurement, MeasurementKind\n"
        "cfg = load_service_config(overrides={'recording.directory': '', 'telemetry.enabled': False})\n"
        "core = build_autopilot(cfg)\n"
        "for k in range(20):\n"
        "    core.add_measurement(Measurement.of(MeasurementKind.POSITION, 0.01 * k, 1.0, 2.0))\n"
        "    core.add_measurement(Measurement.of(MeasurementKind.HEADING, 0.01 * k, 0.1))\n"
        "    core.step(0.01 * k + 0.005, 0.01)\n"
        "assert core.step(0.3, 0.01).estimate is not None, 'the estimator did not start'\n"
        "assert 'filterpy' not in sys.modules, 'filterpy imported by the core'\n"
        "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                         cwd=str(ROOT))
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]
    kf = KinematicKF((1e-5, 1e-5, 1e-6), 0.01, 0.05)
    assert type(kf.filterpy_filter).__mro__[2] is KalmanFilter   # the view, on demand
