"""The offline closed loop: the plant and its sensors around the autopilot core, without sockets.

Every run flies :class:`autopilot.core.Autopilot`, the same object the service flies; only the
vehicle around it is simulated. One step k at ``t_k = k dt`` (s, from engage):

1. the sensors: the true state (noiseless run, ``observe_state``), the noisy sample ``z_k``
   (``sim/noise.py``) handed over raw, or ``z_k``'s measurements fused by the core's estimator;
   with a ``schedule`` (``sim.schedule``) the estimator gets instead what the service would
   receive: the MAVLink streams at their rates, at the messages' field resolution;
2. ``autopilot.step(t_k, dt)``: estimate, mission reference, law, output model. The output model
   is the paper's ideal actuator (the achieved wrench is the command) unless the setup gives a
   vehicle's allocation and ArduSub output stage (``autopilot.core.output.AllocatedOutput``),
   whose achieved wrench then feeds the law's anti-windup and the estimator, as live;
3. the plant, ``x_{k+1} = model.rk4_step(x_k, tau_k, dt)`` with the achieved wrench held over the
   step (zero-order hold, as a thruster set point is), plus the process noise ``w_k`` when on.

The log has ``n = round(duration / dt) + 1`` samples, ``t = 0 .. duration``. A batch of N
vehicles (``initial_state`` of shape ``(N, 6)``, ideal actuator, no estimator) runs in one call,
since the laws, the model and the noise all take a leading vehicle axis; ``StackedPath`` gives
each vehicle its own path. Everything random comes from ``numpy.random.default_rng(seed)``: the
same arguments give the same log, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.core.autopilot import Authority, Autopilot, Controller
from autopilot.core.mission import Mission
from autopilot.core.modes import Mode
from autopilot.core.output import IdealActuator, OutputModel
from autopilot.estimation import StateEstimator
from autopilot.state import Estimate, Reference
from autopilot.vehicle.model import VehicleModel
from sim.metrics import DEFAULT_SETTLE_S, RunMetrics, compute_metrics
from sim.noise import NoiseModel, make_rng, measured_state, process_noise, sensor_measurements
from sim.schedule import MeasurementSchedule

Array = NDArray[np.float64]

ProgressCallback = Callable[[int, int], None]
"""Called as ``progress(steps_done, steps_total)`` during a run (about every 1 % of the steps)."""

__all__ = ["Controller", "ProgressCallback", "RunLog", "RunSetup", "SimulationError", "StackedPath",
           "Trajectory", "run_closed_loop", "run_many"]


class Trajectory(Protocol):
    """A reference path in time (``autopilot.guidance``): ``sample(t)`` gives the NED pose and its
    first two derivatives at t (s)."""

    def sample(self, t: float) -> Reference:
        """The NED reference pose and its first two time derivatives at t (s)."""
        ...


class SimulationError(RuntimeError):
    """The closed loop could not continue (non-finite state or command); says at which step."""


@dataclass(frozen=True)
class StackedPath:
    """N paths sampled together: ``sample(t)`` returns a Reference with arrays ``(N, 3)``.

    Lets one batched run fly vehicle i along ``paths[i]`` (e.g. the straight and the circle).
    """

    paths: tuple[Trajectory, ...]

    @property
    def duration(self) -> float:
        """The shortest path's duration (s; ``inf`` when every path is endless)."""
        return min((float(getattr(p, "duration", math.inf)) for p in self.paths), default=math.inf)

    def sample(self, t: float) -> Reference:
        """Every path's NED reference at t (s), stacked on a leading vehicle axis."""
        refs = [p.sample(t) for p in self.paths]
        return Reference(eta=np.stack([np.asarray(r.eta, dtype=float) for r in refs]),
                         eta_dot=np.stack([np.asarray(r.eta_dot, dtype=float) for r in refs]),
                         eta_ddot=np.stack([np.asarray(r.eta_ddot, dtype=float) for r in refs]),
                         t=float(t))


