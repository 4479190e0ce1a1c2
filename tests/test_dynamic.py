"""Dynamic laws SMC, SAT, BSMC (paper eq. 12-18, docs/control-law.md): tau_eq, switching terms, soft start,
anti-windup, the acceleration source, and the contract every law keeps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control import (
    BioinspiredSlidingMode,
    KinematicOutput,
    SlidingModeSat,
    SlidingModeSgn,
    controller_settings,
)
from autopilot.state import Estimate, NonFiniteInputError
from autopilot.vehicle.model import load_vehicle

DT = 0.01
PAPER = load_vehicle("paper_uuv")
BLUEROV = load_vehicle("bluerov2")


SETTINGS = controller_settings()  # the bundled config/controller.yaml: the paper's gains
LAWS = {"SMC": SlidingModeSgn, "SAT": SlidingModeSat, "BSMC": BioinspiredSlidingMode}


def make(kind: str, model=PAPER, **options):
    """Law ``kind`` with the paper's gains and options, ``options`` overriding any of them."""
    return LAWS[kind](model, **{**SETTINGS.dynamic, **SETTINGS.switching[kind], **options})


KINDS = ["SMC", "SAT", "BSMC"]


def command(vc, vc_dot=(0.0, 0.0, 0.0)):
    return KinematicOutput(np.asarray(vc, dtype=float), np.asarray(vc_dot, dtype=float), {})


def sample(k: int = 0, n: int | None = None, nu_dot: bool = False):
    nu = np.array([0.1, -0.05, 0.02]) + 0.003 * k
    vc = np.array([0.4, 0.3, 0.1]) - 0.002 * k
    vc_dot = np.array([0.05, -0.02, 0.01])
    acc = np.array([0.01, 0.02, -0.03]) if nu_dot else None
    if n is not None:
        nu, vc, vc_dot = (np.tile(a, (n, 1)) for a in (nu, vc, vc_dot))
        acc = None if acc is None else np.tile(acc, (n, 1))
    return Estimate(np.zeros_like(nu), nu, acc), command(vc, vc_dot)


@pytest.mark.parametrize("kind", KINDS)
def test_soft_start_scales_the_wrench_from_engage(kind):
    law = make(kind)
    tau, internals = law.step(*sample(), DT)
    sigma = law.soft_start_sigma
    np.testing.assert_allclose(tau, internals["tau_raw"] * (1 - math.exp(-DT / sigma)), rtol=1e-14)
    for _ in range(1, 300):
        tau, internals = law.step(*sample(), DT)
    assert law.elapsed == pytest.approx(3.0)
    np.testing.assert_allclose(tau, internals["tau_raw"] * (1 - math.exp(-3.0 / sigma)), rtol=1e-12)
    off = make(kind, soft_start_sigma=0.0)
    tau, internals = off.step(*sample(), DT)
    np.testing.assert_array_equal(tau, internals["tau_raw"])


def test_switching_terms_are_sgn_saturation_and_bounded_shunting():
    rng = np.random.default_rng(5)
    for _ in range(20):
        est, cmd = sample()
        cmd = command(rng.normal(scale=30.0, size=3), rng.normal(scale=30.0, size=3))
        for kind in KINDS:
            law = make(kind)
            _, i = law.step(est, cmd, DT)
            term = i["tau_raw"] - i["tau_eq"]
            if kind == "SMC":
                np.testing.assert_allclose(term, law.k * np.sign(i["S"]), atol=1e-9)
            elif kind == "SAT":
                np.testing.assert_allclose(term, np.clip(law.k_sat * i["S"], -law.limit, law.limit),
                                           atol=1e-9)
            else:
                np.testing.assert_allclose(term, i["L_dyn"], atol=1e-9)
                assert np.all((i["L_dyn"] >= -law.D) & (i["L_dyn"] <= law.B))


@pytest.mark.parametrize("model", [PAPER, BLUEROV], ids=["paper", "bluerov2"])
def test_equivalent_control_gives_the_designed_velocity_error_dynamics(model):
    """With a negligible switching term (BSMC with B = D = 1e-9), tau_eq on the true plant gives
    (1 + k_s / (2 Gamma)) e_dot = -(Gamma / 2) e: with Gamma = k_s = 1, e(t) = e(0) exp(-t / 3)."""
    law = make("BSMC", model, Gamma=1.0, k_s=1.0, B=1e-9, D=1e-9, soft_start_sigma=0.0,
               accel_source="model")
    vc = np.array([0.5, -0.3, 0.2])
    state = np.zeros(6)
    tau = None
    for _ in range(300):
        tau, _ = law.step(Estimate(state[:3], state[3:]), command(vc), DT, achieved_tau=tau)
        state = model.rk4_step(state, tau, DT)
    # The law predicts V_a_dot with the previous wrench (one step late): a few % at dt = 0.01 s.
    np.testing.assert_allclose(vc - state[3:], vc * math.exp(-3.0 / 3.0), rtol=0.04)


