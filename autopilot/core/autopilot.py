"""One vehicle's autopilot: estimate -> reference -> law -> output model, with its mode machine.

:class:`Autopilot` is the core that the service (``autopilot.service``), the offline study and
Monte Carlo (``sim.runner``) and the demo's offline reference all fly. It is pure: no I/O, no
clock, no threads. Everything it decides from is handed to it:

- typed measurements (``add_measurement``: ``autopilot.estimation.Measurement``, NED pose and
  body FRD velocity, stamped on the vehicle's clock), or, without an estimator, the state itself
  (``observe_state``: the true state of an offline plant, or raw sensor values);
- vehicle events: ``observe_vehicle(armed, mode)`` (from the HEARTBEAT), ``vehicle_rebooted()``,
  ``observe_pilot_input(sticks)`` (a ground station's MANUAL_CONTROL seen on its way),
  ``observe_topside(alive)`` (the ground station's heartbeat lost or back);
- operator commands: ``command("pause" | "resume" | "engage" | "clear_geofence" | "arm" |
  "disarm")``;
- per cycle, ``step(t, dt, health)``: the vehicle time t (s), the period dt (s), and the link's
  health as the caller measured it on its own clock (:class:`Health`).

Each ``step`` returns one :class:`StepResult`: the mode and its transition, the failsafe causes,
the estimate, the reference, the law's command and internals, and the setpoint of the output
model with the wrench the actuators will really produce. That achieved wrench is fed back into
the law's anti-windup (next step's ``achieved_tau``) and into the estimator's process input
(``set_input``), so the loop is closed the same way live and offline. The mode decisions are
made by :class:`autopilot.core.modes.ModeMachine` (its transition table is in that module).

The pilot has authority (:class:`Authority`). The core asks for an arm or a mode change only at
start (``start_requests``, when configured) or on an operator command; it never asks again on its
own (not after a lost link, not after a reboot). A disarm, an arm or a mode change that it did
not ask for, or stick input beyond the dead band, puts it in ``HELD`` until an operator
``engage`` (or ``resume``). It flies only in the vehicle modes its output kind is valid in.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

from autopilot.ardusub.modes import ardusub_mode_name
from autopilot.control.heave import HeaveController
from autopilot.core.mission import Mission
from autopilot.core.modes import Mode, ModeInputs, ModeMachine, ModeTransition
from autopilot.core.output import OutputModel, Setpoint
from autopilot.core.safety import FailsafeCause, Transition, Watchdog
from autopilot.estimation import Outcome, StateEstimator
from autopilot.estimation.depth_filter import DepthEstimate, DepthFilter, DepthMeasurement
from autopilot.estimation.measurements import Measurement
from autopilot.state import Command, Estimate, NonFiniteInputError, Reference

Array = NDArray[np.float64]

_F64 = np.dtype(np.float64)


def _all_finite(value: object) -> bool:
    """Every value of the array ``value`` is finite (a few values: on floats, a cheaper test
    than numpy's reduction, with the same answer)."""
    if type(value) is np.ndarray and value.dtype is _F64 and value.size <= 48:
        return all(map(math.isfinite, value.ravel().tolist()))
    return bool(np.isfinite(value).all())  # type: ignore[call-overload]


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
    ``link_alive`` whether the vehicle's heartbeat is recent; ``rates_ok`` whether every stream the
    estimator needs arrives at its minimum rate. Offline, :meth:`ideal` at t."""

    local_now: float
    last_state_local: float | None
    link_alive: bool = True
    rates_ok: bool = True

    @classmethod
    def ideal(cls, t: float) -> Health:
        """A perfect link at time t: state fresh, heartbeat alive."""
        return cls(t, t, True)


@dataclass(frozen=True)
class VehicleRequest:
    """Something the core asks the caller to send to the vehicle: ``arm``, ``disarm`` or
    ``set_mode`` (``mode``: the ArduSub custom_mode). ``ARM`` and ``DISARM`` are the two
    constants; compare with ``is``."""

    action: str
    mode: int | None = None

    ARM: ClassVar[VehicleRequest]
    DISARM: ClassVar[VehicleRequest]

    @classmethod
    def set_mode(cls, mode: int) -> VehicleRequest:
        """Ask for the flight mode ``mode``."""
        return cls("set_mode", int(mode))


VehicleRequest.ARM = VehicleRequest("arm")
VehicleRequest.DISARM = VehicleRequest("disarm")


@dataclass(frozen=True)
class Authority:
    """What the core may ask of the vehicle, and what counts as the pilot taking over.

    ``arm_at_start``: arm once at start (config ``output.arm``); ``start_mode``: the flight mode to
    ask for at start (None: leave it); ``stick_dead_band``: a pilot stick beyond this fraction of
    full deflection takes over; ``expect_heartbeats``: how many vehicle heartbeats a requested
    arm, disarm or mode change may take to show before a later change counts as the pilot's."""

    arm_at_start: bool = False
    start_mode: int | None = None
    stick_dead_band: float = 0.05
    expect_heartbeats: int = 5


class _Expected:
    """A requested vehicle change not yet seen in a heartbeat (it expires after ``left`` beats)."""

    def __init__(self, value: object, left: int) -> None:
        self.value = value
        self.left = left


def _seen(expected: _Expected | None, value: object) -> tuple[bool, _Expected | None]:
    """One heartbeat showing ``value``: (it is what the core asked for, what is still expected
    after it). An expectation not met counts the heartbeat down and lapses at zero."""
    if expected is None:
        return False, None
    if expected.value == value:
        return True, None
    expected.left -= 1
    return False, expected if expected.left > 0 else None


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
    depth: DepthEstimate | None = None
    """The depth estimate of the cycle (z, w NED down) when the core has a heave channel."""

    @classmethod
    def _of(cls, t: float, dt: float, mode: Mode, transition: ModeTransition | None,
            failsafe: Transition | None, causes: frozenset[FailsafeCause], estimate: Estimate | None,
            reference: Reference | None, command: Command | None, setpoint: Setpoint,
            estimate_error: str | None, command_error: str | None,
            depth: DepthEstimate | None) -> StepResult:
        """A result built without the frozen ``__init__``'s per-field ``object.__setattr__`` (the
        cycle's constructor; the fields as given)."""
        result = object.__new__(cls)
        result.__dict__.update(t=t, dt=dt, mode=mode, transition=transition, failsafe=failsafe,
                               causes=causes, estimate=estimate, reference=reference,
                               command=command, setpoint=setpoint, estimate_error=estimate_error,
                               command_error=command_error, depth=depth)
        return result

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
    """The core for one vehicle (or, with an ideal actuator, a batch of vehicles along a leading
    axis, as the offline studies fly it: without an estimator, or with an estimator whose estimate
    carries that axis, one filter per vehicle: ``sim.runner.StackedEstimator``).

    Build it from its parts; the service and ``sim.runner`` do that from configuration. The
    parts are the law (``controller``), the ``mission``, the ``output`` model, an optional
    ``estimator`` (without one, ``observe_state`` gives the state), and the ``watchdog``.

    Depth (docs/control-law.md, heave channel): with a ``heave`` law the core flies the
    reference's depth too; its depth and heave velocity come from ``depth_filter`` (fed by
    ``add_vertical``) or, without one, from ``observe_depth``. A heave channel without a depth
    estimate counts as no estimate (the watchdog's ``estimate_invalid``: neutral output).
    """

    def __init__(self, controller: Controller, mission: Mission, output: OutputModel,
                 estimator: StateEstimator | None = None, watchdog: Watchdog | None = None,
                 authority: Authority | None = None, heave: HeaveController | None = None,
                 depth_filter: DepthFilter | None = None) -> None:
        self.controller = controller
        self.mission = mission
        self.output = output
        self.estimator = estimator
        self.watchdog = watchdog if watchdog is not None else Watchdog()
        self.authority = authority if authority is not None else Authority()
        self.modes = ModeMachine()
        self._observed: Estimate | None = None
        self._armed = False
        self._vehicle_mode: int | None = None
        self._vehicle_seen = False
        self._hold: str | None = None
        self._topside_lost = False
        self._armed_by_us = False
        self._expect_armed: _Expected | None = None
        self._expect_mode: _Expected | None = None
        self._paused = False
        self._rebooted = False
        self._stopped = False
        self._output_finite = True
        self._achieved: Array | None = None
        self.estimator_failures = 0
        self.heave = heave
        self.depth_filter = depth_filter
        self._observed_depth: DepthEstimate | None = None
        self._achieved_Z: float | None = None
        self._achieved_w: float | None = None

    # -- inputs ------------------------------------------------------------------------------

    @property
    def mode(self) -> Mode:
        """The mode after the last step."""
        return self.modes.mode

    @property
    def paused(self) -> bool:
        """The operator's pause is in force."""
        return self._paused

    @property
    def hold_reason(self) -> str | None:
        """Why the pilot holds the autopilot (None: not held)."""
        return self._hold

    def start_requests(self) -> list[VehicleRequest]:
        """What to send once at start (the configured mode, then arm), and expect to see."""
        out: list[VehicleRequest] = []
        if self.authority.start_mode is not None:
            out.append(self._request(VehicleRequest.set_mode(self.authority.start_mode)))
        if self.authority.arm_at_start:
            out.append(self._request(VehicleRequest.ARM))
        return out

    def _request(self, request: VehicleRequest) -> VehicleRequest:
        beats = self.authority.expect_heartbeats
        if request.action == "set_mode":
            self._expect_mode = _Expected(request.mode, beats)
        else:
            armed = request is VehicleRequest.ARM
            self._expect_armed = _Expected(armed, beats)
            self._armed_by_us = armed
        return request

    def _take_over(self, why: str) -> None:
        if self._hold is None:
            self._hold = why

    def add_measurement(self, measurement: Measurement) -> Outcome:
        """Fuse one measurement into the estimator (the outcome says whether it was used)."""
        if self.estimator is None:
            raise RuntimeError("this autopilot has no estimator: use observe_state")
        return self.estimator.add(measurement)

    def add_vertical(self, measurement: DepthMeasurement) -> Outcome | None:
        """Fuse a depth, heave-rate or pressure measurement into the depth filter (None: the core
        has none, the measurement is ignored)."""
        if self.depth_filter is None:
            return None
        return self.depth_filter.add(measurement)

    def observe_depth(self, z: float, w: float, t: float = 0.0) -> None:
        """The depth z (m) and heave velocity w (m/s), NED down, to fly on at the next step when
        there is no depth filter (an offline plant's true state)."""
        self._observed_depth = DepthEstimate(float(z), float(w), 0.0, float(t), 0.0, 0.0)

    def observe_state(self, estimate: Estimate) -> None:
        """The state to fly on at the next step, when there is no estimator (NED pose, body FRD
        velocity; arrays may carry a leading vehicle axis)."""
        self._observed = estimate

    def observe_vehicle(self, armed: bool, mode: int | None = None) -> None:
        """The vehicle's latest HEARTBEAT: (dis)armed, in flight mode ``mode`` (custom_mode).

        A change the core did not ask for is the pilot's: it holds (see :class:`Authority`)."""
        armed = bool(armed)
        first = not self._vehicle_seen
        self._vehicle_seen = True
        asked, self._expect_armed = _seen(self._expect_armed, armed)
        if not asked:
            if first:
                if armed and not self._armed_by_us:
                    self._take_over("the vehicle was armed before the autopilot asked")
            elif armed != self._armed:
                self._take_over("armed by someone else" if armed else self.DISARMED_BY_PILOT)
                self._armed_by_us = False
        self._armed = armed
        if mode is not None:
            asked, self._expect_mode = _seen(self._expect_mode, mode)
            if not asked and self._vehicle_mode is not None and mode != self._vehicle_mode:
                self._take_over(f"flight mode changed to {ardusub_mode_name(mode)} by the pilot")
            self._vehicle_mode = int(mode)

    def observe_pilot_input(self, sticks: tuple[float, ...]) -> bool:
        """A pilot's stick values (normalised, -1..1; throttle centred at 0) seen on their way to
        the vehicle. Beyond the dead band the pilot takes over; returns True if they did."""
        if max((abs(float(v)) for v in sticks), default=0.0) > self.authority.stick_dead_band:
            self._take_over("pilot stick input")
            return True
        return False

    TOPSIDE_LOST = "ground station lost"
    DISARMED_BY_PILOT = "disarmed by the pilot"
    """The hold reason of :meth:`observe_topside` (a lost ground station)."""

    def observe_topside(self, alive: bool) -> bool:
        """The ground station's heartbeat, as the caller watches it (after one was seen): lost
        puts the core in ``HELD`` (:attr:`TOPSIDE_LOST`, neutral output) and an ``engage`` is
        refused until it is back; back lifts only the refusal (engaging stays the operator's
        act). Returns True if this call put the core in hold."""
        lost = not alive
        took = lost and not self._topside_lost and self._hold is None
        self._topside_lost = lost
        if took:
            self._take_over(self.TOPSIDE_LOST)
        return took

    @property
    def topside_lost(self) -> bool:
        """The caller reported the ground station lost (and not back since)."""
        return self._topside_lost

    def vehicle_rebooted(self) -> None:
        """The vehicle restarted (its clock ran backwards): the estimate and mission start anew."""
        self._rebooted = True
        self._observed = None
        # A restarted vehicle comes back disarmed: its next heartbeat is a new baseline, not the
        # pilot's doing; and nothing the core asked for before the restart is expected any more.
        self._forget_vehicle()
        # The disarm its restart showed (often before the restart itself is confirmed by the
        # stamps) was the restart's, not the pilot's.
        if self._hold == self.DISARMED_BY_PILOT:
            self._hold = None
        if self.estimator is not None:
            self.estimator.reset()
        if self.depth_filter is not None:
            self.depth_filter.reset()
        self._observed_depth = None
        self.mission.reset()

    def _forget_vehicle(self) -> None:
        """The next heartbeat is a new baseline (after a restart or a lost link): what changed
        meanwhile cannot be told apart from the restart, and nothing asked before is expected."""
        self._vehicle_seen = False
        self._armed_by_us = False
        self._expect_armed = None
        self._expect_mode = None
        self._vehicle_mode = None

    def command(self, name: str) -> CommandReply:
        """An operator command (``modes.COMMANDS``); an unknown one is rejected, never raised."""
        if name == "pause":
            self._paused = True
        elif name in ("resume", "engage"):
            if self._topside_lost:
                return CommandReply(name, False, f"rejected: {self.TOPSIDE_LOST}")
            self._paused = False
            if self._hold is not None:
                released = self._hold
                self._hold = None
                return CommandReply(name, True, f"accepted: released from hold ({released})")
        elif name == "clear_geofence":
            self.watchdog.clear_geofence()
        elif name in ("arm", "disarm"):
            if not self._vehicle_seen:
                return CommandReply(name, False, "rejected: no vehicle yet")
            return CommandReply(name, True, "accepted",
                                self._request(VehicleRequest.ARM if name == "arm" else VehicleRequest.DISARM))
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

    def _depth(self, t: float) -> DepthEstimate | None:
        if self.heave is None:
            return None
        if self.depth_filter is None:
            return self._observed_depth
        return self.depth_filter.estimate_at(t)

    def _heave_step(self, command: Command, reference: Reference, depth: DepthEstimate | None,
                    dt: float) -> Command:
        """The planar ``command`` with the heave channel's (when the reference has depth)."""
        if self.heave is None or depth is None or reference.depth is None:
            return command
        heave = self.heave.step(depth.z, depth.w, reference.depth, dt, achieved_Z=self._achieved_Z,
                                achieved_w=self._achieved_w)
        if not math.isfinite(heave.Z) or not math.isfinite(heave.w_c):
            raise NonFiniteInputError(f"heave command is not finite: Z={heave.Z!r}, w_c={heave.w_c!r}")
        return dataclasses.replace(command, heave=heave)

    @property
    def output_finite(self) -> bool:
        """The law's last command was finite (False after a non-finite one: the watchdog's
        ``output_not_finite``)."""
        return self._output_finite

    def step(self, t: float, dt: float, health: Health | None = None) -> StepResult:
        """One control cycle at vehicle time ``t`` (s), ``dt`` (s) since the previous one.

        The common cycle (engaged, every input as it was, no cause) takes the short path
        through the watchdog and the mode machine: the same decisions, without building their
        inputs (``ModeMachine.decide`` gives ``ENGAGED`` again, so there is no transition)."""
        estimator = self.estimator
        if estimator is None:
            est: Estimate | None = self._observed
            estimate_error: str | None = None
        else:
            est, estimate_error = self._estimate(t)
        heave_law = self.heave
        depth = None
        if heave_law is not None:
            depth = self._depth(t)
            if depth is None:
                est = None  # the heave channel cannot fly without a depth estimate
        last_state: float | None
        if health is None:  # offline: a perfect link at t (Health.ideal)
            local_now, last_state, link_alive, rates_ok = t, t, True, True
        else:
            local_now, last_state = health.local_now, health.last_state_local
            link_alive, rates_ok = health.link_alive, health.rates_ok
        if not link_alive and self._vehicle_seen:
            self._forget_vehicle()
        position = None
        if est is not None:
            eta = est.eta
            if (eta.ndim if type(eta) is np.ndarray else np.ndim(eta)) == 1:
                position = (float(eta[0]), float(eta[1]))
        watchdog = self.watchdog
        failsafe = watchdog.evaluate(
            local_now=local_now, last_state_local=last_state, estimate_valid=est is not None,
            output_finite=self._output_finite, position=position, link_alive=link_alive,
            rates_ok=rates_ok)
        causes = watchdog.active
        valid = self.output.valid_modes
        mode_ok = valid is None or self._vehicle_mode is None or self._vehicle_mode in valid
        modes = self.modes
        if (modes.mode is Mode.ENGAGED and est is not None and not causes and self._armed
                and not self._paused and self._hold is None and mode_ok and not self._rebooted
                and not self._stopped):
            transition = None  # the table's last row from ENGAGED: ENGAGED again
            modes.was_clear = True
        else:
            detail = self._hold or ""
            if self._hold is None and not mode_ok and valid is not None and self._vehicle_mode is not None:
                detail = (f"vehicle in {ardusub_mode_name(self._vehicle_mode)}: {self.output.kind} flies in "
                          f"{', '.join(sorted(ardusub_mode_name(m) for m in valid))} only")
            transition = modes.step(ModeInputs(
                estimate_valid=est is not None, failsafe=watchdog.tripped, armed=self._armed,
                paused=self._paused, held=self._hold is not None, vehicle_mode_ok=mode_ok,
                rebooted=self._rebooted, stopped=self._stopped, detail=detail))
        self._rebooted = False
        mode = modes.mode
        if transition is not None and transition.engage and est is not None:
            self.controller.reset()
            self._reset_heave()
            self._achieved = None
            if not self.mission.engaged:
                self.mission.engage(est.eta, t)

        retry = (bool(causes) and FailsafeCause.OUTPUT_NOT_FINITE in causes and est is not None
                 and self.mission.engaged and mode is not Mode.STOPPED)
        command: Command | None = None
        reference: Reference | None = None
        command_error: str | None = None
        neutral = setpoint = self.output.neutral()
        engaged = mode is Mode.ENGAGED
        if est is not None and (engaged or retry):
            if retry:
                self.controller.reset()
                self._reset_heave()
                self._achieved = None
            reference = self.mission.reference(t)
            try:
                command = self.controller.step(est, reference, dt, achieved_tau=self._achieved)
                if heave_law is not None:
                    command = self._heave_step(command, reference, depth, dt)
                self._output_finite = _all_finite(command.tau)
            except NonFiniteInputError as exc:
                command, command_error = None, str(exc)
                self._output_finite = False
            if engaged and self._output_finite and command is not None:
                setpoint = self.output.command(command)
                achieved = setpoint.achieved_tau
                # The ideal actuator's achieved wrench is the command itself, checked above.
                if achieved is not command.tau and not _all_finite(achieved):
                    setpoint = neutral
        # The law's anti-windup sees a shortfall only when the actuators saturated; the estimator
        # always gets what they really produce (the message's resolution included).
        if engaged and command is not None and not setpoint.saturated:
            tau = command.tau
            self._achieved = (tau if type(tau) is np.ndarray and tau.dtype is _F64
                              else np.asarray(tau, dtype=float))
        else:
            self._achieved = setpoint.achieved_tau if engaged else None
        if estimator is not None and estimator.valid:
            estimator.set_input(setpoint.achieved_tau, t)
        if heave_law is not None or self.depth_filter is not None:
            self._feed_back_heave(mode, command, setpoint, t)
        else:  # what _feed_back_heave leaves without a heave channel
            self._achieved_Z = None
            self._achieved_w = None
        return StepResult._of(t, dt, mode, transition, failsafe, causes, est, reference,
                              command, setpoint, estimate_error, command_error, depth)

    def _reset_heave(self) -> None:
        if self.heave is not None:
            self.heave.reset()
        self._achieved_Z = None
        self._achieved_w = None

    def _feed_back_heave(self, mode: Mode, command: Command | None, setpoint: Setpoint, t: float) -> None:
        """The heave force achieved goes to the heave law's anti-windup (the command itself unless
        the actuators saturated) and to the depth filter's process input."""
        heave = None if command is None else command.heave
        achieved = setpoint.achieved_heave
        if mode is Mode.ENGAGED and heave is not None:
            self._achieved_Z = heave.Z if not setpoint.saturated else achieved
            self._achieved_w = setpoint.achieved_heave_rate
        else:
            self._achieved_Z = None
            self._achieved_w = None
        if self.depth_filter is not None:
            self.depth_filter.set_input(achieved, t)
