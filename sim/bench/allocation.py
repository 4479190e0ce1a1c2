"""Benchmarks of thrust allocation and the output stage (``uuv-autopilot bench allocation``).

Cases: one BlueROV2 allocation by pseudo-inverse with scaling, inside the limits and saturated
(the baseline), one bounded (BVLS) allocation of a saturating wrench, and the ArduSub
expression of an allocation (the general mixer inverse, ``express_allocation``; the stages use
its precomputed form). Then the whole output stage of one cycle, ``AllocatedOutput.command``
(allocation, mixer inverse, sticks, message, ArduSub's mix of what is sent, achieved wrench), for
``ardusub-manual`` (the service's default), with a heave force (``control.depth: 4dof``),
``ardusub-rc``, ``ardusub-passthrough`` and ``depth-hold``, and the stage's ``setpoint`` alone
(the allocation given). Wrenches are fixed (deterministic).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from autopilot.allocation import (
    AllocationConfig,
    express_allocation,
    load_allocator,
    mixer_for_layout,
)
from autopilot.core.output import build_output_model
from autopilot.state import Command, HeaveCommand
from sim.bench import Case

_INSIDE = np.array([20.0, -10.0, 2.0])    # N, N, N m: within the BlueROV2's limits
_OUTSIDE = np.array([300.0, 150.0, 20.0])  # far outside: limits bind


def _scale(tau: np.ndarray) -> Callable[[], Callable[[], object]]:
    def setup() -> Callable[[], object]:
        alloc = load_allocator("bluerov2", AllocationConfig(mode="scale"))
        return lambda: alloc.allocate(tau)
    return setup


def _bounded() -> Callable[[], object]:
    alloc = load_allocator("bluerov2", AllocationConfig(mode="bounded"))
    return lambda: alloc.allocate(_OUTSIDE)


def _express() -> Callable[[], object]:
    alloc = load_allocator("bluerov2", AllocationConfig(mode="scale"))
    mixer = mixer_for_layout(alloc.layout)
    result = alloc.allocate(_INSIDE)
    return lambda: express_allocation(result, alloc.layout, mixer)


_CHANNELS = (9, 10, 11, 12, 13, 14)  # one RC channel per BlueROV2 thruster (passthrough)


def _stage(kind: str, tau: np.ndarray, heave: float | None = None) -> Callable[[], Callable[[], object]]:
    def setup() -> Callable[[], object]:
        alloc = load_allocator("bluerov2", AllocationConfig(mode="scale"))
        out = build_output_model(kind, alloc, 1, pilot_gain=0.5, channels=_CHANNELS)
        z = None if heave is None else HeaveCommand(0.0, 0.0, heave)
        command = Command(np.zeros(3), tau, heave=z)
        return lambda: out.command(command)
    return setup


def _depth_hold() -> Callable[[], object]:
    from autopilot.core.output import DepthHoldOutput
    from autopilot.vehicle.model import load_vehicle

    alloc = load_allocator("bluerov2", AllocationConfig(mode="scale"))
    out = DepthHoldOutput(alloc, 1, pilot_gain=0.5, model=load_vehicle("bluerov2"))
    command = Command(np.array([0.3, 0.0, 0.05]), _INSIDE, heave=HeaveCommand(-0.1, 0.0, 0.0))
    return lambda: out.command(command)


def _setpoint_only() -> Callable[[], object]:
    alloc = load_allocator("bluerov2", AllocationConfig(mode="scale"))
    out = build_output_model("ardusub-manual", alloc, 1, pilot_gain=0.5)
    result = alloc.allocate(_INSIDE)
    stage = out.stage  # type: ignore[attr-defined]
    return lambda: stage.setpoint(result)


STAGE = "output stage ardusub-manual (allocate + setpoint, inside limits)"

CASES: list[Case] = [
    Case("bluerov2 pinv+scale (inside limits)", _scale(_INSIDE), unit="allocation"),
    Case("bluerov2 pinv+scale (saturated)", _scale(_OUTSIDE), unit="allocation",
         baseline="bluerov2 pinv+scale (inside limits)"),
    Case("bluerov2 bounded lsq (saturated)", _bounded, unit="allocation",
         baseline="bluerov2 pinv+scale (inside limits)"),
    Case("bluerov2 ardusub inverse", _express, unit="allocation",
         baseline="bluerov2 pinv+scale (inside limits)"),
    Case(STAGE, _stage("ardusub-manual", _INSIDE), unit="setpoint"),
    Case("output stage ardusub-manual (allocate + setpoint, saturated)", _stage("ardusub-manual", _OUTSIDE),
         unit="setpoint", baseline=STAGE),
    Case("output stage ardusub-manual + heave 4dof (allocate + setpoint)",
         _stage("ardusub-manual", _INSIDE, heave=15.0), unit="setpoint", baseline=STAGE),
    Case("output stage ardusub-rc (allocate + setpoint)", _stage("ardusub-rc", _INSIDE), unit="setpoint",
         baseline=STAGE),
    Case("output stage ardusub-passthrough (allocate + setpoint)", _stage("ardusub-passthrough", _INSIDE),
         unit="setpoint", baseline=STAGE),
    Case("output stage ardusub-manual setpoint alone (allocation given)", _setpoint_only, unit="setpoint",
         baseline=STAGE),
    Case("output stage depth-hold (ALT_HOLD sticks: yaw rate, climb rate)", _depth_hold, unit="setpoint",
         baseline=STAGE),
]
