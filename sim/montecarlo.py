"""Monte Carlo over initial poses: the ``compare`` study's metrics as distributions over starts.

The paper (§4) compares the laws from one start pose (at rest at the NED origin). This asks
whether its claims hold for *any* start: for each path, N initial states are drawn once from
``numpy.random.default_rng(seed)`` and every law flies all N of them as ONE batch (the laws, the
model and the runner take a leading vehicle axis, so one controller call steps N vehicles):

- position: uniform in the disc of ``radius`` (m) around the path's start ``[x_r(0), y_r(0)]``
  (NED), drawn as ``rho = radius sqrt(U)``, ``theta = 2 pi U'`` (uniform in area, not in rho);
- heading psi: uniform in (-pi, pi] (absolute NED heading, not relative to the path's);
- body FRD velocity ``[u, v, r]``: zero, so V_c at engage is the speed jump (``sim.metrics``).

The same N relative offsets and headings are used on every path (one draw per seed), and every
law of a path sees the very same N starts, so laws are compared start by start. Per vehicle the
metrics are exactly the study's (``RunLog.metrics``, docs/control-law.md), summarised per run and axis as
median, 95th percentile (linear interpolation) and max. ``vc_initial`` is signed; its summary is of
``|V_c at engage|`` (the median of a signed jump over symmetric headings means nothing).

The claims over the population (``population_claims``) are measured, never assumed; see there.
Everything here is pure: the same config gives the same numbers, bit for bit (no clock, no I/O;
the CLI, ``sim/montecarlo_cli.py``, times the run and writes the files).

**Batches and where they run.** ``plan_montecarlo`` splits each (path, law) population into tasks
of ``batch`` vehicles (``BatchTask``: starts ``first .. first + n - 1`` of the draw); ``fly_batch``
flies one task and measures its vehicles; ``MonteCarloPlan.assemble`` concatenates the tasks'
metrics in start order. The starts are drawn up front from the seed, so a task needs nothing but
its own slice. A runner (``sim.distributed``: in this process, or on a ``dask.distributed``
cluster) executes the tasks; the result does not depend on the runner. Noiseless, it does not
depend on ``batch`` either: the laws, the model and the runner have no reduction across the
vehicle axis, so vehicle i's numbers are the same, bit for bit, in a batch of 1, 7, 100 or 200
(``tests/test_sweep.py`` checks 200 = 2 x 100 = 7 + ... on every law). With noise
(``noise_seed``) each batch has its own noise stream, seeded from ``(noise_seed, batch index)``
(``batch_noise_seed``), shared by every path and law (common random numbers: laws compared on the
same noise); a vehicle's noise then depends on the split, so ``batch`` is part of the config and
recorded with the results, never chosen by the cluster.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from autopilot.config import ConfigError
from autopilot.guidance import available_paths, load_path, paper_circle, paper_straight
from autopilot.vehicle.model import VehicleModel, load_vehicle
from sim.distributed import LocalRunner, TaskRunner
from sim.metrics import DEFAULT_SETTLE_S, METRIC_NAMES, RunMetrics
from sim.noise import PAPER_NOISE
from sim.runner import ProgressCallback, SimulationError, Trajectory, run_closed_loop
from sim.study import CONVERGED_M, LAWS, Claim

Array = NDArray[np.float64]
log = logging.getLogger(__name__)

DEFAULT_VEHICLES = 200
DEFAULT_RADIUS_M = 10.0
PAPER_PATHS: dict[str, Callable[[], Trajectory]] = {"straight": paper_straight, "circle": paper_circle}
"""The study's paths by name; any bundled ``config/paths/<name>.yaml`` is accepted too."""
STATISTICS: tuple[str, ...] = ("median", "p95", "max")
JUMP_RATIO = 0.2
"""BB "removes" CB's speed jump from a start if its max-axis |V_c at engage| is below this x CB's."""
REVERSAL_RATIO = 0.1
"""BSMC's chattering is "far below" SMC's if its reversal rate is below this x SMC's, per axis."""


class MonteCarloError(ValueError):
    """A bad Monte Carlo argument (count, radius, law, path, ...): the command exits 2 with it."""


