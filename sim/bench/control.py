"""Benchmarks of the control core: one hybrid BB+BSMC step, for one vehicle and for a batch,
and one cycle of the core the service flies.

- ``hybrid BB+BSMC step``: the law alone (eq. 6-18; one call of the compiled kernel
  ``autopilot.control.law_kernels.hybrid_step`` and its wrapper, Command and internals
  included), one vehicle, and a batch of 10,000 independent vehicles in one call
  (``units=10000``); the ratio is how much cheaper a vehicle-step is in a batch (issue 12's
  targets: one vehicle under 10 us, the batch's step under 2 ms).
- ``core cycle``: ``Autopilot.step`` of the core ``build_autopilot`` makes of the default service
  configuration (BlueROV2, estimator, mission, BB+BSMC, allocation, MANUAL_CONTROL output stage),
  after one ATTITUDE's worth of measurements (heading and yaw rate; a position fix every second
  cycle) of a vehicle on a steady 5 m circle is fused: the estimate, the reference, the law, the
  allocation and the output of one 100 Hz cycle (issue 12's target: under 150 us). No MAVLink
  parsing nor telemetry (``bench service_loop`` has the service's whole cycle). That vehicle
  does not fly what the core commands: most position fixes are gated and the estimator
  re-initialises about once a second (with a logged warning), part of what the case times.
- ``core cycle closed-loop``: the same core on measurements of its own flight (the vehicle model
  driven by the achieved wrench, recorded in setup and replayed): the cycle of a vehicle that
  flies its path, nothing gated.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from autopilot.control import build_controller
from autopilot.guidance import paper_circle
from autopilot.state import Estimate, Reference
from autopilot.vehicle.model import load_vehicle
from sim.bench import Case

BATCH = 10_000
DT = 0.01
BATCH_STEP = f"hybrid BB+BSMC step, batch of {BATCH}"
CORE_CYCLE = "core cycle (fuse attitude, estimate, reference, BB+BSMC, allocation, output)"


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


def _service_core() -> Any:
    """The core ``build_autopilot`` makes of the default service configuration, armed in its mode."""
    from autopilot.service.config import load_service_config
    from autopilot.service.wiring import build_autopilot

    cfg = load_service_config(overrides={"recording.directory": "", "telemetry.enabled": False})
    core = build_autopilot(cfg)
    core.start_requests()  # the vehicle does what the service asks at start
    core.observe_vehicle(armed=True, mode=int(cfg.output.mode))
    return core


class _CoreCycle:
    """The service's core (``build_autopilot``) engaged on a vehicle that circles at 0.5 m/s."""

    PERIOD = 0.01  # s, the default 100 Hz cycle

    def __init__(self) -> None:
        self.core = _service_core()
        self.k = 0
        for _ in range(20):  # initialise the estimator with position and heading fixes
            self._fuse(self.k * self.PERIOD)
            self.k += 1
        for _ in range(50):  # engage and settle past the soft start's first steps
            self.step()

    def _fuse(self, t: float) -> None:
        from autopilot.estimation import Measurement, MeasurementKind
        from autopilot.vehicle.model import wrap_angle_float

        add = self.core.add_measurement
        psi = 0.1 * t  # NED heading of a 5 m circle at 0.5 m/s (r = 0.1 rad/s)
        add(Measurement(MeasurementKind.HEADING, t, np.array([wrap_angle_float(psi)])))
        add(Measurement(MeasurementKind.YAW_RATE, t, np.array([0.1])))
        if self.k % 2 == 0:
            add(Measurement(MeasurementKind.POSITION, t,
                            np.array([5.0 * math.sin(psi), 5.0 - 5.0 * math.cos(psi)])))

    def step(self) -> object:
        t = self.k * self.PERIOD
        self._fuse(t - 0.003)  # the measurements arrive a little before the deadline
        result = self.core.step(t, self.PERIOD)
        self.k += 1
        return result


