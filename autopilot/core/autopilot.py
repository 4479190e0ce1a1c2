"""One vehicle's autopilot: estimate -> reference -> law -> output model, with its mode machine.

:class:`Autopilot` is the core that the service (``autopilot.service``), the offline study and
Monte Carlo (``sim.runner``) and the demo's offline reference all fly. It is pure: no I/O, no
clock, no threads. Everything it decides from is handed to it:

- typed measurements (``add_measurement``: ``autopilot.estimation.Measurement``, NED pose and
  body FRD velocity, stamped on the vehicle's clock), or, without an estimator, the state itself
  (``observe_state``: the true state of an offline plant, or raw sensor values);
- vehicle events: ``observe_vehicle(armed)`` (from the HEARTBEAT), ``vehicle_rebooted()``;
- operator commands: ``command("pause" | "resume" | "clear_geofence" | "arm" | "disarm")``;
- per cycle, ``step(t, dt, health)``: the vehicle time t (s), the period dt (s), and the link's
  health as the caller measured it on its own clock (:class:`Health`).

Each ``step`` returns one :class:`StepResult`: the mode and its transition, the failsafe causes,
the estimate, the reference, the law's command and internals, and the setpoint of the output
model with the wrench the actuators will really produce. That achieved wrench is fed back into
the law's anti-windup (next step's ``achieved_tau``) and into the estimator's process input
(``set_input``), so the loop is closed the same way live and offline. The mode decisions are
made by :class:`autopilot.core.modes.ModeMachine` (its transition table is in that module).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from autopilot.core.mission import Mission
from autopilot.core.modes import Mode, ModeInputs, ModeMachine, ModeTransition
from autopilot.core.output import OutputModel, Setpoint
from autopilot.core.safety import FailsafeCause, Transition, Watchdog
from autopilot.estimation import Outcome, StateEstimator
from autopilot.estimation.measurements import Measurement
from autopilot.state import Command, Estimate, NonFiniteInputError, Reference

Array = NDArray[np.float64]

COMMANDS = ("pause", "resume", "clear_geofence", "arm", "disarm")
"""The operator commands :meth:`Autopilot.command` understands."""


class Controller(Protocol):
    """The hybrid law's interface (``autopilot.control.HybridController``)."""

    name: str

    def reset(self) -> None:
        """Forget the law's state: the next step is engage."""
        ...

    def step(self, estimate: Estimate, reference: Reference, dt: float,
             achieved_tau: Array | None = None) -> Command:
        """V_c (body FRD) and tau (body FRD, N, N, N m) for one period dt (s)."""
        ...


@dataclass(frozen=True)
class Health:
    """The link's health for one cycle, measured by the caller on its own (local) clock, in s.

    ``last_state_local`` is when the last state measurement was accepted (None: never);
    ``link_alive`` whether the vehicle's heartbeat is recent. Offline, :meth:`ideal` at t."""

    local_now: float
    last_state_local: float | None
    link_alive: bool = True

    @classmethod
    def ideal(cls, t: float) -> Health:
        """A perfect link at time t: state fresh, heartbeat alive."""
        return cls(t, t, True)


class VehicleRequest(enum.Enum):
    """Something the core asks the caller to send to the vehicle."""

    ARM = "arm"
    DISARM = "disarm"


@dataclass(frozen=True)
class CommandReply:
    """The core's answer to an operator command: accepted or not, why, and what to send."""

    command: str
    accepted: bool
    detail: str
    request: VehicleRequest | None = None


@dataclass(frozen=True)
class StepResult:
    """One cycle of the core (see the module docstring). Frames: ``estimate`` NED pose / body
    FRD velocity; ``reference`` NED; ``command.velocity`` V_c body FRD; ``command.tau`` the law's
    body FRD wrench (N, N, N m); ``setpoint.achieved_tau`` what the actuators will produce."""

    t: float
    dt: float
    mode: Mode
    transition: ModeTransition | None
    failsafe: Transition | None
    causes: frozenset[FailsafeCause]
    estimate: Estimate | None
    reference: Reference | None
    command: Command | None
    setpoint: Setpoint
    estimate_error: str | None = None
    command_error: str | None = None

    @property
    def engaged(self) -> bool:
        """True if the law's command was sent this cycle."""
        return self.mode is Mode.ENGAGED

    @property
    def tau_sent(self) -> Array:
        """The commanded wrench that reached the output (zero when not engaged), N, N, N m."""
        if self.engaged and self.command is not None:
            return np.asarray(self.command.tau, dtype=float)
        return np.zeros(3)