@dataclass(frozen=True)
class MonteCarloConfig:
    """Everything the Monte Carlo's numbers depend on (written to the JSON's ``config``).

    ``vehicles`` N starts per path; ``radius`` (m) of the disc of start positions; ``duration``,
    ``dt``, ``settle`` (s) as in ``compare``; ``seed`` of the draw; ``paths`` and ``laws`` by name;
    ``vehicle`` model name; ``gains`` a controller gains YAML (None: config/controller.yaml);
    ``gain_overrides`` ``(("kinematic.k_a", 4.0), ...)`` dotted keys of that file laid over it (the
    sweep's grid); ``batch`` vehicles per task (None: the whole population of a (path, law) in one
    task); ``noise_seed`` None for noiseless runs, else the paper's process and measurement noise
    (``sim.noise.PAPER_NOISE``, the controller given the raw sample, no estimator) seeded per batch.
    """

    vehicles: int = DEFAULT_VEHICLES
    radius: float = DEFAULT_RADIUS_M
    duration: float = 60.0
    dt: float = 0.01
    settle: float = DEFAULT_SETTLE_S
    seed: int = 0
    paths: tuple[str, ...] = ("straight", "circle")
    laws: tuple[str, ...] = LAWS
    vehicle: str = "paper_uuv"
    gains: str | None = None
    gain_overrides: tuple[tuple[str, Any], ...] = ()
    batch: int | None = None
    noise_seed: int | None = None

    def validate(self) -> None:
        """Raise MonteCarloError naming the flag of the first bad value."""
        if isinstance(self.vehicles, bool) or not isinstance(self.vehicles, int) or self.vehicles < 1:
            raise MonteCarloError(f"--vehicles must be a whole number >= 1, got {self.vehicles!r}")
        if not (math.isfinite(self.radius) and self.radius >= 0):
            raise MonteCarloError(f"--radius must be a distance >= 0 m, got {self.radius}")
        for label, value in (("duration", self.duration), ("dt", self.dt)):
            if not (math.isfinite(value) and value > 0):
                raise MonteCarloError(f"--{label} must be a positive number of seconds, got {value}")
        if self.dt > self.duration:
            raise MonteCarloError(f"--dt {self.dt} s is longer than --duration {self.duration} s")
        if not (math.isfinite(self.settle) and self.settle >= 0):
            raise MonteCarloError(f"--settle must be a number of seconds >= 0, got {self.settle}")
        if self.batch is not None and (isinstance(self.batch, bool) or not isinstance(self.batch, int)
                                       or self.batch < 1):
            raise MonteCarloError(f"--batch must be a whole number >= 1 of vehicles per task, got "
                                  f"{self.batch!r}")
        if self.noise_seed is not None and (isinstance(self.noise_seed, bool)
                                            or not isinstance(self.noise_seed, int) or self.noise_seed < 0):
            raise MonteCarloError(f"--noise-seed must be a whole number >= 0, got {self.noise_seed!r}")
        for key, _value in self.gain_overrides:
            if not isinstance(key, str) or not key or any(not part for part in key.split(".")):
                raise MonteCarloError(f"a gain override needs a dotted key of config/controller.yaml "
                                      f"(kinematic.k_a), got {key!r}")
        if not self.paths or not self.laws:
            raise MonteCarloError("--paths and --laws must each name at least one")
        known = set(PAPER_PATHS) | set(available_paths())
        for name in self.paths:
            if name not in known:
                raise MonteCarloError(f"unknown path {name!r}; known: {', '.join(sorted(known))}")
        for name in (*self.paths, *self.laws):
            if (*self.paths, *self.laws).count(name) > 1:
                raise MonteCarloError(f"{name!r} is named twice")

    def effective(self) -> MonteCarloConfig:
        """This config, with a settle time at or beyond the end of the runs moved to half the
        duration (as ``compare`` does; logged), so a short run still has an after-settle RMSE."""
        if self.settle < self.duration:
            return self
        log.warning("settle time %g s is not before the end of the %g s runs: using %g s", self.settle,
                    self.duration, self.duration / 2.0)
        return dataclasses.replace(self, settle=self.duration / 2.0)

    @property
    def batch_size(self) -> int:
        """Vehicles per task (the whole population when ``batch`` is None or larger)."""
        return min(self.batch or self.vehicles, self.vehicles)

    def gains_mapping(self) -> tuple[dict[str, Any], str]:
        """The controller gains mapping (``gains`` file with ``gain_overrides`` laid over it) and
        the source to name in errors. Raises ConfigError for an unreadable file."""
        from autopilot.control import load_gains
        from autopilot.control.registry import default_gains_path

        source = str(self.gains or default_gains_path())
        gains = load_gains(self.gains)
        if self.gain_overrides:
            gains = overlay_gains(gains, self.gain_overrides)
            source += " + " + ", ".join(f"{k}={v!r}" for k, v in self.gain_overrides)
        return gains, source

    def as_json(self) -> dict[str, object]:
        return {"vehicles": self.vehicles, "radius_m": self.radius, "duration_s": self.duration,
                "dt_s": self.dt, "settle_s": self.settle, "seed": self.seed, "paths": list(self.paths),
                "laws": list(self.laws), "vehicle": self.vehicle,
                "controller_gains": self.gains or "config/controller.yaml",
                "gain_overrides": {k: v for k, v in self.gain_overrides},
                "batch_vehicles": self.batch_size,
                "noise": None if self.noise_seed is None else {
                    "seed": self.noise_seed, **PAPER_NOISE.as_json(),
                    "streams": "one per batch of batch_vehicles starts, seeded from (seed, batch index), "
                               "shared by every path and law; the controller sees the raw sample"},
                "initial_states": "position uniform in a disc of radius_m around the path's start (NED), "
                                  "heading uniform in (-pi, pi], body velocity zero; same draw on every "
                                  "path and law",
                "statistics": list(STATISTICS), "vc_initial_statistic_of": "abs",
                "converged_below_m": CONVERGED_M}