def test_conditional_integration_freezes_only_a_saturated_axis_that_winds_up():
    est, cmd = sample()
    results = {}
    for mode in ("conditional", "off"):
        law = make("BSMC", anti_windup=mode)
        tau, first = law.step(est, cmd, DT)
        # The allocator fell short on surge only (e_u > 0 and the command was positive).
        achieved = tau.copy()
        achieved[0] = 0.5 * tau[0]
        _, second = law.step(est, cmd, DT, achieved_tau=achieved)
        results[mode] = second["integral"] - first["integral"]
    e = cmd.velocity - est.nu
    assert results["conditional"][0] == 0.0
    np.testing.assert_allclose(results["conditional"][1:], e[1:] * DT)
    np.testing.assert_allclose(results["off"], e * DT)
    # An error that unwinds the saturated axis is still integrated.
    law = make("BSMC")
    tau, first = law.step(est, cmd, DT)
    back = command(est.nu - 0.2, cmd.velocity_dot)
    _, second = law.step(est, back, DT, achieved_tau=tau * np.array([0.5, 1.0, 1.0]))
    np.testing.assert_allclose(second["integral"] - first["integral"], -0.2 * DT * np.ones(3))


def test_acceleration_sources():
    est, cmd = sample()
    est_acc = Estimate(est.eta, est.nu, np.array([0.3, -0.2, 0.1]))
    # "estimate" uses nu_dot when present, else the model's prediction (identical to "model").
    a, _ = make("BSMC").step(est_acc, cmd, DT)
    b, bi = make("BSMC").step(est, cmd, DT)
    c, _ = make("BSMC", accel_source="model").step(est, cmd, DT)
    assert not np.allclose(a, b)
    np.testing.assert_array_equal(b, c)
    drag = PAPER.hydrodynamic_force(est.nu) / PAPER.inertia  # at engage no wrench acts yet
    np.testing.assert_allclose(bi["e_vel_dot"], cmd.velocity_dot + drag)
    # "model" predicts with the wrench the allocator achieved.
    law1, law2 = make("BSMC", accel_source="model"), make("BSMC", accel_source="model")
    t1, _ = law1.step(est, cmd, DT)
    law2.step(est, cmd, DT)
    _, i1 = law1.step(est, cmd, DT)
    _, i2 = law2.step(est, cmd, DT, achieved_tau=np.zeros(3))
    np.testing.assert_allclose(i1["e_vel_dot"] - i2["e_vel_dot"], -t1 / PAPER.inertia)
    # "filtered": zero on the first step, then a low-passed difference of the estimated velocity.
    law = make("BSMC", accel_source="filtered", accel_time_constant=0.02)
    _, i = law.step(est, cmd, DT)
    np.testing.assert_array_equal(i["e_vel_dot"], cmd.velocity_dot)
    for k in range(1, 60):
        moving = Estimate(est.eta, est.nu + np.array([0.1, 0.2, -0.3]) * k * DT)
        _, i = law.step(moving, cmd, DT)
    np.testing.assert_allclose(cmd.velocity_dot - i["e_vel_dot"], [0.1, 0.2, -0.3], rtol=1e-9)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("source", ["estimate", "model", "filtered"])
