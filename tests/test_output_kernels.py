"""The output stage's compiled kernels (issue 12): each equals its plain-Python source on random
inputs, the stage's messages equal the ones ``autopilot.link.encode`` builds, the table search
equals ArduSub's stick inverses, and no kernel compiles inside a cycle."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from autopilot import jit as jit_module
from autopilot.allocation import (
    AllocationConfig,
    Allocator,
    MixerInputs,
    PowerLawCurve,
    linear_curve,
    load_allocator,
    mixer_for_layout,
    quadratic_curve,
    t200_curve,
)
from autopilot.allocation import allocator as allocator_module
from autopilot.allocation.ardusub import mix_kernel
from autopilot.allocation.curves import (
    TableCurve,
    curve_command,
    curve_commands,
    curve_thrust,
    curve_thrusts,
    interp,
)
from autopilot.allocation.geometry import layout_commands, layout_thrusts, load_layout
from autopilot.ardusub import rc, sticks
from autopilot.core import output as output_module
from autopilot.core.output import (
    ManualControlOutput,
    PassthroughOutput,
    RcOverrideOutput,
    build_output_model,
)
from autopilot.jit import plain
from autopilot.link import encode
from autopilot.state import Command, HeaveCommand

CURVES: dict[str, TableCurve | PowerLawCurve] = {
    "t200@16V": t200_curve(16.0),
    "t200@12V": t200_curve(12.0),
    "quadratic+band": quadratic_curve(40.0, 30.0, 0.05),
    "quadratic": quadratic_curve(40.0, 30.0),
    "linear": linear_curve(40.0, 30.0),
    "cubic": PowerLawCurve(40.0, 30.0, 3.0, 0.1),
    "table": TableCurve((1100.0, 1400.0, 1500.0, 1600.0, 1900.0), (-10.0, -2.0, 0.0, 3.0, 12.0)),
}


def _same(a: Any, b: Any) -> None:
    """Equal to 1e-12 relative (floats) or exactly (everything else), element by element."""
    if isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
        return
    if isinstance(a, float | np.floating) or (isinstance(a, np.ndarray) and a.dtype.kind == "f"):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-300)
        return
    if isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
        return
    assert a == b


def _both(kernel: Callable[..., Any], *args: Any) -> None:
    """The compiled kernel and its plain-Python source give the same result and the same
    output arrays (each run on its own copies of the array arguments)."""
    copies = [tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args) for _ in range(2)]
    got = kernel(*copies[0])
    want = plain(kernel)(*copies[1])
    _same(got, want)
    for a, b in zip(copies[0], copies[1], strict=True):
        if isinstance(a, np.ndarray):
            _same(a, b)


def _thrusts(rng: np.random.Generator, size: int) -> np.ndarray:
    f = np.concatenate([rng.normal(scale=s, size=size) for s in (0.2, 2.0, 20.0, 80.0)])
    f[:6] = [0.0, -0.0, 1e-9, -1e-9, np.nan, np.inf]
    return f


@pytest.mark.parametrize("name", sorted(CURVES))
def test_curve_kernels_compiled_equal_plain(name: str) -> None:
    rng = np.random.default_rng(1)
    p = CURVES[name].params.copy()
    f = _thrusts(rng, 200)
    c = np.concatenate([rng.uniform(-1.3, 1.3, 400), [0.0, 1.0, -1.0, np.nan]])
    for v in f[:50]:
        _both(curve_command, p, float(v))
    for v in c[:50]:
        _both(curve_thrust, p, float(v))
    _both(curve_commands, p, f, np.empty_like(f))
    _both(curve_thrusts, p, c, np.empty_like(c))


def test_interp_is_numpys_interp_exactly() -> None:
    rng = np.random.default_rng(2)
    xp = np.sort(rng.uniform(-50.0, 50.0, 12))
    yp = np.cumsum(rng.uniform(0.0, 3.0, 12))
    p = np.concatenate([xp, yp])
    xs = np.concatenate([rng.uniform(-60.0, 60.0, 2000), xp, [np.nan, -np.inf, np.inf]])
    want = np.interp(xs, xp, yp)
    for fn in (interp, plain(interp)):
        got = np.array([fn(float(x), p, 0, 12, 12) for x in xs])
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("vehicle", ["bluerov2", "bluerov2_heavy", "paper_uuv"])
def test_layout_kernels_compiled_equal_plain(vehicle: str) -> None:
    layout = load_layout(vehicle)
    n = len(layout.thrusters)
    rng = np.random.default_rng(3)
    f = rng.normal(scale=30.0, size=(40, n))
    c = rng.uniform(-1.2, 1.2, size=(40, n))
    curves, dirs = layout.curve_table.copy(), layout.motor_directions
    _both(layout_commands, curves, dirs, f, np.empty_like(f))
    _both(layout_thrusts, curves, dirs, c, np.empty_like(c))


def _wrenches(rng: np.random.Generator, k: int) -> np.ndarray:
    taus = np.concatenate([rng.normal(scale=s, size=(60, k)) for s in (0.3, 5.0, 30.0, 400.0)])
    taus[0] = 0.0
    return taus


def _kernel_args(alloc: Allocator, tau: np.ndarray) -> tuple[Any, ...]:
    n, k = len(alloc.layout.thrusters), len(alloc.axes)
    return (np.array(tau, dtype=float), alloc._A, alloc._scale_mode, np.zeros(2 * n + k + 6),
            np.zeros(n, dtype=np.int64), np.zeros(k + n, dtype=bool))


@pytest.mark.parametrize("vehicle", ["bluerov2", "bluerov2_heavy", "paper_uuv"])
@pytest.mark.parametrize("mode", ["scale", "bounded"])
def test_allocation_kernels_compiled_equal_plain(vehicle: str, mode: str) -> None:
    alloc = load_allocator(vehicle, AllocationConfig(mode=mode))
    rng = np.random.default_rng(4)
    for tau in _wrenches(rng, len(alloc.axes)):
        _both(allocator_module.allocate_kernel, *_kernel_args(alloc, tau))
    bad = np.array([np.nan, 1.0, 0.0])
    assert allocator_module.allocate_kernel(*_kernel_args(alloc, bad))[0] == allocator_module.NON_FINITE
    lo, hi = alloc._A[:, 1].copy(), alloc._A[:, 2].copy()
    for _ in range(50):
        base = rng.uniform(lo * 0.5, hi * 0.5)
        _both(allocator_module.fit_scale, base, rng.normal(scale=40.0, size=base.size), lo, hi)
        tau, A, _, buf, pwm, flags = _kernel_args(alloc, rng.normal(scale=50.0, size=len(alloc.axes)))
        buf[: len(lo)] = rng.normal(scale=60.0, size=len(lo))
        _both(allocator_module.finish_kernel, tau, A, True, buf, pwm, flags)


@pytest.mark.parametrize("vehicle", ["bluerov2", "bluerov2_heavy"])
def test_mix_kernel_compiled_equals_plain(vehicle: str) -> None:
    mixer = mixer_for_layout(load_layout(vehicle), forward_vertical_coupling=0.7)
    rng = np.random.default_rng(5)
    table = mixer.kernel_table.copy()
    for _ in range(300):
        x = rng.normal(scale=0.8, size=6)
        x[rng.random(6) < 0.2] = 0.0
        if rng.random() < 0.05:
            x[rng.integers(6)] = np.nan
        _both(mix_kernel, table, 0.7, mixer.frame_code, *(float(v) for v in x), np.empty(mixer.n_motors))


def _stage_args(stage: Any, commands: np.ndarray, ok: bool, heave: bool, Z: float) -> tuple[Any, ...]:
    return (np.array(commands, dtype=float), ok, heave, Z, stage._A, stage._M, stage._z_table,
            np.zeros(stage._out_len))


@pytest.mark.parametrize("vehicle", ["bluerov2", "bluerov2_heavy"])
@pytest.mark.parametrize("kind", [ManualControlOutput, RcOverrideOutput])
def test_mixer_stage_kernels_compiled_equal_plain(vehicle: str, kind: type) -> None:
    alloc = load_allocator(vehicle, AllocationConfig())
    stage = kind(alloc, 1)
    rng = np.random.default_rng(6)
    for tau in _wrenches(rng, len(alloc.axes))[::2]:
        commands = alloc.allocate(tau).commands
        Z = float(rng.normal(scale=60.0))
        manual = kind is ManualControlOutput
        _both(output_module.mixer_stage_kernel, *_stage_args(stage, commands, True, manual, Z))
        _both(output_module.mixer_stage_kernel, *_stage_args(stage, commands, False, False, 0.0))
        _both(output_module.mixer_inputs_kernel, stage._A, np.array(commands), np.zeros(3))
        _both(output_module.throttle_for_heave_kernel, stage._A, stage._M, Z)
        x = rng.uniform(-1.0, 1.0, size=6)
        _both(output_module.thrusts_of_mix, stage._A, stage._M, *(float(v) for v in x),
              np.zeros(stage.mixer.n_motors), np.zeros(len(alloc.layout.thrusters)))


def test_passthrough_kernel_compiled_equals_plain() -> None:
    alloc = load_allocator("bluerov2", AllocationConfig())
    stage = PassthroughOutput(alloc, 1, channels=(9, 10, 11, 12, 13, 14))
    rng = np.random.default_rng(7)
    for _ in range(100):
        pwm = rng.integers(1100, 1901, size=6).astype(np.int64)
        raw = np.full(18, rc.RC_IGNORE, dtype=np.int64)
        _both(output_module.passthrough_kernel, pwm, True, stage._A, stage._channels, np.zeros(9), raw)


def test_stick_search_is_ardusubs_stick_inverse() -> None:
    """The tabulated search gives the same StickChoice as ``sticks``' own bisection, for the
    throttle, the climb rate and the yaw rate, compiled and plain."""
    p = sticks.StickParams(gain=0.5)
    tables = (
        (lambda z: sticks.manual_throttle(z, p), 0, 1000, sticks.manual_z_for_throttle, 1.2),
        (lambda z: sticks.climb_rate_for_manual_z(z, p), 0, 1000, sticks.manual_z_for_climb_rate, 6.0),
        (lambda r: sticks.yaw_rate_for_manual_r(r, p), -1000, 1000, sticks.manual_r_for_yaw_rate, 2.0),
    )
    rng = np.random.default_rng(8)
    for fn, lo, hi, inverse, spread in tables:
        table = np.array([fn(v) for v in range(lo, hi + 1)], dtype=float)
        ends = [table[0] - 1.0, table[-1] + 1.0]
        wanted = np.concatenate([rng.uniform(-spread, spread, 300), table[::37], ends])
        for w in wanted:
            if w == 0.0:
                continue
            choice = inverse(float(w), p)
            expect = (choice.value, choice.achieved, choice.limited)
            for search in (output_module.stick_search, plain(output_module.stick_search)):
                assert search(table, lo, float(w)) == expect


def _msg(sp: Any) -> Any:
    assert sp.message is not None
    return sp.message


def _results(alloc: Allocator, rng: np.random.Generator) -> list[Any]:
    return [alloc.allocate(t) for t in _wrenches(rng, len(alloc.axes))]


def test_manual_control_message_is_encodes_message() -> None:
    alloc = load_allocator("bluerov2", AllocationConfig())
    stage = ManualControlOutput(alloc, 7, pilot_gain=0.6)
    rng = np.random.default_rng(9)
    for result in _results(alloc, rng):
        for heave in (None, float(rng.normal(scale=40.0))):
            sp = stage.setpoint(result, heave=heave)
            x, _ = stage.sticks(result)
            want = encode.manual_control(7, float(x[0]), float(x[1]), float(x[2]), z=_msg(sp).z).message
            assert _msg(sp).to_dict() == want.to_dict()
            assert np.all(np.abs(np.array(sp.values)) <= 1.0)


def test_rc_override_and_passthrough_messages_are_encodes_messages() -> None:
    alloc = load_allocator("bluerov2", AllocationConfig())
    rc_stage = RcOverrideOutput(alloc, 3, 2)
    pt = PassthroughOutput(alloc, 3, 2, channels=(9, 10, 11, 12, 13, 14))
    rng = np.random.default_rng(10)
    for result in _results(alloc, rng):
        x, _ = rc_stage.sticks(result)
        want = encode.rc_override(3, 2, *(float(v) for v in x)).message
        assert _msg(rc_stage.setpoint(result)).to_dict() == want.to_dict()
        want = encode.passthrough_pwm(3, 2, pt.layout, [float(p) for p in result.pwm]).message
        assert _msg(pt.setpoint(result)).to_dict() == want.to_dict()
    neutral = _msg(pt.setpoint(None))
    assert neutral.to_dict() == encode.passthrough_neutral(3, 2, pt.layout).to_dict()


@pytest.mark.parametrize("kind", ["ardusub-manual", "ardusub-rc", "ardusub-passthrough"])
def test_setpoints_stay_finite_in_range_and_keep_the_direction(kind: str) -> None:
    """Any finite wrench, however large: finite values and wrench, in range, and in scale mode
    an achieved wrench that is the demand scaled (never bent), flagged saturated when short."""
    alloc = load_allocator("bluerov2", AllocationConfig(mode="scale"))
    out = build_output_model(kind, alloc, 1, channels=(9, 10, 11, 12, 13, 14))
    rng = np.random.default_rng(12)
    for tau in np.concatenate([_wrenches(rng, 3), rng.normal(scale=1e6, size=(40, 3))]):
        sp = out.command(Command(np.zeros(3), tau, heave=None))
        assert np.all(np.isfinite(sp.achieved_tau)) and np.all(np.isfinite(sp.thrusts))
        assert np.all(np.isfinite(sp.values))
        limit = 1.0 if kind != "ardusub-passthrough" else rc.PWM_MAX
        assert np.all(np.abs(np.array(sp.values)) <= limit)
        a = sp.allocation
        assert a is not None and a.ok
        np.testing.assert_allclose(a.wrench, a.scale * tau, rtol=1e-9, atol=1e-9)
        if a.scale < 1.0:
            assert sp.saturated


def test_the_heave_throttle_stays_in_range() -> None:
    alloc = load_allocator("bluerov2", AllocationConfig())
    out = build_output_model("ardusub-manual", alloc, 1)
    rng = np.random.default_rng(13)
    for Z in np.concatenate([rng.normal(scale=200.0, size=100), [0.0, np.nan, np.inf, 1e9]]):
        heave = HeaveCommand(0.0, 0.0, float(Z))
        sp = out.command(Command(np.zeros(3), rng.normal(scale=20.0, size=3), heave=heave))
        assert rc.MANUAL_Z_MIN <= _msg(sp).z <= rc.MANUAL_Z_MAX
        assert np.isfinite(sp.achieved_heave)
        if not np.isfinite(Z) or Z == 0.0:
            assert _msg(sp).z == rc.MANUAL_Z_NEUTRAL


@pytest.mark.skipif(not jit_module.ENABLED, reason="numba off: nothing compiles")
def test_no_kernel_compiles_inside_a_cycle() -> None:
    """Built stages have compiled every signature their cycle uses: a cycle adds none."""
    kernels: tuple[Any, ...] = (allocator_module.allocate_kernel, allocator_module.finish_kernel,
               output_module.mixer_stage_kernel, output_module.passthrough_kernel, mix_kernel)
    alloc = load_allocator("bluerov2", AllocationConfig(mode="scale"))
    bounded = load_allocator("bluerov2", AllocationConfig(mode="bounded"))
    stages = [build_output_model(kind, a, 1, channels=(9, 10, 11, 12, 13, 14))
              for kind in ("ardusub-manual", "ardusub-rc", "ardusub-passthrough") for a in (alloc, bounded)]
    before = [len(k.signatures) for k in kernels]
    for out in stages:
        out.neutral()
        for tau in ([1.0, 2.0, 0.5], [400.0, -300.0, 50.0], [0.0, 0.0, 0.0]):
            heave = HeaveCommand(0.0, 0.0, 30.0) if out.kind == "ardusub-manual" else None
            out.command(Command(np.zeros(3), np.array(tau), heave=heave))
    assert [len(k.signatures) for k in kernels] == before


def test_mixer_outputs_keep_their_api() -> None:
    mixer = mixer_for_layout(load_layout("bluerov2"))
    out = mixer.outputs(MixerInputs(forward=0.5, yaw=0.2))
    assert out.shape == (6,) and np.all(np.abs(out) <= 1.0)
