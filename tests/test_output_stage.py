"""Output stages (autopilot/output.py): allocated thrusts -> MANUAL_CONTROL / RC override /
passthrough PWM, checked the way ArduSub reads them.

The reference for "what ArduSub does with this message" is the mixer model
(:class:`autopilot.allocation.ardusub.ArduSubMixer`, AP_Motors6DOF): MANUAL_CONTROL x/y/r in
+-1000 are scaled by the pilot gain (full stick = gain), RC ch5/ch6/ch4 give (PWM - 1500) / 400
directly; the mixer's integer PWM per motor goes through each thruster's curve back to thrust
(N), and the allocation matrix gives the body FRD wrench [X N, Y N, N N m].
"""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.allocation import AllocationConfig, Allocator, MixerInputs, load_allocator
from autopilot.ardusub.rc import RC_IGNORE
from autopilot.core.output import (
    ManualControlOutput,
    PassthroughOutput,
    RcOverrideOutput,
    Setpoint,
    build_output,
)

NEUTRAL_MANUAL = (0, 0, 500, 0)
# Wrenches the BlueROV2 can produce without saturating (N, N, N m; body FRD).
WITHIN_LIMITS = [(20.0, 0.0, 0.0), (0.0, -15.0, 0.0), (0.0, 0.0, 3.0), (25.0, 10.0, -2.0),
                 (-12.0, 8.0, 1.5), (5.0, 5.0, 0.5)]


def _motor(motor: int | None) -> int:
    """A thruster's ArduSub motor number (every bundled ArduSub thruster has one)."""
    assert motor is not None
    return motor


@pytest.fixture(scope="module")
def allocator() -> Allocator:
    return load_allocator("bluerov2", AllocationConfig.load())


def roundtrip(msg: mavlink2.MAVLink_message) -> mavlink2.MAVLink_message:
    """Pack with our ids and parse back, as the vehicle receives it."""
    tx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=191)
    rx = mavlink2.MAVLink(None)
    parsed = rx.parse_buffer(msg.pack(tx))
    assert parsed is not None and len(parsed) == 1
    return parsed[0]


def wrench_from_inputs(stage: ManualControlOutput | RcOverrideOutput, inputs: MixerInputs) -> np.ndarray:
    """What ArduSub does with mixer inputs: integer PWM per motor -> thrust per thruster -> wrench."""
    pwm_by_motor = stage.mixer.pwm(inputs)
    layout = stage.layout
    pwm = np.array([pwm_by_motor[_motor(t.motor) - 1] for t in layout.thrusters], dtype=float)
    return stage.allocator.allocation_matrix @ layout.thrusts_from_pwm(pwm)


def manual_inputs(msg: mavlink2.MAVLink_message, gain: float) -> MixerInputs:
    return MixerInputs(forward=msg.x / 1000 * gain, lateral=msg.y / 1000 * gain, yaw=msg.r / 1000 * gain)


def rc_inputs(msg: mavlink2.MAVLink_message) -> MixerInputs:
    def value(pwm: int) -> float:
        return (pwm - 1500) / 400

    return MixerInputs(yaw=value(msg.chan4_raw), forward=value(msg.chan5_raw), lateral=value(msg.chan6_raw))


def tolerance(tau: np.ndarray) -> float:
    """Integer sticks and PWM, the 4-thrusters-3-inputs fit and the dead band: 6 % + 0.6 N."""
    return 0.06 * float(np.max(np.abs(tau))) + 0.6


# ------------------------------------------------------------------------------------- neutral

def test_manual_neutral_is_exactly_neutral(allocator: Allocator) -> None:
    stage = ManualControlOutput(allocator, target_system=1, pilot_gain=0.5)
    for sp in (stage.neutral(), stage.setpoint(None), stage.setpoint(allocator.allocate([0.0, 0.0, 0.0]))):
        msg = roundtrip(sp.message)
        assert msg.get_type() == "MANUAL_CONTROL" and msg.target == 1
        assert (msg.x, msg.y, msg.z, msg.r) == NEUTRAL_MANUAL and msg.buttons == 0
        np.testing.assert_array_equal(sp.achieved_tau, 0.0)
        assert sp.values == (0.0, 0.0, 0.0)