class _ClosedLoopCycle:
    """The same core flying its own mission closed-loop on the vehicle model it believes in: the
    achieved wrench of each cycle drives the 3-DOF model (``VehicleModel.acceleration``, RK4 in
    steps of up to 7 ms), whose true heading, yaw rate and position (every second cycle) are the measurements,
    stamped 3 ms before the deadline. They are consistent with the estimator (nothing gated, as
    on a vehicle that flies its path), unlike ``core cycle``'s fixed circle, which the core does
    not fly (its position fixes are mostly gated and the estimator re-initialises every second).

    The flight is recorded in setup (2 s to settle, then RECORD cycles) and replayed: each timed
    call fuses the recorded measurements of its cycle and steps a copy of the core taken at the
    start of the recording (deterministic: the same commands, so the measurements stay true)."""

    RECORD = 2000
    PERIOD = _CoreCycle.PERIOD

    def __init__(self) -> None:
        import copy

        self.core = _service_core()
        self.k = 0
        model = self.core.controller.dynamic.model
        self._model = model
        self._eta = np.zeros(3)
        self._nu = np.zeros(3)
        self._tau = np.zeros(3)
        for _ in range(200):
            self._fly()
        self._start = (copy.deepcopy(self.core), self.k)
        self._tape: list[tuple[float, list[object]]] = []
        for _ in range(self.RECORD):
            self._fly(record=True)
        self._restart()

    def _advance(self, h: float) -> None:
        from autopilot.estimation.kinematic_kf import pose_step

        n = max(1, round(h / 0.005))
        for _ in range(n):
            nu0 = self._nu
            acc = self._model.acceleration
            k1 = acc(nu0, self._tau)
            k2 = acc(nu0 + 0.5 * h / n * k1, self._tau)
            k3 = acc(nu0 + 0.5 * h / n * k2, self._tau)
            k4 = acc(nu0 + h / n * k3, self._tau)
            self._nu = nu0 + h / n / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            self._eta = pose_step(self._eta, nu0, self._nu, h / n)

    def _measurements(self, t: float) -> list[object]:
        from autopilot.estimation import Measurement, MeasurementKind
        from autopilot.vehicle.model import wrap_angle_float

        heading = np.array([wrap_angle_float(float(self._eta[2]))])
        out: list[object] = [Measurement(MeasurementKind.HEADING, t, heading),
                             Measurement(MeasurementKind.YAW_RATE, t, self._nu[2:].copy())]
        if self.k % 2 == 0:
            out.append(Measurement(MeasurementKind.POSITION, t, self._eta[:2].copy()))
        return out

    def _fly(self, record: bool = False) -> None:
        t = self.k * self.PERIOD
        self._advance(self.PERIOD - 0.003)
        ms = self._measurements(t - 0.003)
        self._advance(0.003)
        for m in ms:
            self.core.add_measurement(m)
        result = self.core.step(t, self.PERIOD)
        self._tau = np.asarray(result.setpoint.achieved_tau, dtype=float)
        if record:
            self._tape.append((t, ms))
        self.k += 1

    def _restart(self) -> None:
        import copy

        self.core = copy.deepcopy(self._start[0])
        self._i = 0

    def step(self) -> object:
        if self._i == len(self._tape):
            self._restart()
        t, ms = self._tape[self._i]
        add = self.core.add_measurement
        for m in ms:
            add(m)
        self._i += 1
        return self.core.step(t, self.PERIOD)


CORE_CYCLE_CLOSED = "core cycle closed-loop (the same, measurements of the flight itself: nothing gated)"

CASES: list[Case] = [
    Case("hybrid BB+BSMC step, 1 vehicle", lambda: _stepper(None), unit="vehicle-step"),
    Case(BATCH_STEP, lambda: _stepper(BATCH), units=BATCH,
         unit="vehicle-step", baseline="hybrid BB+BSMC step, 1 vehicle", repeat=7),
    Case(CORE_CYCLE, lambda: _CoreCycle().step, unit="cycle"),
    Case(CORE_CYCLE_CLOSED, lambda: _ClosedLoopCycle().step, unit="cycle"),
]
