"""ArduSub's AP_Motors6DOF mixer model: factors against our geometry, PWM map, MOT_n_DIRECTION,
the frame-specific nonlinear bits, and the inverse used to express an allocation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.allocation import (
    AllocationConfig,
    ArduSubMixer,
    MixerInputs,
    express_allocation,
    load_allocator,
    load_layout,
    mixer_for_layout,
    motor_outputs,
)
from autopilot.allocation.ardusub import FRAME_FACTORS, HORIZONTAL_INPUTS, INPUTS

# AP_Motors6DOF.cpp setup_motors(), SUB_FRAME_VECTORED: (roll, pitch, yaw, throttle, forward, lateral)
VECTORED_SOURCE = [
    [0, 0, 1, 0, -1, 1],
    [0, 0, -1, 0, -1, -1],
    [0, 0, -1, 0, 1, 1],
    [0, 0, 1, 0, 1, -1],
    [1, 0, 0, -1, 0, 0],
    [-1, 0, 0, -1, 0, 0],
]
VECTORED_6DOF_EXTRA = [[1, -1, 0, -1, 0, 0], [-1, -1, 0, -1, 0, 0], [1, 1, 0, -1, 0, 0], [-1, 1, 0, -1, 0, 0]]


def test_factors_are_ardusubs() -> None:
    np.testing.assert_array_equal(ArduSubMixer("vectored").factors, VECTORED_SOURCE)
    np.testing.assert_array_equal(ArduSubMixer("vectored_6dof").factors,
                                  VECTORED_SOURCE[:4] + VECTORED_6DOF_EXTRA)


@pytest.mark.parametrize("vehicle", ["bluerov2", "bluerov2_heavy"])
@pytest.mark.parametrize(("axis", "tau", "factor"), [
    ("surge", [10.0, 0.0, 0.0], "forward"),
    ("sway", [0.0, 10.0, 0.0], "lateral"),
    ("yaw", [0.0, 0.0, 1.0], "yaw"),
])
def test_geometry_allocation_signs_match_ardusub_factors(vehicle: str, axis: str, tau: list[float],
                                                          factor: str) -> None:
    alloc = load_allocator(vehicle, AllocationConfig())
    mixer = mixer_for_layout(alloc.layout)
    r = alloc.allocate(tau)
    per_motor = motor_outputs(alloc.layout, r.thrusts, mixer.n_motors)
    expected = mixer.factors[:, INPUTS.index(factor)]
    np.testing.assert_array_equal(np.sign(np.round(per_motor, 12)), expected, err_msg=f"{vehicle} {axis}")


@pytest.mark.parametrize("vehicle", ["bluerov2", "bluerov2_heavy"])
def test_vertical_thruster_geometry_matches_throttle_roll_pitch_factors(vehicle: str) -> None:
    layout = load_layout(vehicle)
    mixer = mixer_for_layout(layout)
    B = layout.wrench_matrix()
    for i, t in enumerate(layout.thrusters):
        assert t.motor is not None
        f = mixer.factors[t.motor - 1]
        # throttle +1 is up (body FRD -Z); roll right is +K; pitch up is +M
        assert np.sign(round(-B[2, i], 12)) == f[3], t.name
        assert np.sign(round(B[3, i], 12)) == f[0], t.name
        assert np.sign(round(B[4, i], 12)) == f[1], t.name


def test_outputs_pwm_and_clamp() -> None:
    mixer = ArduSubMixer("vectored")
    out = mixer.outputs(MixerInputs(forward=0.5))
    np.testing.assert_allclose(out, [-0.5, -0.5, 0.5, 0.5, 0.0, 0.0])
    assert mixer.pwm(MixerInputs(forward=0.5)).tolist() == [1300, 1300, 1700, 1700, 1500, 1500]
    big = mixer.outputs(MixerInputs(forward=1.0, lateral=1.0, yaw=1.0))
    assert np.all(np.abs(big) <= 1.0) and big[0] == 1.0  # M1: -1 + 1 + 1 clamps at +1
    pwm = mixer.pwm(MixerInputs(forward=5.0, lateral=-3.0, yaw=np.nan, throttle=2.0))
    assert np.all((pwm >= 1100) & (pwm <= 1900)) and pwm.dtype.kind == "i"


def test_motor_direction_reverses_that_motor_only() -> None:
    normal = ArduSubMixer("vectored").outputs(MixerInputs(forward=0.3, yaw=0.2))
    flipped = ArduSubMixer("vectored", (1, -1, 1, 1, 1, 1)).outputs(MixerInputs(forward=0.3, yaw=0.2))
    np.testing.assert_allclose(flipped, normal * np.array([1, -1, 1, 1, 1, 1]))


def test_vectored_forward_vertical_decoupling() -> None:
    mixer = ArduSubMixer("vectored")
    out = mixer.outputs(MixerInputs(forward=0.8, throttle=0.5))
    # going forward, the "rear" thrusters M3/M4 carry at most 1 - 1.0 * 0.5 of forward
    np.testing.assert_allclose(out, [-0.8, -0.8, 0.5, 0.5, -0.5, -0.5])
    out = mixer.outputs(MixerInputs(forward=-0.8, throttle=0.5))
    np.testing.assert_allclose(out[:4], [0.5, 0.5, -0.8, -0.8])
    assert ArduSubMixer("vectored", forward_vertical_coupling=0.0).outputs(
        MixerInputs(forward=0.8, throttle=0.5))[2] == pytest.approx(0.8)


def test_vectored_6dof_normalises_each_mix() -> None:
    out = ArduSubMixer("vectored_6dof").outputs(MixerInputs(forward=1.0, yaw=1.0))
    np.testing.assert_allclose(out[:4], [0.0, -1.0, 0.0, 1.0])  # (yaw + forward) / 2
    out = ArduSubMixer("vectored_6dof").outputs(MixerInputs(throttle=1.0, roll=1.0))
    np.testing.assert_allclose(out[4:], [0.0, -1.0, 0.0, -1.0])  # (roll + throttle factors) * 1 / 2


small = st.floats(-0.3, 0.3)


@pytest.mark.parametrize("frame", ["vectored", "vectored_6dof"])
@settings(max_examples=150, deadline=None, derandomize=True)
@given(roll=small, pitch=small, yaw=small, throttle=small, forward=small, lateral=small)
def test_inverse_is_exact_on_the_mixers_range(frame: str, roll: float, pitch: float, yaw: float,
                                              throttle: float, forward: float, lateral: float) -> None:
    mixer = ArduSubMixer(frame, (1, -1, 1, -1) + (1,) * (mixer_size(frame) - 4))
    pitch = pitch if frame == "vectored_6dof" else 0.0  # no pitch authority on the vectored frame
    throttle = throttle if frame == "vectored_6dof" else 0.0  # keep the decoupling inactive
    inputs = MixerInputs(roll, pitch, yaw, throttle, forward, lateral)
    sol = mixer.inverse(mixer.outputs(inputs))
    np.testing.assert_allclose(sol.inputs.as_array(), inputs.as_array(), atol=1e-12)
    assert sol.max_residual < 1e-12
    horizontal = mixer.inverse(mixer.outputs(inputs), HORIZONTAL_INPUTS, given=inputs)
    assert (horizontal.inputs.forward, horizontal.inputs.lateral, horizontal.inputs.yaw) == pytest.approx(
        (forward, lateral, yaw), abs=1e-12)


def mixer_size(frame: str) -> int:
    return ArduSubMixer(frame).n_motors


def test_inverse_reports_what_ardusub_cannot_reproduce() -> None:
    mixer = ArduSubMixer("vectored")
    # all four horizontal motors forward: no forward/lateral/yaw mix makes that
    sol = mixer.inverse([0.4, 0.4, 0.4, 0.4, 0.0, 0.0], HORIZONTAL_INPUTS)
    assert sol.inputs.forward == pytest.approx(0.0) and sol.max_residual == pytest.approx(0.4)
    sol = mixer.inverse([np.nan, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert np.all(np.isfinite(sol.outputs)) and np.all(np.isfinite(sol.inputs.as_array()))
    with pytest.raises(ValueError, match="6 motor outputs"):
        mixer.inverse([0.0, 0.0])


def test_express_allocation_compensates_the_curve_and_reports_the_residual() -> None:
    alloc = load_allocator("bluerov2", AllocationConfig())
    mixer = mixer_for_layout(alloc.layout)
    r = alloc.allocate([10.0, 0.0, 0.0])  # pure surge
    sol = express_allocation(r, alloc.layout, mixer)
    a, b = r.commands[0], r.commands[2]  # front pair reverse, rear pair forward (T200 asymmetric)
    assert a < 0 < b and abs(a) != pytest.approx(abs(b))
    # ArduSub's forward input is the antisymmetric part; the symmetric part it cannot make
    assert sol.inputs.forward == pytest.approx((b - a) / 2)
    assert sol.inputs.lateral == pytest.approx(0.0, abs=1e-12)
    assert sol.inputs.yaw == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(sol.residual[:4], (a + b) / 2)
    # through ArduSub and the T200s the vehicle still gets (nearly) the surge asked for
    wrench = alloc.allocation_matrix @ alloc.layout.thrusts_from_commands(sol.outputs)
    assert wrench[0] == pytest.approx(10.0, rel=0.1) and abs(wrench[1]) < 1e-9 and abs(wrench[2]) < 0.1


def test_mixer_for_layout_needs_an_ardusub_frame() -> None:
    with pytest.raises(ValueError, match="no ArduSub frame"):
        mixer_for_layout(load_layout("paper_uuv"))
    heavy = mixer_for_layout(load_layout("bluerov2_heavy"))
    assert heavy.frame == "vectored_6dof" and heavy.n_motors == 8


def test_vectored_mix_is_the_factor_matrix_with_the_rear_forward_limited():
    """The vectored frame's outputs (``mix_kernel``) are ArduSub's
    ``output_armed_stabilizing_vectored`` written out as matrices: ``F x`` with the rear
    thrusters' forward limited to ``1 - MOT_FV_CPLNG_K |throttle|``, then MOT_n_DIRECTION and the
    clamp; forward coupling, zero and non-finite inputs included."""
    rng = np.random.default_rng(11)
    F = np.array(FRAME_FACTORS["vectored"], dtype=float)
    coupling = np.array([-1.0, -1.0, 1.0, 1.0, 0.0, 0.0])
    for dirs in ((1, 1, 1, 1, 1, 1), (1, -1, -1, 1, -1, 1)):
        mixer = ArduSubMixer("vectored", dirs, forward_vertical_coupling=0.7)
        for _ in range(2000):
            v = rng.normal(scale=0.8, size=6)
            v[rng.random(6) < 0.2] = 0.0
            if rng.random() < 0.05:
                v[rng.integers(6)] = rng.choice([np.nan, np.inf, -np.inf])
            x = np.clip(np.where(np.isfinite(v), v, 0.0), -1.0, 1.0)
            forward, throttle = x[4], x[3]
            limit = max(0.0, 1.0 - 0.7 * abs(throttle))
            rear = (coupling != 0.0) & ((coupling < 0) == (forward < 0)) & (forward != 0.0)
            fwd = np.where(rear, np.clip(forward, -limit, limit), forward)
            mix = (x[0] * F[:, 0] + x[1] * F[:, 1] + x[2] * F[:, 2]) + (
                x[3] * F[:, 3] + fwd * F[:, 4] + x[5] * F[:, 5])
            expected = np.clip(np.asarray(dirs, dtype=float) * mix, -1.0, 1.0)
            np.testing.assert_allclose(mixer.outputs(MixerInputs(*v)), expected, rtol=0.0, atol=1e-15)
