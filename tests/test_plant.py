"""The SITL plant's physics (sim/plant.py): thrusters, lag, RK4, current, noise, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.allocation import t200_curve
from sim.plant import (
    PAPER_SENSOR_NOISE_VARIANCE,
    Plant,
    SensorNoise,
    WaterCurrent,
    plant_for_vehicle,
)

NEUTRAL6 = np.full(6, 1500.0)


@pytest.fixture(scope="module")
def bluerov2() -> Plant:
    return plant_for_vehicle("bluerov2")[0]


def run(plant: Plant, pwm: np.ndarray, seconds: float, dt: float = 0.005, state=None):
    s = state or plant.initial_state()
    for _ in range(round(seconds / dt)):
        s = plant.step(s, pwm, dt)
    return s


def test_neutral_pwm_keeps_the_vehicle_at_rest(bluerov2: Plant) -> None:
    s = run(bluerov2, NEUTRAL6, 2.0)
    assert np.all(s.eta == 0) and np.all(s.nu == 0) and np.all(s.thrust == 0)
    assert s.t == pytest.approx(2.0)
    assert s.depth == bluerov2.depth


def test_thruster_lag_is_first_order(bluerov2: Plant) -> None:
    pwm = NEUTRAL6.copy()
    pwm[4] = 1700.0  # a vertical thruster: no horizontal wrench, the vehicle stays put
    target = float(t200_curve(16.0).thrust((1700 - 1500) / 400))
    tc = bluerov2.thrusters.time_constant
    s = run(bluerov2, pwm, tc)
    assert s.thrust[4] == pytest.approx(target * (1 - math.exp(-1)), rel=1e-6)
    s = run(bluerov2, pwm, 10 * tc, state=s)
    assert s.thrust[4] == pytest.approx(target, rel=1e-4)
    assert np.all(s.nu == 0)


def test_one_thruster_gives_the_wrench_the_geometry_predicts(bluerov2: Plant) -> None:
    """Passthrough-like PWM on motor 1 alone: M nu_dot (at rest, thrust settled) = B[:, 0] T1."""
    pwm = NEUTRAL6.copy()
    pwm[0] = 1750.0
    t1 = float(t200_curve(16.0).thrust((1750 - 1500) / 400))
    predicted = bluerov2.thrusters.allocation[:, 0] * t1
    np.testing.assert_allclose(bluerov2.steady_wrench(pwm), predicted, rtol=1e-12)
    # front-right thruster pushes back-left and turns the nose to starboard (FRD yaw > 0)
    assert predicted[0] < 0 and predicted[1] > 0 and predicted[2] > 0
    settled = bluerov2.initial_state()
    settled = type(settled)(0.0, settled.eta, settled.nu, bluerov2.thrusters.command(pwm),
                            settled.nu_dot, settled.depth)
    s = bluerov2.step(settled, pwm, 1e-4)
    measured = bluerov2.model.inertia * s.nu_dot  # at rest: no drag or Coriolis yet
    np.testing.assert_allclose(measured, predicted, rtol=1e-9, atol=1e-12)


def test_forward_thrust_reaches_the_drag_balance(bluerov2: Plant) -> None:
    pwm = np.array([1300.0, 1300.0, 1700.0, 1700.0, 1500.0, 1500.0])  # ArduSub's forward pattern
    s = run(bluerov2, pwm, 6.0)
    tau = bluerov2.steady_wrench(pwm)
    assert tau[0] > 0 and abs(tau[1]) < 1e-9
    assert s.nu[0] > 0.5 and abs(s.nu[1]) < 1e-9
    np.testing.assert_allclose(bluerov2.model.hydrodynamic_force(s.nu)[0], tau[0], rtol=1e-3)
    coast = run(bluerov2, NEUTRAL6, 8.0, state=s)
    assert coast.nu[0] < 0.1 * s.nu[0]    # neutral: drag stops it
    assert coast.eta[0] > s.eta[0]


def test_rk4_converges_at_fourth_order(bluerov2: Plant) -> None:
    pwm = np.array([1700.0, 1350.0, 1650.0, 1600.0, 1500.0, 1500.0])
    ref = run(bluerov2, pwm, 2.0, dt=0.001)
    errs = [np.abs(run(bluerov2, pwm, 2.0, dt=dt).eta - ref.eta).max() for dt in (0.02, 0.01)]
    assert errs[1] < errs[0] / 10   # ~16x for a fourth-order method
    assert errs[1] < 1e-5


def test_constant_current_carries_an_idle_vehicle(bluerov2: Plant) -> None:
    plant = Plant(bluerov2.model, bluerov2.thrusters, WaterCurrent((0.2, -0.1)))
    s = run(plant, NEUTRAL6, 30.0, dt=0.01)
    np.testing.assert_allclose(s.ned_velocity[:2], [0.2, -0.1], atol=5e-3)


def test_varying_current_is_seeded_smooth_and_has_the_asked_rms() -> None:
    a, b, c = WaterCurrent(variation=0.1, seed=3), WaterCurrent(variation=0.1, seed=3), \
        WaterCurrent(variation=0.1, seed=4)
    np.testing.assert_array_equal(a.at(12.5), b.at(12.5))
    assert not np.allclose(a.at(12.5), c.at(12.5))
    ts = np.arange(0.0, 20000.0, 5.0)
    values = np.array([a.at(t) for t in ts])
    assert np.sqrt(np.mean(values ** 2, axis=0)) == pytest.approx([0.1, 0.1], rel=0.25)
    assert np.abs(np.diff(values, axis=0)).max() < 0.05  # slow: periods >= 60 s, < 5 cm/s in 5 s


def test_sensor_noise_is_seeded_and_has_the_papers_variance() -> None:
    noise = SensorNoise(PAPER_SENSOR_NOISE_VARIANCE, seed=7)
    np.testing.assert_array_equal(noise.sample(42), SensorNoise(PAPER_SENSOR_NOISE_VARIANCE, 7).sample(42))
    samples = np.array([noise.sample(k) for k in range(4000)])
    np.testing.assert_allclose(samples.var(axis=0), PAPER_SENSOR_NOISE_VARIANCE, rtol=0.1)
    eta, _nu = noise.measure([0.0, 0.0, math.pi], [0.0, 0.0, 0.0], 5)
    assert -math.pi <= eta[2] < math.pi
    assert np.all(SensorNoise().sample(3) == 0)


def test_bad_inputs_give_clear_errors_or_neutral_thrust(bluerov2: Plant) -> None:
    s = bluerov2.initial_state()
    for dt in (0.0, -0.01, math.nan):
        with pytest.raises(ValueError, match="dt"):
            bluerov2.step(s, NEUTRAL6, dt)
    with pytest.raises(ValueError, match="6 PWM"):
        bluerov2.step(s, [1500.0] * 5, 0.01)
    nan_pwm = np.array([math.nan, math.inf, 1500, 1500, 1500, 1500])
    out = bluerov2.step(s, nan_pwm, 0.01)
    assert np.all(np.isfinite(out.thrust)) and np.all(out.thrust == 0)
    huge = bluerov2.thrusters.command(np.array([5000.0, 0.0, 1500, 1500, 1500, 1500]))
    np.testing.assert_allclose(huge[:2], bluerov2.thrusters.command(np.array([1900.0, 1100, 1500, 1500,
                                                                              1500, 1500]))[:2])
    with pytest.raises(ValueError):
        bluerov2.initial_state(eta=[math.nan, 0, 0])


def test_the_state_is_never_mutated(bluerov2: Plant) -> None:
    s = bluerov2.initial_state()
    eta = s.eta.copy()
    bluerov2.step(s, np.array([1900.0] * 6), 0.01)
    np.testing.assert_array_equal(s.eta, eta)
    assert s.t == 0.0


def test_heavy_and_paper_vehicles_load() -> None:
    heavy, _ = plant_for_vehicle("bluerov2_heavy")
    paper, _ = plant_for_vehicle("paper_uuv")
    assert heavy.thrusters.count == 8 and paper.thrusters.count == 4
    s = run(paper, np.array([1800.0, 1800.0, 1500.0, 1500.0]), 1.0)
    assert s.nu[0] > 0 and abs(s.nu[2]) < 1e-9


# --- the offline runner's batched plant (sim.plant.rk4_batch) -------------------------------------

def _random_batch(seed: int, m: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(m, 6)) * [10.0, 10.0, 4.0, 1.5, 1.0, 0.8]
    tau = rng.normal(size=(m, 3)) * [60.0, 60.0, 10.0]
    w = rng.normal(size=(m, 6)) * 1e-3
    return x, tau, w


@pytest.mark.parametrize("vehicle", ["paper_uuv", "bluerov2"])
def test_rk4_batch_is_the_models_rk4_step_bit_for_bit(vehicle: str) -> None:
    from autopilot.vehicle.kernels import model_params
    from autopilot.vehicle.model import load_vehicle
    from sim.plant import rk4_batch

    model = load_vehicle(vehicle)
    x, tau, w = _random_batch(1)
    noisy = np.arange(len(x)) % 3 == 0
    out = np.empty_like(x)
    assert rk4_batch(model_params(model), x, tau, 0.01, w, noisy, out) == -1
    expected = model.rk4_step(x, tau, 0.01)
    expected[noisy] += w[noisy]
    np.testing.assert_array_equal(out, expected)
    # In place (out is x): each row is read whole before it is written.
    y = x.copy()
    rk4_batch(model_params(model), y, tau, 0.01, w, noisy, y)
    np.testing.assert_array_equal(y, expected)


@pytest.mark.parametrize("seed", [2, 3])
def test_rk4_batch_compiled_and_plain_agree_exactly(seed: int) -> None:
    from autopilot.jit import plain
    from autopilot.vehicle.kernels import model_params
    from autopilot.vehicle.model import load_vehicle
    from sim.plant import rk4_batch

    params = model_params(load_vehicle("bluerov2"))
    x, tau, w = _random_batch(seed)
    noisy = np.random.default_rng(seed).random(len(x)) < 0.5
    a, b = np.empty_like(x), np.empty_like(x)
    assert rk4_batch(params, x, tau, 0.02, w, noisy, a) == plain(rk4_batch)(params, x, tau, 0.02, w, noisy, b)
    np.testing.assert_array_equal(a, b)


def test_rk4_batch_names_the_first_row_that_became_non_finite() -> None:
    from autopilot.vehicle.kernels import model_params
    from autopilot.vehicle.model import load_vehicle
    from sim.plant import rk4_batch

    x, tau, w = _random_batch(4, 5)
    tau[3, 1] = np.inf
    w[1, 0] = np.nan
    noisy = np.array([False, False, False, False, True])
    out = np.empty_like(x)
    params = model_params(load_vehicle("paper_uuv"))
    assert rk4_batch(params, x, tau, 0.01, w, noisy, out) == 3   # row 1's nan noise is not added
    noisy[1] = True
    assert rk4_batch(params, x, tau, 0.01, w, noisy, out) == 1
