"""The tracking controller of the paper: shunting model, kinematic laws (CB, BB), dynamic laws
(SMC, SAT, BSMC), their hybrid composition and the registry that builds them by name."""

from autopilot.control.dynamic import (
    BioinspiredSlidingMode,
    SlidingModeBase,
    SlidingModeSat,
    SlidingModeSgn,
)
from autopilot.control.hybrid import HybridController
from autopilot.control.kinematic import (
    Backstepping,
    BioinspiredBackstepping,
    ConventionalBackstepping,
    KinematicOutput,
)
from autopilot.control.registry import (
    PAPER_COMBINATIONS,
    ControllerSettings,
    build_controller,
    controller_names,
    controller_settings,
    load_gains,
)
from autopilot.control.shunting import shunting_equilibrium, shunting_rate, shunting_step

__all__ = [
    "PAPER_COMBINATIONS",
    "Backstepping",
    "BioinspiredBackstepping",
    "BioinspiredSlidingMode",
    "ControllerSettings",
    "ConventionalBackstepping",
    "HybridController",
    "KinematicOutput",
    "SlidingModeBase",
    "SlidingModeSat",
    "SlidingModeSgn",
    "build_controller",
    "controller_names",
    "controller_settings",
    "load_gains",
    "shunting_equilibrium",
    "shunting_rate",
    "shunting_step",
]