def sample_initial_states(start_ned: ArrayLike, n: int, radius: float, rng: np.random.Generator) -> Array:
    """N plant states ``[x, y, psi, u, v, r]`` (NED pose m, m, rad; body FRD velocity m/s, m/s, rad/s),
    shape ``(n, 6)``: position uniform in the disc of ``radius`` m around ``start_ned[:2]``, heading
    uniform in (-pi, pi], velocity zero. Draws 3 n numbers from ``rng`` (which it advances)."""
    start = np.asarray(start_ned, dtype=float)
    if start.ndim != 1 or start.size < 2 or not np.all(np.isfinite(start[:2])):
        raise ValueError(f"start_ned must hold a finite [x, y, ...], got {start_ned!r}")
    if n < 1 or not (math.isfinite(radius) and radius >= 0):
        raise ValueError(f"need n >= 1 and a radius >= 0 m, got n={n}, radius={radius}")
    u = rng.uniform(0.0, 1.0, size=(3, n))
    rho = radius * np.sqrt(u[0])
    theta = 2.0 * math.pi * u[1]
    states = np.zeros((n, 6))
    states[:, 0] = start[0] + rho * np.cos(theta)
    states[:, 1] = start[1] + rho * np.sin(theta)
    states[:, 2] = math.pi - 2.0 * math.pi * u[2]  # u in [0, 1) -> psi in (-pi, pi]
    return states


def relative_draw(config: MonteCarloConfig) -> Array:
    """The seed's N starts relative to a path start at the origin, ``(N, 6)`` (shared by every path)."""
    return sample_initial_states((0.0, 0.0), config.vehicles, config.radius,
                                 np.random.default_rng(config.seed))


def overlay_gains(gains: Mapping[str, Any], overrides: Sequence[tuple[str, Any]]) -> dict[str, Any]:
    """``gains`` (a mapping as config/controller.yaml) with each ``(dotted key, value)`` laid over it:
    ``("dynamic.smc.k", [2, 2, 0.5])`` sets ``gains["dynamic"]["smc"]["k"]``; nothing is
    validated here (``build_controller`` is, naming the key)."""
    out: dict[str, Any] = _copy_mapping(gains)
    for key, value in overrides:
        *parents, leaf = key.split(".")
        node = out
        for part in parents:
            if not isinstance(node.get(part), dict):
                node[part] = {}  # absent (or not a mapping: the validator then names the key)
            node = node[part]
        node[leaf] = value
    return out


def _copy_mapping(m: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _copy_mapping(v) if isinstance(v, Mapping) else v for k, v in m.items()}


def batch_noise_seed(noise_seed: int, batch_index: int) -> int:
    """The seed of batch ``batch_index``'s noise stream (``sim.noise.make_rng``): independent
    streams per batch from one ``noise_seed`` (``numpy.random.SeedSequence`` spawn key)."""
    state = np.random.SeedSequence(noise_seed, spawn_key=(batch_index,)).generate_state(2, np.uint64)
    return int(state[0]) << 64 | int(state[1])


@dataclass(frozen=True)
class Summary:
    """Median, 95th percentile and max over the population: ``(3,)`` per axis, or floats."""

    median: Array | float
    p95: Array | float
    max: Array | float

    def as_json(self) -> dict[str, list[float] | float]:
        return {name: _json_value(getattr(self, name)) for name in STATISTICS}


def summarise(values: ArrayLike) -> Summary:
    """The summary of ``(N,)`` or ``(N, 3)`` values over axis 0 (the population)."""
    v = np.asarray(values, dtype=float)

    def shaped(x: Array) -> Array | float:
        return float(x) if x.ndim == 0 else x

    return Summary(shaped(np.median(v, axis=0)), shaped(np.percentile(v, 95.0, axis=0)),
                   shaped(np.max(v, axis=0)))


@dataclass(frozen=True)
class PopulationMetrics:
    """The study's metrics of N vehicles: each field of ``RunMetrics`` with a leading vehicle axis,
    ``(N, 3)`` per axis ([u, v, r] or [X, Y, N]) and ``(N,)`` for the two position errors (m)."""

    vc_initial: Array
    vc_jump_max: Array
    tau_tv_per_s: Array
    tau_reversals_per_s: Array
    tau_peak: Array
    pos_rmse_after_settle: Array
    pos_err_final: Array

    @classmethod
    def from_runs(cls, runs: Sequence[RunMetrics]) -> PopulationMetrics:
        arrays = {name: np.array([getattr(m, name) for m in runs], dtype=float) for name in METRIC_NAMES}
        for a in arrays.values():
            a.setflags(write=False)
        return cls(**arrays)

    @classmethod
    def concatenate(cls, parts: Sequence[PopulationMetrics]) -> PopulationMetrics:
        """The populations one after another (vehicle axis), e.g. a run's batches in start order."""
        if not parts:
            raise ValueError("nothing to concatenate")
        arrays = {name: np.concatenate([getattr(p, name) for p in parts]) for name in METRIC_NAMES}
        for a in arrays.values():
            a.setflags(write=False)
        return cls(**arrays)

    @property
    def size(self) -> int:
        return int(self.pos_err_final.shape[0])

    def vehicle(self, i: int) -> RunMetrics:
        """The metrics of vehicle i, as ``compare`` reports one run."""
        values: dict[str, Any] = {name: (float(getattr(self, name)[i]) if getattr(self, name).ndim == 1
                                         else getattr(self, name)[i].copy()) for name in METRIC_NAMES}
        return RunMetrics(**values)

    @property
    def speed_jump(self) -> Array:
        """``max(|u_c|, |v_c|)`` at engage (m/s), ``(N,)``: the translational speed jump."""
        return np.max(np.abs(self.vc_initial[:, :2]), axis=1)

    @property
    def converged(self) -> NDArray[np.bool_]:
        """Per vehicle: final and after-settle RMS position errors both below CONVERGED_M."""
        return (self.pos_err_final < CONVERGED_M) & (self.pos_rmse_after_settle < CONVERGED_M)

    @property
    def worst(self) -> int:
        """Index of the vehicle with the largest of its final and after-settle position errors."""
        return int(np.argmax(np.maximum(self.pos_err_final, self.pos_rmse_after_settle)))

    def summary(self) -> dict[str, Summary]:
        """Per metric, the summary over the population (``vc_initial`` as ``|V_c at engage|``)."""
        return {name: summarise(np.abs(self.vc_initial) if name == "vc_initial" else getattr(self, name))
                for name in METRIC_NAMES}


