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
   step (zero-order hold, as a thruster set point is), plus the process noise ``w_k`` when on;
   every vehicle of every loop in one compiled call (``sim.plant.rk4_batch``, the same operations
   as ``VehicleModel.rk4_step``, so the same states bit for bit).

The log has ``n = round(duration / dt) + 1`` samples, ``t = 0 .. duration``. A batch of N
vehicles (``initial_state`` of shape ``(N, 6)``, ideal actuator) runs in one call, since the
laws, the model and the noise all take a leading vehicle axis; ``StackedPath`` gives each vehicle
its own path. A batch may fly through N estimators (one per vehicle, :class:`StackedEstimator`:
the core sees one estimator whose estimate has the vehicle axis) and with N seeds (one noise
stream per vehicle), so vehicle i's log is the one its seed gives alone. Everything random comes
from ``numpy.random.default_rng(seed)``: the same arguments give the same log, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.core.autopilot import Authority, Autopilot, Controller, StepResult
from autopilot.core.mission import Mission
from autopilot.core.modes import Mode
from autopilot.core.output import IdealActuator, OutputModel
from autopilot.estimation import StateEstimator
from autopilot.guidance.paths import Circle, StraightLine
from autopilot.state import Command, Estimate, Reference
from autopilot.vehicle.kernels import model_params
from autopilot.vehicle.model import VehicleModel
from sim.metrics import DEFAULT_SETTLE_S, RunMetrics, compute_metrics
from sim.noise import NoiseModel, make_rng, measure, process_sigma, sensor_measurements, sensor_variances
from sim.plant import rk4_batch
from sim.schedule import MeasurementSchedule

Array = NDArray[np.float64]

ProgressCallback = Callable[[int, int], None]
"""Called as ``progress(steps_done, steps_total)`` during a run (about every 1 % of the steps)."""

__all__ = ["Controller", "ProgressCallback", "RunLog", "RunSetup", "SimulationError",
           "StackedEstimator", "StackedPath", "Trajectory", "run_closed_loop", "run_many"]


class Trajectory(Protocol):
    """A reference path in time (``autopilot.guidance``): ``sample(t)`` gives the NED pose and its
    first two derivatives at t (s)."""

    def sample(self, t: float) -> Reference:
        """The NED reference pose and its first two time derivatives at t (s)."""
        ...


_FLOAT_PATHS = (StraightLine, Circle)
"""The paths whose ``sample_values(t)`` gives ``sample(t)``'s nine values as floats."""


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
        values = []
        for p in self.paths:
            if type(p) not in _FLOAT_PATHS:
                return self._sample_each(t)
            values.append(p.sample_values(t))  # type: ignore[attr-defined]  # nine floats, no arrays
        n = len(self.paths)
        out = np.empty((3, n, 3))
        out[...] = np.array(values).reshape(n, 3, 3).transpose(1, 0, 2)
        return Reference(out[0], out[1], out[2], float(t))

    def _sample_each(self, t: float) -> Reference:
        out = np.empty((3, len(self.paths), 3))
        eta, eta_dot, eta_ddot = out
        for i, p in enumerate(self.paths):
            r = p.sample(t)
            eta[i], eta_dot[i], eta_ddot[i] = r.eta, r.eta_dot, r.eta_ddot
        return Reference(eta, eta_dot, eta_ddot, float(t))


