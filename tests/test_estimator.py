"""The StateEstimator as the controller uses it: consistency on simulated data, faults, time, config.

Simulated data: the paper's UUV stepped with ``model.rk4_step`` at 0.01 s under a varying wrench,
with the configured process noise added to the state each step (the noise the filters assume)
and measurements with the configured measurement noise, seeded.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass, field

import numpy as np
import pytest
from reference_models import velocity_rk4
from scipy.stats import chi2

from autopilot.config import ConfigError
from autopilot.estimation import (
    EstimatorConfig,
    EstimatorNotInitialisedError,
    Measurement,
    MeasurementKind,
    Outcome,
    StateEstimator,
    estimator_config_from_mapping,
    load_estimator_config,
)
from autopilot.vehicle.model import load_vehicle, rotation, wrap_angle

K = MeasurementKind
DT = 0.01


def wrench(t: float) -> np.ndarray:
    """A persistently varying body wrench (N, N, N m): the vehicle keeps moving and turning."""
    return np.array([20.0 + 10.0 * np.sin(0.1 * t), 8.0 * np.cos(0.07 * t), 0.5 * np.sin(0.13 * t)])


@dataclass
class Run:
    pose_nees: list[float] = field(default_factory=list)
    velocity_nees: list[float] = field(default_factory=list)
    errors: dict[MeasurementKind, list[np.ndarray]] = field(default_factory=dict)
    raw_errors: dict[MeasurementKind, list[np.ndarray]] = field(default_factory=dict)
    estimator: StateEstimator | None = None


def simulate(duration: float, periods: dict[MeasurementKind, int], seed: int,
             config: EstimatorConfig, nees_every: int = 50, warmup: float = 10.0) -> Run:
    """Truth + estimator; ``periods[kind]`` = steps between measurements of that kind (offset per kind).

    Records NEES of both filters every ``nees_every`` steps after ``warmup`` s, and for every
    fused measurement the posterior error of the measured components next to the raw error.
    """
    model = load_vehicle("paper_uuv")
    est = StateEstimator(model, config)
    rng = np.random.default_rng(seed)
    n = round(duration / DT)
    q_std = np.sqrt(np.concatenate([config.pose_process_variance, config.velocity_process_variance]))
    process_noise = rng.normal(0.0, 1.0, (n, 6)) * q_std
    offsets = {K.POSITION: 0, K.HEADING: 3, K.BODY_VELOCITY: 7, K.YAW_RATE: 1}
    measured = {K.POSITION: slice(0, 2), K.HEADING: slice(2, 3), K.BODY_VELOCITY: slice(3, 5),
                K.YAW_RATE: slice(5, 6)}
    run = Run(estimator=est)
    state = np.zeros(6)
    for k in range(n):
        t = k * DT
        for kind, period in periods.items():
            if k % period != offsets[kind] % period:
                continue
            truth = state[measured[kind]]
            z = truth + rng.normal(0.0, np.sqrt(config.measurement_variance(kind)))
            if kind is K.HEADING:
                z = wrap_angle(z)
            outcome = est.add(Measurement(kind, t, z))
            if outcome is Outcome.ACCEPTED and t >= warmup:
                estimate = np.concatenate([est.estimate_at(t).eta, est.estimate_at(t).nu])
                err, raw = estimate[measured[kind]] - truth, z - truth
                if kind is K.HEADING:
                    err, raw = wrap_angle(err), wrap_angle(raw)
                run.errors.setdefault(kind, []).append(err)
                run.raw_errors.setdefault(kind, []).append(raw)
        if est.valid and t >= warmup and k % nees_every == 1 and est.time == t:
            e = est.estimate_at(t)
            de = state[:3] - e.eta
            de[2] = wrap_angle(de[2])
            dv = state[3:] - e.nu
            run.pose_nees.append(float(de @ np.linalg.solve(est.pose_covariance, de)))
            run.velocity_nees.append(float(dv @ np.linalg.solve(est.velocity_covariance, dv)))
        tau = wrench(t)
        est.set_input(tau, t)
        state = model.rk4_step(state, tau, DT) + process_noise[k]
    return run


def nees_band(samples: int, dim: int = 3) -> tuple[float, float]:
    """Two-sided 95% band of the average NEES of ``samples`` independent samples of dimension dim."""
    lo, hi = chi2.ppf([0.025, 0.975], dim * samples) / samples
    return float(lo), float(hi)


@pytest.fixture(scope="module")
def multirate_run() -> Run:
    """Paper noise; position 5 Hz, heading 10 Hz, DVL 5 Hz, yaw rate 50 Hz; 130 s."""
    periods = {K.POSITION: 20, K.HEADING: 10, K.BODY_VELOCITY: 20, K.YAW_RATE: 2}
    return simulate(130.0, periods, seed=11, config=EstimatorConfig())


def test_kinematic_kf_is_consistent_on_multirate_data(multirate_run: Run) -> None:
    # NEES sampled every 0.5 s (longer than the error's correlation time) over 120 s.
    nees = multirate_run.pose_nees
    lo, hi = nees_band(len(nees))
    assert len(nees) >= 200
    assert lo < np.mean(nees) < hi, (np.mean(nees), lo, hi)


def test_dynamic_ekf_is_consistent_on_multirate_data(multirate_run: Run) -> None:
    nees = multirate_run.velocity_nees
    lo, hi = nees_band(len(nees))
    assert len(nees) >= 200
    assert lo < np.mean(nees) < hi, (np.mean(nees), lo, hi)


def test_multirate_run_fuses_everything_and_stays_valid(multirate_run: Run) -> None:
    est = multirate_run.estimator
    assert est is not None and est.valid
    status = est.status
    assert status.total_resets == 0
    # The gate (p = 0.9999) almost never rejects a consistent measurement.
    assert status.gated <= 0.002 * status.accepted
    assert status.count(K.YAW_RATE, Outcome.ACCEPTED) > 6000
    assert status.last_update_t == pytest.approx(129.99)


def test_estimate_rmse_clearly_below_raw_measurement_at_the_papers_rate() -> None:
    """With the paper's noise added per 0.01 s, sampling at 0.01 s (the paper's) lets the filters
    halve the error; at 5 Hz fixes the noise accumulated between fixes exceeds the measurement's
    and no filter can do much better than the raw value (see the report)."""
    periods = dict.fromkeys(K, 1)
    run = simulate(25.0, periods, seed=5, config=EstimatorConfig(), warmup=5.0)
    for kind in K:
        rmse = np.sqrt(np.mean(np.square(run.errors[kind]), axis=0))
        raw = np.sqrt(np.mean(np.square(run.raw_errors[kind]), axis=0))
        assert np.all(rmse < 0.7 * raw), (kind, rmse, raw)


# ---- gating ----------------------------------------------------------------------------------


def at_rest(config: EstimatorConfig | None = None) -> StateEstimator:
    """An estimator started at a known pose, the vehicle at rest, no input."""
    est = StateEstimator(load_vehicle("paper_uuv"), config or EstimatorConfig())
    est.initialize([1.0, 2.0, 0.3], [0.0, 0.0, 0.0], t=0.0)
    return est


def feed_clean(est: StateEstimator, t0: float, steps: int, pose: tuple[float, float, float],
               dt: float = 0.1) -> float:
    """Exact fixes of a vehicle at rest at ``pose`` (the fixes are at rest at [1, 2, 0.3] unless moved)."""
    t = t0
    for _ in range(steps):
        t += dt
        est.add(Measurement.of(K.POSITION, t, pose[0], pose[1]))
        est.add(Measurement.of(K.HEADING, t, pose[2]))
        est.add(Measurement.of(K.BODY_VELOCITY, t, 0.0, 0.0))
        est.add(Measurement.of(K.YAW_RATE, t, 0.0))
    return t


def test_single_wild_position_is_gated_and_does_not_move_the_estimate() -> None:
    est = at_rest()
    t = feed_clean(est, 0.0, 20, (1.0, 2.0, 0.3))
    before = est.estimate_at(t + 0.1)
    assert est.add(Measurement.of(K.POSITION, t + 0.1, 21.0, 2.0)) is Outcome.GATED
    after = est.estimate_at(t + 0.1)
    np.testing.assert_allclose(after.eta, before.eta, atol=1e-12)
    t = feed_clean(est, t + 0.1, 3, (1.0, 2.0, 0.3))
    assert est.status.count(K.POSITION, Outcome.GATED) == 1
    assert np.linalg.norm(est.estimate_at(t).eta[:2] - [1.0, 2.0]) < 0.01


def test_single_wild_heading_is_gated() -> None:
    est = at_rest()
    t = feed_clean(est, 0.0, 20, (1.0, 2.0, 0.3))
    before = est.estimate_at(t + 0.1).eta[2]
    assert est.add(Measurement.of(K.HEADING, t + 0.1, 0.3 + np.pi / 2)) is Outcome.GATED
    assert est.estimate_at(t + 0.1).eta[2] == pytest.approx(before, abs=1e-12)


def test_sustained_position_step_is_accepted_after_bounded_rejections() -> None:
    config = EstimatorConfig(max_consecutive_rejections=4, min_reinit_time=0.35)
    est = at_rest(config)
    t = feed_clean(est, 0.0, 20, (1.0, 2.0, 0.3))
    outcomes = []
    for _ in range(8):  # the vehicle was really moved 20 m north
        t += 0.1
        outcomes.append(est.add(Measurement.of(K.POSITION, t, 21.0, 2.0)))
        est.add(Measurement.of(K.HEADING, t, 0.3))
    assert outcomes[:4] == [Outcome.GATED] * 4  # 4 in a row over 0.3 s: not yet
    assert outcomes[4] is Outcome.REINITIALISED  # 5th, 0.4 s after the first
    assert outcomes[5:] == [Outcome.ACCEPTED] * 3
    assert np.linalg.norm(est.estimate_at(t).eta[:2] - [21.0, 2.0]) < 0.05
    assert est.valid


def test_sustained_heading_step_is_accepted_after_bounded_rejections() -> None:
    est = at_rest()
    t = feed_clean(est, 0.0, 20, (1.0, 2.0, 0.3))
    outcomes = []
    for _ in range(14):
        t += 0.1
        outcomes.append(est.add(Measurement.of(K.HEADING, t, 0.3 + np.pi / 2)))
    # as many in a row as configured AND over min_reinit_time (1 s): the 11th at 0.1 s spacing
    n = max(est.config.max_consecutive_rejections, round(est.config.min_reinit_time / 0.1))
    assert outcomes[:n] == [Outcome.GATED] * n
    assert outcomes[n] is Outcome.REINITIALISED
    assert abs(wrap_angle(est.estimate_at(t).eta[2] - (0.3 + np.pi / 2))) < 0.01


# ---- time, order, bad values -----------------------------------------------------------------


def test_out_of_order_duplicate_and_nan_measurements_are_dropped_and_counted(caplog) -> None:
    est = at_rest()
    t = feed_clean(est, 0.0, 10, (1.0, 2.0, 0.3))
    reference = est.estimate_at(t)
    with caplog.at_level(logging.WARNING, logger="autopilot.estimation.estimator"):
        assert est.add(Measurement.of(K.POSITION, t - 0.5, 50.0, 50.0)) is Outcome.STALE
        assert est.add(Measurement.of(K.POSITION, t, 1.0, 2.0)) is Outcome.DUPLICATE
        assert est.add(Measurement.of(K.YAW_RATE, t, 0.0)) is Outcome.DUPLICATE
        assert est.add(Measurement.of(K.POSITION, t + 0.1, np.nan, 2.0)) is Outcome.INVALID
        assert est.add(Measurement.of(K.HEADING, t + 0.1, np.inf)) is Outcome.INVALID
        assert est.add(Measurement.of(K.BODY_VELOCITY, np.nan, 0.0, 0.0)) is Outcome.INVALID
        assert est.add(Measurement.of(K.BODY_VELOCITY, t + 0.1, 0.0)) is Outcome.INVALID  # 1 of 2
        assert est.add(Measurement.of(K.YAW_RATE, t + 0.1, 0.0, variance=(-1.0,))) is Outcome.INVALID
    assert "invalid measurement" in caplog.text
    after = est.estimate_at(t)
    assert np.all(np.isfinite(after.eta)) and np.all(np.isfinite(after.nu))
    np.testing.assert_allclose(after.eta, reference.eta)
    s = est.status
    assert (s.stale, s.duplicate, s.invalid) == (1, 2, 5)
    assert s.count(K.POSITION, Outcome.STALE) == 1
    assert est.valid


def test_heading_crossing_pi_has_no_2pi_innovation() -> None:
    """Truth turns at 0.5 rad/s through +-pi; heading fixes wrap; the estimate follows continuously."""
    est = StateEstimator(load_vehicle("paper_uuv"))
    rng = np.random.default_rng(3)
    r = 0.5
    psi0 = np.pi - 1.0
    est.initialize([0.0, 0.0, psi0], [0.0, 0.0, r], t=0.0, velocity_variance=[1e-4, 1e-4, 1e-4])
    tau = np.array([0.0, 0.0, 2.4 * r + 2.0 * r * r])  # holds r = 0.5 against the damping
    est.set_input(tau, 0.0)
    previous = psi0
    for k in range(1, 81):  # 4 s: from pi - 1 to pi + 1
        t = 0.05 * k
        truth = wrap_angle(psi0 + r * t)
        z = wrap_angle(truth + rng.normal(0.0, np.sqrt(1e-5)))
        assert est.add(Measurement.of(K.HEADING, t, float(z))) is Outcome.ACCEPTED
        est.add(Measurement.of(K.YAW_RATE, t, r + rng.normal(0.0, np.sqrt(1e-3))))
        psi = est.estimate_at(t).eta[2]
        assert -np.pi <= psi < np.pi
        assert abs(wrap_angle(psi - truth)) < 0.02
        assert abs(wrap_angle(psi - previous)) < 0.1  # continuous on the circle
        previous = psi
    assert est.status.gated == 0


def test_estimate_at_predicts_without_changing_the_filter() -> None:
    model = load_vehicle("paper_uuv")
    est = StateEstimator(model)
    est.initialize([0.0, 0.0, 0.0], [0.2, 0.0, 0.0], t=1.0)
    tau = np.array([30.0, 5.0, 0.4])
    est.set_input(tau, 1.0)
    first = est.estimate_at(3.0)
    again = est.estimate_at(3.0)
    np.testing.assert_array_equal(first.eta, again.eta)
    assert est.time == 1.0
    state = np.array([0.0, 0.0, 0.0, 0.2, 0.0, 0.0])
    for _ in range(200):
        state = model.rk4_step(state, tau, 0.01)
    np.testing.assert_allclose(first.eta, state[:3], atol=1e-4)
    np.testing.assert_allclose(first.nu, state[3:], atol=1e-6)
    assert first.nu_dot is not None
    np.testing.assert_allclose(first.nu_dot, model.acceleration(first.nu, tau))
    assert first.t == 3.0
    assert est.estimate_at(0.0).t == 1.0  # never backwards


def test_input_changes_are_applied_at_their_time() -> None:
    model = load_vehicle("paper_uuv")
    est = StateEstimator(model)
    est.initialize([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], t=0.0)
    est.set_input([40.0, 0.0, 0.0], 0.0)
    est.set_input([0.0, 0.0, 0.0], 1.0)  # scheduled ahead of the filter
    nu = np.zeros(3)
    for k in range(200):
        nu = model.rk4_step(np.concatenate([np.zeros(3), nu]), [40.0 if k < 100 else 0.0, 0, 0], 0.01)[3:]
    np.testing.assert_allclose(est.estimate_at(2.0).nu, nu, atol=1e-6)
    assert not est.set_input([np.nan, 0.0, 0.0], 2.0)
    assert est.status.invalid_inputs == 1


def test_initialises_from_first_position_and_heading() -> None:
    est = StateEstimator(load_vehicle("paper_uuv"))
    assert not est.valid
    with pytest.raises(EstimatorNotInitialisedError):
        est.estimate_at(0.0)
    assert est.add(Measurement.of(K.BODY_VELOCITY, 0.0, 0.1, 0.0)) is Outcome.NOT_INITIALISED
    assert est.add(Measurement.of(K.POSITION, 0.1, 3.0, 4.0)) is Outcome.BUFFERED
    assert not est.valid
    assert est.add(Measurement.of(K.HEADING, 0.1, 1.0)) is Outcome.INITIALISED
    assert est.valid
    e = est.estimate_at(0.1)
    np.testing.assert_allclose(e.eta, [3.0, 4.0, 1.0])
    np.testing.assert_allclose(e.nu, 0.0)
    np.testing.assert_allclose(np.diag(est.velocity_covariance), est.config.initial_velocity_variance)
    est.reset()
    assert not est.valid


def test_broken_covariance_resets_the_filter_and_says_so(caplog) -> None:
    est = at_rest()
    est.set_input([1e300, 0.0, 0.0], 0.0)  # the model overflows: state and covariance go infinite
    with caplog.at_level(logging.WARNING, logger="autopilot.estimation.estimator"):
        est.add(Measurement.of(K.YAW_RATE, 0.5, 0.0))
    assert est.status.resets.get("dynamic", 0) >= 1
    assert "EKF reset" in caplog.text
    assert est.valid
    e = est.estimate_at(0.5)
    assert e.nu_dot is not None
    assert np.all(np.isfinite(e.eta)) and np.all(np.isfinite(e.nu)) and np.all(np.isfinite(e.nu_dot))


def test_long_silence_resets_and_reinitialises() -> None:
    est = at_rest()
    feed_clean(est, 0.0, 2, (1.0, 2.0, 0.3))
    gap = est.config.max_gap + 1.0
    assert est.add(Measurement.of(K.POSITION, 0.2 + gap, 5.0, 5.0)) is Outcome.BUFFERED
    assert est.status.resets["time_gap"] == 1
    assert est.add(Measurement.of(K.HEADING, 0.2 + gap, 0.0)) is Outcome.INITIALISED
    np.testing.assert_allclose(est.estimate_at(0.2 + gap).eta, [5.0, 5.0, 0.0])


# ---- config -----------------------------------------------------------------------------------


def test_bundled_config_has_the_papers_values() -> None:
    c = load_estimator_config()
    assert c.velocity_process_variance == (1e-3, 1e-3, 1e-4)
    assert c.pose_process_variance == (1e-5, 1e-5, 1e-6)
    np.testing.assert_allclose(c.position_variance, 10 * np.array(c.pose_process_variance[:2]))
    assert c.heading_variance == pytest.approx(10 * c.pose_process_variance[2])
    np.testing.assert_allclose(c.body_velocity_variance, 10 * np.array(c.velocity_process_variance[:2]))
    assert c.yaw_rate_variance == pytest.approx(10 * c.velocity_process_variance[2])
    assert c.gate_position == pytest.approx(chi2.ppf(0.9999, 2), abs=0.01)
    assert c.gate_heading == pytest.approx(chi2.ppf(0.9999, 1), abs=0.01)


def test_unknown_config_key_is_rejected_naming_file_and_key(tmp_path) -> None:
    path = tmp_path / "estimator.yaml"
    path.write_text("gating:\n  position: 18.4\n  max_consecutive_rejection: 3\n")
    with pytest.raises(ConfigError) as info:
        load_estimator_config(path)
    assert info.value.key == "gating.max_consecutive_rejection"
    assert str(path) in str(info.value)
    with pytest.raises(ConfigError, match=r"process_noise\.velocity"):
        estimator_config_from_mapping({"process_noise": {"velocity": [1e-3, 1e-3]}}, "test")
    with pytest.raises(ConfigError, match="unknown key"):
        estimator_config_from_mapping({"kalman": {}}, "test")


def test_garbage_is_counted_not_raised_and_input_history_stays_bounded() -> None:
    est = StateEstimator(load_vehicle("paper_uuv"))
    assert est.add(None) is Outcome.INVALID  # type: ignore[arg-type]
    assert est.add(Measurement("position", 0.0, np.zeros(2))) is Outcome.INVALID  # type: ignore[arg-type]
    assert est.status.counts["unknown"]["invalid"] == 2
    for k in range(5000):  # a controller running before the first fix
        est.set_input([float(k % 7), 0.0, 0.0], 0.01 * k)
    assert len(est.input_schedule) <= round(est.config.max_gap / 0.01) + 2


def test_prediction_horizon_is_bounded_by_max_gap() -> None:
    est = at_rest()
    e = est.estimate_at(1e9)
    assert e.t == est.config.max_gap
    assert np.all(np.isfinite(e.eta))


@pytest.mark.parametrize("vehicle", ["paper_uuv", "bluerov2"])
def test_estimate_at_equals_the_numpy_reference_prediction(vehicle: str) -> None:
    """The float prediction equals the numpy one (model RK4 + midpoint pose step) to 1e-9, across
    input changes inside the horizon and sub-steps of at most ``max_step``."""
    model = load_vehicle(vehicle)
    est = StateEstimator(model)
    rng = np.random.default_rng(12)
    eta0, nu0 = np.array([3.0, -1.0, 3.1]), np.array([0.4, -0.2, 0.6])
    est.initialize(eta0, nu0, t=1.0)
    schedule = [(1.0, rng.normal(0.0, 10.0, 3)), (1.013, rng.normal(0.0, 10.0, 3)),
                (1.07, rng.normal(0.0, 10.0, 3))]
    for t_i, tau in schedule:
        est.set_input(tau, t_i)

    def reference(t_end: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        bounds = [1.0] + [t_i for t_i, _ in schedule if 1.0 < t_i < t_end] + [t_end]
        eta, nu = eta0.copy(), nu0.copy()
        for a, b in itertools.pairwise(bounds):
            tau = [tau for t_i, tau in schedule if t_i <= a][-1]
            n = max(1, int(np.ceil((b - a) / est.config.max_step - 1e-9)))
            for _ in range(n):
                nu_next = velocity_rk4(model, nu, tau, (b - a) / n)
                nu_m = 0.5 * (nu + nu_next)
                psi_m = eta[2] + 0.25 * (b - a) / n * (nu[2] + nu_next[2])
                eta = eta + (b - a) / n * (rotation(psi_m) @ nu_m)
                nu = nu_next
        tau_end = [tau for t_i, tau in schedule if t_i <= t_end][-1]
        return wrap_angle(eta), nu, model.acceleration(nu, tau_end)

    for horizon in (0.0, 0.004, 0.01, 0.013, 0.03, 0.2, 0.5):
        e = est.estimate_at(1.0 + horizon)
        eta, nu, nu_dot = reference(1.0 + horizon)
        assert e.t == 1.0 + horizon
        np.testing.assert_allclose(e.eta, eta, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(e.nu, nu, rtol=1e-9, atol=1e-12)
        assert e.nu_dot is not None
        np.testing.assert_allclose(e.nu_dot, nu_dot, rtol=1e-9, atol=1e-12)
    assert est.time == 1.0



@pytest.mark.reliability
def test_a_burst_of_far_fixes_is_not_a_move() -> None:
    """10 spoofed fixes 20 m away within 0.1 s: a count, not a time: the estimate stays."""
    est = at_rest()
    t = feed_clean(est, 0.0, 20, (1.0, 2.0, 0.3))
    for k in range(10):
        assert est.add(Measurement.of(K.POSITION, t + 0.001 * (k + 1), 21.0, 2.0)) is Outcome.GATED
    assert np.linalg.norm(est.estimate_at(t + 0.02).eta[:2] - [1.0, 2.0]) < 0.05


@pytest.mark.reliability
def test_fuzzed_fixes_far_away_never_agree_enough_to_move_the_estimate() -> None:
    rng = np.random.default_rng(5)
    est = at_rest()
    t = feed_clean(est, 0.0, 20, (1.0, 2.0, 0.3))
    outcomes = []
    for _ in range(40):  # 4 s of random far fixes, one every 0.1 s
        t += 0.1
        x, y = rng.uniform(-100.0, 100.0, 2)
        outcomes.append(est.add(Measurement.of(K.POSITION, t, 30.0 + abs(x), y)))
        est.add(Measurement.of(K.HEADING, t, 0.3))
    assert Outcome.REINITIALISED not in outcomes


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_estimator_goes_on_as_the_original(how: str) -> None:
    """A deep copy or a pickle (the bench and the study copy cores) is one estimator: its filters,
    estimates and input schedule go on exactly as the original's, and never touch it."""
    import copy
    import pickle

    est = StateEstimator(load_vehicle("bluerov2"), load_estimator_config())
    est.set_input(np.array([5.0, 1.0, 0.2]), 0.0)
    est.add(Measurement.of(K.POSITION, 0.0, 1.0, 2.0))
    est.add(Measurement.of(K.HEADING, 0.0, 0.3))
    twin = copy.deepcopy(est) if how == "deepcopy" else pickle.loads(pickle.dumps(est))
    for k in range(1, 30):
        t = 0.01 * k
        for e in (est, twin):
            e.set_input(np.array([5.0, 1.0, 0.2 + 0.01 * k]), t)
            e.add(Measurement.of(K.POSITION, t, 1.0 + 0.001 * k, 2.0))
            e.add(Measurement.of(K.BODY_VELOCITY, t, 0.01 * k, 0.0))
        a, b = est.estimate_at(t + 0.01), twin.estimate_at(t + 0.01)
        for x, y in ((a.eta, b.eta), (a.nu, b.nu), (a.nu_dot, b.nu_dot)):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(est.pose_covariance, twin.pose_covariance)
        np.testing.assert_array_equal(est.velocity_covariance, twin.velocity_covariance)
    twin.add(Measurement.of(K.POSITION, 1.0, 1.5, 2.0))
    assert est.time == pytest.approx(0.29) and twin.time == 1.0


def test_a_measurement_is_frozen_and_replaceable() -> None:
    """Measurement's own __init__ (the hot path builds several a cycle) keeps the dataclass's
    behaviour: frozen, keyword arguments and defaults, dataclasses.replace, pickle."""
    import dataclasses
    import pickle

    m = Measurement(kind=K.POSITION, t=1.0, value=np.array([2.0, 3.0]), source="x")
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.t = 2.0  # type: ignore[misc]
    r = dataclasses.replace(m, t=2.0)
    assert (r.kind, r.t, r.variance, r.source) == (K.POSITION, 2.0, None, "x")
    np.testing.assert_array_equal(r.value, [2.0, 3.0])
    p = pickle.loads(pickle.dumps(m))
    assert (p.kind, p.t, p.source) == (m.kind, m.t, m.source)
    assert [f.name for f in dataclasses.fields(Measurement)] == ["kind", "t", "value", "variance", "source"]