@dataclass(frozen=True)
class RunLog:
    """The record of one closed-loop run; time is axis 0 of every array (``n`` samples).

    - ``t`` (n,): s from engage.
    - ``state`` (n, [N,] 6): the true plant state ``[x, y, psi, u, v, r]`` (NED pose, body FRD velocity).
    - ``estimate`` (n, [N,] 6): what the controller was given, same layout.
    - ``reference`` (n, [N,] 3): the reference pose eta_r (NED).
    - ``velocity_command`` (n, [N,] 3): V_c of the kinematic law (body FRD).
    - ``tau`` (n, [N,] 3): the body wrench applied over ``[t_k, t_k + dt)`` (N, N, N m).
    - ``internals``: each of the law's inner signals (``Command.internals``), (n, [N,] 3).
    """

    t: Array
    state: Array
    estimate: Array
    reference: Array
    velocity_command: Array
    tau: Array
    internals: Mapping[str, Array] = field(default_factory=dict)

    @property
    def batch_size(self) -> int | None:
        """N for a batched run, None for a single vehicle."""
        return None if self.state.ndim == 2 else int(self.state.shape[1])

    def vehicle(self, i: int) -> RunLog:
        """The log of vehicle i of a batched run, as a single-vehicle log."""
        if self.batch_size is None:
            raise ValueError("not a batched run")
        return RunLog(self.t, self.state[:, i], self.estimate[:, i], self.reference[:, i],
                      self.velocity_command[:, i], self.tau[:, i],
                      {k: v[:, i] for k, v in self.internals.items()})

    def metrics(self, settle: float = DEFAULT_SETTLE_S) -> RunMetrics:
        """The study's metrics (``sim.metrics``) of a single-vehicle log."""
        if self.batch_size is not None:
            raise ValueError("metrics are per vehicle: use log.vehicle(i).metrics()")
        return compute_metrics(self.t, self.state[:, :3], self.reference, self.velocity_command,
                               self.tau, settle)


@dataclass(frozen=True)
class RunSetup:
    """One closed loop of a ``run_many`` call: see ``run_closed_loop`` for the fields' meaning.

    ``output``: the core's output model (default the paper's ideal actuator); ``schedule``: the
    service's measurement schedule (stream rates, MAVLink field resolution) to feed the estimator
    with, instead of the paper's every-step sensors."""

    controller: Controller
    path: Trajectory
    initial_state: ArrayLike | None = None
    estimator: StateEstimator | Sequence[StateEstimator] | None = None
    noise: NoiseModel | None = None
    seed: int = 0
    output: OutputModel | None = None
    schedule: MeasurementSchedule | None = None
    autopilot: Autopilot | None = None
    """A core built elsewhere (``autopilot.service.wiring.build_autopilot`` of a service config,
    so an offline run flies exactly what the service flies); its controller, mission, output and
    estimator are used, and ``controller``, ``path``, ``output`` and ``estimator`` must be its own."""

    @classmethod
    def of(cls, core: Autopilot, initial_state: ArrayLike | None = None,
           noise: NoiseModel | None = None, seed: int = 0,
           schedule: MeasurementSchedule | None = None) -> RunSetup:
        """A setup that flies ``core`` itself (one vehicle)."""
        return cls(core.controller, core.mission.base, initial_state, core.estimator, noise, seed,
                   core.output, schedule, core)


def run_closed_loop(model: VehicleModel, controller: Controller, path: Trajectory, duration: float,
                    dt: float, initial_state: ArrayLike | None = None,
                    estimator: StateEstimator | Sequence[StateEstimator] | None = None,
                    noise: NoiseModel | None = None, seed: int = 0,
                    progress: ProgressCallback | None = None, output: OutputModel | None = None,
                    schedule: MeasurementSchedule | None = None) -> RunLog:
    """Fly ``controller`` along ``path`` for ``duration`` s at step ``dt`` s; return the log.

    ``initial_state``: ``(6,)`` or ``(N, 6)`` for a batch (default: at rest at the NED origin,
    heading north, as in the paper). ``noise``: process noise on the plant and noisy sensors (paper
    §4.3); without an ``estimator`` the controller gets the raw sensor sample (``nu_dot`` None, so
    the law uses its own configured acceleration source), with one it gets the estimator's output.
    Without noise the controller sees the true state (or, with a ``schedule``, the estimator is fed
    the service's MAVLink streams of the true state). The core is built afresh, so a run never
    inherits another's state. ``seed`` seeds the noise.
    """
    setup = RunSetup(controller, path, initial_state, estimator, noise, seed, output, schedule)
    return run_many(model, [setup], duration, dt, progress)[0]