@dataclass(frozen=True)
class MonteCarloResult:
    """The Monte Carlo's outcome. ``initial_states[path]`` ``(N, 6)`` (NED pose, body FRD velocity);
    ``path_start[path]`` the reference pose eta_r(0) (NED m, m, rad) the disc is centred on;
    ``metrics["<path>/<law>"]`` per vehicle i of those starts; ``jump_bound[path]`` ``(3,)`` BB's
    bound on |V_c at engage| per axis (m/s, m/s, rad/s; None without a BB law)."""

    config: MonteCarloConfig
    initial_states: Mapping[str, Array]
    path_start: Mapping[str, Array]
    metrics: Mapping[str, PopulationMetrics]
    jump_bound: Mapping[str, Array | None]


def _path(name: str) -> Trajectory:
    return PAPER_PATHS[name]() if name in PAPER_PATHS else load_path(name)


def _controller(law: str, model: VehicleModel, gains: Mapping[str, Any], source: str) -> object:
    from autopilot.control import build_controller

    return build_controller(law, model, gains, source=source)


def bb_jump_bound(controller: object, path: Trajectory) -> Array | None:
    """BB's bound on V_c at engage from a vehicle at rest, per axis (m/s, m/s, rad/s) (BB docstring,
    paper eq. 11, shunting bounds of eq. 7): ``|V_r| + k_a (B_1 + B_2)`` in surge and sway (``|V_r|``
    the horizontal reference speed at t = 0, since ``R(e_psi)`` keeps its norm) and
    ``|r_r| + k_b B_3`` in yaw; with ``max(B_i, D_i)`` for B_i, as L lies in (-D, B). None if the
    controller's kinematic law has no shunting bounds (CB)."""
    kinematic = getattr(controller, "kinematic", None)
    if not hasattr(kinematic, "B"):
        return None
    bound = np.maximum(np.asarray(kinematic.B), np.asarray(kinematic.D))  # type: ignore[union-attr]
    v_r = path.sample(0.0).body_velocity
    trans = math.hypot(v_r[0], v_r[1]) + kinematic.k_a * (bound[0] + bound[1])  # type: ignore[union-attr]
    return np.array((trans, trans, abs(v_r[2]) + kinematic.k_b * bound[2]))  # type: ignore[union-attr]


@dataclass(frozen=True)
class BatchTask:
    """One task: fly ``law`` along ``path`` from starts ``first .. first + n - 1`` of the draw
    (``initial_state`` ``(n, 6)``) and measure each vehicle. Self-contained and picklable (the
    model, path and gains mapping travel with it), so a ``dask.distributed`` worker needs only the
    package, not this machine's config files. ``noise_seed`` is this batch's stream (None:
    noiseless)."""

    run: str
    law: str
    model: VehicleModel
    path: Trajectory
    gains: Mapping[str, Any]
    gains_source: str
    initial_state: Array
    first: int
    duration: float
    dt: float
    settle: float
    noise_seed: int | None = None

    @property
    def size(self) -> int:
        return int(self.initial_state.shape[0])

    @property
    def work(self) -> int:
        """Vehicle-steps of this task: the progress bar's unit."""
        return self.size * (round(self.duration / self.dt) + 1)


def fly_batch(task: BatchTask, progress: ProgressCallback | None = None) -> PopulationMetrics:
    """Fly one task as one batch and return its vehicles' metrics (in start order). Raises
    MonteCarloError naming the run and the starts if the closed loop fails. Pure: the same task
    gives the same numbers, in this process or on a worker."""
    controller = _controller(task.law, task.model, task.gains, task.gains_source)
    noise = PAPER_NOISE if task.noise_seed is not None else None
    try:
        batch = run_closed_loop(task.model, controller, task.path, task.duration, task.dt,  # type: ignore[arg-type]
                                initial_state=task.initial_state, noise=noise,
                                seed=task.noise_seed or 0, progress=progress)
    except SimulationError as exc:
        raise MonteCarloError(f"{task.run} failed (starts {task.first}..{task.first + task.size - 1}): "
                              f"{exc}") from exc
    return PopulationMetrics.from_runs([batch.vehicle(i).metrics(task.settle) for i in range(task.size)])