def test_rc_neutral_holds_1500_on_ch4_to_6_and_ignores_the_rest(allocator: Allocator) -> None:
    stage = RcOverrideOutput(allocator, target_system=1)
    msg = roundtrip(stage.neutral().message)
    assert msg.get_type() == "RC_CHANNELS_OVERRIDE"
    channels = [getattr(msg, f"chan{i}_raw") for i in range(1, 19)]
    assert channels[3:6] == [1500, 1500, 1500]
    assert all(c == RC_IGNORE for i, c in enumerate(channels) if i not in (3, 4, 5))


def test_passthrough_neutral_is_1500_on_every_thruster_channel(allocator: Allocator) -> None:
    channels = (9, 10, 11, 12, 13, 14)
    stage = PassthroughOutput(allocator, 1, channels=channels)
    msg = roundtrip(stage.neutral().message)
    for ch in range(1, 19):
        assert getattr(msg, f"chan{ch}_raw") == (1500 if ch in channels else RC_IGNORE)
    np.testing.assert_array_equal(stage.neutral().achieved_tau, 0.0)


# ----------------------------------------------------------------- wrench -> ArduSub -> wrench

@pytest.mark.parametrize("tau", WITHIN_LIMITS)
@pytest.mark.parametrize("gain", [0.5, 1.0])
def test_manual_control_reproduces_the_allocated_wrench(allocator: Allocator, tau: tuple[float, ...],
                                                        gain: float) -> None:
    result = allocator.allocate(tau)
    assert result.ok and not result.saturated
    stage = ManualControlOutput(allocator, 1, pilot_gain=gain)
    sp = stage.setpoint(result)
    msg = roundtrip(sp.message)
    assert msg.z == 500 and all(-1000 <= v <= 1000 for v in (msg.x, msg.y, msg.r))
    produced = wrench_from_inputs(stage, manual_inputs(msg, gain))
    np.testing.assert_allclose(produced, result.wrench, atol=tolerance(np.asarray(tau)))
    # The stage's own claim of the achieved wrench (used by anti-windup and the estimator) is
    # what the wire produces, up to the integer rounding of sticks and PWM.
    np.testing.assert_allclose(sp.achieved_tau, produced, atol=tolerance(np.asarray(tau)))


@pytest.mark.parametrize("tau", WITHIN_LIMITS)
def test_rc_override_reproduces_the_allocated_wrench(allocator: Allocator, tau: tuple[float, ...]) -> None:
    result = allocator.allocate(tau)
    stage = RcOverrideOutput(allocator, 1)
    msg = roundtrip(stage.setpoint(result).message)
    assert all(1100 <= getattr(msg, f"chan{c}_raw") <= 1900 for c in (4, 5, 6))
    assert msg.chan1_raw == msg.chan2_raw == msg.chan3_raw == RC_IGNORE
    produced = wrench_from_inputs(stage, rc_inputs(msg))
    np.testing.assert_allclose(produced, result.wrench, atol=tolerance(np.asarray(tau)))


def test_manual_direction_of_forward_lateral_yaw(allocator: Allocator) -> None:
    """Surge, sway and yaw demands land on x, y and r with their signs (body FRD)."""
    stage = ManualControlOutput(allocator, 1)
    for axis, field in enumerate(("x", "y", "r")):
        for sign in (1.0, -1.0):
            tau = np.zeros(3)
            tau[axis] = sign * (20.0 if axis < 2 else 2.0)
            msg = roundtrip(stage.setpoint(allocator.allocate(tau)).message)
            main = getattr(msg, field)
            others = [abs(getattr(msg, f)) for f in ("x", "y", "r") if f != field]
            assert np.sign(main) == sign and abs(main) > 5 * max([*others, 1]), (tau, msg)


# --------------------------------------------------------------------------------- pilot gain

def test_sticks_are_inputs_divided_by_the_pilot_gain(allocator: Allocator) -> None:
    result = allocator.allocate([10.0, -5.0, 1.0])
    full = ManualControlOutput(allocator, 1, pilot_gain=1.0).setpoint(result)
    half = ManualControlOutput(allocator, 1, pilot_gain=0.5).setpoint(result)
    assert not full.scaled and not half.scaled
    # the values are what is sent: whole thousandths of full stick
    np.testing.assert_allclose(np.array(half.values), 2.0 * np.array(full.values), atol=1e-3)
    m_full, m_half = roundtrip(full.message), roundtrip(half.message)
    for f, v in zip(("x", "y", "r"), half.values, strict=True):
        assert abs(getattr(m_half, f) - 2 * getattr(m_full, f)) <= 1
        assert getattr(m_half, f) == round(v * 1000)
    # the achieved wrench is ArduSub's mix of those integers: the same wrench to within one
    # stick count of either message, and close to the allocation's (a thruster asked for less
    # than the dead-band blend thrust gives less: autopilot/allocation/curves.py)
    np.testing.assert_allclose(half.achieved_tau, full.achieved_tau, atol=0.3)
    np.testing.assert_allclose(half.achieved_tau, result.wrench, atol=0.7)


