"""The control law's compiled kernels (autopilot/control/law_kernels.py): the compiled code and
its plain-Python source give the same numbers, the kernels check and shape what they are given,
and the wrappers hand out views that nothing later modifies."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from autopilot.control import build_controller, controller_names
from autopilot.control import law_kernels as lk
from autopilot.jit import ENABLED
from autopilot.state import Estimate, NonFiniteInputError, Reference
from autopilot.vehicle.model import VehicleModel, load_vehicle

DT = 0.01
ROOT = Path(__file__).resolve().parents[1]
OPTIONS = [  # (vc_dot_source, accel_source, anti_windup)
    ("analytic", "estimate", "conditional"), ("filtered", "model", "off"),
    ("analytic", "filtered", "conditional"), ("filtered", "estimate", "off"),
]


def _gains(vc_dot_source: str, accel_source: str, anti_windup: str) -> dict[str, object]:
    return {"kinematic": {"vc_dot_source": vc_dot_source},
            "dynamic": {"accel_source": accel_source, "anti_windup": {"mode": anti_windup}}}


def _run(name: str, options: tuple[str, str, str], vehicle: str, n: int | None,
         steps: int = 40) -> list[np.ndarray]:
    """A controller flown on random inputs (seeded), through engage, a reset, the estimator's
    acceleration now and then and allocator shortfalls: every output of every step, flattened."""
    rng = np.random.default_rng(3)
    law = build_controller(name, load_vehicle(vehicle), _gains(*options))
    shape = (3,) if n is None else (n, 3)
    achieved = None
    out: list[np.ndarray] = []
    for k in range(steps):
        if k == 25:
            law.reset()
            achieved = None
        eta = rng.normal(scale=[3.0, 3.0, 2.0], size=shape)
        nu = rng.normal(scale=0.3, size=shape)
        nu_dot = rng.normal(size=shape) if k % 3 else None
        ref = Reference(rng.normal(size=shape), rng.normal(size=shape), rng.normal(size=shape))
        cmd = law.step(Estimate(eta, nu, nu_dot), ref, DT, achieved_tau=achieved)
        out += [cmd.velocity.ravel(), cmd.tau.ravel()]
        out += [v.ravel() for _, v in sorted(cmd.internals.items())]
        achieved = cmd.tau * np.where(rng.random(shape) < 0.3, 0.5, 1.0) if k % 2 else None
    return out


def _all_runs() -> dict[str, list[list[float]]]:
    runs = {}
    for name in controller_names():
        for options in OPTIONS:
            for vehicle in ("paper_uuv", "bluerov2"):
                for n in (None, 4):
                    key = f"{name}/{'-'.join(options)}/{vehicle}/{n}"
                    runs[key] = [a.tolist() for a in _run(name, options, vehicle, n)]
    return runs


def test_compiled_kernels_equal_their_plain_python_source():
    """Every combination and option, one vehicle and a batch, the coupled model and not: the
    numba-compiled kernels and the same source run as plain Python (UUV_AUTOPILOT_JIT=0, in a
    fresh process) give the same numbers to the last bit."""
    if not ENABLED:
        pytest.skip("numba is not available: the kernels run as plain Python already")
    script = ("import json, sys; sys.path.insert(0, 'tests'); import test_law_kernels as t; "
              "json.dump(t._all_runs(), sys.stdout)")
    env = {**os.environ, "UUV_AUTOPILOT_JIT": "0"}
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, check=True,
                          capture_output=True, text=True, timeout=600)
    reference = json.loads(done.stdout)
    compiled = _all_runs()
    assert reference.keys() == compiled.keys()
    for key, runs in compiled.items():
        for got, want in zip(runs, reference[key], strict=True):
            np.testing.assert_array_equal(np.array(got), np.array(want), err_msg=key)


def _kernel_args(n: int, rng: np.random.Generator) -> list[Any]:
    law = build_controller("BB+BSMC", load_vehicle("paper_uuv"))
    vectors = [rng.normal(size=3 * n) for _ in range(8)]
    return [law.kinematic._kp, law.dynamic._dp, *vectors, lk.F_STARTED | lk.F_NU_DOT | lk.F_ACHIEVED,
            DT, 1.0, rng.normal(size=(lk.N_KIN_STATE * n, 3)),
            rng.normal(size=(lk.N_DYN_STATE * n, 3)), np.full((lk.ROWS * n, 3), 7.0)]


@pytest.mark.parametrize("where", [2, 3, 4, 5, 6, 7, 8])
def test_a_non_finite_input_returns_a_status_and_writes_nothing(where):
    args = _kernel_args(5, np.random.default_rng(1))
    inputs = [a.copy() for a in args[2:10]]
    args[where] = args[where].copy()
    args[where][7] = math.inf if where % 2 else math.nan
    assert lk.hybrid_step(*args) == 1
    np.testing.assert_array_equal(args[-1], 7.0)
    args[where] = inputs[where - 2]
    assert lk.hybrid_step(*args) == 0
    assert not np.any(args[-1][: lk.N_OUT * 5] == 7.0)


def test_the_kernels_never_write_their_inputs():
    args = _kernel_args(6, np.random.default_rng(2))
    before = [np.array(a, copy=True) for a in args[:-1] if isinstance(a, np.ndarray)]
    lk.hybrid_step(*args)
    after = [a for a in args[:-1] if isinstance(a, np.ndarray)]
    for x, y in zip(before, after, strict=True):
        np.testing.assert_array_equal(x, y)


def test_leading_axes_and_shared_rows_are_n_vehicles():
    """Shape (2, 4, 3) is 8 vehicles; a reference of one row serves them all; the internals keep
    the leading axes."""
    rng = np.random.default_rng(4)
    model = load_vehicle("paper_uuv")
    eta, nu = rng.normal(size=(2, 4, 3)), rng.normal(scale=0.3, size=(2, 4, 3))
    ref = Reference(rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
    batch = build_controller("BB+BSMC", model)
    singles = [build_controller("BB+BSMC", model) for _ in range(8)]
    for _ in range(5):
        cmd = batch.step(Estimate(eta, nu), ref, DT)
        assert cmd.tau.shape == (2, 4, 3) and cmd.internals["L_dyn"].shape == (2, 4, 3)
        for j, law in enumerate(singles):
            one = law.step(Estimate(eta.reshape(8, 3)[j], nu.reshape(8, 3)[j]), ref, DT)
            np.testing.assert_array_equal(cmd.tau.reshape(8, 3)[j], one.tau)
            for key, value in one.internals.items():
                np.testing.assert_array_equal(cmd.internals[key].reshape(8, 3)[j], value)
        eta, nu = eta + 0.01, nu * 0.99


def test_read_only_non_contiguous_and_integer_inputs_are_copied_not_compiled():
    model = load_vehicle("paper_uuv")
    a, b = build_controller("CB+SAT", model), build_controller("CB+SAT", model)
    wide = np.array([0.5, 9.0, 0.2, 9.0, 0.1, 9.0])
    eta = wide[::2]                       # not contiguous
    nu = np.array([0.1, 0.0, 0.02])
    nu.setflags(write=False)              # read-only
    ref = Reference(np.array([1, 2, 0]), np.zeros(3), np.zeros(3))  # integers
    for _ in range(3):
        x = a.step(Estimate(eta, nu), ref, DT)
        y = b.step(Estimate(eta.copy(), nu.copy()), Reference(ref.eta.astype(float), ref.eta_dot,
                                                              ref.eta_ddot), DT)
        np.testing.assert_array_equal(x.tau, y.tau)
    batch = build_controller("CB+SAT", model)
    many = np.tile(wide, (3, 1))[:, ::2]  # a non-contiguous (3, 3)
    cmd = batch.step(Estimate(many, np.tile(nu, (3, 1))), ref, DT)
    assert cmd.tau.shape == (3, 3)


class _StandIn:
    """A model that is not a VehicleModel: only inertia and hydrodynamic_force (the paper's)."""

    def __init__(self, model: VehicleModel) -> None:
        self.inertia = model.inertia
        self._model = model
        self.calls = 0

    def hydrodynamic_force(self, nu: np.ndarray) -> np.ndarray:
        self.calls += 1
        force: np.ndarray = self._model.hydrodynamic_force(nu)
        return force


@pytest.mark.parametrize("n", [None, 3])
def test_a_stand_in_model_gives_its_own_hydrodynamic_force_to_the_same_kernel(n):
    model = load_vehicle("bluerov2")
    stand_in = _StandIn(model)
    a = build_controller("BB+BSMC", model)
    b = build_controller("BB+BSMC", stand_in)  # type: ignore[arg-type]
    rng = np.random.default_rng(6)
    shape = (3,) if n is None else (n, 3)
    for _ in range(10):
        est = Estimate(rng.normal(size=shape), rng.normal(scale=0.5, size=shape))
        ref = Reference(rng.normal(size=shape), rng.normal(size=shape), rng.normal(size=shape))
        x, y = a.step(est, ref, DT), b.step(est, ref, DT)
        np.testing.assert_array_equal(x.tau, y.tau)
        for key, value in x.internals.items():
            np.testing.assert_array_equal(value, y.internals[key], err_msg=key)
    assert stand_in.calls == 10
    bad = Estimate(np.zeros(shape), np.full(shape, math.nan))
    with pytest.raises(NonFiniteInputError, match=r"estimate\.nu"):
        b.step(bad, ref, DT)


def test_internals_are_views_of_the_steps_own_block_and_never_of_the_state():
    law = build_controller("BB+BSMC", load_vehicle("paper_uuv"))
    est, ref = Estimate(np.array([0.5, 0.2, 0.1]), np.array([0.1, 0.05, 0.02])), Reference(
        np.zeros(3), np.array([0.5, 0.0, 0.1]), np.zeros(3))
    first = law.step(est, ref, DT)
    kept = {key: value.copy() for key, value in first.internals.items()}
    second = law.step(est, ref, DT)
    for key, value in first.internals.items():  # a later step never writes an earlier output
        np.testing.assert_array_equal(value, kept[key])
        assert not np.shares_memory(value, second.internals[key])
        assert not np.shares_memory(value, law.kinematic._state)
        assert not np.shares_memory(value, law.dynamic._state)
