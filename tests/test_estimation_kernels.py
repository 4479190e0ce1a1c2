"""The estimator's compiled kernels (autopilot/estimation/kernels.py, the model's in
autopilot/vehicle/kernels.py) give the same numbers as their plain-Python functions
(``autopilot.jit.plain``), and the estimator's hot path never compiles one."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from autopilot import jit
from autopilot.estimation import kernels
from autopilot.vehicle import kernels as vk
from autopilot.vehicle.model import load_vehicle

VEHICLES = ["paper_uuv", "bluerov2", "bluerov2_heavy"]


def same(a: Any, b: Any) -> None:
    """Equal results, bit for bit (nan equal to nan), for floats, tuples and arrays."""
    np.testing.assert_array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float))


def both(kernel: Callable[..., Any], *args: Any) -> None:
    """Run the compiled kernel and its plain function on copies of ``args``; the returned values
    and every array argument afterwards are the same."""
    compiled_args = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    plain_args = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    got = kernel(*compiled_args)
    want = jit.plain(kernel)(*plain_args)
    if got is not None or want is not None:
        same(got, want)
    for a, b in zip(compiled_args, plain_args, strict=True):
        if isinstance(a, np.ndarray):
            same(a, b)


def random_block(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """A filter block: a state and a symmetric positive definite covariance."""
    A = rng.normal(0.0, scale, (3, 3))
    return np.concatenate([rng.normal(0.0, 2.0, 3), (A @ A.T + 1e-3 * np.eye(3)).ravel()])


def random_state(rng: np.random.Generator) -> np.ndarray:
    S = np.empty(kernels.STATE_SIZE)
    S[kernels.KIN:kernels.KIN + 12] = random_block(rng, 0.1)
    S[kernels.DYN:kernels.DYN + 12] = random_block(rng, 0.3)
    S[kernels.THRUST:kernels.THRUST + 3] = rng.normal(0.0, 20.0, 3)
    return S


def config(vehicle: str, lag: float, rng: np.random.Generator) -> np.ndarray:
    C = np.concatenate([vk.model_params(load_vehicle(vehicle)), rng.uniform(1e-4, 1e-1, 6),
                        [0.05, lag, 0.05], [1.0, 1.0, 0.25], [1e-4, 1e-4, 1e-5]])
    assert C.shape == (kernels.N_CONFIG,)
    return C


def schedule(rng: np.random.Generator, rows: int) -> np.ndarray:
    sched = np.zeros((rows + 4, kernels.SCHEDULE_COLUMNS))
    sched[0, 0] = -math.inf
    sched[1:rows, 0] = np.sort(rng.uniform(0.0, 0.2, rows - 1))
    sched[:rows, 1:] = rng.normal(0.0, 20.0, (rows, 3))
    return sched


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_model_kernels_compiled_equal_plain(vehicle: str) -> None:
    params = vk.model_params(load_vehicle(vehicle))
    rng = np.random.default_rng(11)
    for _ in range(200):
        nu, tau, h = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 20.0, 3), float(rng.uniform(0.001, 0.05))
        both(vk.wrap_angle, float(rng.normal(0.0, 10.0)))
        both(vk.damping_slopes, params, *nu)
        both(vk.jacobian, params, *nu)
        both(vk.rk4_points, params, *nu, *tau, h)
        both(vk.rk4, params, *nu, *tau, h)
        both(vk.rk4_with_transition, params, *nu, *tau, h)
    for a in (math.pi, -math.pi, 3 * math.pi, math.inf, math.nan, 0.0, -0.0):
        both(vk.wrap_angle, a)


def test_filter_kernels_compiled_equal_plain() -> None:
    rng = np.random.default_rng(12)
    params = vk.model_params(load_vehicle("bluerov2"))
    for _ in range(300):
        S = random_state(rng)
        h = float(rng.uniform(0.001, 0.05))
        both(kernels.finite3, *rng.normal(0.0, 1.0, 3))
        both(kernels.healthy, S, kernels.KIN)
        both(kernels.healthy, -S, kernels.DYN)
        both(kernels.ekf_predict, S, kernels.DYN, params, 0.1, 0.1, 0.01, h, *rng.normal(0.0, 20.0, 3))
        both(kernels.pose_step, *S[:3], *rng.normal(0.0, 1.0, 6), h)
        both(kernels.kf_predict, S, kernels.KIN, S, kernels.DYN + 3, 1e-3, 1e-3, 1e-4, 0.05, h,
             *rng.normal(0.0, 1.0, 6))
        for o, wrap in ((kernels.KIN, True), (kernels.DYN, False)):
            z, r = rng.normal(0.0, 2.0, 2), rng.uniform(1e-4, 1e-1, 2)
            i = int(rng.integers(3))
            for args in ((o, 0, 1, 2, z[0], z[1], r[0], 0.0, 0.0, r[1], wrap),
                         (o, i, -1, 1, z[0], 0.0, r[0], 0.0, 0.0, 0.0, wrap)):
                both(kernels.innovation, S, *args)
                y = kernels.innovation(S, *args)
                both(kernels.squared_distance, args[3], *y)
                both(kernels.joseph_update, S, *args[:4], *y, *args[6:])
                both(kernels.reinitialise, S, *args)
        both(kernels.both_healthy, S)


@pytest.mark.parametrize("vehicle", ["paper_uuv", "bluerov2"])
@pytest.mark.parametrize("lag", [0.0, 0.1])
def test_estimator_kernels_compiled_equal_plain(vehicle: str, lag: float) -> None:
    rng = np.random.default_rng(13)
    C = config(vehicle, lag, rng)
    for k in range(100):
        S = random_state(rng)
        if k % 10 == 0:
            S[kernels.DYN + 3] = -1.0  # a broken covariance: the reset paths
        if k % 17 == 0:
            S[kernels.KIN + 3] = math.nan
        if k % 23 == 0:
            S[kernels.KIN] = math.inf
        rows = int(rng.integers(1, 5))
        sched = schedule(rng, rows)
        t0 = float(rng.uniform(0.0, 0.1))
        t1 = t0 + float(rng.choice([0.0, 0.004, 0.01, 0.07, 0.3]))
        both(kernels.kin_health, S, C)
        both(kernels.dyn_health, S, C)
        both(kernels.health, S, C, kernels.KIN)
        both(kernels.input_index, sched, rows, t0)
        both(kernels.input_at, sched, rows, t1)
        both(kernels.prune, sched, rows, t0)
        both(kernels.schedule_set, sched, rows, t0, 1.0, 2.0, 3.0, 0.05)
        both(kernels.schedule_set, sched, sched.shape[0], 1.0, 1.0, 2.0, 3.0, 5.0)  # full: -1
        both(kernels.advance, S, C, sched, rows, t0, t1, True)
        both(kernels.advance, S, C, sched, rows, t0, t1, False)
        both(kernels.predict, S, C, sched, rows, t0, t1)
        z = rng.normal(0.0, 1.0, 2)
        both(kernels.fuse, S, C, sched, rows, t0, t1, kernels.KIN, 0, 1, 2, z[0], z[1], 1e-4, 1e-4,
             18.42, True)
        both(kernels.fuse, S, C, sched, rows, t0, t1, kernels.DYN, 2, -1, 1, z[0], 0.0, 1e-3, 0.0,
             15.13, False)
        both(kernels.estimate, np.concatenate([S, S]), C, sched, rows, t0, t1, np.empty(9))


_HOT_PATH = """
import numpy as np
from autopilot.estimation import Measurement, MeasurementKind as K, StateEstimator, kernels
from autopilot.vehicle import kernels as vk
from autopilot.vehicle.model import load_vehicle