def test_sticks_past_full_scale_keep_the_wrench_direction(allocator: Allocator) -> None:
    """A demand needing more than full stick at gain 0.3: all three scaled by one factor."""
    result = allocator.allocate([45.0, 20.0, 2.0])
    gain = 0.3
    stage = ManualControlOutput(allocator, 1, pilot_gain=gain)
    unscaled = np.array(ManualControlOutput(allocator, 1, pilot_gain=1.0).setpoint(result).values) / gain
    assert np.max(np.abs(unscaled)) > 1.0  # the case under test
    sp = stage.setpoint(result)
    assert sp.scaled
    sticks = np.array(sp.values)
    assert np.max(np.abs(sticks)) == pytest.approx(1.0)
    # one factor for all three, to the message's resolution (1/1000 of full stick)
    # (``unscaled`` comes from sticks rounded at gain 1, so its rounding is divided by the gain)
    np.testing.assert_allclose(sticks, unscaled / np.max(np.abs(unscaled)), atol=5e-4 + 5e-4 / gain)
    msg = roundtrip(sp.message)
    assert max(abs(msg.x), abs(msg.y), abs(msg.r)) == 1000
    # direction of the produced wrench = direction of the demanded one (within rounding)
    produced = wrench_from_inputs(stage, manual_inputs(msg, gain))
    cos = produced @ result.wrench / (np.linalg.norm(produced) * np.linalg.norm(result.wrench))
    assert cos > 0.99
    assert np.linalg.norm(sp.achieved_tau) < np.linalg.norm(result.wrench)


def test_build_output_passes_the_pilot_gain_only_to_manual_control(allocator: Allocator) -> None:
    manual = build_output("ardusub-manual", allocator, 3, pilot_gain=0.25)
    assert isinstance(manual, ManualControlOutput) and manual.gain == 0.25 and manual.target_system == 3
    rc = build_output("ardusub-rc", allocator, 3, pilot_gain=0.25)
    assert isinstance(rc, RcOverrideOutput) and rc.gain == 1.0
    with pytest.raises(ValueError, match="output kind"):
        build_output("ardusub-servo", allocator, 1)


# ------------------------------------------------------------------------------ bad input

NON_FINITE = [(float("nan"), 0.0, 0.0), (0.0, float("inf"), 0.0), (1e3, 0.0, float("-inf"))]


@pytest.mark.parametrize("bad", NON_FINITE)
@pytest.mark.parametrize("kind", ["ardusub-manual", "ardusub-rc", "ardusub-passthrough"])
def test_non_finite_wrench_gives_neutral(allocator: Allocator, bad: tuple[float, ...], kind: str) -> None:
    stage = build_output(kind, allocator, 1, channels=(9, 10, 11, 12, 13, 14))
    sp: Setpoint = stage.setpoint(allocator.allocate(bad))
    assert roundtrip(sp.message).to_dict() == roundtrip(stage.neutral().message).to_dict()
    np.testing.assert_array_equal(sp.achieved_tau, 0.0)
    assert all(np.isfinite(sp.values))


def test_every_value_finite_and_in_range_for_any_wrench(allocator: Allocator) -> None:
    rng = np.random.default_rng(6)
    stages = {k: build_output(k, allocator, 1, channels=(9, 10, 11, 12, 13, 14))
              for k in ("ardusub-manual", "ardusub-rc", "ardusub-passthrough")}
    for tau in rng.normal(0.0, [80.0, 80.0, 10.0], size=(200, 3)):
        result = allocator.allocate(tau)
        for kind, stage in stages.items():
            sp = stage.setpoint(result)
            msg = roundtrip(sp.message)
            assert np.all(np.isfinite(sp.achieved_tau))
            if kind == "ardusub-manual":
                assert all(-1000 <= v <= 1000 for v in (msg.x, msg.y, msg.r)) and msg.z == 500
            else:
                chans = [getattr(msg, f"chan{i}_raw") for i in range(1, 19)]
                assert all(c == RC_IGNORE or 1100 <= c <= 1900 for c in chans)


