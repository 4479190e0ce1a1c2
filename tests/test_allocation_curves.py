"""Thrust <-> command curves: T200 data, round trips, dead band, PWM encoding."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.allocation import (
    command_from_pwm,
    linear_curve,
    pwm_from_command,
    quadratic_curve,
    t200_curve,
)
from autopilot.allocation.curves import (
    KGF,
    PowerLawCurve,
    TableCurve,
    curve_from_section,
    t200_max_thrust,
)
from autopilot.config import ConfigError, Section

CURVES: dict[str, TableCurve | PowerLawCurve] = {
    "t200@12V": t200_curve(12.0),
    "t200@16V": t200_curve(16.0),
    "t200@20V": t200_curve(20.0),
    "quadratic": quadratic_curve(60.0, 45.0),
    "quadratic+deadband": quadratic_curve(60.0, 45.0, dead_band=0.07),
    "linear": linear_curve(30.0, 20.0),
}

SETTINGS = settings(max_examples=200, deadline=None, derandomize=True)


def test_t200_at_16v_matches_the_data_sheet() -> None:
    curve = t200_curve(16.0)
    assert curve.max_forward == pytest.approx(5.25 * KGF)  # 51.5 N at 1900 us
    assert curve.max_reverse == pytest.approx(4.07 * KGF)  # 39.9 N at 1100 us
    assert curve.thrust(1.0) == pytest.approx(5.25 * KGF)
    assert curve.thrust(-1.0) == pytest.approx(-4.07 * KGF)
    # a point of the table: 1728 us -> 2.22 kgf
    assert curve.thrust((1728 - 1500) / 400) == pytest.approx(2.22 * KGF)
    assert curve.dead_band_us == (1472.0, 1528.0)


def test_t200_thrust_rises_with_voltage_and_rejects_unsupported_voltage() -> None:
    fwd = [t200_max_thrust(v)[0] for v in (12.0, 14.0, 16.0, 18.0, 20.0)]
    rev = [t200_max_thrust(v)[1] for v in (12.0, 14.0, 16.0, 18.0, 20.0)]
    assert np.all(np.diff(fwd) > 0) and np.all(np.diff(rev) > 0)
    assert all(f > r for f, r in zip(fwd, rev, strict=True))  # forward stronger than reverse
    with pytest.raises(ValueError, match="12-20 V"):
        t200_curve(24.0)
    with pytest.raises(ConfigError, match="voltage"):
        curve_from_section(Section({"type": "t200", "voltage": 9.0}, "v.yaml", "thrusters[0].curve"))


@pytest.mark.parametrize("pwm", range(1472, 1529))
def test_t200_dead_band_gives_zero_thrust(pwm: int) -> None:
    for curve in (t200_curve(12.0), t200_curve(16.0), t200_curve(20.0)):
        assert curve.thrust((pwm - 1500) / 400) == 0.0


def test_t200_just_outside_dead_band_thrusts() -> None:
    curve = t200_curve(16.0)
    assert curve.thrust((1530 - 1500) / 400) > 0.0
    assert curve.thrust((1470 - 1500) / 400) < 0.0


@pytest.mark.parametrize("name", sorted(CURVES))
def test_zero_thrust_is_exactly_neutral(name: str) -> None:
    curve = CURVES[name]
    assert curve.command(0.0) == 0.0
    pwm, valid = pwm_from_command(curve.command(np.zeros(4)))
    assert pwm.tolist() == [1500] * 4 and valid.all()


@pytest.mark.parametrize("name", sorted(CURVES))
@SETTINGS
@given(fraction=st.floats(-1.0, 1.0))
def test_thrust_of_command_of_thrust_round_trips(name: str, fraction: float) -> None:
    curve = CURVES[name]
    f = fraction * (curve.max_forward if fraction > 0 else curve.max_reverse)
    c = curve.command(f)
    assert -1.0 <= c <= 1.0
    if abs(f) >= curve.blend_thrust:
        assert curve.thrust(c) == pytest.approx(f, abs=1e-9)
    else:  # the blend through the dead band: less than asked, never more, same sign
        assert 0.0 <= curve.thrust(c) * np.sign(f) <= abs(f) + 1e-12


@pytest.mark.parametrize("name", sorted(CURVES))
@SETTINGS
@given(c=st.floats(-1.0, 1.0))
def test_command_of_thrust_of_command_round_trips_outside_dead_band(name: str, c: float) -> None:
    curve = CURVES[name]
    f = curve.thrust(c)
    if f == 0.0:
        assert curve.command(f) == 0.0  # inside the dead band: back to neutral
    elif abs(f) >= curve.blend_thrust:
        assert curve.command(f) == pytest.approx(c, abs=1e-9)
    else:  # inside the blend: a smaller command of the same sign
        assert 0.0 < curve.command(f) * np.sign(c) <= abs(c) + 1e-12


@pytest.mark.parametrize("name", sorted(CURVES))
def test_the_inverse_is_continuous_and_monotone_through_zero(name: str) -> None:
    """No jump from one edge of the dead band to the other: a demand crossing zero slowly gives a
    command that moves by small steps, never back and forth."""
    curve = CURVES[name]
    f = np.linspace(-2.0, 2.0, 4001)  # N, a slow sweep through zero
    c = curve.command(f)
    assert np.all(np.diff(c) >= 0.0)
    assert np.max(np.abs(np.diff(c))) < 0.01  # 4 us of PWM per 1 mN step at most
    assert curve.command(0.0) == 0.0


@pytest.mark.parametrize("name", sorted(CURVES))
def test_curve_is_monotone_and_saturates(name: str) -> None:
    curve = CURVES[name]
    c = np.linspace(-1.5, 1.5, 601)
    f = curve.thrust(c)
    assert np.all(np.diff(f) >= 0)
    assert f[0] == pytest.approx(-curve.max_reverse) and f[-1] == pytest.approx(curve.max_forward)
    # thrusts beyond the curve are clipped to full command
    assert curve.command(10 * curve.max_forward) == 1.0
    assert curve.command(-10 * curve.max_forward) == -1.0


def test_quadratic_is_n_abs_n() -> None:
    curve = quadratic_curve(60.0, 45.0)
    assert curve.thrust(0.5) == pytest.approx(60.0 * 0.25)
    assert curve.thrust(-0.5) == pytest.approx(-45.0 * 0.25)
    assert linear_curve(30.0, 20.0).thrust(-0.25) == pytest.approx(-5.0)


@pytest.mark.parametrize("name", sorted(CURVES))
def test_non_finite_inputs_never_propagate(name: str) -> None:
    curve = CURVES[name]
    bad = np.array([np.nan, np.inf, -np.inf])
    assert np.all(np.isfinite(curve.thrust(bad))) and np.all(np.isfinite(curve.command(bad)))
    assert np.all(curve.command(bad) == 0.0)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=12))
def test_pwm_is_always_an_integer_in_range(values: list[float]) -> None:
    pwm, valid = pwm_from_command(values)
    assert pwm.dtype.kind == "i"
    assert np.all((pwm >= 1100) & (pwm <= 1900))
    finite = np.isfinite(values)
    assert np.array_equal(valid, finite)
    assert np.all(pwm[~finite] == 1500)


def test_pwm_encoding_is_1500_plus_400_command() -> None:
    pwm, _ = pwm_from_command([-1.0, -0.5, 0.0, 0.2501, 1.0, 3.0])
    assert pwm.tolist() == [1100, 1300, 1500, 1600, 1900, 1900]
    np.testing.assert_allclose(command_from_pwm([1100, 1500, 1700, 2500, np.nan]), [-1, 0, 0.5, 1, 0])


def test_table_curve_validation() -> None:
    with pytest.raises(ValueError, match="1100 to 1900"):
        TableCurve((1000.0, 1500.0, 1900.0), (-1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="non-decreasing"):
        TableCurve((1100.0, 1500.0, 1900.0), (1.0, 0.0, 1.0))
    table = curve_from_section(Section({"type": "table", "pwm": [1100, 1480, 1520, 1900],
                                        "thrust": [-10.0, 0.0, 0.0, 12.0]}, "x.yaml", "c"))
    assert table.thrust(0.0) == 0.0 and table.thrust(1.0) == 12.0
    assert table.command(6.0) == pytest.approx((1710 - 1500) / 400)
    with pytest.raises(ConfigError, match="unknown key"):
        curve_from_section(Section({"type": "linear", "max_forward": 1, "max_reverse": 1, "gain": 2},
                                   "x.yaml", "c"))