@dataclass(frozen=True)
class MonteCarloPlan:
    """A Monte Carlo split into tasks, before any is flown: the (effective) config, the starts and
    bounds of the result, and ``tasks`` in order (path, then law, then batch)."""

    config: MonteCarloConfig
    tasks: tuple[BatchTask, ...]
    initial_states: Mapping[str, Array]
    path_start: Mapping[str, Array]
    jump_bound: Mapping[str, Array | None]

    @property
    def work(self) -> int:
        """Vehicle-steps over every task."""
        return sum(t.work for t in self.tasks)

    def assemble(self, parts: Sequence[PopulationMetrics]) -> MonteCarloResult:
        """The result from each task's metrics, ``parts[i]`` of ``tasks[i]``: concatenated per run
        in start order."""
        if len(parts) != len(self.tasks):
            raise ValueError(f"{len(parts)} results for {len(self.tasks)} tasks")
        grouped: dict[str, list[tuple[int, PopulationMetrics]]] = {}
        for task, part in zip(self.tasks, parts, strict=True):
            if part.size != task.size:
                raise ValueError(f"{task.run}: {part.size} vehicles measured for {task.size} starts")
            grouped.setdefault(task.run, []).append((task.first, part))
        metrics = {run: PopulationMetrics.concatenate([p for _, p in sorted(chunks, key=lambda c: c[0])])
                   for run, chunks in grouped.items()}
        return MonteCarloResult(self.config, self.initial_states, self.path_start, metrics, self.jump_bound)


def plan_montecarlo(config: MonteCarloConfig) -> MonteCarloPlan:
    """Validate ``config``, draw the starts and split every (path, law) into tasks of
    ``config.batch_size`` vehicles. Raises MonteCarloError on a bad config (a law, path, vehicle
    or gain that cannot be built)."""
    config.validate()
    config = config.effective()
    try:
        model = load_vehicle(config.vehicle)
        gains, source = config.gains_mapping()
        controllers = {law: _controller(law, model, gains, source) for law in config.laws}
        paths = {name: _path(name) for name in config.paths}
    except (ConfigError, ValueError) as exc:
        raise MonteCarloError(str(exc)) from exc
    offsets = relative_draw(config)
    size = config.batch_size
    tasks: list[BatchTask] = []
    starts: dict[str, Array] = {}
    path_starts: dict[str, Array] = {}
    bounds: dict[str, Array | None] = {}
    for path_name, path in paths.items():
        start = np.asarray(path.sample(0.0).eta, dtype=float)
        x0 = offsets.copy()
        x0[:, :2] += start[:2]
        x0.setflags(write=False)
        starts[path_name] = x0
        path_starts[path_name] = start
        bounds[path_name] = next((b for b in (bb_jump_bound(c, path) for c in controllers.values())
                                  if b is not None), None)
        for law in controllers:
            for index, first in enumerate(range(0, config.vehicles, size)):
                noise = None if config.noise_seed is None else batch_noise_seed(config.noise_seed, index)
                tasks.append(BatchTask(f"{path_name}/{law}", law, model, path, gains, source,
                                       x0[first:first + size], first, config.duration, config.dt,
                                       config.settle, noise))
    return MonteCarloPlan(config, tuple(tasks), starts, path_starts, bounds)


def run_montecarlo(config: MonteCarloConfig, progress: ProgressCallback | None = None,
                   runner: TaskRunner | None = None) -> MonteCarloResult:
    """Fly every law of ``config`` on every path from the seed's N starts, in tasks of
    ``config.batch_size`` vehicles (``plan_montecarlo``), and measure each vehicle.
    ``progress(done, total)`` counts vehicle-steps over all tasks. ``runner`` executes the tasks
    (``sim.distributed``; default: one after another in this process); the numbers do not depend
    on it.

    In this process a task's log lives only while it is measured (a 60 s log of 200 vehicles is
    ~0.5 GB with the law's internals); only the metrics are kept. Raises MonteCarloError on a bad
    config or a failed run.
    """
    plan = plan_montecarlo(config)
    parts = (runner or LocalRunner()).run(fly_batch, plan.tasks, [t.work for t in plan.tasks], progress)
    return plan.assemble(parts)


# --- claims over the population ------------------------------------------------------------------

def _fmt(x: float) -> str:
    a = abs(x)
    if a != 0 and (a < 0.01 or a >= 1e4):
        return f"{x:.2e}"
    return f"{x:.3g}" if a < 1 else f"{x:.2f}" if a < 100 else f"{x:.0f}"


def _triple(v: ArrayLike) -> str:
    return "/".join(_fmt(float(x)) for x in np.atleast_1d(v))


def _count_verdict(ok: NDArray[np.bool_]) -> str:
    return "yes" if ok.all() else "partly" if ok.any() else "NO"


