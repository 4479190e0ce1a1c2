"""The offline closed loop (sim/runner.py) and the paper's noise (sim/noise.py)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from autopilot.control import build_controller
from autopilot.estimation import StateEstimator
from autopilot.guidance.paths import paper_circle, paper_straight
from autopilot.state import Command
from autopilot.vehicle.model import load_vehicle
from sim.noise import PAPER_NOISE, NoiseModel, make_rng, measured_state, process_noise, sensor_measurements
from sim.runner import RunLog, RunSetup, SimulationError, StackedPath, run_closed_loop, run_many

DT = 0.01


@pytest.fixture(scope="module")
def model():
    return load_vehicle("paper_uuv")


def assert_same_log(a: RunLog, b: RunLog) -> None:
    for field in ("t", "state", "estimate", "reference", "velocity_command", "tau"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert set(a.internals) == set(b.internals)


def test_log_layout_and_noiseless_view_is_the_true_state(model) -> None:
    log = run_closed_loop(model, build_controller("BB+BSMC", model), paper_circle(), 2.0, DT)
    n = 201
    assert log.t.shape == (n,) and log.t[0] == 0.0 and log.t[-1] == pytest.approx(2.0)
    assert log.state.shape == (n, 6) and log.estimate.shape == (n, 6)
    assert log.reference.shape == log.velocity_command.shape == log.tau.shape == (n, 3)
    np.testing.assert_array_equal(log.state[0], np.zeros(6))
    np.testing.assert_array_equal(log.estimate, log.state)
    np.testing.assert_allclose(log.reference[0], [5.0, 7.0, 0.0])
    assert {"S", "L_dyn", "L_kin"} <= set(log.internals)
    assert all(v.shape == (n, 3) for v in log.internals.values())
    assert log.batch_size is None
    with pytest.raises(ValueError):
        log.tau[0, 0] = 1.0   # a log is a read-only record


def test_plant_follows_rk4_with_tau_held_over_the_step(model) -> None:
    log = run_closed_loop(model, build_controller("CB+SAT", model), paper_straight(), 0.5, DT)
    for k in (0, 10, 49):
        # The compiled batched plant (sim.plant.rk4_batch) is VehicleModel.rk4_step, bit for bit.
        np.testing.assert_array_equal(log.state[k + 1], model.rk4_step(log.state[k], log.tau[k], DT))


def test_noisy_plant_is_rk4_plus_the_seeds_process_noise_drawn_after_the_measurement(model) -> None:
    """x_{k+1} = rk4(x_k, tau_k) + w_k, with the seed's stream drawing v_k (measurement) then w_k
    at every step: what measured_state and process_noise draw, in that order."""
    log = run_closed_loop(model, build_controller("BB+BSMC", model), paper_circle(), 0.3, DT,
                          noise=PAPER_NOISE, seed=4)
    rng = make_rng(4)
    for k in range(30):
        z = measured_state(log.state[k], PAPER_NOISE, rng)
        np.testing.assert_array_equal(log.estimate[k], z)   # raw: the controller saw z_k
        w = process_noise(PAPER_NOISE, rng, DT)
        np.testing.assert_array_equal(log.state[k + 1], model.rk4_step(log.state[k], log.tau[k], DT) + w)


def test_measure_is_measured_state_with_the_deviations_given() -> None:
    from autopilot.vehicle.model import wrap_angle
    from sim.noise import measure
    sigma = np.sqrt(PAPER_NOISE.measurement_var)
    for shape in ((6,), (4, 6)):
        state = make_rng(1).normal(size=shape) * [3, 3, 4, 1, 1, 1]
        a, b = measure(state, sigma, make_rng(9)), measured_state(state, PAPER_NOISE, make_rng(9))
        z = state + make_rng(9).standard_normal(shape) * sigma   # the documented formula
        expected = np.concatenate([z[..., :2], wrap_angle(z[..., 2:3]), z[..., 3:]], axis=-1)
        np.testing.assert_array_equal(a, expected)
        np.testing.assert_array_equal(b, expected)


def test_same_seed_same_log_and_a_different_seed_a_different_one(model) -> None:
    def run(seed: int) -> RunLog:
        return run_closed_loop(model, build_controller("BB+BSMC", model), paper_circle(), 1.0, DT,
                               noise=PAPER_NOISE, seed=seed)

    first, again, other = run(7), run(7), run(8)
    assert_same_log(first, again)
    assert not np.array_equal(first.state, other.state)
    assert not np.array_equal(first.tau, other.tau)
    # Noise really reaches the controller: what it saw differs from the true state.
    assert not np.array_equal(first.estimate, first.state)


def test_controller_is_reset_so_reusing_it_repeats_the_run(model) -> None:
    controller = build_controller("BB+SMC", model)
    a = run_closed_loop(model, controller, paper_straight(), 1.0, DT)
    b = run_closed_loop(model, controller, paper_straight(), 1.0, DT)
    assert_same_log(a, b)


def test_batch_of_identical_vehicles_gives_the_single_vehicle_log_n_times(model) -> None:
    single = run_closed_loop(model, build_controller("BB+BSMC", model), paper_circle(), 1.0, DT)
    batch = run_closed_loop(model, build_controller("BB+BSMC", model), paper_circle(), 1.0, DT,
                            initial_state=np.zeros((3, 6)))
    assert batch.batch_size == 3 and batch.state.shape == (101, 3, 6)
    for i in range(3):
        v = batch.vehicle(i)
        np.testing.assert_allclose(v.state, single.state, rtol=0, atol=1e-12)
        np.testing.assert_allclose(v.tau, single.tau, rtol=0, atol=1e-9)


def test_stacked_paths_fly_each_vehicle_on_its_own_path(model) -> None:
    alone = [run_closed_loop(model, build_controller("CB+SMC", model), p, 1.0, DT)
             for p in (paper_straight(), paper_circle())]
    both = run_closed_loop(model, build_controller("CB+SMC", model),
                           StackedPath((paper_straight(), paper_circle())), 1.0, DT, np.zeros((2, 6)))
    for i in range(2):
        np.testing.assert_allclose(both.vehicle(i).state, alone[i].state, rtol=0, atol=1e-12)
        np.testing.assert_allclose(both.vehicle(i).reference, alone[i].reference, rtol=0, atol=0)


def test_run_many_equals_the_runs_made_one_by_one(model) -> None:
    circle = paper_circle()
    setups = [RunSetup(build_controller("BB+BSMC", model), circle),
              RunSetup(build_controller("CB+SAT", model), circle, noise=PAPER_NOISE, seed=3)]
    together = run_many(model, setups, 1.0, DT)
    apart = [run_closed_loop(model, build_controller("BB+BSMC", model), paper_circle(), 1.0, DT),
             run_closed_loop(model, build_controller("CB+SAT", model), paper_circle(), 1.0, DT,
                             noise=PAPER_NOISE, seed=3)]
    for a, b in zip(together, apart, strict=True):
        np.testing.assert_allclose(a.state, b.state, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-9)


@pytest.mark.parametrize("through_estimator", [True, False])
def test_a_batch_over_seeds_gives_each_vehicle_the_log_of_its_seed_alone(model, through_estimator) -> None:
    # One batched core, N estimators (or raw samples) and N noise streams: vehicle i's log is
    # the run its seed gives alone (the study flies its noisy claim runs this way).
    seeds = [4, 0, 7]

    def estimators(n: int) -> list[StateEstimator] | None:
        return [StateEstimator(model) for _ in range(n)] if through_estimator else None

    batch = run_many(model, [RunSetup(build_controller("BB+BSMC", model), paper_circle(),
                                      np.zeros((len(seeds), 6)), estimators(len(seeds)),
                                      PAPER_NOISE, seeds)], 1.5, DT)[0]
    assert batch.batch_size == len(seeds)
    for i, seed in enumerate(seeds):
        alone = run_many(model, [RunSetup(build_controller("BB+BSMC", model), paper_circle(),
                                          np.zeros((1, 6)), estimators(1), PAPER_NOISE, seed)], 1.5, DT)[0]
        one = batch.vehicle(i)
        np.testing.assert_allclose(one.state, alone.state[:, 0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(one.estimate, alone.estimate[:, 0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(one.tau, alone.tau[:, 0], rtol=0, atol=1e-9)


def test_a_stacked_estimator_stacks_estimates_and_refuses_a_measurement_without_a_vehicle(model) -> None:
    from sim.runner import StackedEstimator

    members = [StateEstimator(model), StateEstimator(model)]
    for i, est in enumerate(members):
        est.initialize([float(i), 0.0, 0.1 * i], [0.2, 0.0, 0.0], t=0.0)
    stacked = StackedEstimator(members)
    assert stacked.valid
    estimate = stacked.estimate_at(0.01)
    assert estimate.eta.shape == estimate.nu.shape == (2, 3)
    np.testing.assert_array_equal(estimate.eta[1], members[1].estimate_at(0.01).eta)
    assert stacked.set_input(np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]]), 0.0)
    with pytest.raises(TypeError, match="per vehicle"):
        stacked.add(object())
    stacked.reset()
    assert not stacked.valid


def test_estimator_run_gives_the_controller_a_filtered_state(model, caplog) -> None:
    caplog.set_level(logging.WARNING)
    estimator = StateEstimator(model)
    log = run_closed_loop(model, build_controller("BB+BSMC", model), paper_circle(), 3.0, DT,
                          estimator=estimator, noise=PAPER_NOISE, seed=0)
    raw = run_closed_loop(model, build_controller("BB+BSMC", model), paper_circle(), 3.0, DT,
                          noise=PAPER_NOISE, seed=0)
    est_err = np.abs(log.estimate[100:, 3:5] - log.state[100:, 3:5]).mean()
    raw_err = np.abs(raw.estimate[100:, 3:5] - raw.state[100:, 3:5]).mean()
    assert np.all(np.isfinite(log.estimate))
    assert est_err < 0.7 * raw_err   # measured ~0.5: the process noise is large (per step)
    assert estimator.status.accepted > 0


def test_bad_arguments_are_refused_clearly(model) -> None:
    ctl = build_controller("BB+BSMC", model)
    with pytest.raises(ValueError, match="dt"):
        run_closed_loop(model, ctl, paper_circle(), 1.0, 0.0)
    with pytest.raises(ValueError, match="initial_state"):
        run_closed_loop(model, ctl, paper_circle(), 1.0, DT, initial_state=np.zeros(5))
    with pytest.raises(ValueError, match="initial_state"):
        run_closed_loop(model, ctl, paper_circle(), 1.0, DT, initial_state=np.full(6, np.nan))
    with pytest.raises(ValueError, match="noise"):
        run_closed_loop(model, ctl, paper_circle(), 1.0, DT, estimator=StateEstimator(model))
    with pytest.raises(ValueError, match="one estimator per vehicle"):
        run_closed_loop(model, ctl, paper_circle(), 1.0, DT, np.zeros((2, 6)),
                        estimator=[StateEstimator(model)], noise=PAPER_NOISE)
    with pytest.raises(ValueError, match="seed: one, or one per vehicle"):
        run_many(model, [RunSetup(ctl, paper_circle(), np.zeros((3, 6)), noise=PAPER_NOISE, seed=[1, 2])],
                 1.0, DT)


class _NaNController:
    """A broken law (unit-test stand-in): returns a NaN wrench from the third step on."""

    def __init__(self) -> None:
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def step(self, estimate, reference, dt, achieved_tau=None) -> Command:
        self.calls += 1
        tau = np.full(3, np.nan) if self.calls >= 3 else np.zeros(3)
        return Command(np.zeros(3), tau, {})


def test_a_non_finite_command_stops_the_run_with_the_step_named(model) -> None:
    with pytest.raises(SimulationError, match=r"step 2 \(t = 0.020 s\)"):
        run_closed_loop(model, _NaNController(), paper_circle(), 1.0, DT)


def test_noise_variances_are_the_papers_and_measurements_ten_times_larger() -> None:
    np.testing.assert_allclose(PAPER_NOISE.process_var, [1e-5, 1e-5, 1e-6, 1e-3, 1e-3, 1e-4])
    np.testing.assert_allclose(PAPER_NOISE.measurement_var, 10 * PAPER_NOISE.process_var)
    rng = make_rng(0)
    w = process_noise(PAPER_NOISE, rng, DT, (20000,))
    np.testing.assert_allclose(w.var(axis=0), PAPER_NOISE.process_var, rtol=0.05)
    # At twice the paper's period the per-step variance doubles (random walk).
    w2 = process_noise(PAPER_NOISE, rng, 2 * DT, (20000,))
    np.testing.assert_allclose(w2.var(axis=0), 2 * PAPER_NOISE.process_var, rtol=0.05)
    state = np.tile([1.0, 2.0, 0.3, 0.5, -0.2, 0.1], (20000, 1))
    z = measured_state(state, PAPER_NOISE, rng)
    np.testing.assert_allclose((z - state).var(axis=0), PAPER_NOISE.measurement_var, rtol=0.05)


def test_measured_heading_is_wrapped_and_split_into_the_four_sensors() -> None:
    z = measured_state(np.array([0.0, 0.0, 3.14159, 0.0, 0.0, 0.0]), NoiseModel(measurement_factor=1e6),
                       make_rng(2))
    assert -np.pi <= z[2] < np.pi
    ms = sensor_measurements(z, 1.5, PAPER_NOISE)
    assert [m.kind.value for m in ms] == ["position", "heading", "body_velocity", "yaw_rate"]
    assert all(m.t == 1.5 for m in ms)
    np.testing.assert_array_equal(np.concatenate([m.value for m in ms]), z)
    np.testing.assert_allclose(np.concatenate([m.variance for m in ms]), PAPER_NOISE.measurement_var)


def test_bad_noise_values_are_refused() -> None:
    with pytest.raises(ValueError):
        NoiseModel(process_velocity_var=(1e-3, -1.0, 1e-4))
    with pytest.raises(ValueError):
        NoiseModel(period=0.0)


class _WithoutBlock:
    """A law's commands without their block (``Command.block`` None): the runner logs the
    internals one by one."""

    def __init__(self, law):
        self.law = law
        self.name = law.name

    def reset(self):
        self.law.reset()

    def step(self, estimate, reference, dt, achieved_tau=None):
        cmd = self.law.step(estimate, reference, dt, achieved_tau=achieved_tau)
        return Command(cmd.velocity, cmd.tau, dict(cmd.internals.items()))


def test_the_block_log_equals_the_internals_logged_one_by_one(model):
    path = StackedPath((paper_straight(), paper_circle()))
    with_block = run_closed_loop(model, build_controller("BB+BSMC", model), path, 2.0, DT, np.zeros((2, 6)))
    one_by_one = run_closed_loop(model, _WithoutBlock(build_controller("BB+BSMC", model)), path, 2.0, DT,
                                 np.zeros((2, 6)))
    assert_same_log(with_block, one_by_one)
    assert list(with_block.internals) == list(one_by_one.internals)
    for key, value in one_by_one.internals.items():
        np.testing.assert_array_equal(with_block.internals[key], value, err_msg=key)
        assert not with_block.internals[key].flags.writeable