class Autopilot:
    """The core for one vehicle (or, without an estimator and with an ideal actuator, a batch of
    vehicles along a leading axis, as the offline studies fly it).

    Build it from its parts; the service and ``sim.runner`` do that from configuration. The
    parts are the law (``controller``), the ``mission``, the ``output`` model, an optional
    ``estimator`` (without one, ``observe_state`` gives the state), and the ``watchdog``.
    """

    def __init__(self, controller: Controller, mission: Mission, output: OutputModel,
                 estimator: StateEstimator | None = None, watchdog: Watchdog | None = None) -> None:
        self.controller = controller
        self.mission = mission
        self.output = output
        self.estimator = estimator
        self.watchdog = watchdog if watchdog is not None else Watchdog()
        self.modes = ModeMachine()
        self._observed: Estimate | None = None
        self._armed = False
        self._vehicle_seen = False
        self._paused = False
        self._rebooted = False
        self._stopped = False
        self._output_finite = True
        self._achieved: Array | None = None
        self.estimator_failures = 0

    # -- inputs ------------------------------------------------------------------------------

    @property
    def mode(self) -> Mode:
        """The mode after the last step."""
        return self.modes.mode

    @property
    def paused(self) -> bool:
        """The operator's pause is in force."""
        return self._paused

    def add_measurement(self, measurement: Measurement) -> Outcome:
        """Fuse one measurement into the estimator (the outcome says whether it was used)."""
        if self.estimator is None:
            raise RuntimeError("this autopilot has no estimator: use observe_state")
        return self.estimator.add(measurement)

    def observe_state(self, estimate: Estimate) -> None:
        """The state to fly on at the next step, when there is no estimator (NED pose, body FRD
        velocity; arrays may carry a leading vehicle axis)."""
        self._observed = estimate

    def observe_vehicle(self, armed: bool) -> None:
        """The vehicle's latest HEARTBEAT said it is (dis)armed."""
        self._vehicle_seen = True
        self._armed = bool(armed)

    def vehicle_rebooted(self) -> None:
        """The vehicle restarted (its clock ran backwards): the estimate and mission start anew."""
        self._rebooted = True
        self._observed = None
        if self.estimator is not None:
            self.estimator.reset()
        self.mission.reset()

    def command(self, name: str) -> CommandReply:
        """An operator command (``COMMANDS``); an unknown one is rejected, never raised."""
        if name == "pause":
            self._paused = True
        elif name == "resume":
            self._paused = False
        elif name == "clear_geofence":
            self.watchdog.clear_geofence()
        elif name in ("arm", "disarm"):
            if not self._vehicle_seen:
                return CommandReply(name, False, "rejected: no vehicle yet")
            return CommandReply(name, True, "accepted",
                                VehicleRequest.ARM if name == "arm" else VehicleRequest.DISARM)
        else:
            return CommandReply(name, False, "rejected: unknown command")
        return CommandReply(name, True, "accepted")

    def stop(self) -> None:
        """Stop for good: the next step goes to ``STOPPED`` and sends neutral."""
        self._stopped = True

    # -- the cycle ---------------------------------------------------------------------------

    def _estimate(self, t: float) -> tuple[Estimate | None, str | None]:
        if self.estimator is None:
            return self._observed, None
        if not self.estimator.valid:
            return None, None
        try:
            return self.estimator.estimate_at(t), None
        except Exception as exc:  # a failing estimator is a failsafe, never a crash
            self.estimator_failures += 1
            return None, f"{type(exc).__name__}: {exc}"

    def step(self, t: float, dt: float, health: Health | None = None) -> StepResult:
        """One control cycle at vehicle time ``t`` (s), ``dt`` (s) since the previous one."""
        est, estimate_error = self._estimate(t)
        h = health if health is not None else Health.ideal(t)
        position = None
        if est is not None and np.ndim(est.eta) == 1:
            position = (float(est.eta[0]), float(est.eta[1]))
        failsafe = self.watchdog.evaluate(
            local_now=h.local_now, last_state_local=h.last_state_local,
            estimate_valid=est is not None, output_finite=self._output_finite,
            position=position, link_alive=h.link_alive)
        transition = self.modes.step(ModeInputs(
            estimate_valid=est is not None, failsafe=self.watchdog.tripped, armed=self._armed,
            paused=self._paused, rebooted=self._rebooted, stopped=self._stopped))
        self._rebooted = False
        mode = self.modes.mode
        if transition is not None and transition.engage and est is not None:
            self.controller.reset()
            self._achieved = None
            if not self.mission.engaged:
                self.mission.engage(est.eta, t)

        retry = (FailsafeCause.OUTPUT_NOT_FINITE in self.watchdog.active and est is not None
                 and self.mission.engaged and mode is not Mode.STOPPED)
        command: Command | None = None
        reference: Reference | None = None
        command_error: str | None = None
        setpoint = self.output.neutral()
        if est is not None and (mode is Mode.ENGAGED or retry):
            if retry:
                self.controller.reset()
                self._achieved = None
            reference = self.mission.reference(t)
            try:
                command = self.controller.step(est, reference, dt, achieved_tau=self._achieved)
                self._output_finite = bool(np.all(np.isfinite(command.tau)))
            except NonFiniteInputError as exc:
                command, command_error = None, str(exc)
                self._output_finite = False
            if mode is Mode.ENGAGED and self._output_finite and command is not None:
                setpoint = self.output.command(command)
                if not np.all(np.isfinite(setpoint.achieved_tau)):
                    setpoint = self.output.neutral()
        self._achieved = setpoint.achieved_tau if mode is Mode.ENGAGED else None
        if self.estimator is not None and self.estimator.valid:
            self.estimator.set_input(setpoint.achieved_tau, t)
        return StepResult(t, dt, mode, transition, failsafe, self.watchdog.active, est, reference,
                          command, setpoint, estimate_error, command_error)