def _laws(result: MonteCarloResult, path: str, kinematic: str) -> list[str]:
    return [law for law in result.config.laws if law.startswith(f"{kinematic}+")
            and f"{path}/{law}" in result.metrics]


def _speed_jump_bound_claim(result: MonteCarloResult, path: str) -> Claim:
    text = (f"BB's speed jump stays below |V_r| + k_a(B_1+B_2) (u, v) and |r_r| + k_b B_3 (r) for every "
            f"start ({path})")
    bb = _laws(result, path, "BB")
    bound = result.jump_bound.get(path)
    if not bb or bound is None:
        return Claim(text, "not measured", f"needs a BB law on {path}")
    jumps = np.concatenate([np.abs(result.metrics[f"{path}/{law}"].vc_initial) for law in bb])
    ok = np.all(jumps <= bound, axis=1)
    msg = (f"max u/v/r {_triple(jumps.max(axis=0))} vs bound {_triple(bound)}, {int(ok.sum())} of "
           f"{ok.size} (start, law) pairs within ({', '.join(bb)})")
    cb = _laws(result, path, "CB")
    if cb:
        cb_jumps = np.concatenate([np.abs(result.metrics[f"{path}/{law}"].vc_initial) for law in cb])
        over = int(np.any(cb_jumps > bound, axis=1).sum())
        msg += f"; CB for comparison: max {_triple(cb_jumps.max(axis=0))}, {over} of {len(cb_jumps)} above"
    return Claim(text, "yes" if ok.all() else "NO", msg)


def _jump_removed_claim(result: MonteCarloResult, path: str) -> Claim:
    text = (f"BB removes CB's speed jump from every start (max-axis |V_c at engage| below "
            f"{JUMP_RATIO:g} x CB's, same start and dynamic law) ({path})")
    for dyn in ("SMC", "SAT", "BSMC"):
        bb, cb = f"{path}/BB+{dyn}", f"{path}/CB+{dyn}"
        if bb in result.metrics and cb in result.metrics:
            a = np.max(np.abs(result.metrics[bb].vc_initial), axis=1)
            b = np.max(np.abs(result.metrics[cb].vc_initial), axis=1)
            ok = a < JUMP_RATIO * b
            worst = int(np.argmax(a / np.maximum(b, 1e-12)))
            return Claim(text, _count_verdict(ok),
                         f"{int(ok.sum())} of {ok.size} starts ({bb} vs {cb}); worst ratio "
                         f"{_fmt(float(a[worst] / max(b[worst], 1e-12)))} ({_fmt(float(a[worst]))} vs "
                         f"{_fmt(float(b[worst]))} m/s, start {_start(result, path, worst)})")
    return Claim(text, "not measured", f"needs {path}/BB+X and {path}/CB+X for the same X")


def _reversal_claim(result: MonteCarloResult, path: str) -> Claim:
    text = (f"BSMC's torque reversals far below SMC's (below {REVERSAL_RATIO:g} x, every axis) for every "
            f"start ({path})")
    bsmc, smc = f"{path}/BB+BSMC", f"{path}/BB+SMC"
    if bsmc not in result.metrics or smc not in result.metrics:
        return Claim(text, "not measured", f"needs {bsmc} and {smc}")
    a = result.metrics[bsmc].tau_reversals_per_s
    b = result.metrics[smc].tau_reversals_per_s
    ok = np.all(a < REVERSAL_RATIO * b, axis=1)
    ratio = a / np.maximum(b, 1e-12)
    return Claim(text, _count_verdict(ok),
                 f"{int(ok.sum())} of {ok.size} starts; reversals/s X/Y/N max {_triple(a.max(axis=0))} vs "
                 f"min {_triple(b.min(axis=0))}; largest ratio per axis {_triple(ratio.max(axis=0))}")


def _sat_yaw_claim(result: MonteCarloResult, path: str) -> Claim:
    text = f"SAT still chatters in yaw with the paper's gains, from every start ({path})"
    sat, bsmc = f"{path}/BB+SAT", f"{path}/BB+BSMC"
    if sat not in result.metrics or bsmc not in result.metrics:
        return Claim(text, "not measured", f"needs {sat} and {bsmc}")
    a = result.metrics[sat].tau_reversals_per_s[:, 2]
    b = result.metrics[bsmc].tau_reversals_per_s[:, 2]
    ok = (a >= 1.0) & (a >= 10.0 * b)
    return Claim(text, _count_verdict(ok),
                 f"{int(ok.sum())} of {ok.size} starts (yaw reversals/s >= 1 and >= 10 x BB+BSMC's); "
                 f"BB+SAT yaw min/median {_fmt(float(a.min()))}/{_fmt(float(np.median(a)))} vs BB+BSMC "
                 f"max {_fmt(float(b.max()))}")