dispatchers = [getattr(m, name) for m in (kernels, vk) for name in dir(m)
               if hasattr(getattr(m, name), "signatures")]
est = StateEstimator(load_vehicle("bluerov2"))
before = {d.__name__: len(d.signatures) for d in dispatchers}
est.set_input(np.array([1.0, 2.0, 3.0]), 0)
est.add(Measurement.of(K.POSITION, 0.0, 1.0, 2.0))
est.add(Measurement.of(K.HEADING, 0.01, 0.3))
for k in range(2, 200):
    t = 0.01 * k
    est.set_input([1, 2, 3], t + 0.005)
    est.add(Measurement.of(K.POSITION, t, 1.0 + 5.0 * (k > 40), 2.0, variance=(1e-4, 1e-4)))
    est.add(Measurement.of(K.HEADING, t, 0.3))
    est.add(Measurement.of(K.BODY_VELOCITY, t, 0.0, 0.0))
    est.add(Measurement.of(K.YAW_RATE, t, 0.0))
    est.estimate_at(t + 0.01)
_ = est.valid, est.status, est.input_schedule, est.input_at(0.3)
after = {d.__name__: len(d.signatures) for d in dispatchers}
print(sorted(name for name in after if after[name] != before[name]))
print(est.status.counts["position"])
"""


@pytest.mark.skipif(not jit.ENABLED, reason="numba absent or disabled: nothing is compiled")
def test_the_hot_path_compiles_nothing() -> None:
    """Every kernel the estimator calls was compiled (or loaded from the cache) at import, with
    the argument types the estimator passes: a control cycle never compiles. (A fresh
    interpreter: this process has called the kernels with the tests' own arguments.)"""
    out = subprocess.run([sys.executable, "-c", _HOT_PATH], capture_output=True, text=True,
                         check=True, timeout=300).stdout.splitlines()
    assert out[0] == "[]"
    assert "reinitialised" in out[1]  # the rare paths ran too
