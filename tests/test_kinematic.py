"""Kinematic laws CB (paper eq. 8) and BB (eq. 11) as docs/control-law.md reads them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.control import (
    BioinspiredBackstepping,
    ConventionalBackstepping,
    controller_settings,
    shunting_rate,
)
from autopilot.guidance import paper_circle, paper_straight
from autopilot.state import Estimate, NonFiniteInputError, Reference
from autopilot.vehicle.model import body_to_ned

DT = 0.01
SETTINGS = controller_settings()  # the bundled config/controller.yaml: the paper's gains
K_A, K_B = SETTINGS.kinematic["k_a"], SETTINGS.kinematic["k_b"]


def cb(**options):
    """CB with the paper's gains and options, ``options`` overriding any of them."""
    return ConventionalBackstepping(**{**SETTINGS.kinematic, **options})


def bb(**options):
    """BB with the paper's gains, shunting model and options, ``options`` overriding any of them."""
    return BioinspiredBackstepping(**{**SETTINGS.kinematic, **SETTINGS.shunting, **options})


def laws(**options):
    return [cb(**options), bb(**options)]


def fly_kinematics(law, path, eta0, t_end, dt=DT):
    """Perfect velocity tracking: V_a = V_c, pose integrated exactly over each step (RK4 of
    eta_dot = J(psi) V_c with V_c held). Yields (t, estimate, output) per step."""
    eta, nu = np.asarray(eta0, dtype=float), np.zeros(3)
    for k in range(round(t_end / dt)):
        t = k * dt
        # The command depends on nu only through V_c_dot; feed back the previous command.
        out = law.step(Estimate(eta, nu, None, t), path.sample(t), dt)
        yield t, eta, out
        nu = out.velocity

        def f(e, v=nu):
            return body_to_ned(e[2], v)
        k1 = f(eta)
        k2 = f(eta + 0.5 * dt * k1)
        k3 = f(eta + 0.5 * dt * k2)
        k4 = f(eta + dt * k3)
        eta = eta + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@pytest.mark.parametrize("path", [paper_straight(), paper_circle()], ids=["straight", "circle"])