def run_many(model: VehicleModel, setups: Sequence[RunSetup], duration: float, dt: float,
             progress: ProgressCallback | None = None) -> list[RunLog]:
    """Several independent closed loops in lock step, the plants of all integrated in one batched
    RK4 call (the cost of a study is then mostly the control laws). Each log is identical to the
    one ``run_closed_loop`` gives for that setup alone (each has its own noise stream, seeded by its
    own seed). A path object shared by several setups is sampled once per step.
    """
    if not (np.isfinite(duration) and duration > 0 and np.isfinite(dt) and dt > 0):
        raise ValueError(f"duration and dt must be finite and > 0, got {duration}, {dt}")
    if not setups:
        raise ValueError("run_many needs at least one setup")
    n = round(duration / dt) + 1
    samplers: dict[tuple[int, int | None], _SharedSample] = {}
    loops = [_Loop(s, n, samplers) for s in setups]
    t_log = np.arange(n, dtype=np.float64) * dt  # the same values as int arange * dt, typed float64
    every = max(1, n // 100)
    for k in range(n):
        t = float(t_log[k])
        for loop in loops:
            loop.control(k, t, dt)
        if k + 1 < n:
            x = np.concatenate([loop.x.reshape(-1, 6) for loop in loops])
            tau = np.concatenate([loop.tau.reshape(-1, 3) for loop in loops])
            x_next = model.rk4_step(x, tau, dt)
            start = 0
            for loop in loops:
                loop.advance(x_next[start:start + loop.size], k, t, dt)
                start += loop.size
        if progress is not None and (k % every == 0 or k == n - 1):
            progress(k + 1, n)
    return [loop.log(t_log) for loop in loops]


class _SharedSample:
    """A path sampled once per step for every loop that flies it, widened to a batch's shape."""

    def __init__(self, path: Trajectory, batch: int | None) -> None:
        self.path = path
        self.batch = batch
        self.duration = float(getattr(path, "duration", math.inf))
        self._t: float | None = None
        self._ref: Reference | None = None

    def sample(self, t: float) -> Reference:
        """The path's NED reference at t (s), ``(batch, 3)`` arrays for a batch."""
        if self._ref is None or self._t != t:
            ref = self.path.sample(t)
            self._ref = ref if self.batch is None else _broadcast_reference(ref, self.batch)
            self._t = t
        return self._ref


class _Loop:
    """The running state of one setup inside ``run_many``: the plant's state, its sensors, the
    core, and the log's arrays (private)."""

    def __init__(self, setup: RunSetup, n: int,
                 samplers: dict[tuple[int, int | None], _SharedSample]) -> None:
        x = np.zeros(6) if setup.initial_state is None else np.array(setup.initial_state, dtype=float)
        if x.shape[-1] != 6 or x.ndim > 2 or not np.all(np.isfinite(x)):
            raise ValueError(f"initial_state must be finite, (6,) or (N, 6), got shape {x.shape}")
        self.setup = setup
        self.batch = None if x.ndim == 1 else x.shape[0]
        self.size = self.batch or 1
        estimator = _single_estimator(setup.estimator, self.size)
        if estimator is not None and setup.noise is None and setup.schedule is None:
            raise ValueError("an estimator needs measurements: pass noise= with measurement variances > 0, "
                             "or a schedule=")
        noise = setup.noise
        if estimator is not None and noise is not None and not np.all(noise.measurement_var > 0.0):
            # The estimator refuses a measurement of zero variance: it would never initialise.
            raise ValueError(f"an estimator needs measurement variances > 0 (process variances and "
                             f"measurement_factor > 0), got {noise.measurement_var.tolist()}")
        if setup.schedule is not None and estimator is None:
            raise ValueError("a measurement schedule feeds an estimator: pass estimator=")
        output = setup.output if setup.output is not None else IdealActuator()
        if not isinstance(output, IdealActuator) and self.size > 1:
            raise ValueError("an allocated output flies one vehicle: initial_state (6,) or (1, 6)")
        # The core flies a batch only without an estimator and with the ideal actuator; a run of
        # one vehicle given as (1, 6) is then flown as one vehicle and logged as (1, ...).
        self.core_batch = self.batch if estimator is None and isinstance(output, IdealActuator) else None
        key = (id(setup.path), self.core_batch)
        if key not in samplers:
            samplers[key] = _SharedSample(setup.path, self.core_batch)
        if setup.autopilot is not None:
            core = setup.autopilot
            if (core.controller is not setup.controller or core.estimator is not estimator
                    or core.output is not output or core.mission.base is not setup.path):
                raise ValueError("RunSetup.autopilot: use RunSetup.of(core) (the parts must be the core's)")
            if self.core_batch is not None and self.size > 1:
                raise ValueError("RunSetup.autopilot flies one vehicle")
            self.core_batch = None
            self.autopilot = core
        else:
            mission = Mission(samplers[key], "absolute")  # type: ignore[arg-type]
            self.autopilot = Autopilot(setup.controller, mission, output, estimator,
                                       authority=Authority(arm_at_start=True))
        # The simulated vehicle does what the core asks at start: armed by the autopilot.
        self.autopilot.start_requests()
        self.autopilot.observe_vehicle(armed=True)
        self.estimator = estimator
        self.sensors = setup.schedule.start() if setup.schedule is not None else None
        self.rng = make_rng(setup.seed)
        self.x = x
        self.tau = np.zeros((*x.shape[:-1], 3))
        self.states = np.empty((n, *x.shape))
        self.seen = np.empty((n, *x.shape))
        self.refs = np.empty((n, *x.shape[:-1], 3))
        self.vcs = np.empty_like(self.refs)
        self.taus = np.empty_like(self.refs)
        self.internals: dict[str, Array] = {}
        self.n = n

    def _sense(self, t: float) -> None:
        """Hand the core this step's view of the vehicle: true state, raw sample or measurements."""
        x, noise = self.x, self.setup.noise
        if self.sensors is not None:
            z = x if noise is None else measured_state(x, noise, self.rng)
            for measurement in self.sensors.measurements(z.reshape(6), t):
                self.autopilot.add_measurement(measurement)
            return
        shape = (6,) if self.core_batch is None else x.shape
        if noise is None:
            x = x.reshape(shape)
            self.autopilot.observe_state(Estimate(eta=x[..., :3].copy(), nu=x[..., 3:].copy(), t=t))
            return
        z = measured_state(x, noise, self.rng)
        if self.estimator is None:
            z = z.reshape(shape)
            self.autopilot.observe_state(Estimate(eta=z[..., :3], nu=z[..., 3:], t=t))
            return
        for measurement in sensor_measurements(z.reshape(6), t, noise):
            self.autopilot.add_measurement(measurement)

    def control(self, k: int, t: float, dt: float) -> None:
        """Step k: sensors, then one step of the core; ``self.tau`` becomes the achieved wrench
        to hold over the step."""
        self._sense(t)
        result = self.autopilot.step(t, dt)
        cmd = result.command
        if result.mode is not Mode.ENGAGED or cmd is None or result.estimate is None:
            detail = result.command_error or result.estimate_error or sorted(c.value for c in result.causes)
            raise SimulationError(f"step {k} (t = {t:.3f} s): the autopilot is {result.mode.value}, "
                                  f"not engaged ({detail})")
        shape = self.tau.shape
        tau_cmd = np.asarray(cmd.tau, dtype=float).reshape(shape)
        if not np.all(np.isfinite(tau_cmd)):
            raise SimulationError(f"step {k} (t = {t:.3f} s): controller returned tau {tau_cmd!r}")
        applied = np.asarray(result.setpoint.achieved_tau, dtype=float).reshape(shape)
        est, ref = result.estimate, result.reference
        assert ref is not None
        self.states[k], self.taus[k] = self.x, applied
        self.refs[k] = np.reshape(ref.eta, shape)
        self.vcs[k] = np.reshape(cmd.velocity, shape)
        self.seen[k] = np.concatenate([np.reshape(est.eta, shape), np.reshape(est.nu, shape)], axis=-1)
        internals = dict(cmd.internals)
        if not isinstance(self.autopilot.output, IdealActuator):
            internals["tau_cmd"] = tau_cmd
            internals["saturated"] = np.array(float(result.setpoint.saturated))
        for key, value in internals.items():
            if key not in self.internals:
                self.internals[key] = np.full((self.n, *np.shape(value)), np.nan)
            self.internals[key][k] = value
        self.tau = applied

    def advance(self, x_next: Array, k: int, t: float, dt: float) -> None:
        """Take the plant's next state (plus process noise when on)."""
        x = x_next.reshape(self.x.shape)
        if self.setup.noise is not None:
            x = x + process_noise(self.setup.noise, self.rng, dt, x.shape[:-1])
        if not np.all(np.isfinite(x)):
            raise SimulationError(f"step {k} (t = {t:.3f} s): plant state became non-finite")
        self.x = x

    def log(self, t_log: Array) -> RunLog:
        """The finished log; its arrays are made read-only (a log is a record, not a workspace)."""
        arrays = [t_log.copy(), self.states, self.seen, self.refs, self.vcs, self.taus,
                  *self.internals.values()]
        for a in arrays:
            a.setflags(write=False)
        return RunLog(arrays[0], self.states, self.seen, self.refs, self.vcs, self.taus, self.internals)


def _single_estimator(estimator: StateEstimator | Sequence[StateEstimator] | None,
                      size: int) -> StateEstimator | None:
    """The one estimator of a one-vehicle run (a list of one is accepted, as a batch of one)."""
    if estimator is None:
        return None
    ests = list(estimator) if isinstance(estimator, Sequence) else [estimator]
    if size != 1 or len(ests) != 1:
        raise ValueError(f"an estimator flies one vehicle: {len(ests)} estimator(s) for {size} vehicle(s)")
    return ests[0]


def _broadcast_reference(ref: Reference, batch: int) -> Reference:
    def widen(a: ArrayLike) -> Array:
        return np.broadcast_to(np.asarray(a, dtype=float), (batch, 3))
    return Reference(widen(ref.eta), widen(ref.eta_dot), widen(ref.eta_ddot), ref.t)
