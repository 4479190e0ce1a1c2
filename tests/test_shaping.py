"""Command shaping (autopilot/core/shaping.py): bounds, the core's anti-windup and estimator see
the shaped (achieved) wrench, a neutral cycle restarts it, nothing non-finite leaves it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.ardusub.modes import ArduSubMode
from autopilot.control import build_controller, load_gains
from autopilot.core.autopilot import Authority, Autopilot
from autopilot.core.mission import Mission
from autopilot.core.output import IdealActuator
from autopilot.core.shaping import CommandShaper, ShapedOutput, ShapingConfig, with_shaping
from autopilot.guidance.paths import paper_circle
from autopilot.state import Command, Estimate
from autopilot.vehicle import load_vehicle

DT = 0.01
RATE = (5.0, 5.0, 1.0)


def test_the_rate_limit_bounds_every_step_and_the_low_pass_converges():
    shaper = CommandShaper(ShapingConfig(time_constant=0.1, rate_limit=RATE))
    rng = np.random.default_rng(0)
    previous = np.zeros(3)
    for _ in range(500):
        y = shaper.shape(rng.uniform(-50, 50, 3), DT)
        assert np.all(np.abs(y - previous) <= np.array(RATE) * DT + 1e-12)
        previous = y
    target = np.array([3.0, -2.0, 0.5])
    for _ in range(400):
        y = shaper.shape(target, DT)
    np.testing.assert_allclose(y, target, atol=1e-9)


def test_the_low_pass_is_the_exact_first_order_step_and_stays_within_the_inputs():
    shaper = CommandShaper(ShapingConfig(time_constant=0.1))
    y = shaper.shape([10.0, -10.0, 1.0], DT)
    np.testing.assert_allclose(y, np.array([10.0, -10.0, 1.0]) * (1 - math.exp(-DT / 0.1)))
    for _ in range(50):
        y = shaper.shape([10.0, -10.0, 1.0], DT)
        assert np.all(np.abs(y) <= [10.0, 10.0, 1.0])


def test_non_finite_input_never_leaves_the_shaper():
    shaper = CommandShaper(ShapingConfig(time_constant=0.1, rate_limit=RATE))
    y = shaper.shape([1.0, 1.0, 1.0], DT)
    for bad in ([math.nan, 0.0, 0.0], [math.inf, -math.inf, 0.0]):
        np.testing.assert_array_equal(shaper.shape(bad, DT), y)
    np.testing.assert_array_equal(shaper.shape([1.0, 1.0, 1.0], math.nan), y)


def test_config_is_validated_and_off_means_the_output_itself():
    for bad in ({"time_constant": -1.0}, {"rate_limit": (1.0, 0.0, 1.0)}, {"rate_limit": (1.0, 2.0)}):
        with pytest.raises(ValueError):
            ShapingConfig(**bad)
    ideal = IdealActuator()
    assert with_shaping(ideal, ShapingConfig(), DT) is ideal
    assert isinstance(with_shaping(ideal, ShapingConfig(time_constant=0.1), DT), ShapedOutput)


class Recorder:
    """A law that commands a fixed big wrench and records the achieved_tau it is handed."""

    name = "REC"

    def __init__(self) -> None:
        self.achieved: list[np.ndarray | None] = []

    def reset(self) -> None:
        pass

    def step(self, estimate, reference, dt, achieved_tau=None):
        self.achieved.append(None if achieved_tau is None else np.array(achieved_tau))
        return Command(np.zeros(3), np.array([40.0, -40.0, 4.0]), {})


def armed(core: Autopilot) -> Autopilot:
    core.start_requests()
    core.observe_vehicle(armed=True, mode=int(ArduSubMode.MANUAL))
    return core


def test_the_core_hands_the_law_and_the_estimator_the_shaped_wrench():
    law = Recorder()
    output = ShapedOutput(IdealActuator(), ShapingConfig(rate_limit=RATE), DT)
    core = armed(Autopilot(law, Mission(paper_circle()), output,
                           authority=Authority(arm_at_start=True, start_mode=int(ArduSubMode.MANUAL))))
    sent = []
    for k in range(5):
        core.observe_state(Estimate(eta=np.zeros(3), nu=np.zeros(3), t=k * DT))
        r = core.step(k * DT, DT)
        assert r.setpoint.saturated  # held back by the rate limit
        sent.append(np.array(r.setpoint.achieved_tau))
        np.testing.assert_allclose(sent[-1], np.array(RATE) * DT * (k + 1) * [1, -1, 1])
    # the law's anti-windup got the shaped wrench of the previous cycle, not its own command
    assert law.achieved[0] is None
    for k in range(1, 5):
        achieved = law.achieved[k]
        assert achieved is not None
        np.testing.assert_allclose(np.asarray(achieved, dtype=float), np.asarray(sent[k - 1], dtype=float))


def test_a_neutral_cycle_restarts_the_shaper_from_zero():
    output = ShapedOutput(IdealActuator(), ShapingConfig(rate_limit=RATE), DT)
    cmd = Command(np.zeros(3), np.array([40.0, 0.0, 0.0]), {})
    for _ in range(3):
        output.neutral()
        output.command(cmd)
    assert output.shaper.value[0] == pytest.approx(3 * RATE[0] * DT)
    output.neutral()
    output.neutral()  # a cycle without a command: the thrusters went idle
    assert output.command(cmd).achieved_tau[0] == pytest.approx(RATE[0] * DT)


def test_a_shaped_bb_bsmc_flight_stays_bounded_and_finite():
    from sim.runner import run_closed_loop

    model = load_vehicle("paper_uuv")
    law = build_controller("BB+BSMC", model, load_gains())
    shaping = ShapingConfig(time_constant=0.05, rate_limit=(50.0, 50.0, 10.0))
    output = ShapedOutput(IdealActuator(), shaping, DT)
    log = run_closed_loop(model, law, paper_circle(), 10.0, DT, output=output)
    assert np.all(np.isfinite(log.tau))
    assert np.all(np.abs(np.diff(log.tau, axis=0)) <= np.array([50.0, 50.0, 10.0]) * DT + 1e-9)


def test_the_service_config_wires_the_shaping_in_front_of_the_output():
    from autopilot.config import ConfigError
    from autopilot.service.config import load_service_config
    from autopilot.service.wiring import build_autopilot

    default = build_autopilot(load_service_config(None))
    assert not isinstance(default.output, ShapedOutput)  # off by default
    config = load_service_config(None, {"output.shaping": {"time_constant": 0.1, "rate_limit": [50, 50, 5]}})
    core = build_autopilot(config)
    assert isinstance(core.output, ShapedOutput)
    assert core.output.period == pytest.approx(1.0 / config.rate)
    assert core.output.shaper.config.rate_limit == (50.0, 50.0, 5.0)
    assert core.output.allocator is not None  # the inner model's attributes stay reachable
    with pytest.raises(ConfigError):
        load_service_config(None, {"output.shaping": {"rate_limit": [1, 2]}})
