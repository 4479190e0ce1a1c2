"""The estimator's thruster lag (``prediction.thrust_time_constant``, docs/estimator.md): the EKF
drives its model with the wrench the thrusters produce, a first-order lag of the one sent."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from autopilot.estimation import StateEstimator, load_estimator_config
from autopilot.estimation.measurements import Measurement, MeasurementKind
from autopilot.vehicle.model import load_vehicle

MODEL = load_vehicle("bluerov2")
STEP = np.array([20.0, -10.0, 1.0])


def started(lag: float) -> StateEstimator:
    config = dataclasses.replace(load_estimator_config(), thrust_time_constant=lag)
    est = StateEstimator(MODEL, config)
    est.initialize(np.zeros(3), np.zeros(3), 0.0)
    est.set_input(STEP, 0.0)
    return est


def lagged_truth(t_end: float, lag: float, h: float = 1e-3) -> np.ndarray:
    """The body velocity after a wrench step through a first-order lag, finely integrated."""
    nu = np.zeros(3)
    for k in range(round(t_end / h)):
        f = STEP * (1.0 - math.exp(-(k + 0.5) * h / lag))
        nu = MODEL.rk4_step(np.concatenate([np.zeros(3), nu]), f, h)[3:]
    return nu


def test_without_a_lag_the_step_acts_at_once():
    est = started(0.0)
    e = est.estimate_at(0.0)
    assert e.nu_dot is not None
    np.testing.assert_allclose(e.nu_dot, STEP / MODEL.inertia, rtol=1e-12)


def test_with_a_lag_the_acceleration_builds_up_and_the_prediction_follows_the_lagged_plant():
    lag = 0.1
    est = started(lag)
    now = est.estimate_at(0.0).nu_dot
    assert now is not None and np.allclose(now, 0.0)
    later = est.estimate_at(0.3)
    assert later.nu_dot is not None
    acting = STEP * (1.0 - math.exp(-0.3 / lag))
    np.testing.assert_allclose(later.nu_dot, MODEL.acceleration(later.nu, acting), rtol=1e-9)
    np.testing.assert_allclose(later.nu, lagged_truth(0.3, lag), rtol=2e-3, atol=1e-6)
    # the filter itself, predicted to a measurement time, lands on the same state
    est.add(Measurement.of(MeasurementKind.YAW_RATE, 0.3, float(later.nu[2]), variance=(1e6,)))
    np.testing.assert_allclose(est.estimate_at(0.3).nu, later.nu, rtol=1e-6, atol=1e-9)
    # and a prediction never changes the filter
    assert est.time == 0.3


def test_the_shipped_vehicle_file_models_the_t200_lag_and_the_papers_does_not():
    from autopilot.config import config_file

    assert load_estimator_config(config_file("estimator_vehicle.yaml")).thrust_time_constant == 0.1
    assert load_estimator_config().thrust_time_constant == 0.0


def test_an_output_that_cannot_tell_its_wrench_gets_the_unknown_input_variances():
    from autopilot.config import config_file
    from autopilot.service.config import load_service_config
    from autopilot.service.wiring import build_autopilot

    shipped = load_estimator_config(config_file("estimator_vehicle.yaml"))
    assert shipped.unknown_input_process_variance is not None
    guided = build_autopilot(load_service_config(None, {"output.kind": "ardusub-guided"})).estimator
    manual = build_autopilot(load_service_config(None)).estimator
    assert guided is not None and manual is not None
    pose, velocity = shipped.unknown_input_process_variance
    assert guided.config.velocity_process_variance == velocity
    assert guided.config.pose_process_variance == pose
    assert guided.config.thrust_time_constant == 0.0
    assert manual.config == shipped
