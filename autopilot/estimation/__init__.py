"""State estimation (paper §4.3): KF on the kinematics (pose, NED), EKF on the dynamics (body FRD
velocity), innovation gating, and the asynchronous multi-rate ``StateEstimator`` the controller uses.

The names below are imported on first use (PEP 562): a process that needs only the measurement
types (the SITL, ``sim.noise``) does not import the filters. No process imports filterpy (and
SciPy's stats, about 0.5 s) until it asks a filter for its ``filterpy_filter``
(``float_kalman.py``): the service never does.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from autopilot.estimation.dynamic_ekf import DynamicEKF
    from autopilot.estimation.estimator import (
        EstimatorConfig,
        EstimatorNotInitialisedError,
        EstimatorStatus,
        Outcome,
        StateEstimator,
        estimator_config_from_mapping,
        load_estimator_config,
    )
    from autopilot.estimation.kinematic_kf import KinematicKF
    from autopilot.estimation.measurements import Measurement, MeasurementKind

_HOMES = {
    "DynamicEKF": "dynamic_ekf",
    "EstimatorConfig": "estimator",
    "EstimatorNotInitialisedError": "estimator",
    "EstimatorStatus": "estimator",
    "Outcome": "estimator",
    "StateEstimator": "estimator",
    "estimator_config_from_mapping": "estimator",
    "load_estimator_config": "estimator",
    "KinematicKF": "kinematic_kf",
    "Measurement": "measurements",
    "MeasurementKind": "measurements",
}

__all__ = [
    "DynamicEKF",
    "EstimatorConfig",
    "EstimatorNotInitialisedError",
    "EstimatorStatus",
    "KinematicKF",
    "Measurement",
    "MeasurementKind",
    "Outcome",
    "StateEstimator",
    "estimator_config_from_mapping",
    "load_estimator_config",
]


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value
    return value