def test_deterministic_resettable_and_batched(kind, source):
    a, b = make(kind, accel_source=source), make(kind, accel_source=source)
    run_a = [a.step(*sample(k, nu_dot=True), DT) for k in range(15)]
    run_b = [b.step(*sample(k, nu_dot=True), DT) for k in range(15)]
    a.reset()
    run_c = [a.step(*sample(k, nu_dot=True), DT) for k in range(15)]
    batch = make(kind, accel_source=source)
    run_n = [batch.step(*sample(k, 6, nu_dot=True), DT, achieved_tau=None) for k in range(15)]
    for (ta, ia), (tb, _), (tc, ic), (tn, _) in zip(run_a, run_b, run_c, run_n, strict=True):
        np.testing.assert_array_equal(ta, tb)
        np.testing.assert_array_equal(ta, tc)
        for key in ia:
            np.testing.assert_array_equal(ia[key], ic[key])
        assert tn.shape == (6, 3)
        np.testing.assert_allclose(tn, np.tile(ta, (6, 1)), rtol=1e-12, atol=1e-12)
    assert not np.allclose(run_a[0][0], run_a[-1][0])


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("where", ["nu", "nu_dot", "vc", "vc_dot", "achieved", "dt"])
def test_non_finite_input_raises_and_leaves_the_state_alone(kind, where):
    law, twin = make(kind), make(kind)
    law.step(*sample(0), DT)
    twin.step(*sample(0), DT)
    est, cmd = sample(1, nu_dot=True)
    achieved, dt = None, DT
    nan = np.array([0.0, math.nan, 0.0])
    if where == "nu":
        est = Estimate(est.eta, est.nu + nan, est.nu_dot)
    elif where == "nu_dot":
        est = Estimate(est.eta, est.nu, est.nu_dot + np.array([math.inf, 0, 0]))
    elif where == "vc":
        cmd = command(cmd.velocity + nan, cmd.velocity_dot)
    elif where == "vc_dot":
        cmd = command(cmd.velocity, cmd.velocity_dot + nan)
    elif where == "achieved":
        achieved = nan
    else:
        dt = math.nan
    with pytest.raises(NonFiniteInputError):
        law.step(est, cmd, dt, achieved_tau=achieved)
    a, _ = law.step(*sample(1, nu_dot=True), DT)
    b, _ = twin.step(*sample(1, nu_dot=True), DT)
    np.testing.assert_array_equal(a, b)


def test_inputs_not_mutated_batch_shape_fixed_and_bad_gains_rejected():
    law = make("BSMC")
    est, cmd = sample(0, 4, nu_dot=True)
    achieved = np.ones((4, 3))
    kept = [x.copy() for x in (est.nu, est.nu_dot, cmd.velocity, cmd.velocity_dot, achieved)]
    law.step(est, cmd, DT)
    law.step(est, cmd, DT, achieved_tau=achieved)
    for x, y in zip((est.nu, est.nu_dot, cmd.velocity, cmd.velocity_dot, achieved), kept, strict=True):
        np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError, match="batch shape changed"):
        law.step(*sample(0, 3), DT)
    with pytest.raises(ValueError, match="dt must be > 0"):
        law.step(est, cmd, 0.0)
    for bad in ({"soft_start_sigma": -1.0}, {"accel_source": "raw"}, {"anti_windup": "maybe"},
                {"accel_time_constant": 0.0}, {"anti_windup_tolerance": math.nan}):
        with pytest.raises(ValueError):
            make("SMC", **bad)
    with pytest.raises(ValueError, match="Gamma"):
        make("SMC", Gamma=0.0)
    with pytest.raises(ValueError, match="limit"):
        make("SAT", limit=(1.0, -1.0, 0.03))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("source", ["estimate", "model", "filtered"])
@pytest.mark.parametrize("anti_windup", ["conditional", "off"])
@pytest.mark.parametrize("model", [PAPER, BLUEROV], ids=["decoupled", "coupled"])
def test_one_vehicle_equals_a_batch_of_one(kind, source, anti_windup, model):
    """One vehicle (shape (3,)) and the same vehicle as a batch of one ((1, 3)) run the same
    kernel: the same numbers (every internal too), through engage, saturation shortfalls and the
    estimator's nu_dot."""
    rng = np.random.default_rng(7)
    single = make(kind, model, accel_source=source, anti_windup=anti_windup)
    batch = make(kind, model, accel_source=source, anti_windup=anti_windup)
    achieved = None
    for k in range(200):
        nu, vc, vc_dot = rng.normal(scale=0.5, size=(3, 3))
        acc = None if k % 4 == 0 else rng.normal(size=3)
        if k == 120:
            single.reset()
            batch.reset()
            achieved = None
        tau_1, int_1 = single.step(Estimate(np.zeros(3), nu, acc), command(vc, vc_dot), DT, achieved)
        tau_n, int_n = batch.step(Estimate(np.zeros((1, 3)), nu[None], None if acc is None else acc[None]),
                                  command(vc[None], vc_dot[None]), DT,
                                  None if achieved is None else achieved[None])
        assert tau_1.shape == (3,) and tau_n.shape == (1, 3)
        np.testing.assert_array_equal(tau_1, tau_n[0])
        assert int_1.keys() == int_n.keys()
        for key in int_1:
            np.testing.assert_array_equal(int_1[key], int_n[key][0], err_msg=key)
        # a shortfall on some axes now and then (anti-windup), else the command achieved
        achieved = tau_1 * np.where(rng.random(3) < 0.3, 0.5, 1.0) if k % 3 else None