def _convergence_claim(result: MonteCarloResult, path: str) -> Claim:
    text = f"every start converges (final and after-settle RMS errors below {CONVERGED_M:g} m) ({path})"
    names = [f"{path}/{law}" for law in result.config.laws if f"{path}/{law}" in result.metrics]
    if not names:
        return Claim(text, "not measured", f"no run on {path}")
    counts = {n: int(result.metrics[n].converged.sum()) for n in names}
    n_total = result.metrics[names[0]].size
    worst_name = max(names, key=lambda n: _worst_error(result.metrics[n]))
    m = result.metrics[worst_name]
    i = m.worst
    ok = np.array([c == n_total for c in counts.values()])
    return Claim(text, _count_verdict(ok),
                 "; ".join(f"{n.split('/', 1)[1]} {c} of {n_total}" for n, c in counts.items())
                 + f"; worst {worst_name}: final {_fmt(float(m.pos_err_final[i]))} m, RMSE after settle "
                   f"{_fmt(float(m.pos_rmse_after_settle[i]))} m from start {_start(result, path, i)}")


def _worst_error(m: PopulationMetrics) -> float:
    return float(np.max(np.maximum(m.pos_err_final, m.pos_rmse_after_settle)))


def _start(result: MonteCarloResult, path: str, i: int) -> str:
    x, y, psi = result.initial_states[path][i, :3]
    return f"[{x:.2f} m, {y:.2f} m, {math.degrees(psi):.0f} deg]"


def population_claims(result: MonteCarloResult) -> list[Claim]:
    """The paper's claims (docs/control-law.md, "What the study measures"), start by start over
    the population, per path:

    - BB's speed jump bound (``bb_jump_bound``) holds for every start and every BB law (and how
      many of CB's starts exceed it);
    - BB removes CB's jump: BB's max-axis |V_c at engage| below JUMP_RATIO x CB's from the same
      start with the same dynamic law (SMC, else SAT, else BSMC), counted over the starts;
    - BSMC removes SMC's chattering: BB+BSMC's reversals/s below REVERSAL_RATIO x BB+SMC's on every
      axis, counted over the starts;
    - SAT still chatters in yaw: BB+SAT's yaw reversals >= 1/s and >= 10 x BB+BSMC's, counted;
    - every start converges: per law, the starts whose final and after-settle RMS position errors
      are both below CONVERGED_M, with the worst start named.

    The verdict is "yes" (every start), "partly" (some), "NO" (none) or "not measured".
    """
    claims: list[Claim] = []
    for build in (_speed_jump_bound_claim, _jump_removed_claim, _reversal_claim, _sat_yaw_claim,
                  _convergence_claim):
        claims.extend(build(result, path) for path in result.config.paths)
    return claims


# --- reporting --------------------------------------------------------------------------------------

_HEADERS = {"vc_initial": "abs(V_c at engage) u/v/r", "vc_jump_max": "max step of V_c u/v/r",
            "tau_tv_per_s": "TV(tau)/s X/Y/N", "tau_reversals_per_s": "reversals/s X/Y/N",
            "tau_peak": "peak abs(tau) X/Y/N", "pos_rmse_after_settle": "pos RMSE after settle (m)",
            "pos_err_final": "final pos error (m)"}


def format_markdown(result: MonteCarloResult, wall_time_s: float | None = None) -> str:
    """The summary as a Markdown table (three rows per run: median, p95, max; triples u/v/r or
    X/Y/N as in ``compare``), a line on the population, then the claims with their verdicts."""
    lines = ["| run | stat | " + " | ".join(_HEADERS[k] for k in METRIC_NAMES) + " | converged |",
             "|---|---|" + "---|" * (len(METRIC_NAMES) + 1)]
    for name, m in result.metrics.items():
        summary = m.summary()
        for stat in STATISTICS:
            cells = []
            for key in METRIC_NAMES:
                value = getattr(summary[key], stat)
                cells.append(_fmt(value) if np.ndim(value) == 0 else " / ".join(_fmt(v) for v in value))
            conv = f"{int(m.converged.sum())}/{m.size}" if stat == "median" else ""
            lines.append(f"| {name if stat == 'median' else ''} | {stat} | " + " | ".join(cells)
                         + f" | {conv} |")
    cfg = result.config
    timing = f"; {wall_time_s:.1f} s wall time" if wall_time_s is not None else ""
    claims = "\n".join(c.line() for c in population_claims(result))
    return (f"{chr(10).join(lines)}\n\n"
            f"{cfg.vehicles} starts per path (disc of {cfg.radius:g} m around the path's start, heading "
            f"uniform, at rest), {len(result.metrics)} runs of {cfg.vehicles} in tasks of {cfg.batch_size}, "
            f"{cfg.duration:g} s at dt {cfg.dt:g} s on "
            f"{cfg.vehicle}, settle {cfg.settle:g} s, seed {cfg.seed}{timing}\n\n"
            f"## Claims over the population\n{claims}")


def _json_value(value: Any) -> list[float] | float:  # a float or an array
    return float(value) if np.ndim(value) == 0 else [float(v) for v in np.asarray(value)]