# ----------------------------------------------------------------------------- passthrough

def test_passthrough_puts_each_thrusters_pwm_on_its_motor_channel(allocator: Allocator) -> None:
    channels = (9, 10, 11, 12, 13, 14)
    stage = PassthroughOutput(allocator, 1, channels=channels)
    result = allocator.allocate([25.0, 10.0, -2.0])
    sp = stage.setpoint(result)
    msg = roundtrip(sp.message)
    for t, pwm in zip(allocator.layout.thrusters, result.pwm, strict=True):
        assert getattr(msg, f"chan{channels[_motor(t.motor) - 1]}_raw") == int(pwm)
    for ch in range(1, 9):
        assert getattr(msg, f"chan{ch}_raw") == RC_IGNORE  # the pilot's channels are left alone
    # what the thrusters make of the integer pulses: the allocation's wrench to within 1 us of PWM
    np.testing.assert_allclose(sp.achieved_tau, result.wrench, atol=0.1)
    assert not sp.saturated
    # thrust-curve compensated: the PWM sent gives the allocated thrusts through the T200 curve
    thrusts = allocator.layout.thrusts_from_pwm(result.pwm)
    np.testing.assert_allclose(allocator.allocation_matrix @ thrusts, result.wrench,
                               atol=tolerance(result.wrench))


def test_passthrough_needs_a_channel_for_every_motor(allocator: Allocator) -> None:
    with pytest.raises(ValueError, match="channel"):
        PassthroughOutput(allocator, 1, channels=(9, 10, 11, 12))


def alternations(x: np.ndarray, min_step: float) -> int:
    """How often consecutive steps of x larger than ``min_step`` reverse direction."""
    d = np.diff(x)
    d = d[np.abs(d) > min_step]
    return int(np.sum(np.sign(d[1:]) != np.sign(d[:-1])))


def test_a_demand_crossing_zero_slowly_never_makes_the_sticks_alternate(allocator: Allocator) -> None:
    """The dead band's two edges used to alternate on the wire, cycle after cycle, while the
    demanded thrust hovered around zero (45-90/1000 of stick travel): the curve's inverse is now
    continuous through the dead band, so the sticks follow a slow sweep monotonically."""
    stage = ManualControlOutput(allocator, 1, pilot_gain=0.5)
    sweep = np.linspace(-3.0, 3.0, 601)  # N of surge and sway, 6 s at 100 Hz through zero
    for axis in (0, 1):
        sticks = []
        for f in sweep:
            tau = np.zeros(3)
            tau[axis] = f
            msg = roundtrip(stage.setpoint(allocator.allocate(tau)).message)
            sticks.append([msg.x, msg.y, msg.r])
        s = np.array(sticks, dtype=float)
        for k in range(3):  # (a flicker of one count, the message's rounding, is not a swing)
            assert alternations(s[:, k], 1.0) == 0, (axis, k)
        assert np.max(np.abs(np.diff(s, axis=0))) <= 20  # never more than 20/1000 per cycle
    # and hovering around zero (the demand's sign flipping each cycle) moves the sticks little
    hover = np.array([0.05 * (-1) ** k for k in range(100)])
    xs = [roundtrip(stage.setpoint(allocator.allocate([f, 0.0, 0.0])).message).x for f in hover]
    assert max(xs) - min(xs) <= 20


def test_the_manual_control_model_mixes_ardusubs_truncated_override() -> None:
    """ArduSub turns MANUAL_CONTROL x, y, r into RC overrides truncated to whole microseconds
    (joystick.cpp's constrain_int16): the output stage's model of the mix is that PWM's
    norm_input, for every stick value and pilot gain, as the stick module (and the SITL) make it."""
    from autopilot.ardusub import sticks
    from autopilot.core.output import manual_axis_mix
    from autopilot.jit import plain

    for gain in (0.25, 0.33, 0.5, 0.7, 1.0):
        p = sticks.StickParams(gain=gain)
        for i in range(-1000, 1001):
            want = (sticks.axis_pwm(i, p) - 1500) / 400.0
            assert manual_axis_mix(i, gain) == want and plain(manual_axis_mix)(i, gain) == want
    assert manual_axis_mix(3, 0.5) == 0.0 and manual_axis_mix(5, 0.5) == 1.0 / 400.0   # 1.2 us -> 1 us
