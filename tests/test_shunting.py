"""The shunting model's exact step (paper eq. 6-7, docs/control-law.md): bounded, convergent, exact."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.control.shunting import shunting_equilibrium, shunting_rate, shunting_step

positive = st.floats(0.01, 100.0)


@settings(max_examples=300, deadline=None)
@given(L0=st.floats(0.0, 1.0), e=st.floats(-1e6, 1e6), h=st.floats(0.0, 10.0),
       A=positive, B=positive, D=positive)
def test_output_stays_inside_bounds_for_any_input_and_step(L0, e, h, A, B, D):
    start = -D + L0 * (B + D)  # anywhere in [-D, B]
    L = shunting_step(start, e, A, B, D, h)
    assert -D <= L <= B
    # and it never moves away from the equilibrium it is heading for
    target = shunting_equilibrium(e, A, B, D)
    assert abs(L - target) <= abs(start - target) + 1e-12


@settings(max_examples=100, deadline=None)
@given(e=st.floats(-1e6, 1e6), A=positive, B=positive, D=positive)
def test_repeated_steps_stay_bounded_from_the_rails(e, A, B, D):
    L = np.array([-D, B, 0.0])
    for _ in range(20):
        L = shunting_step(L, e, A, B, D, 10.0)
        assert np.all(L >= -D) and np.all(L <= B)


def test_constant_input_converges_to_the_equilibrium():
    A, B, D = np.array([4.0, 3.0, 1.0]), np.array([1.0, 2.0, 0.5]), np.array([1.0, 0.5, 2.0])
    e = np.array([3.0, -2.0, 0.7])
    L = np.zeros(3)
    for _ in range(2000):
        L = shunting_step(L, e, A, B, D, 0.01)
    target = shunting_equilibrium(e, A, B, D)
    np.testing.assert_allclose(L, target, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(shunting_rate(target, e, A, B, D), 0.0, atol=1e-12)
    assert target[0] == 1.0 * 3.0 / 7.0 and target[1] < 0


def test_zero_input_decays_to_zero_at_the_passive_rate():
    A = np.array([4.0, 1.0, 0.5])
    L0 = np.array([0.9, -0.8, 0.3])
    for t in (0.1, 1.0, 5.0):
        np.testing.assert_allclose(shunting_step(L0, 0.0, A, 1.0, 1.0, t), L0 * np.exp(-A * t),
                                   rtol=1e-14)
    assert np.all(np.abs(shunting_step(L0, 0.0, A, 1.0, 1.0, 100.0)) < 1e-20)


def test_exact_step_matches_a_fine_integration_of_the_ode():
    A, B, D, e, L0, h = 4.0, 1.0, 1.0, 2.5, -0.3, 0.5
    L, n = L0, 20000
    for _ in range(n):  # RK4 with a tiny step as the reference solution
        k1 = shunting_rate(L, e, A, B, D)
        k2 = shunting_rate(L + 0.5 * h / n * k1, e, A, B, D)
        k3 = shunting_rate(L + 0.5 * h / n * k2, e, A, B, D)
        k4 = shunting_rate(L + h / n * k3, e, A, B, D)
        L = float(L + h / n / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
    assert abs(shunting_step(L0, e, A, B, D, h) - L) < 1e-12


def test_vectorised_over_a_batch_equals_element_by_element():
    rng = np.random.default_rng(1)
    L0 = rng.uniform(-1, 1, size=(50, 3))
    e = rng.normal(scale=100.0, size=(50, 3))
    A, B, D = np.array([4.0, 3.0, 2.0]), np.array([1.0, 2.0, 3.0]), np.array([3.0, 2.0, 1.0])
    before = (L0.copy(), e.copy())
    batch = shunting_step(L0, e, A, B, D, 0.05)
    for i in range(50):
        for j in range(3):
            assert batch[i, j] == shunting_step(L0[i, j], e[i, j], A[j], B[j], D[j], 0.05)
    np.testing.assert_array_equal(L0, before[0])  # inputs untouched
    np.testing.assert_array_equal(e, before[1])


def _plain_step(L, e, A, B, D, h):
    """The exact step as docs/control-law.md writes it (the reference for the buffered form)."""
    f, g = np.maximum(e, 0.0), np.maximum(-e, 0.0)
    a = A + f + g
    L_star = (B * f - D * g) / a
    return np.clip(L_star + (L - L_star) * np.exp(-a * h), -D, B)


def test_array_forms_equal_the_plain_formula_and_the_scalar_kernels():
    """shunting_step, shunting_rate and shunting_equilibrium (the scalar kernels looped over the
    broadcast) give the plain numpy formula's values, for a batch, zero errors and engage (L = 0):
    the rate and the fixed point to the last bit, the step to 1e-15 (numpy's SIMD exp may round
    1 ulp away from math.exp, which the kernels use), and each element is the scalar kernel's."""
    from autopilot.control.shunting import shunting_derivative, shunting_exact, shunting_fixed_point

    rng = np.random.default_rng(5)
    A, B, D = rng.uniform(0.1, 5.0, size=(3, 3))
    e = rng.normal(scale=3.0, size=(500, 3))
    e[::7] = 0.0
    L = rng.uniform(-1.0, 1.0, size=(500, 3)) * np.minimum(B, D)
    for h in (0.0, 0.01, 0.3, 10.0):
        np.testing.assert_allclose(shunting_step(L, e, A, B, D, h), _plain_step(L, e, A, B, D, h),
                                   rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(shunting_step(0.0, e, A, B, D, h), _plain_step(0.0, e, A, B, D, h),
                                   rtol=1e-15, atol=1e-15)
        step = shunting_step(L, e, A, B, D, h)
        for (i, j) in [(i, j) for i in range(60) for j in range(3)]:
            assert step[i, j] == shunting_exact(L[i, j], e[i, j], A[j], B[j], D[j], h)
    f, g = np.maximum(e, 0.0), np.maximum(-e, 0.0)
    np.testing.assert_array_equal(shunting_rate(L, e, A, B, D), -A * L + (B - L) * f - (D + L) * g)
    np.testing.assert_array_equal(shunting_equilibrium(e, A, B, D), (B * f - D * g) / (A + f + g))
    assert shunting_rate(L[0, 0], e[0, 0], A[0], B[0], D[0]) == shunting_derivative(
        L[0, 0], e[0, 0], A[0], B[0], D[0])
    assert shunting_equilibrium(e[1, 1], A[1], B[1], D[1]) == shunting_fixed_point(e[1, 1], A[1], B[1], D[1])
    assert isinstance(shunting_step(0.0, 0.5, 1.0, 2.0, 3.0, 0.1), float)  # scalars in, a scalar out
    # read-only and non-contiguous inputs are fine, and never modified
    ro = L.copy()
    ro.setflags(write=False)
    np.testing.assert_array_equal(shunting_step(ro[:, ::2], e[:, ::2], A[::2], B[::2], D[::2], 0.1),
                                  step_ref := shunting_step(L[:, ::2].copy(), e[:, ::2].copy(),
                                                            A[::2], B[::2], D[::2], 0.1))
    assert step_ref.shape == (500, 2)


def test_compiled_scalar_kernels_equal_their_plain_python():
    """The compiled kernels (autopilot/jit.py) and their plain-Python source: the same values."""
    from autopilot.control.shunting import shunting_derivative, shunting_exact, shunting_fixed_point
    from autopilot.jit import plain

    rng = np.random.default_rng(11)
    for _ in range(2000):
        L, e = rng.uniform(-2.0, 2.0), rng.normal(scale=10.0) * (rng.random() < 0.9)
        A, B, D = rng.uniform(0.01, 10.0, size=3)
        h = rng.choice([0.0, 0.01, rng.uniform(0.0, 20.0)])
        assert shunting_exact(L, e, A, B, D, h) == plain(shunting_exact)(L, e, A, B, D, h)
        assert shunting_derivative(L, e, A, B, D) == plain(shunting_derivative)(L, e, A, B, D)
        assert shunting_fixed_point(e, A, B, D) == plain(shunting_fixed_point)(e, A, B, D)
