"""Benchmarks of the estimator (``uuv-autopilot bench estimation``).

``estimator step``: one predict of both filters over 0.01 s plus one update with one
measurement of each kind (position, heading, DVL body velocity, yaw rate), all through
``StateEstimator.add`` (validation, gating, health checks included). Baseline: the same work on
bare filterpy (a 3-state KalmanFilter and a 3-state ExtendedKalmanFilter with a linear
predict, no gating): what the estimator's model propagation and checks cost on top.

The hot paths of the companion service's control loop, one call each: ``estimate_at`` 0.01 s
ahead of the filter time (once per control cycle), ``add`` of one accepted measurement 0.01 s
after the previous one (predict both filters + gate + update; ~900 a second in SITL at 5x real
time), ``set_input`` (once per cycle). ``paper_uuv`` is the paper's decoupled model, ``bluerov2``
the coupled model the service flies by default.

The step case's truth (the pose in steady motion, the measurement values) is made on floats, so
that its time is the estimator's and the four ``Measurement`` objects a caller builds.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter

from autopilot.estimation import Measurement, MeasurementKind, StateEstimator
from sim.bench import Case

K = MeasurementKind
DT = 0.01
MOVING = np.array([0.3, 0.1, 0.05])  # body FRD velocity (m/s, m/s, rad/s) of the steady-motion cases


def _steady(vehicle: str) -> StateEstimator:
    """An estimator at the NED origin in steady motion at MOVING, its holding wrench applied."""
    from autopilot.vehicle.model import load_vehicle

    model = load_vehicle(vehicle)
    est = StateEstimator(model)
    est.initialize([0.0, 0.0, 0.0], MOVING, t=0.0)
    est.set_input(model.hydrodynamic_force(MOVING), 0.0)
    return est


def _estimator_step() -> Callable[[], object]:
    from autopilot.estimation.kinematic_kf import pose_step_floats
    from autopilot.vehicle.model import wrap_angle_float

    est = _steady("paper_uuv")
    nu = tuple(MOVING.tolist())
    uv, r = MOVING[:2].copy(), MOVING[2:].copy()
    truth: dict[str, Any] = {"k": 0, "eta": (0.0, 0.0, 0.0)}

    def step() -> None:
        truth["k"] += 1
        t = truth["k"] * DT
        eta = pose_step_floats(truth["eta"], nu, nu, DT)
        truth["eta"] = eta
        est.add(Measurement(K.POSITION, t, np.array(eta[:2])))
        est.add(Measurement(K.HEADING, t, np.array((wrap_angle_float(eta[2]),))))
        est.add(Measurement(K.BODY_VELOCITY, t, uv))
        est.add(Measurement(K.YAW_RATE, t, r))

    return step


def _estimate_at() -> Callable[[], object]:
    from autopilot.vehicle.model import load_vehicle

    est = StateEstimator(load_vehicle("paper_uuv"))
    est.initialize([0.0, 0.0, 0.0], [0.3, 0.1, 0.05], t=0.0)
    return lambda: est.estimate_at(0.01)


def _estimate_at_moving(vehicle: str) -> Callable[[], Callable[[], object]]:
    def setup() -> Callable[[], object]:
        est = _steady(vehicle)
        return lambda: est.estimate_at(0.01)
    return setup


def _add_one(vehicle: str, kind: MeasurementKind) -> Callable[[], Callable[[], object]]:
    """One accepted measurement of ``kind`` per call, 0.01 s after the previous one.

    The vehicle is at rest at a known pose (no input), so a constant value stays consistent with
    the filter for ever: every call predicts both filters over 0.01 s, gates and updates.
    """
    value = {K.POSITION: np.array([1.0, 2.0]), K.HEADING: np.array([0.3]),
             K.BODY_VELOCITY: np.zeros(2), K.YAW_RATE: np.zeros(1)}[kind]

    def setup() -> Callable[[], object]:
        from autopilot.vehicle.model import load_vehicle

        est = StateEstimator(load_vehicle(vehicle))
        est.initialize([1.0, 2.0, 0.3], [0.0, 0.0, 0.0], t=0.0)
        clock = {"k": 0}

        def add() -> object:
            clock["k"] += 1
            return est.add(Measurement(kind, clock["k"] * DT, value))
        return add
    return setup


def _set_input() -> Callable[[], object]:
    est = _steady("bluerov2")
    tau = np.array([5.0, 1.0, 0.1])
    # Always the same time: replaces the last entry, so the schedule keeps its steady length (in
    # the service the measurements move the filter time on and prune the older inputs).
    return lambda: est.set_input(tau, DT)


def _bare_filterpy() -> Callable[[], object]:
    kf = KalmanFilter(dim_x=3, dim_z=2)
    ekf = ExtendedKalmanFilter(dim_x=3, dim_z=2)
    kf.Q = np.eye(3) * 1e-5
    ekf.Q = np.eye(3) * 1e-3
    H_pos, H_head = np.eye(3)[:2], np.eye(3)[2:]
    H_dvl, H_rate = np.eye(3)[:2], np.eye(3)[2:]
    R2, R1 = np.eye(2) * 1e-4, np.eye(1) * 1e-5
    z2, z1 = np.zeros((2, 1)), np.zeros((1, 1))

    def step() -> None:
        kf.predict()
        kf.update(z2, R=R2, H=H_pos)
        kf.update(z1, R=R1, H=H_head)
        ekf.predict()
        ekf.update(z2, lambda _x: H_dvl, lambda x: H_dvl @ x, R=R2)
        ekf.update(z1, lambda _x: H_rate, lambda x: H_rate @ x, R=R1)

    return step


CASES: list[Case] = [
    Case("filterpy bare KF+EKF predict+update, 4 measurements", _bare_filterpy, unit="step"),
    Case("estimator step: predict both + 4 measurements", _estimator_step, unit="step",
         baseline="filterpy bare KF+EKF predict+update, 4 measurements"),
    Case("estimate_at (prediction 0.01 s)", _estimate_at, unit="call"),
    Case("estimate_at 0.01 s ahead, bluerov2 moving", _estimate_at_moving("bluerov2"), unit="call"),
    Case("add: one position fix, paper_uuv", _add_one("paper_uuv", K.POSITION), unit="call"),
    Case("add: one heading, paper_uuv", _add_one("paper_uuv", K.HEADING), unit="call"),
    Case("add: one DVL velocity, paper_uuv", _add_one("paper_uuv", K.BODY_VELOCITY), unit="call"),
    Case("add: one position fix, bluerov2", _add_one("bluerov2", K.POSITION), unit="call"),
    Case("add: one DVL velocity, bluerov2", _add_one("bluerov2", K.BODY_VELOCITY), unit="call"),
    Case("add: one yaw rate, bluerov2", _add_one("bluerov2", K.YAW_RATE), unit="call"),
    Case("set_input (bluerov2)", _set_input, unit="call"),
]