@pytest.mark.parametrize("law", laws(), ids=["CB", "BB"])
def test_perfect_tracking_gives_the_designed_error_dynamics(law, path):
    """e_x_dot = -k_a q1, e_y_dot = -k_a q2, e_psi_dot = -k_b q3 (q = e for CB, L for BB)."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        eta = rng.normal(scale=[5.0, 5.0, 2.0])
        t = rng.uniform(0, 60)
        law.reset()
        ref = path.sample(t)
        out = law.step(Estimate(eta, np.zeros(3), None, t), ref, DT)
        q = out.internals["L_kin"] if law.name == "BB" else out.internals["e_ned"]
        e_dot = ref.eta_dot - body_to_ned(eta[2], out.velocity)  # vehicle moving at V_c
        np.testing.assert_allclose(e_dot, -np.array([K_A, K_A, K_B]) * q, rtol=0, atol=1e-12)


def test_cb_error_decays_exponentially_under_perfect_tracking():
    """Continuous perfect tracking (V_c re-evaluated inside every RK4 stage; CB keeps no state
    that V_c depends on): e(t) = e(0) exp(-diag(k_a, k_a, k_b) t)."""
    law, path, dt = cb(), paper_circle(), 0.01

    def eta_dot(eta, t):
        output, _ = law.compute(Estimate(eta, np.zeros(3)), path.sample(t), dt)
        return body_to_ned(eta[2], output.velocity)

    eta = np.array([0.0, 0.0, 0.5])
    e0 = path.sample(0.0).eta - eta
    for k in range(300):
        t = k * dt
        k1 = eta_dot(eta, t)
        k2 = eta_dot(eta + 0.5 * dt * k1, t + 0.5 * dt)
        k3 = eta_dot(eta + 0.5 * dt * k2, t + 0.5 * dt)
        k4 = eta_dot(eta + dt * k3, t + dt)
        eta = eta + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    e = path.sample(3.0).eta - eta
    np.testing.assert_allclose(e, e0 * np.exp(-np.array([K_A, K_A, K_B]) * 3.0), rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("path", [paper_straight(), paper_circle()], ids=["straight", "circle"])
def test_bb_lyapunov_function_decreases_under_perfect_tracking(path):
    """V_p = 1/2 |e|^2 + k_a/(2 B1) L1^2 + k_a/(2 B2) L2^2 + k_b/(2 B3) L3^2 (paper §3.2, eq. 22):
    along the run its derivative (vehicle moving at V_c, L moving by eq. 7) is
    -sum k_i/B_i (A_i + |e_i|) L_i^2 <= 0, and V_p falls to nothing."""
    law = bb()
    gains = np.array([K_A, K_A, K_B])
    values = []
    for t, eta, out in fly_kinematics(law, path, [0.0, 0.0, 0.0], 20.0):
        e, L = out.internals["e_ned"], out.internals["L_kin"]
        e_dot = path.sample(t).eta_dot - body_to_ned(eta[2], out.velocity)
        V_dot = e @ e_dot + np.sum(gains * L * shunting_rate(L, e, law.A, law.B, law.D))
        assert V_dot == pytest.approx(-np.sum(gains * (law.A + np.abs(e)) * L**2), abs=1e-12)
        assert V_dot <= 0.0
        values.append(0.5 * e @ e + 0.5 * np.sum(gains * L**2))
    assert values[-1] < 1e-3 * values[0]


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-1e4, 1e4), y=st.floats(-1e4, 1e4), psi=st.floats(-10, 10), t=st.floats(0, 100))
def test_bb_speed_at_engage_is_bounded_whatever_the_error(x, y, psi, t):
    for path in (paper_straight(), paper_circle()):
        ref = path.sample(t)
        out = bb().step(Estimate(np.array([x, y, psi]), np.zeros(3)), ref, DT)
        V_r = ref.body_velocity
        bound = math.hypot(V_r[0], V_r[1]) + K_A * (1.0 + 1.0)
        assert abs(out.velocity[0]) <= bound + 1e-12
        assert abs(out.velocity[1]) <= bound + 1e-12
        assert abs(out.velocity[2]) <= abs(V_r[2]) + K_B * 1.0 + 1e-12


def test_bb_speed_stays_bounded_along_a_run_and_cb_grows_with_the_error():
    path = paper_straight()
    bound = 0.4 * math.sqrt(2) + K_A * 2.0
    law = bb()
    for _, _, out in fly_kinematics(law, path, [-50.0, 80.0, 2.0], 5.0):
        assert np.all(np.abs(out.velocity[:2]) <= bound)
    first = []
    for scale in (1.0, 10.0, 1000.0):
        eta = np.array([-scale, scale, 0.0])
        out = cb().step(Estimate(eta, np.zeros(3)), path.sample(0.0), DT)
        speed = np.hypot(*out.velocity[:2])
        error = np.hypot(*(path.sample(0.0).eta - eta)[:2])
        assert speed >= K_A * error - 0.4 * math.sqrt(2)
        first.append(speed)
    assert first[0] < first[1] < first[2]
    assert first[2] > 100 * bound


@pytest.mark.parametrize("name", ["CB", "BB"])
@pytest.mark.parametrize("path", [paper_straight(), paper_circle()], ids=["straight", "circle"])
def test_analytic_vc_dot_is_the_time_derivative_of_vc(name, path):
    law = laws()[name == "BB"]
    dt = 1e-3
    outs = [out for _, _, out in fly_kinematics(law, path, [1.0, -2.0, 0.5], 2.0, dt)]
    vc = np.array([o.velocity for o in outs])
    vc_dot = np.array([o.velocity_dot for o in outs])
    numeric = (vc[2:] - vc[:-2]) / (2 * dt)
    scale = np.abs(vc_dot).max(axis=0)
    np.testing.assert_allclose(numeric[50:], vc_dot[1:-1][50:], rtol=0, atol=2e-3 * scale.max())


def test_filtered_vc_dot_starts_at_zero_and_follows_the_analytic_one():
    path = paper_circle()
    analytic = bb()
    filtered = bb(vc_dot_source="filtered", vc_dot_time_constant=0.05)
    runs = [list(fly_kinematics(law, path, [4.0, 8.0, 0.2], 10.0)) for law in (analytic, filtered)]
    np.testing.assert_array_equal(runs[1][0][2].velocity_dot, 0.0)
    for (_, _, a), (_, _, f) in zip(runs[0][500:], runs[1][500:], strict=True):
        np.testing.assert_allclose(a.velocity, f.velocity)  # same V_c
        np.testing.assert_allclose(f.velocity_dot, a.velocity_dot, atol=2e-3)


def test_heading_error_is_wrapped():
    ref = Reference(np.array([0.0, 0.0, 3.1]), np.zeros(3), np.zeros(3))
    out = cb().step(Estimate(np.array([0.0, 0.0, -3.1]), np.zeros(3)), ref, DT)
    assert out.internals["e_ned"][2] == pytest.approx(6.2 - 2 * math.pi)
    assert out.velocity[2] == pytest.approx(K_B * (6.2 - 2 * math.pi))


# -- the contract every law keeps --------------------------------------------------------------

def inputs(n: int | None = None, k: int = 0):
    eta = np.array([0.3, -0.5, 0.2]) + 0.01 * k
    nu = np.array([0.1, 0.2, -0.05])
    ref = paper_circle().sample(k * DT)
    if n is None:
        return Estimate(eta, nu), ref
    return (Estimate(np.tile(eta, (n, 1)), np.tile(nu, (n, 1))),
            Reference(*(np.tile(a, (n, 1)) for a in (ref.eta, ref.eta_dot, ref.eta_ddot))))


@pytest.mark.parametrize("source", ["analytic", "filtered"])
@pytest.mark.parametrize("index", [0, 1], ids=["CB", "BB"])
def test_deterministic_resettable_and_batched(index, source):
    fresh = lambda: laws(vc_dot_source=source)[index]  # noqa: E731
    a, b = fresh(), fresh()
    run_a = [a.step(*inputs(k=k), DT) for k in range(20)]
    run_b = [b.step(*inputs(k=k), DT) for k in range(20)]
    a.reset()
    run_c = [a.step(*inputs(k=k), DT) for k in range(20)]
    batch = fresh()
    run_n = [batch.step(*inputs(7, k), DT) for k in range(20)]
    for x, y, z, n in zip(run_a, run_b, run_c, run_n, strict=True):
        for field in ("velocity", "velocity_dot"):
            np.testing.assert_array_equal(getattr(x, field), getattr(y, field))
            np.testing.assert_array_equal(getattr(x, field), getattr(z, field))
            assert getattr(n, field).shape == (7, 3)
            np.testing.assert_allclose(getattr(n, field), np.tile(getattr(x, field), (7, 1)),
                                       rtol=1e-12, atol=1e-12)
    assert not np.allclose(run_a[0].velocity, run_a[-1].velocity)  # the law is not stuck


@pytest.mark.parametrize("index", [0, 1], ids=["CB", "BB"])
@pytest.mark.parametrize("where", ["eta", "nu", "ref.eta", "ref.eta_dot", "ref.eta_ddot", "dt"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_input_raises_and_leaves_the_state_alone(index, where, bad):
    law, twin = laws()[index], laws()[index]
    law.step(*inputs(k=0), DT)
    twin.step(*inputs(k=0), DT)
    est, ref = inputs(k=1)
    dt = DT
    if where == "dt":
        dt = bad
    elif where.startswith("ref."):
        field = where[4:]
        arr = getattr(ref, field).copy()
        arr[1] = bad
        ref = Reference(**{**ref.__dict__, field: arr})
    else:
        arr = getattr(est, where).copy()
        arr[2] = bad
        est = Estimate(**{**est.__dict__, where: arr})
    with pytest.raises(NonFiniteInputError, match=r"NaN or infinite|not finite"):
        law.step(est, ref, dt)
    a, b = law.step(*inputs(k=1), DT), twin.step(*inputs(k=1), DT)
    np.testing.assert_array_equal(a.velocity, b.velocity)
    np.testing.assert_array_equal(a.velocity_dot, b.velocity_dot)


def test_inputs_are_not_mutated_and_batch_shape_is_fixed_until_reset():
    law = bb()
    est, ref = inputs(3)
    kept = [a.copy() for a in (est.eta, est.nu, ref.eta, ref.eta_dot, ref.eta_ddot)]
    out = law.step(est, ref, DT)
    for a, b in zip((est.eta, est.nu, ref.eta, ref.eta_dot, ref.eta_ddot), kept, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not any(np.shares_memory(out.velocity, a) for a in kept)
    with pytest.raises(ValueError, match="batch shape changed"):
        law.step(*inputs(4), DT)
    law.reset()
    assert law.step(*inputs(4), DT).velocity.shape == (4, 3)


def test_a_batch_may_share_one_reference():
    est, ref = inputs(5)
    single_ref = paper_circle().sample(0.0)
    a = bb().step(est, ref, DT)
    b = bb().step(est, single_ref, DT)
    np.testing.assert_allclose(a.velocity, b.velocity, rtol=1e-15)


@pytest.mark.parametrize("kwargs", [{"k_a": 0.0}, {"k_b": -1.0}, {"k_a": math.nan},
                                    {"vc_dot_source": "raw"}, {"vc_dot_time_constant": 0.0}])
def test_bad_gains_are_rejected(kwargs):
    with pytest.raises(ValueError):
        cb(**kwargs)
    with pytest.raises(ValueError, match="A must be"):
        bb(A=(1.0, 0.0, 1.0))
