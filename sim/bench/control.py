"""Benchmarks of the control core: one hybrid BB+BSMC step, for one vehicle and for a batch.

The batch case steps 10,000 independent vehicles in one call (``units=10000``); its ratio to
the single step is how much cheaper a vehicle-step is in a batch.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from autopilot.control import build_controller
from autopilot.guidance import paper_circle
from autopilot.state import Estimate, Reference
from autopilot.vehicle.model import load_vehicle
from sim.bench import Case

BATCH = 10_000
DT = 0.01


def _stepper(n: int | None) -> Callable[[], object]:
    """A warmed-up BB+BSMC controller stepping the same (engage-like) input again and again."""
    model = load_vehicle("paper_uuv")
    controller = build_controller("BB+BSMC", model)
    ref = paper_circle().sample(1.0)
    eta, nu = np.array([0.5, 0.2, 0.1]), np.array([0.1, 0.05, 0.02])
    if n is not None:
        rng = np.random.default_rng(0)
        eta = eta + rng.normal(scale=0.5, size=(n, 3))
        nu = nu + rng.normal(scale=0.05, size=(n, 3))
        r_eta, r_dot, r_ddot = (np.broadcast_to(a, (n, 3)).copy() for a in (ref.eta, ref.eta_dot,
                                                                             ref.eta_ddot))
        ref = Reference(r_eta, r_dot, r_ddot, ref.t)
    estimate = Estimate(eta, nu, None, 1.0)
    controller.step(estimate, ref, DT)

    def step() -> object:
        return controller.step(estimate, ref, DT)

    return step


CASES: list[Case] = [
    Case("hybrid BB+BSMC step, 1 vehicle", lambda: _stepper(None), unit="vehicle-step"),
    Case(f"hybrid BB+BSMC step, batch of {BATCH}", lambda: _stepper(BATCH), units=BATCH,
         unit="vehicle-step", baseline="hybrid BB+BSMC step, 1 vehicle", repeat=7),
]