def result_as_json(result: MonteCarloResult, wall_time_s: float | None = None) -> dict[str, object]:
    """JSON-ready layout::

        {"runs": {"straight/BB+BSMC": {"vc_initial": {"median": [u, v, r], "p95": [...], "max": [...]},
                                       ..., "pos_rmse_after_settle": {"median": x, "p95": x, "max": x},
                                       "pos_err_final": {...}, "vehicles": N, "converged": n,
                                       "worst_start": {"initial_state": [x, y, psi, u, v, r],
                                                       "pos_rmse_after_settle": x, "pos_err_final": x}},
                  ...},
         "claims": [{"text": ..., "verdict": "yes" | "partly" | "NO" | "not measured", "evidence": ...}],
         "speed_jump_bound": {"straight": [u, v, r] | null, ...},
         "config": {...}}

    Keys of a run are ``sim.metrics.METRIC_NAMES`` (``vc_initial`` summarised as its absolute value).
    """
    runs: dict[str, object] = {}
    for name, m in result.metrics.items():
        entry: dict[str, object] = {k: s.as_json() for k, s in m.summary().items()}
        i = m.worst
        start = result.initial_states[name.split("/", 1)[0]][i]
        entry.update(vehicles=m.size, converged=int(m.converged.sum()),
                     worst_start={"initial_state": _json_value(start),
                                  "pos_rmse_after_settle": float(m.pos_rmse_after_settle[i]),
                                  "pos_err_final": float(m.pos_err_final[i])})
        runs[name] = entry
    config: dict[str, object] = {**result.config.as_json(),
                                 "path_start": {p: _json_value(eta) for p, eta in result.path_start.items()}}
    if wall_time_s is not None:
        config["wall_time_s"] = wall_time_s
    return {"runs": runs,
            "claims": [{"text": c.text, "verdict": c.verdict, "evidence": c.evidence}
                       for c in population_claims(result)],
            "speed_jump_bound": {p: None if b is None else _json_value(b)
                                 for p, b in result.jump_bound.items()},
            "config": config}


# --- the table: one row per start ---------------------------------------------------------------------

AXES: dict[str, tuple[str, str, str]] = {"vc_initial": ("u", "v", "r"), "vc_jump_max": ("u", "v", "r"),
                                         "tau_tv_per_s": ("X", "Y", "N"),
                                         "tau_reversals_per_s": ("X", "Y", "N"), "tau_peak": ("X", "Y", "N")}
"""The axis suffixes of the per-axis metrics' columns (body FRD velocity u/v/r, wrench X/Y/N)."""
START_COLUMNS: tuple[str, ...] = ("x0", "y0", "psi0", "u0", "v0", "r0")


def metric_columns() -> list[str]:
    """The metric columns of a table, in ``METRIC_NAMES`` order: ``vc_initial_u`` (signed) ...
    ``tau_peak_N``, ``pos_rmse_after_settle``, ``pos_err_final``, then ``converged`` (0/1)."""
    cols: list[str] = []
    for name in METRIC_NAMES:
        cols.extend([f"{name}_{a}" for a in AXES[name]] if name in AXES else [name])
    return [*cols, "converged"]


def start_rows(result: MonteCarloResult) -> list[dict[str, object]]:
    """The Monte Carlo as a table: one row per (path, law, start), in the order of the runs and
    starts: ``path, law, start`` (index in the draw), the start state ``x0 .. r0`` (NED m, m, rad;
    body FRD m/s, m/s, rad/s), then ``metric_columns()`` of that vehicle (units as
    ``sim.metrics``; ``vc_initial`` signed). Floats are Python floats (a CSV writes them with
    ``repr``, which reads back to the same float)."""
    rows: list[dict[str, object]] = []
    for name, m in result.metrics.items():
        path, law = name.split("/", 1)
        x0 = result.initial_states[path]
        converged = m.converged
        for i in range(m.size):
            row: dict[str, object] = {"path": path, "law": law, "start": i}
            row.update({c: float(v) for c, v in zip(START_COLUMNS, x0[i], strict=True)})
            for key in METRIC_NAMES:
                value = getattr(m, key)[i]
                if key in AXES:
                    row.update({f"{key}_{a}": float(v) for a, v in zip(AXES[key], value, strict=True)})
                else:
                    row[key] = float(value)
            row["converged"] = int(converged[i])
            rows.append(row)
    return rows


def fly_tasks(scheduler: str | None, tasks: Sequence[BatchTask], describe: str, quiet: bool = False
              ) -> tuple[list[PopulationMetrics], float]:
    """Fly ``tasks`` in this process or on the Dask scheduler at ``scheduler`` (``sim.distributed``),
    with a progress bar on stderr labelled ``describe`` (unless ``quiet``); the results in task
    order and the wall time (s). Raises DistributedError when the cluster cannot be used."""
    import io
    import sys
    import time

    from sim.distributed import runner_for
    from sim.study import ProgressBar

    runner, cluster = runner_for(scheduler)
    try:
        where = f" on {cluster.workers} workers at {cluster.address}" if cluster is not None else ""
        bar = ProgressBar(sum(t.work for t in tasks), io.StringIO() if quiet else sys.stderr,
                          label=f"{describe}{where}")
        t0 = time.perf_counter()
        try:
            parts = runner.run(fly_batch, list(tasks), [t.work for t in tasks], bar.report)
        finally:
            bar.finish()
        return parts, time.perf_counter() - t0
    finally:
        if cluster is not None:
            cluster.close()
