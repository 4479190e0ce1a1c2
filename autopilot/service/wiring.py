"""From a validated service configuration to the core it flies: one place for the wiring.

The service builds its :class:`autopilot.core.Autopilot` here, and so does anything that wants to
fly exactly what the service flies offline (the demo's offline reference, the benchmarks).
"""

from __future__ import annotations

from autopilot.allocation import load_allocator
from autopilot.control.registry import build_controller
from autopilot.core.autopilot import Authority, Autopilot
from autopilot.core.mission import Mission
from autopilot.core.output import build_output_model
from autopilot.core.safety import Watchdog
from autopilot.estimation import StateEstimator
from autopilot.service.config import ServiceConfig


def build_autopilot(config: ServiceConfig) -> Autopilot:
    """The core of ``config``: its vehicle's law with the configured gains, the estimator, the
    mission, the allocation and output stage, and the watchdog (state timeout, geofence)."""
    model = config.model()
    allocator = load_allocator(config.vehicle, config.allocation)
    output = build_output_model(config.output.kind, allocator, config.link.vehicle_sysid or 1,
                                pilot_gain=config.output.pilot_gain,
                                channels=config.output.passthrough_channels, model=model)
    return Autopilot(
        controller=build_controller(config.controller, model, config.gains),
        mission=Mission(config.path, config.mission_frame),
        output=output,
        estimator=StateEstimator(model, config.estimator),
        watchdog=Watchdog(config.state_timeout, config.geofence),
        authority=Authority(arm_at_start=config.output.arm, start_mode=int(config.output.mode),
                            stick_dead_band=config.output.pilot_dead_band),
    )