class StackedEstimator:
    """N vehicles' estimators seen by one batched core as one: ``estimate_at`` stacks their
    estimates on a leading vehicle axis (NED pose, body FRD velocity and acceleration, ``(N, 3)``),
    ``set_input`` hands vehicle i row i of the ``(N, 3)`` body wrench (N, N, N m). Measurements go
    to a vehicle's own estimator (``members[i].add``): the batch changes nothing in any of them.
    The offline runner's adapter (the service flies one vehicle and one estimator)."""

    def __init__(self, members: Sequence[StateEstimator]) -> None:
        if not members:
            raise ValueError("a stacked estimator needs at least one estimator")
        self.members = tuple(members)

    @property
    def valid(self) -> bool:
        """Every vehicle's estimate is valid."""
        return all(m.valid for m in self.members)

    def estimate_at(self, t: float) -> Estimate:
        """Every vehicle's estimate at ``t`` (s), stacked; ``t`` of the result the earliest of theirs."""
        ests = [m.estimate_at(t) for m in self.members]
        accels = [e.nu_dot for e in ests if e.nu_dot is not None]
        nu_dot = np.stack(accels) if len(accels) == len(ests) else None
        return Estimate(eta=np.stack([e.eta for e in ests]), nu=np.stack([e.nu for e in ests]),
                        nu_dot=nu_dot, t=min(e.t for e in ests))

    def set_input(self, tau: ArrayLike, t: float) -> bool:
        """Row i of ``tau`` ``(N, 3)`` (body FRD, N, N, N m) to vehicle i's estimator from ``t`` (s)."""
        rows = np.asarray(tau, dtype=float).reshape(len(self.members), 3)
        return all([m.set_input(row, t) for m, row in zip(self.members, rows, strict=True)])

    def reset(self) -> None:
        """Reset every vehicle's estimator."""
        for m in self.members:
            m.reset()

    def add(self, measurement: object) -> object:
        """Refused: a measurement is one vehicle's, give it to ``members[i].add``."""
        raise TypeError("a stacked estimator takes measurements per vehicle: members[i].add(m)")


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
    with, instead of the paper's every-step sensors. A batch of N (``initial_state`` ``(N, 6)``)
    may have N ``estimator``s (one per vehicle) and N ``seed``s (one noise stream per vehicle:
    vehicle i's log is then the one ``seed[i]`` gives alone); one seed is one stream for the batch."""

    controller: Controller
    path: Trajectory
    initial_state: ArrayLike | None = None
    estimator: StateEstimator | Sequence[StateEstimator] | None = None
    noise: NoiseModel | None = None
    seed: int | Sequence[int] = 0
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
    RK4 call (``sim.plant.rk4_batch``, compiled; the cost of a study is then mostly the control
    laws). Each log is identical to the one ``run_closed_loop`` gives for that setup alone (each
    has its own noise stream, seeded by its own seed). A path object shared by several setups is
    sampled once per step.

    The states of all vehicles live in one ``(M, 6)`` array and their wrenches in one ``(M, 3)``
    array, each loop holding views of its rows: the plant step updates them in place, and no
    array is gathered or split per step.
    """
    if not (np.isfinite(duration) and duration > 0 and np.isfinite(dt) and dt > 0):
        raise ValueError(f"duration and dt must be finite and > 0, got {duration}, {dt}")
    if not setups:
        raise ValueError("run_many needs at least one setup")
    n = round(duration / dt) + 1
    samplers: dict[tuple[int, int | None], _SharedSample] = {}
    loops = [_Loop(s, n, samplers) for s in setups]
    rows = sum(loop.size for loop in loops)
    x_all, tau_all = np.empty((rows, 6)), np.zeros((rows, 3))
    w_all, noisy = np.zeros((rows, 6)), np.zeros(rows, dtype=np.bool_)
    start = 0
    for loop in loops:
        loop.bind(x_all, tau_all, w_all, noisy, start, dt)
        start += loop.size
    params = model_params(model)
    drawing = [loop for loop in loops if loop.setup.noise is not None]
    t_log = np.arange(n, dtype=np.float64) * dt  # the same values as int arange * dt, typed float64
    every = max(1, n // 100)
    for k in range(n):
        t = float(t_log[k])
        for loop in loops:
            loop.control(k, t, dt)
        if k + 1 < n:
            for loop in drawing:
                loop.draw_process_noise()
            bad = rk4_batch(params, x_all, tau_all, dt, w_all, noisy, x_all)
            if bad >= 0:
                raise SimulationError(f"step {k} (t = {t:.3f} s): plant state became non-finite")
        if progress is not None and (k % every == 0 or k == n - 1):
            progress(k + 1, n)
    return [loop.log(t_log) for loop in loops]


class _SharedSample:
    """A path sampled once per step for every loop that flies it, widened to a batch's shape.
    ``source``: the path's sampler of no batch, when this one widens its samples (so a path that
    loops of several batch shapes fly is still sampled once per step)."""

    def __init__(self, path: Trajectory, batch: int | None, source: _SharedSample | None = None) -> None:
        self.path = path
        self.batch = batch
        self.source = source
        self.duration = float(getattr(path, "duration", math.inf))
        self._t: float | None = None
        self._ref: Reference | None = None

    def sample(self, t: float) -> Reference:
        """The path's NED reference at t (s), ``(batch, 3)`` arrays for a batch."""
        if self._ref is None or self._t != t:
            ref = self.path.sample(t) if self.source is None else self.source.sample(t)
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
        members = _estimators(setup.estimator, self.size)
        estimator: StateEstimator | None = None
        self.members: tuple[StateEstimator, ...] | None = None
        if members is not None and len(members) == 1:
            estimator = members[0]
        elif members is not None:
            self.members = tuple(members)
            estimator = cast(StateEstimator, StackedEstimator(members))
        if estimator is not None and setup.noise is None and setup.schedule is None:
            raise ValueError("an estimator needs measurements: pass noise= with measurement variances > 0, "
                             "or a schedule=")
        noise = setup.noise
        if estimator is not None and noise is not None and not np.all(noise.measurement_var > 0.0):
            # The estimator refuses a measurement of zero variance: it would never initialise.
            raise ValueError(f"an estimator needs measurement variances > 0 (process variances and "
                             f"measurement_factor > 0), got {noise.measurement_var.tolist()}")
        if setup.schedule is not None and (estimator is None or self.members is not None):
            raise ValueError("a measurement schedule feeds one vehicle's estimator: pass estimator=")
        output = setup.output if setup.output is not None else IdealActuator()
        if not isinstance(output, IdealActuator) and self.size > 1:
            raise ValueError("an allocated output flies one vehicle: initial_state (6,) or (1, 6)")
        seeds = [setup.seed] if isinstance(setup.seed, int) else [int(k) for k in setup.seed]
        if len(seeds) not in (1, self.size):
            raise ValueError(f"seed: one, or one per vehicle ({self.size}), got {len(seeds)}")
        # The core flies a batch with the ideal actuator and either no estimator or one per
        # vehicle; a run of one vehicle given as (1, 6) is flown as one vehicle, logged as (1, ...).
        self.core_batch = (self.batch if isinstance(output, IdealActuator)
                           and (members is None or self.members is not None) else None)
        key = (id(setup.path), self.core_batch)
        if key not in samplers:
            plain = (id(setup.path), None)
            if plain not in samplers:
                samplers[plain] = _SharedSample(setup.path, None)
            samplers[key] = (samplers[plain] if self.core_batch is None
                             else _SharedSample(setup.path, self.core_batch, samplers[plain]))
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
        self.rngs = [make_rng(k) for k in seeds] if len(seeds) == self.size > 1 else None
        self.rng = make_rng(seeds[0])
        self.ideal = isinstance(output, IdealActuator)
        # The noise's standard deviations, computed once (the values process_noise and
        # measured_state compute at every call).
        self.process_sigma: Array | None = None
        self.measurement_sigma = None if noise is None else np.sqrt(noise.measurement_var)
        self.x = x
        self.tau = np.zeros((*x.shape[:-1], 3))
        self.states = np.empty((n, *x.shape))
        self.seen = np.empty((n, *x.shape))
        self.refs = np.empty((n, *x.shape[:-1], 3))
        self.vcs = np.empty_like(self.refs)
        self.taus = np.empty_like(self.refs)
        self.internals: dict[str, Array] = {}
        # The law's block log (Command.block): rows 0 .. _block_rows - 1 of each step's block,
        # set up by the first step when the law hands out its block with the row map _rows.
        self._rows: Mapping[str, int] | None = None
        self._block_rows = 0
        self._block_shape: tuple[int, ...] | None = None
        self._block_log = np.empty(0)
        self.n = n
        self._sensed = x  # the state in the core's shape (a view of the plant's rows once bound)
        self._w: Array | None = None
        self._given: Estimate | None = None  # the state handed to the core this step, and its array
        self._given_array = x
        self.variances = None if noise is None else sensor_variances(noise)

    def bind(self, x_all: Array, tau_all: Array, w_all: Array, noisy: NDArray[np.bool_],
             start: int, dt: float) -> None:
        """Take rows ``start .. start + size`` of ``run_many``'s state, wrench and process-noise
        arrays as this loop's own (views, updated in place by the plant step of dt s)."""
        stop = start + self.size
        rows = x_all[start:stop]
        rows[...] = self.x.reshape(-1, 6)
        self.x = rows.reshape(self.x.shape)
        self.tau = tau_all[start:stop].reshape(self.tau.shape)
        self._sensed = self.x.reshape((6,) if self.core_batch is None else self.x.shape)
        if self.setup.noise is not None:
            self.process_sigma = process_sigma(self.setup.noise, dt)
            noisy[start:stop] = True
            self._w = w_all[start:stop]

    def draw_process_noise(self) -> None:
        """This step's process noise into the loop's rows of ``run_many``'s noise array: the draws
        of ``process_noise`` (one stream per vehicle with one seed each)."""
        w, sigma = self._w, self.process_sigma
        assert w is not None and sigma is not None
        if self.rngs is None:
            np.multiply(self.rng.standard_normal(w.shape), sigma, out=w)
        else:
            for i, rng in enumerate(self.rngs):
                np.multiply(rng.standard_normal(6), sigma, out=w[i])

    def _measure(self, x: Array) -> Array:
        """The noisy sample ``z = x + v`` (``measured_state``), one stream per vehicle when seeded so."""
        sigma = self.measurement_sigma
        assert sigma is not None
        if self.rngs is None:
            return measure(x, sigma, self.rng)
        return np.stack([measure(x[i], sigma, rng) for i, rng in enumerate(self.rngs)])

    def _sense(self, t: float) -> None:
        """Hand the core this step's view of the vehicle: true state, raw sample or measurements."""
        noise = self.setup.noise
        if self.sensors is not None:
            z = self.x.copy() if noise is None else self._measure(self.x)
            for measurement in self.sensors.measurements(z.reshape(6), t):
                self.autopilot.add_measurement(measurement)
            return
        if noise is None:
            x = self._sensed
            self._given = Estimate(x[..., :3].copy(), x[..., 3:].copy(), None, t)
            self._given_array = x
            self.autopilot.observe_state(self._given)
            return
        z = self._measure(self.x)
        variance = self.variances
        if self.estimator is None:
            z = z.reshape(self._sensed.shape)
            self._given = Estimate(z[..., :3], z[..., 3:], None, t)
            self._given_array = z
            self.autopilot.observe_state(self._given)
            return
        if self.members is None:
            for measurement in sensor_measurements(z.reshape(6), t, noise, variance=variance):
                self.autopilot.add_measurement(measurement)
            return
        for member, z_i in zip(self.members, z, strict=True):
            for measurement in sensor_measurements(z_i, t, noise, variance=variance):
                member.add(measurement)

    def control(self, k: int, t: float, dt: float) -> None:
        """Step k: sensors, then one step of the core; ``self.tau`` becomes the achieved wrench
        to hold over the step."""
        self._sense(t)
        core = self.autopilot
        result = core.step(t, dt)
        cmd = result.command
        est = result.estimate
        if result.mode is not Mode.ENGAGED or cmd is None or est is None:
            detail = result.command_error or result.estimate_error or sorted(c.value for c in result.causes)
            raise SimulationError(f"step {k} (t = {t:.3f} s): the autopilot is {result.mode.value}, "
                                  f"not engaged ({detail})")
        if k == 0:
            self._check_shapes(result)
        if not core.output_finite:
            tau_cmd = np.asarray(cmd.tau, dtype=float).reshape(self.tau.shape)
            raise SimulationError(f"step {k} (t = {t:.3f} s): controller returned tau {tau_cmd!r}")
        setpoint = result.setpoint
        ref = result.reference
        assert ref is not None
        applied = setpoint.achieved_tau
        self.states[k] = self.x
        self.taus[k] = applied
        self.refs[k] = ref.eta
        self.vcs[k] = cmd.velocity
        if est is self._given:  # the state or raw sample this loop handed the core
            self.seen[k] = self._given_array
        else:
            seen = self.seen[k]
            seen[..., :3] = est.eta
            seen[..., 3:] = est.nu
        block = cmd.block
        if block is not None and cmd.rows is self._rows and block.shape == self._block_shape:
            self._block_log[k] = block[:self._block_rows]  # every internal in one copy
        else:
            self._log_internals(k, cmd)
        if not self.ideal:
            self._record(k, {"tau_cmd": np.reshape(cmd.tau, self.tau.shape),
                             "saturated": float(setpoint.saturated)})
        self.tau[...] = applied

    def _log_internals(self, k: int, cmd: Command) -> None:
        """Step k's internals into the log, one by one; the first step of a law that hands out
        its block (``Command.block``, ``rows``) sets up the block's log instead, in which each
        internal's log is a view of its row (``control`` then copies the block whole)."""
        logs = self.internals
        block, rows = cmd.block, cmd.rows
        if k == 0 and block is not None and rows is not None and not logs:
            self._block_rows = max(rows.values(), default=-1) + 1
            self._block_shape = block.shape
            self._block_log = np.full((self.n, self._block_rows, *block.shape[1:]), np.nan)
            for key, row in rows.items():
                logs[key] = self._block_log[:, row]
            self._rows = rows
            self._block_log[k] = block[:self._block_rows]
            return
        for key, value in cmd.internals.items():
            log = logs.get(key)
            if log is None:
                log = logs[key] = np.full((self.n, *np.shape(value)), np.nan)
            log[k] = value

    def _check_shapes(self, result: StepResult) -> None:
        """The core's arrays have the loop's shape (checked once, on the first step: afterwards
        they are written into the log by broadcasting)."""
        shape = self.tau.shape
        cmd, est, ref = result.command, result.estimate, result.reference
        assert cmd is not None and est is not None and ref is not None
        for value in (cmd.tau, cmd.velocity, result.setpoint.achieved_tau, ref.eta, est.eta, est.nu):
            np.reshape(value, shape)  # raises ValueError for an array of another size

    def _record(self, k: int, internals: Mapping[str, ArrayLike]) -> None:
        """Step k's inner signals into the log (a signal's array is made on its first step)."""
        logs = self.internals
        for key, value in internals.items():
            if key not in logs:
                logs[key] = np.full((self.n, *np.shape(value)), np.nan)
            logs[key][k] = value

    def log(self, t_log: Array) -> RunLog:
        """The finished log; its arrays are made read-only (a log is a record, not a workspace)."""
        arrays = [t_log.copy(), self.states, self.seen, self.refs, self.vcs, self.taus,
                  *self.internals.values()]
        for a in arrays:
            a.setflags(write=False)
        self._block_log.setflags(write=False)  # the base of the internals' logs, when they are views
        return RunLog(arrays[0], self.states, self.seen, self.refs, self.vcs, self.taus, self.internals)


def _estimators(estimator: StateEstimator | Sequence[StateEstimator] | None,
                size: int) -> list[StateEstimator] | None:
    """The estimators of a run: one, or one per vehicle of a batch (a list of one is accepted)."""
    if estimator is None:
        return None
    ests = list(estimator) if isinstance(estimator, Sequence) else [estimator]
    if len(ests) != size:
        raise ValueError(f"one estimator per vehicle: {len(ests)} estimator(s) for {size} vehicle(s)")
    return ests


def _broadcast_reference(ref: Reference, batch: int) -> Reference:
    shape = (batch, 3)
    if all(np.shape(a) == shape for a in (ref.eta, ref.eta_dot, ref.eta_ddot)):
        return ref  # a StackedPath of the batch's size: already one row per vehicle

    def widen(a: ArrayLike) -> Array:
        return np.broadcast_to(np.asarray(a, dtype=float), shape)
    return Reference(widen(ref.eta), widen(ref.eta_dot), widen(ref.eta_ddot), ref.t)
