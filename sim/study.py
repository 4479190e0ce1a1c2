"""The ``compare`` command: the paper's comparison study (paper §4, Figs. 4-12), measured.

``uuv-autopilot compare [--duration S] [--dt DT] [--settle S] [--seed N] [--claim-seeds N]
[--json PATH] [--plots DIR] [--vehicle NAME] [--jobs N] [RUN ...]``

Runs, by default all of them:

- ``straight/<LAW>`` and ``circle/<LAW>`` for the five laws CB+SMC, BB+SMC, BB+SAT, BB+BSMC and
  CB+SAT on the paper's paths, noiseless, the controller seeing the true state;
- ``circle-noisy/<LAW>`` and ``circle-noisy-raw/<LAW>`` for CB+SAT and BB+BSMC: the circle with
  the paper's process and measurement noise (``sim/noise.py``), through the state estimator, and
  fed the raw noisy measurements (the law then takes e_dot from its own model-predicted
  acceleration, never from a raw difference). One seed for all four, so they share the noise.

These are the paper's runs (the table, the JSON's ``runs``). The claims over seeds and V_c_dot
sources fly more, the *claim runs* (the JSON's ``claim_runs``; ``--claim-seeds N``, default 5 for
the full study and 0, none, when RUNs are named):

- ``circle-noisy/<LAW>/vc_dot=<SOURCE>/seed=<K>`` for CB+SAT, BB+BSMC, BB+SAT and CB+BSMC, the
  kinematic option ``vc_dot_source`` analytic and filtered, seeds K = ``--seed`` .. ``--seed`` +
  N - 1 (each run its own estimator and noise stream);
- ``<path>/<LAW>/vc_dot=<SOURCE>`` for BB+SAT and CB+SAT, noiseless on both paths, both sources.

A claim run equal to a paper run (same path, law, seed and the V_c_dot source the gains file
configures) is not flown twice: it is that paper run's log, under its claim-run name.

The paper applies tau directly. The *actuated runs* (the JSON's ``actuated_runs``;
``--actuated``, on for the full study and off when RUNs are named) fly the same laws on the same
paths through the vehicle's real output path instead: ``straight-actuated/<LAW>`` and
``circle-actuated/<LAW>``. That path is the thruster allocation (``config/allocation.yaml``,
scale mode: the wrench's direction kept when a thruster saturates), then a per-thruster PWM stage
(``autopilot.core.output.AllocatedOutput``). The plant gets the achieved wrench, and so does the
law's anti-windup. CB's speed jump saturates the thrusters, so these runs show the anti-windup
acting.

A RUN is ``<path>/<LAW>``, a law alone (``BB+BSMC``: the straight and the circle) or a path alone
(``circle``: every law on it). Output: a Markdown table of the metrics (``sim/metrics.py``) on
stdout, then the paper's claims each with the measured verdict (the claims over seeds last);
``--json`` writes ``{"runs": {name: metrics}, "config": {...}, "claim_runs": {name: metrics}}``;
``--plots`` writes PNGs matching the figures (``sim/plots.py``, the paper's runs). A plain-text
progress bar goes to stderr. Exit 2 on a bad argument.

The runs of a process advance in lock step (``sim.runner.run_many``): the noiseless runs of one
law (and V_c_dot source) as one batched controller (one vehicle per path, since the laws take a
leading vehicle axis), the noisy runs of one scenario, law and source as one batched controller
over their seeds (each vehicle its own estimator and noise stream, ``sim.runner.StackedEstimator``,
so each run's numbers are those it gives alone), every plant in one RK4 call. ``--jobs``
(default: one per CPU) shares the runs out over worker processes; the numbers are the same either
way. The paper's noisy runs use the same seed, so all four see the same noise draws.

The numbers (table, claims) are printed before any figure is drawn; ``--plots`` then draws the
paper's figures shared out over ``--jobs`` forked processes (``sim.plots.write_figures``;
matplotlib is imported there only), after the JSON is written.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import functools
import io
import json
import logging
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np

from autopilot.config import ConfigError
from autopilot.vehicle.model import VehicleModel, load_vehicle
from sim.metrics import (
    DEFAULT_SETTLE_S,
    METRIC_NAMES,
    REVERSAL_ATOL,
    REVERSAL_RTOL,
    RunMetrics,
    total_variation_per_s,
)
from sim.noise import PAPER_NOISE, NoiseModel
from sim.runner import RunLog, RunSetup, SimulationError, StackedPath, run_many

if TYPE_CHECKING:
    from autopilot.control import HybridController
    from autopilot.core.output import OutputModel
    from autopilot.estimation import StateEstimator
    from autopilot.guidance.paths import ReferencePath

LAWS: tuple[str, ...] = ("CB+SMC", "BB+SMC", "BB+SAT", "BB+BSMC", "CB+SAT")
CLAIM_NOISY_LAWS: tuple[str, ...] = ("CB+SAT", "BB+BSMC", "BB+SAT", "CB+BSMC")
"""The laws of the noisy claim runs: the paper's pair and the two cross pairings."""
SAT_LAWS: tuple[str, ...] = ("BB+SAT", "CB+SAT")
"""The laws of the noiseless claim runs (where does SAT chatter, with either V_c_dot source)."""
VC_DOT_SOURCES: tuple[str, ...] = ("analytic", "filtered")
"""The kinematic option ``vc_dot_source`` (autopilot.control.kinematic), both flown by the claims."""
DEFAULT_CLAIM_SEEDS = 5
"""Seeds of the claims over seeds when the full study runs (``--claim-seeds``)."""
NOISELESS_PATHS: tuple[str, ...] = ("straight", "circle")
NOISY_PATHS: tuple[str, ...] = ("circle-noisy", "circle-noisy-raw")
RAW_PATHS: tuple[str, ...] = ("circle-noisy-raw",)
ACTUATED_PATHS: tuple[str, ...] = ("straight-actuated", "circle-actuated")
"""The paper's paths flown through the vehicle's allocation and output stage (module docstring)."""
ACTUATED_OUTPUT = "ardusub-passthrough"
"""The output stage of the actuated runs: per-thruster PWM (the paper's UUV has no ArduSub frame)."""
"""The noisy scenarios whose controller is fed the raw measurements (no estimator)."""
NOISY_LAWS: tuple[str, ...] = ("CB+SAT", "BB+BSMC")
log = logging.getLogger(__name__)

CONVERGED_M = 0.25
"""A run "converges" if its final and its after-settle RMS position errors are below this (m)."""
CHATTER_PER_S = 1.0
"""An axis "chatters" if its torque reverses at least this often (reversals/s)."""


class StudyError(ValueError):
    """A bad study argument (run name, duration, ...): the command exits 2 with this message."""


@dataclass(frozen=True)
class RunSpec:
    """One run of the study: the path (or noisy scenario) name and the law, e.g. circle, BB+BSMC;
    for a claim run also the kinematic ``vc_dot_source`` and (noisy) the seed, else None: the gains
    file's source and the study's seed."""

    path: str
    law: str
    vc_dot: str | None = None
    seed: int | None = None

    @property
    def name(self) -> str:
        name = f"{self.path}/{self.law}"
        if self.vc_dot is not None:
            name += f"/vc_dot={self.vc_dot}"
        if self.seed is not None:
            name += f"/seed={self.seed}"
        return name

    @functools.cached_property
    def noisy(self) -> bool:
        """The paper's process and measurement noise is on (one of :data:`NOISY_PATHS`)."""
        return self.path in NOISY_PATHS

    @functools.cached_property
    def actuated(self) -> bool:
        """Flown through the vehicle's allocation and output stage (one of :data:`ACTUATED_PATHS`)."""
        return self.path in ACTUATED_PATHS

    @functools.cached_property
    def raw_measurements(self) -> bool:
        """A noisy run whose controller sees the raw measurements instead of the estimate."""
        return self.path in RAW_PATHS


def all_runs() -> list[RunSpec]:
    """Every run of the default study, in table order."""
    runs = [RunSpec(p, law) for p in NOISELESS_PATHS for law in LAWS]
    return runs + [RunSpec(p, law) for p in NOISY_PATHS for law in NOISY_LAWS]


def select_runs(names: Sequence[str]) -> list[RunSpec]:
    """The runs named on the command line (all if none), in table order, without duplicates."""
    everything = all_runs()
    if not names:
        return everything
    chosen: set[RunSpec] = set()
    for raw in names:
        name = raw.strip()
        if "/" in name:
            path, law = name.split("/", 1)
            spec = RunSpec(path, law.upper())
            if spec not in everything:
                raise StudyError(_unknown_run(name))
            chosen.add(spec)
        elif name.upper() in LAWS:
            chosen.update(RunSpec(p, name.upper()) for p in NOISELESS_PATHS)
        elif name in NOISELESS_PATHS or name in NOISY_PATHS:
            chosen.update(s for s in everything if s.path == name)
        else:
            raise StudyError(_unknown_run(name))
    return [s for s in everything if s in chosen]


def claim_runs(config: StudyConfig) -> list[RunSpec]:
    """The claim runs of ``config`` (none when ``claim_seeds`` is 0): the noiseless SAT runs with
    both V_c_dot sources, then the noisy circle for :data:`CLAIM_NOISY_LAWS` per source and seed."""
    if config.claim_seeds <= 0:
        return []
    clean = [RunSpec(p, law, src) for law in SAT_LAWS for src in VC_DOT_SOURCES for p in NOISELESS_PATHS]
    return clean + [RunSpec("circle-noisy", law, src, seed) for src in VC_DOT_SOURCES
                    for law in CLAIM_NOISY_LAWS for seed in config.claim_seed_list]


def actuated_runs(config: StudyConfig) -> list[RunSpec]:
    """The actuated runs of ``config`` (none unless ``config.actuated``): every law on both paths."""
    return [RunSpec(p, law) for p in ACTUATED_PATHS for law in LAWS] if config.actuated else []


def _unknown_run(name: str) -> str:
    return (f"unknown run {name!r}: give PATH/LAW, a LAW or a PATH; paths: "
            f"{', '.join(NOISELESS_PATHS)} (laws {', '.join(LAWS)}), {', '.join(NOISY_PATHS)} "
            f"(laws {', '.join(NOISY_LAWS)})")


@dataclass(frozen=True)
class StudyConfig:
    """Everything a study's numbers depend on (written to the JSON's ``config``)."""

    vehicle: str = "paper_uuv"
    duration: float = 60.0
    dt: float = 0.01
    settle: float = DEFAULT_SETTLE_S
    seed: int = 0
    noise: NoiseModel = PAPER_NOISE
    gains: str | None = None  # controller gains YAML; None = config/controller.yaml
    claim_seeds: int = 0  # seeds of the claims over seeds (seed .. seed + claim_seeds - 1); 0 = none
    actuated: bool = False  # fly the actuated runs too (module docstring)

    @property
    def claim_seed_list(self) -> list[int]:
        return list(range(self.seed, self.seed + max(0, self.claim_seeds)))

    def validate(self) -> None:
        for label, value in (("duration", self.duration), ("dt", self.dt)):
            if not (np.isfinite(value) and value > 0):
                raise StudyError(f"--{label} must be a positive number of seconds, got {value}")
        if self.dt > self.duration:
            raise StudyError(f"--dt {self.dt} s is longer than --duration {self.duration} s")
        if not (np.isfinite(self.settle) and self.settle >= 0):
            raise StudyError(f"--settle must be a number of seconds >= 0, got {self.settle}")
        if self.claim_seeds < 0:
            raise StudyError(f"--claim-seeds must be >= 0 (0: no claim runs), got {self.claim_seeds}")

    def effective(self) -> StudyConfig:
        """This config, with a settle time at or beyond the end of the runs moved to half the
        duration (so a short ``--duration`` still gives an after-settle RMSE; logged)."""
        if self.settle < self.duration:
            return self
        half = self.duration / 2.0
        log.warning("settle time %g s is not before the end of the %g s runs: using %g s", self.settle,
                    self.duration, half)
        return dataclasses.replace(self, settle=half)

    def as_json(self) -> dict[str, object]:
        return {"vehicle": self.vehicle, "duration_s": self.duration, "dt_s": self.dt,
                "settle_s": self.settle, "seed": self.seed, "initial_state": [0.0] * 6,
                "noise": self.noise.as_json(),
                "reversal_tolerance": {"rtol_of_peak": REVERSAL_RTOL, "atol": REVERSAL_ATOL},
                "converged_below_m": CONVERGED_M,
                "controller_gains": self.gains or "config/controller.yaml",
                "estimator": "autopilot.estimation.StateEstimator, config/estimator.yaml",
                "raw_runs_accel_source": "model",
                "claim_seeds": self.claim_seed_list, "claim_chatter_per_s": CHATTER_PER_S,
                "actuated_output": (f"allocation ({self.vehicle}, config/allocation.yaml) + "
                                    f"{ACTUATED_OUTPUT}") if self.actuated else None}


@dataclass(frozen=True)
class ClaimRuns:
    """The claim runs of a study (module docstring), keyed by run name, and what the claims need to
    split a yaw torque: ``vc_dot_gain`` = M (1 + k_s / (2 Gamma)), per axis, the factor of V_c_dot
    in tau_eq (``autopilot.control.dynamic``)."""

    seeds: tuple[int, ...]
    metrics: Mapping[str, RunMetrics]
    logs: Mapping[str, RunLog]
    vc_dot_gain: np.ndarray | None = None


@dataclass(frozen=True)
class StudyResult:
    config: StudyConfig
    logs: Mapping[str, RunLog]
    metrics: Mapping[str, RunMetrics]
    wall_time_s: float
    claim_runs: ClaimRuns | None = None
    actuated_logs: Mapping[str, RunLog] = dataclasses.field(default_factory=dict)
    actuated_metrics: Mapping[str, RunMetrics] = dataclasses.field(default_factory=dict)

    def as_json(self) -> dict[str, object]:
        """The documented layout: ``{"runs": {name: {metric: value}}, "config": {...},
        "claim_runs": {name: {metric: value}}, "actuated_runs": {name: {metric: value,
        "saturated_share": x}}}`` (``claim_runs`` / ``actuated_runs`` empty when not flown)."""
        extra = {} if self.claim_runs is None else self.claim_runs.metrics
        actuated = {name: {**m.as_json(), "saturated_share": saturated_share(self.actuated_logs[name])}
                    for name, m in self.actuated_metrics.items()}
        return {"runs": {name: m.as_json() for name, m in self.metrics.items()},
                "config": {**self.config.as_json(), "wall_time_s": self.wall_time_s},
                "claim_runs": {name: m.as_json() for name, m in extra.items()},
                "actuated_runs": actuated}


def saturated_share(log: RunLog) -> float:
    """The share of the steps of an actuated run on which the thrusters saturated (the output's
    own flag: a thruster at its limit; the PWM resolution's small shortfall is not saturation)."""
    flags = log.internals.get("saturated")
    return 0.0 if flags is None else float(np.mean(flags))


# --- the pieces the study is built from (control, guidance, estimation) ------------------------

def _paths() -> dict[str, Callable[[], ReferencePath]]:
    from autopilot.guidance.paths import paper_circle, paper_straight
    return {"straight": paper_straight, "circle": paper_circle, "circle-noisy": paper_circle,
            "circle-noisy-raw": paper_circle, "straight-actuated": paper_straight,
            "circle-actuated": paper_circle}


def _actuated_output(vehicle: str) -> OutputModel:
    """The vehicle's allocation and the per-thruster PWM stage (the actuated runs)."""
    from autopilot.allocation import load_allocator
    from autopilot.core.output import build_output_model
    allocator = load_allocator(vehicle)
    channels = tuple(range(1, len(allocator.layout.thrusters) + 1))
    return build_output_model(ACTUATED_OUTPUT, allocator, channels=channels)


def _controller(law: str, model: VehicleModel, raw_measurements: bool,
                gains_path: str | None = None, vc_dot_source: str | None = None) -> HybridController:
    """The law by name with the gains of config/controller.yaml; fed raw measurements, it takes
    V_a_dot from its own model prediction (``dynamic.accel_source: model``), never a raw difference.
    ``vc_dot_source`` (a claim run) overrides the file's ``kinematic.vc_dot_source``."""
    from autopilot.control import build_controller, load_gains
    from autopilot.control.registry import default_gains_path

    gains = copy.deepcopy(load_gains(gains_path))
    if raw_measurements:
        gains.setdefault("dynamic", {})["accel_source"] = "model"
    if vc_dot_source is not None:
        gains.setdefault("kinematic", {})["vc_dot_source"] = vc_dot_source
    return build_controller(law, model, gains, source=str(gains_path or default_gains_path()))


def _estimator(model: VehicleModel) -> StateEstimator:
    """The project's estimator (KF + EKF, config/estimator.yaml: the paper's covariances)."""
    from autopilot.estimation import StateEstimator
    return StateEstimator(model)


# --- running ------------------------------------------------------------------------------------

class ProgressBar:
    """A plain-text progress bar on a stream (stderr): ``[#####.....]  52% 14 runs``.

    Redrawn in place with carriage returns on a terminal; elsewhere (a log file, a CI console)
    one line per 10 %, so the log stays readable.
    """

    def __init__(self, total_steps: int, stream: TextIO | None = None, label: str = "",
                 width: int = 30) -> None:
        self.total = max(1, total_steps)
        self.stream = stream if stream is not None else sys.stderr
        self.label = label
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last = -1

    def report(self, done: int, _total: int) -> None:
        """A ``ProgressCallback``: redraw for ``done`` steps (the total was fixed at construction)."""
        percent = int(100 * min(done, self.total) / self.total)
        step = 1 if self.tty else 10
        if percent // step == self._last // step and self._last >= 0:
            return
        self._last = percent
        filled = self.width * percent // 100
        bar = f"[{'#' * filled}{'.' * (self.width - filled)}] {percent:3d}% {self.label}"
        self.stream.write(f"\r{bar}" if self.tty else f"{bar}\n")
        self.stream.flush()

    def finish(self) -> None:
        """End the bar's line on a terminal."""
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def run_study(specs: Sequence[RunSpec], config: StudyConfig, progress_stream: TextIO | None = None,
              jobs: int = 1) -> StudyResult:
    """Fly the given runs and measure them; the logs and metrics are keyed by run name.

    With ``jobs`` = 1 all runs advance in lock step in one ``run_many`` call: the noiseless runs of
    one law as one batched controller (one vehicle per path), the noisy runs of one scenario and
    law as one batched controller over their seeds (each vehicle with its own estimator and noise
    stream), each actuated run on its own, the plants of all in one RK4 call. With ``jobs`` > 1 the
    runs are shared out over that many worker processes, balanced by their measured cost (a
    vehicle through the estimator costs about three quarters of a law's batch, ``_unit_cost``);
    every run gives the same numbers either way (each has its own seeded noise).
    The claim runs of ``config.claim_seeds`` (:func:`claim_runs`) fly with them, those equal to
    one of ``specs`` taken from it.
    """
    config.validate()
    config = config.effective()
    if jobs < 1:
        raise StudyError(f"--jobs must be >= 1, got {jobs}")
    try:
        model = load_vehicle(config.vehicle)
    except (ConfigError, ValueError) as exc:
        raise StudyError(str(exc)) from exc
    extra = claim_runs(config)
    same: dict[RunSpec, RunSpec] = {}
    vc_dot_gain = None
    if extra:
        reference = _controller("BB+BSMC", model, False, config.gains)
        configured = reference.kinematic.vc_dot_source
        dyn = reference.dynamic
        vc_dot_gain = np.asarray(model.inertia, dtype=float) * (1.0 + dyn.k_s / (2.0 * dyn.Gamma))
        paper = set(specs)
        for spec in extra:
            twin = RunSpec(spec.path, spec.law)
            if spec.vc_dot == configured and spec.seed in (None, config.seed) and twin in paper:
                same[spec] = twin
    actuated = actuated_runs(config)
    flown = list(specs) + [s for s in extra if s not in same] + actuated
    bar = ProgressBar(round(config.duration / config.dt) + 1, progress_stream,
                      label=f"{len(flown)} runs")
    t0 = time.perf_counter()
    try:
        configured = _configured_vc_dot(model, config)
        parts = _share_out(flown, jobs, configured)
        if len(parts) == 1:
            logs = _fly(parts[0], config, bar.report, configured)
        else:
            logs = _fly_in_processes(parts, config, bar.report, configured)
    except SimulationError as exc:
        raise StudyError(f"a run failed: {exc}") from exc
    finally:
        bar.finish()
    wall = time.perf_counter() - t0
    ordered = {s.name: logs[s.name] for s in specs}
    metrics = {name: log.metrics(config.settle) for name, log in ordered.items()}
    claims = None
    if extra:
        claim_logs = {s.name: logs[same.get(s, s).name] for s in extra}
        claim_metrics = {s.name: metrics[same[s].name] if s in same
                         else claim_logs[s.name].metrics(config.settle) for s in extra}
        claims = ClaimRuns(tuple(config.claim_seed_list), claim_metrics, claim_logs, vc_dot_gain)
    actuated_logs = {s.name: logs[s.name] for s in actuated}
    actuated_metrics = {name: log.metrics(config.settle) for name, log in actuated_logs.items()}
    return StudyResult(config, ordered, metrics, wall, claims, actuated_logs, actuated_metrics)


def _units(specs: Sequence[RunSpec], configured: str | None = None) -> list[list[RunSpec]]:
    """The runs grouped as they are flown, each group one batched core: the noiseless runs of a
    law (and V_c_dot source) together, the noisy runs of a scenario, law and source together (one
    vehicle, estimator and noise stream per seed), each actuated run alone. ``configured``: the
    gains file's V_c_dot source, which a run without one (a paper run) flies with."""
    batches: dict[tuple[str, str, str | None], list[RunSpec]] = {}
    units: list[list[RunSpec]] = []
    for spec in specs:
        if spec.actuated:
            units.append([spec])
        else:
            path = spec.path if spec.noisy else ""
            batches.setdefault((path, spec.law, spec.vc_dot or configured), []).append(spec)
    return list(batches.values()) + units


def _configured_vc_dot(model: VehicleModel, config: StudyConfig) -> str:
    """The V_c_dot source of the gains file (``kinematic.vc_dot_source``), the paper runs' own."""
    return str(_controller("BB+BSMC", model, False, config.gains).kinematic.vc_dot_source)


def _unit_cost(unit: Sequence[RunSpec]) -> float:
    """Relative cost of flying a unit, measured (60 s runs, the plant compiled): a unit's own
    loop (the core's and the runner's per-step work, the law's call) ~1 whatever its batch, a
    noiseless vehicle ~0.05 more, a raw noisy one ~0.1 (the noise draws), a vehicle through the
    estimator ~0.75, an actuated run (allocation, output stage) ~1.1."""
    spec = unit[0]
    if spec.actuated:
        return 1.1
    if spec.raw_measurements:
        return 0.9 + 0.1 * len(unit)
    if spec.noisy:
        return 0.9 + 0.75 * len(unit)
    return 0.9 + 0.05 * len(unit)


def _share_out(specs: Sequence[RunSpec], jobs: int, configured: str | None = None) -> list[list[RunSpec]]:
    """At most ``jobs`` parts of about equal cost (longest unit first to the lightest part)."""
    units = sorted(_units(specs, configured), key=_unit_cost, reverse=True)
    parts: list[list[RunSpec]] = [[] for _ in range(min(jobs, len(units)) or 1)]
    loads = [0.0] * len(parts)
    for unit in units:
        i = loads.index(min(loads))
        parts[i].extend(unit)
        loads[i] += _unit_cost(unit)
    return [p for p in parts if p] or [[]]


def _fly(specs: Sequence[RunSpec], config: StudyConfig,
         progress: Callable[[int, int], None] | None, configured: str | None = None) -> dict[str, RunLog]:
    """Fly the runs in one process (one ``run_many``); logs keyed by run name. ``configured``:
    the gains file's V_c_dot source when the caller has it (``_configured_vc_dot``)."""
    if not specs:
        return {}
    model = load_vehicle(config.vehicle)
    makers = _paths()
    shared_paths: dict[tuple[str, ...], StackedPath] = {}

    def path_for(names: tuple[str, ...]) -> StackedPath:
        if names not in shared_paths:
            shared_paths[names] = StackedPath(tuple(makers[n]() for n in names))
        return shared_paths[names]

    setups: list[RunSetup] = []
    units = _units(specs, configured if configured is not None else _configured_vc_dot(model, config))
    for unit in units:
        spec = unit[0]
        if spec.actuated:
            setups.append(RunSetup(_controller(spec.law, model, False, config.gains),
                                   makers[spec.path](), output=_actuated_output(config.vehicle)))
        elif not spec.noisy:
            setups.append(RunSetup(_controller(spec.law, model, False, config.gains, spec.vc_dot),
                                   path_for(tuple(s.path for s in unit)), np.zeros((len(unit), 6))))
        else:
            raw = spec.raw_measurements
            setups.append(RunSetup(_controller(spec.law, model, raw, config.gains, spec.vc_dot),
                                   path_for(("circle",)), np.zeros((len(unit), 6)),
                                   estimator=None if raw else [_estimator(model) for _ in unit],
                                   noise=config.noise,
                                   seed=[config.seed if s.seed is None else s.seed for s in unit]))
    results = run_many(model, setups, config.duration, config.dt, progress=progress)
    logs: dict[str, RunLog] = {}
    for log, unit in zip(results, units, strict=True):
        for i, spec in enumerate(unit):
            logs[spec.name] = log if log.batch_size is None else log.vehicle(i)
    return logs


def _worker(specs: list[RunSpec], config: StudyConfig, queue: object, index: int,
            configured: str | None = None) -> None:
    """Body of a worker process: fly its part, report progress and then the logs on the queue."""
    put = queue.put  # type: ignore[attr-defined]
    try:
        logs = _fly(specs, config, lambda done, _total: put(("progress", index, done)), configured)
        put(("result", index, logs))
    except BaseException as exc:  # reported to the parent, which raises it as a study error
        put(("error", index, f"{type(exc).__name__}: {exc}"))


def _fly_in_processes(parts: list[list[RunSpec]], config: StudyConfig,
                      progress: Callable[[int, int], None],
                      configured: str | None = None) -> dict[str, RunLog]:
    """Fly each part in its own process; the bar shows the mean progress of the parts."""
    import multiprocessing
    import queue as queue_module

    ctx: multiprocessing.context.DefaultContext | multiprocessing.context.ForkContext | \
        multiprocessing.context.SpawnContext
    if "fork" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("fork")
    else:
        ctx = multiprocessing.get_context("spawn")
    channel = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(part, config, channel, i, configured), daemon=True)
             for i, part in enumerate(parts)]
    total = round(config.duration / config.dt) + 1
    done = [0] * len(parts)
    results: dict[int, dict[str, RunLog]] = {}
    try:
        for proc in procs:
            proc.start()
        while len(results) < len(parts):
            try:
                kind, index, payload = channel.get(timeout=1.0)
            except queue_module.Empty:
                dead = [i for i, p in enumerate(procs) if p.exitcode is not None and i not in results]
                if dead:
                    raise StudyError(f"worker {dead[0]} exited (code {procs[dead[0]].exitcode}) "
                                     "without its results") from None
                continue
            if kind == "error":
                raise StudyError(f"a run failed in worker {index}: {payload}")
            if kind == "progress":
                done[index] = payload
                progress(sum(done) // len(parts), total)
            else:
                results[index] = payload
    finally:
        for proc in procs:
            proc.join(timeout=5.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
        channel.close()
    logs: dict[str, RunLog] = {}
    for part_logs in results.values():
        for name, log in part_logs.items():
            for value in (log.t, log.state, log.estimate, log.reference, log.velocity_command, log.tau,
                          *log.internals.values()):
                value.setflags(write=False)
            logs[name] = log
    return logs


# --- reporting ------------------------------------------------------------------------------------

_HEADERS = {"vc_initial": "V_c at engage u/v/r", "vc_jump_max": "max step of V_c u/v/r",
            "tau_tv_per_s": "TV(tau)/s X/Y/N", "tau_reversals_per_s": "reversals/s X/Y/N",
            "tau_peak": "peak abs(tau) X/Y/N", "pos_rmse_after_settle": "pos RMSE after settle (m)",
            "pos_err_final": "final pos error (m)"}


def _fmt(x: float) -> str:
    a = abs(x)
    if a != 0 and (a < 0.01 or a >= 1e4):
        return f"{x:.2e}"
    return f"{x:.3g}" if a < 1 else f"{x:.2f}" if a < 100 else f"{x:.0f}"


def format_table(metrics: Mapping[str, RunMetrics]) -> str:
    """The metrics as a Markdown table, one row per run (triples are u/v/r or X/Y/N)."""
    lines = ["| run | " + " | ".join(_HEADERS[k] for k in METRIC_NAMES) + " |",
             "|---|" + "---|" * len(METRIC_NAMES)]
    for name, m in metrics.items():
        cells = []
        for key in METRIC_NAMES:
            value = getattr(m, key)
            cells.append(_fmt(value) if np.ndim(value) == 0 else " / ".join(_fmt(v) for v in value))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


@dataclass(frozen=True)
class Claim:
    """One claim and what the numbers say: ``verdict`` is "yes", "partly" (some axes), "NO", or
    "not measured" (a run it needs was not flown)."""

    text: str
    verdict: str
    evidence: str

    def line(self) -> str:
        return f"- {self.text}: {self.verdict}, {self.evidence}"


def _verdict(holds: np.ndarray) -> str:
    holds = np.atleast_1d(holds)
    return "yes" if holds.all() else "partly" if holds.any() else "NO"


def evaluate_claims(metrics: Mapping[str, RunMetrics], logs: Mapping[str, RunLog] | None = None,
                    settle: float = DEFAULT_SETTLE_S, claim_runs: ClaimRuns | None = None) -> list[Claim]:
    """The paper's claims (docs/control-law.md, "What the study measures") checked against the
    measured metrics.

    - BB removes CB's speed jump: max-axis |V_c at engage| of BB below a fifth of CB's, same
      dynamic law (SMC, else SAT, else BSMC), per path.
    - BSMC removes SMC's chattering: BB+BSMC's reversal rate below a tenth of BB+SMC's, per axis.
    - SAT still chatters in yaw with the paper's gains: BB+SAT's yaw reversals at least 1 per
      second and at least ten times BB+BSMC's, per path.
    - With noise BB+BSMC's commands stay smooth where CB+SAT's do not: per axis, BB+BSMC's
      TV(tau)/s below half of CB+SAT's; and (the paper's Fig. 12 shows velocity commands) the total
      variation per second of V_c after the settle time below half (from the logs, if given), with
      the estimator and with raw measurements.
    - The estimator smooths the torque: TV(tau)/s through the estimator below raw, per law and axis.
    - Every noiseless run tracks the path: final and after-settle RMS position errors below
      CONVERGED_M; for the noisy runs the errors are reported, not judged (the paper claims none).

    Over the seeds and V_c_dot sources of ``claim_runs`` (each "not measured" without them):
    :func:`seed_claims`.
    """
    claims: list[Claim] = []
    for path in NOISELESS_PATHS:
        claims.append(_speed_jump_claim(metrics, path))
    for path in NOISELESS_PATHS:
        claims.append(_ratio_claim(metrics, f"BSMC removes SMC's chattering ({path})",
                                   f"{path}/BB+BSMC", f"{path}/BB+SMC", "tau_reversals_per_s", 0.1,
                                   "reversals/s X/Y/N"))
    for path in NOISELESS_PATHS:
        claims.append(_sat_yaw_claim(metrics, path))
    for scenario in NOISY_PATHS:
        how = "through the estimator" if scenario == "circle-noisy" else "raw measurements"
        better, worse = f"{scenario}/BB+BSMC", f"{scenario}/CB+SAT"
        claims.append(_ratio_claim(metrics, f"with noise, BB+BSMC's torque stays smooth where CB+SAT's "
                                   f"does not ({how})", better, worse, "tau_tv_per_s", 0.5,
                                   "TV(tau)/s X/Y/N"))
        if logs is not None:
            claims.append(_velocity_smoothness_claim(logs, better, worse, how, settle))
    for law in NOISY_LAWS:
        claims.append(_ratio_claim(metrics, f"the estimator smooths {law}'s torque",
                                   f"circle-noisy/{law}", f"circle-noisy-raw/{law}", "tau_tv_per_s", 1.0,
                                   "TV(tau)/s X/Y/N, estimated vs raw"))
    claims.append(_convergence_claim(metrics))
    noisy = [n for n in metrics if n.split("/", 1)[0] in NOISY_PATHS]
    if noisy:
        claims.append(Claim("tracking under noise (reported, not claimed by the paper)", "info",
                            "; ".join(f"{n} RMSE after settle {_fmt(metrics[n].pos_rmse_after_settle)} m"
                                      for n in noisy)))
    return claims + seed_claims(claim_runs, settle)


# --- the claims over seeds and V_c_dot sources (the claim runs) ---------------------------------

def seed_claims(runs: ClaimRuns | None, settle: float = DEFAULT_SETTLE_S) -> list[Claim]:
    """What the paper's claims about yaw under noise and about SAT's chattering really say, measured
    on the claim runs (``claim_runs``) over their seeds and both V_c_dot sources:

    - per source, the yaw TV(tau)/s of each of CB+SAT, BB+BSMC, BB+SAT, CB+BSMC on the noisy circle
      (through the estimator): median and range over the seeds ("info");
    - per source, BB+BSMC's yaw TV(tau)/s below half of CB+SAT's: the ratio per seed and the number
      of seeds where it holds (yes: every seed, partly: some, NO: none);
    - per source, the kinematic law and not the dynamic law sets it: per seed, exchanging the
      kinematic law (BB/CB, with SAT and with BSMC) changes the yaw TV in the same direction and by a
      larger factor than exchanging the dynamic law (BSMC/SAT, with BB and with CB) does;
    - (analytic, needs the logs) the V_c_dot term of BB+BSMC's yaw tau_eq, M_N (1 + k_s / (2 Gamma))
      r_c_dot, has under a quarter of its yaw TV(tau)/s (per seed); CB+SAT's split for contrast;
    - (needs the logs) CB's analytic r_c_dot = r_r_dot + k_b (r_r - r) cancels most of the yaw
      torque's sensitivity to the yaw-rate estimate and a filtered V_c_dot does not: per seed, the
      least-squares slope of the step increments of tau_N on those of the estimated r after the
      settle time, CB+SAT's below half of BB+BSMC's with the analytic V_c_dot and above with the
      filtered one;
    - noiseless, per source, where SAT chatters (an axis reversing at least CHATTER_PER_S times a
      second) in the BB+SAT and CB+SAT runs whose yaw chatters: with the filtered V_c_dot in yaw
      only (the paper's Fig. 7), with the analytic one on every axis.
    """
    seeds = () if runs is None else tuple(runs.seeds)
    over = _seeds_text(seeds)
    claims: list[Claim] = []
    for src in VC_DOT_SOURCES:
        claims.append(_yaw_tv_spread_claim(runs, src, over))
    for src in VC_DOT_SOURCES:
        claims.append(_yaw_ratio_claim(runs, src, over))
    for src in VC_DOT_SOURCES:
        claims.append(_kinematic_decides_claim(runs, src, over))
    claims.append(_vc_dot_term_claim(runs, over))
    claims.append(_yaw_rate_cancellation_claim(runs, settle, over))
    for src in ("filtered", "analytic"):
        claims.append(_sat_chatter_where_claim(runs, src))
    return claims


def _seeds_text(seeds: Sequence[int]) -> str:
    if not seeds:
        return "seeds"
    if len(seeds) == 1:
        return f"seed {seeds[0]}"
    return f"{len(seeds)} seeds {seeds[0]}-{seeds[-1]}"


def _not_measured(text: str) -> Claim:
    return Claim(text, "not measured", "needs the claim runs (--claim-seeds > 0)")


def _noisy_name(law: str, src: str, seed: int) -> str:
    return RunSpec("circle-noisy", law, src, seed).name


def _per_seed(runs: ClaimRuns | None, law: str, src: str,
              value: Callable[[ClaimRuns, str], float]) -> np.ndarray | None:
    """``value(runs, run name)`` of ``law`` with ``src`` on the noisy circle, one per seed; None if a
    run is missing."""
    if runs is None or not runs.seeds:
        return None
    names = [_noisy_name(law, src, k) for k in runs.seeds]
    if not all(n in runs.metrics for n in names):
        return None
    return np.array([value(runs, n) for n in names])


def _yaw_tvs(runs: ClaimRuns | None, src: str) -> dict[str, np.ndarray] | None:
    """Yaw TV(tau)/s per claim law (one value per seed), None if a run is missing."""
    out = {}
    for law in CLAIM_NOISY_LAWS:
        tv = _per_seed(runs, law, src, lambda r, n: float(r.metrics[n].tau_tv_per_s[2]))
        if tv is None:
            return None
        out[law] = tv
    return out


def _spread(x: np.ndarray) -> str:
    """Median and range: ``3.0 (2.9 to 3.1)``, or the value alone for one seed."""
    if x.size == 1:
        return _fmt(float(x[0]))
    return f"{_fmt(float(np.median(x)))} ({_fmt(float(x.min()))} to {_fmt(float(x.max()))})"


def _count(holds: np.ndarray) -> str:
    return f"{int(np.count_nonzero(holds))} of {holds.size} seeds"


def _yaw_tv_spread_claim(runs: ClaimRuns | None, src: str, over: str) -> Claim:
    text = (f"under noise (estimator), yaw TV(tau)/s per law, median (range) over {over} "
            f"({src} V_c_dot)")
    tvs = _yaw_tvs(runs, src)
    if tvs is None:
        return _not_measured(text)
    return Claim(text, "info", ", ".join(f"{law} {_spread(tv)}" for law, tv in tvs.items()) + " N m/s")


def _yaw_ratio_claim(runs: ClaimRuns | None, src: str, over: str) -> Claim:
    text = (f"under noise (estimator), BB+BSMC's yaw moment varies less than half as much as CB+SAT's "
            f"({src} V_c_dot, {over})")
    tvs = _yaw_tvs(runs, src)
    if tvs is None or runs is None:
        return _not_measured(text)
    ratio = tvs["BB+BSMC"] / tvs["CB+SAT"]
    holds = ratio < 0.5
    per_seed = ", ".join(f"{k}: {_fmt(float(r))}" for k, r in zip(runs.seeds, ratio, strict=True))
    return Claim(text, _verdict(holds),
                 f"below 1/2 in {_count(holds)}; yaw TV(tau)/s BB+BSMC / CB+SAT per seed {per_seed}; "
                 f"BB+BSMC {_spread(tvs['BB+BSMC'])} vs CB+SAT {_spread(tvs['CB+SAT'])} N m/s")


def _kinematic_decides_claim(runs: ClaimRuns | None, src: str, over: str) -> Claim:
    text = (f"under noise the kinematic law, not the dynamic law, sets the yaw TV(tau)/s "
            f"({src} V_c_dot, {over})")
    tvs = _yaw_tvs(runs, src)
    if tvs is None:
        return _not_measured(text)
    kin = np.stack([tvs["BB+SAT"] / tvs["CB+SAT"], tvs["BB+BSMC"] / tvs["CB+BSMC"]])
    dyn = np.stack([tvs["BB+BSMC"] / tvs["BB+SAT"], tvs["CB+BSMC"] / tvs["CB+SAT"]])
    same_way = np.all(kin > 1.0, axis=0) | np.all(kin < 1.0, axis=0)
    holds = same_way & (np.min(np.abs(np.log(kin)), axis=0) > np.max(np.abs(np.log(dyn)), axis=0))
    med = [_fmt(float(np.median(r))) for r in (*kin, *dyn)]
    return Claim(text, _verdict(holds),
                 f"in {_count(holds)}; median factor BB/CB {med[0]} with SAT, {med[1]} with BSMC vs "
                 f"BSMC/SAT {med[2]} with BB, {med[3]} with CB; BB+SAT {_spread(tvs['BB+SAT'])} vs "
                 f"CB+BSMC {_spread(tvs['CB+BSMC'])} N m/s")


def _yaw_split(log: RunLog, gain: float) -> tuple[float, float, float]:
    """TV/s of tau_N, of its V_c_dot term ``gain * r_c_dot`` (soft-started like tau) and of the rest."""
    tau = log.tau[:, 2]
    raw = log.internals["tau_raw"][:, 2]
    soft = np.divide(tau, raw, out=np.ones_like(tau), where=raw != 0.0)
    term = gain * log.internals["vc_dot"][:, 2] * soft

    def tv(x: np.ndarray) -> float:
        return float(total_variation_per_s(log.t, x))
    return tv(tau), tv(term), tv(tau - term)


def _yaw_splits(runs: ClaimRuns | None, law: str) -> np.ndarray | None:
    """Per seed (rows): TV/s of tau_N, of its V_c_dot term and of the rest, analytic V_c_dot."""
    if runs is None or runs.vc_dot_gain is None or not runs.seeds:
        return None
    names = [_noisy_name(law, "analytic", k) for k in runs.seeds]
    if not all(n in runs.logs and {"tau_raw", "vc_dot"} <= set(runs.logs[n].internals) for n in names):
        return None
    gain = float(np.asarray(runs.vc_dot_gain)[2])
    return np.array([_yaw_split(runs.logs[n], gain) for n in names])


def _vc_dot_term_claim(runs: ClaimRuns | None, over: str) -> Claim:
    text = ("under noise, BB's V_c_dot term has under a quarter of BB+BSMC's yaw TV(tau)/s, the rest "
            f"coming from the inner loop's other terms (analytic V_c_dot, {over})")
    bb, cb = _yaw_splits(runs, "BB+BSMC"), _yaw_splits(runs, "CB+SAT")
    if bb is None or cb is None:
        return _not_measured(text)
    holds = bb[:, 1] < 0.25 * bb[:, 0]
    return Claim(text, _verdict(holds),
                 f"in {_count(holds)}; TV/s of M_N (1 + k_s/(2 Gamma)) r_c_dot {_spread(bb[:, 1])}, of the "
                 f"rest {_spread(bb[:, 2])}, of tau_N {_spread(bb[:, 0])} N m/s; CB+SAT's: term "
                 f"{_spread(cb[:, 1])}, rest {_spread(cb[:, 2])}, tau_N {_spread(cb[:, 0])} (they cancel)")


def _yaw_rate_sensitivity(log: RunLog, settle: float) -> float:
    """Least-squares slope of the step increments of tau_N on those of the estimated yaw rate
    after the settle time (N m s): how much of the yaw-rate estimate's noise the torque passes."""
    keep = log.t >= log.t[0] + settle
    d_tau = np.diff(log.tau[keep, 2])
    d_r = np.diff(log.estimate[keep, 5])
    denom = float(d_r @ d_r)
    return float(d_tau @ d_r) / denom if denom > 0.0 else float("nan")


def _yaw_rate_cancellation_claim(runs: ClaimRuns | None, settle: float, over: str) -> Claim:
    text = ("under noise, CB's analytic r_c_dot = r_r_dot + k_b (r_r - r) cancels most of the yaw torque's "
            f"sensitivity to the yaw-rate estimate, a filtered V_c_dot does not ({over})")
    slopes: dict[tuple[str, str], np.ndarray] = {}
    for law in ("CB+SAT", "BB+BSMC"):
        for src in VC_DOT_SOURCES:
            value = _per_seed(runs, law, src, lambda r, n: _yaw_rate_sensitivity(r.logs[n], settle)
                              if n in r.logs else float("nan"))
            if value is None or not np.all(np.isfinite(value)):
                return _not_measured(text)
            slopes[law, src] = value
    analytic = slopes["CB+SAT", "analytic"] / slopes["BB+BSMC", "analytic"]
    filtered = slopes["CB+SAT", "filtered"] / slopes["BB+BSMC", "filtered"]
    holds = (analytic < 0.5) & (filtered > 0.5)
    cancelled = 100.0 * (1.0 - float(np.median(analytic)))
    return Claim(text, _verdict(holds),
                 f"in {_count(holds)}; d tau_N / d r_hat (least squares of step increments after settle) "
                 f"analytic CB+SAT {_spread(slopes['CB+SAT', 'analytic'])} vs BB+BSMC "
                 f"{_spread(slopes['BB+BSMC', 'analytic'])} N m s (median {cancelled:.0f}% cancelled), "
                 f"filtered {_spread(slopes['CB+SAT', 'filtered'])} vs "
                 f"{_spread(slopes['BB+BSMC', 'filtered'])}")


def _sat_chatter_where_claim(runs: ClaimRuns | None, src: str) -> Claim:
    if src == "filtered":
        text = "with a filtered V_c_dot SAT chatters in yaw only, as in the paper's Fig. 7 (noiseless)"
    else:
        text = ("with the analytic V_c_dot SAT's yaw chatter leaks into X and Y through the measured "
                "u, v, r (noiseless)")
    names = [RunSpec(p, law, src).name for law in SAT_LAWS for p in NOISELESS_PATHS]
    if runs is None or not all(n in runs.metrics for n in names):
        return _not_measured(text)
    holds, seen, calm = [], [], []
    for name in names:
        rev = np.asarray(runs.metrics[name].tau_reversals_per_s)
        chatters = rev >= CHATTER_PER_S
        if not chatters[2]:
            calm.append(name)
            continue
        holds.append(bool(chatters.all()) if src == "analytic" else not chatters[0] and not chatters[1])
        seen.append(f"{name} {_triple(rev)}")
    if not holds:
        return Claim(text, "NO", f"no SAT run chatters in yaw (>= {_fmt(CHATTER_PER_S)} reversals/s)")
    quiet = f"; no axis chatters in {', '.join(calm)}" if calm else ""
    return Claim(text, _verdict(np.array(holds)),
                 f"in {sum(holds)} of {len(holds)} runs chattering in yaw; reversals/s X/Y/N "
                 f"{', '.join(seen)}{quiet} (chatter: >= {_fmt(CHATTER_PER_S)}/s)")


def _triple(v: np.ndarray) -> str:
    return "/".join(_fmt(float(x)) for x in np.atleast_1d(v))


def _ratio_claim(metrics: Mapping[str, RunMetrics], text: str, better: str, worse: str, key: str,
                 factor: float, what: str) -> Claim:
    """Per axis: does ``better``'s metric fall below ``factor`` times ``worse``'s?"""
    if better not in metrics or worse not in metrics:
        return Claim(text, "not measured", f"needs {better} and {worse}")
    a = np.asarray(getattr(metrics[better], key))
    b = np.asarray(getattr(metrics[worse], key))
    return Claim(text, _verdict(a < factor * b), f"{what} {_triple(a)} vs {_triple(b)} ({better} vs {worse})")


def _velocity_smoothness_claim(logs: Mapping[str, RunLog], better: str, worse: str, how: str,
                               settle: float) -> Claim:
    text = f"with noise, BB+BSMC's velocity command stays smooth where CB+SAT's does not ({how})"
    if better not in logs or worse not in logs:
        return Claim(text, "not measured", f"needs {better} and {worse}")

    def tv(name: str) -> np.ndarray:
        log = logs[name]
        keep = log.t >= log.t[0] + settle
        return total_variation_per_s(log.t[keep], log.velocity_command[keep])

    a, b = tv(better), tv(worse)
    return Claim(text, _verdict(a < 0.5 * b),
                 f"TV(V_c)/s after settle u/v/r {_triple(a)} vs {_triple(b)} ({better} vs {worse})")


def _speed_jump_claim(metrics: Mapping[str, RunMetrics], path: str) -> Claim:
    text = f"BB removes CB's speed jump ({path})"
    for dyn in ("SMC", "SAT", "BSMC"):
        bb, cb = f"{path}/BB+{dyn}", f"{path}/CB+{dyn}"
        if bb in metrics and cb in metrics:
            a = float(np.max(np.abs(metrics[bb].vc_initial)))
            b = float(np.max(np.abs(metrics[cb].vc_initial)))
            return Claim(text, _verdict(np.array(a < 0.2 * b)),
                         f"max abs(V_c at engage) {_fmt(a)} vs {_fmt(b)} ({bb} vs {cb})")
    return Claim(text, "not measured", f"needs {path}/BB+X and {path}/CB+X for the same X")


def _sat_yaw_claim(metrics: Mapping[str, RunMetrics], path: str) -> Claim:
    text = f"SAT still chatters in yaw with the paper's gains ({path})"
    sat, bsmc = f"{path}/BB+SAT", f"{path}/BB+BSMC"
    if sat not in metrics or bsmc not in metrics:
        return Claim(text, "not measured", f"needs {sat} and {bsmc}")
    a = float(metrics[sat].tau_reversals_per_s[2])
    b = float(metrics[bsmc].tau_reversals_per_s[2])
    return Claim(text, _verdict(np.array(a >= 1.0 and a >= 10.0 * b)),
                 f"yaw reversals/s {_fmt(a)} vs {_fmt(b)} ({sat} vs {bsmc})")


def _convergence_claim(metrics: Mapping[str, RunMetrics]) -> Claim:
    text = f"every noiseless run tracks the path (errors below {CONVERGED_M} m)"
    clean = {n: m for n, m in metrics.items() if n.split("/", 1)[0] in NOISELESS_PATHS}
    if not clean:
        return Claim(text, "not measured", "no noiseless run")
    worst_name = max(clean, key=lambda n: max(clean[n].pos_err_final, clean[n].pos_rmse_after_settle))
    worst = clean[worst_name]
    ok = np.array([m.pos_err_final < CONVERGED_M and m.pos_rmse_after_settle < CONVERGED_M
                   for m in clean.values()])
    return Claim(text, "yes" if ok.all() else "NO",
                 f"worst {worst_name}: final {_fmt(worst.pos_err_final)} m, "
                 f"RMSE after settle {_fmt(worst.pos_rmse_after_settle)} m")


def format_report(result: StudyResult) -> str:
    claims = "\n".join(c.line() for c in evaluate_claims(result.metrics, result.logs,
                                                              result.config.settle, result.claim_runs))
    cfg = result.config
    extra = result.claim_runs
    also = (f", plus {len(extra.metrics)} claim runs ({_seeds_text(extra.seeds)}, V_c_dot "
            f"{' and '.join(VC_DOT_SOURCES)})") if extra is not None else ""
    actuated = ""
    if result.actuated_metrics:
        actuated = (f", plus {len(result.actuated_metrics)} actuated runs\n\n"
                    f"## Through the thrusters (allocation, limits, {ACTUATED_OUTPUT}; anti-windup on "
                    f"the achieved wrench)\n{format_table(result.actuated_metrics)}\n\n"
                    f"{actuated_summary(result)}")
    return (f"{format_table(result.metrics)}\n\n"
            f"{len(result.metrics)} runs{also}, {cfg.duration:g} s at dt {cfg.dt:g} s on {cfg.vehicle}, "
            f"settle {cfg.settle:g} s, seed {cfg.seed}; {result.wall_time_s:.1f} s wall time{actuated}\n\n"
            f"## Claims of the paper, measured\n{claims}")


def actuated_summary(result: StudyResult) -> str:
    """Per actuated run: how often the thrusters saturated, and the tracking against the ideal run."""
    lines = []
    for name, log in result.actuated_logs.items():
        ideal = result.metrics.get(name.replace("-actuated/", "/"))
        m = result.actuated_metrics[name]
        vs = f" (ideal actuator {_fmt(ideal.pos_rmse_after_settle)} m)" if ideal is not None else ""
        lines.append(f"- {name}: thrusters saturated on {100 * saturated_share(log):.1f}% of the steps; "
                     f"RMSE after settle {_fmt(m.pos_rmse_after_settle)} m{vs}")
    return "\n".join(lines)


# --- the command ------------------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="*", metavar="RUN",
                        help="runs to fly: PATH/LAW (e.g. circle/BB+BSMC), a LAW (both paths) or a PATH; "
                             "default all")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds per run (default 60)")
    parser.add_argument("--dt", type=float, default=0.01, help="control and plant step, s (default 0.01)")
    parser.add_argument("--settle", type=float, default=DEFAULT_SETTLE_S,
                        help="end of the transient for the position RMSE, s (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the noisy runs (default 0)")
    parser.add_argument("--claim-seeds", type=int, default=None, metavar="N",
                        help="seeds SEED..SEED+N-1 of the claim runs (the noisy circle for CB+SAT, "
                             "BB+BSMC, BB+SAT, CB+BSMC and the noiseless SAT runs, with the analytic and "
                             f"the filtered V_c_dot); 0 = none (default {DEFAULT_CLAIM_SEEDS} for the "
                             "full study, 0 when RUNs are named)")
    parser.add_argument("--actuated", action=argparse.BooleanOptionalAction, default=None,
                        help="also fly every law through the vehicle's allocation and output stage "
                             "(default: on for the full study, off when RUNs are named)")
    parser.add_argument("--vehicle", default="paper_uuv", help="vehicle model (default paper_uuv)")
    parser.add_argument("--gains", help="controller gains YAML (default config/controller.yaml)")
    parser.add_argument("--json", type=Path, help="write the metrics and config as JSON here")
    parser.add_argument("--plots", type=Path, help="write the PNG figures into this directory")
    parser.add_argument("--mcap", type=Path, metavar="DIR",
                        help="write one MCAP per run into this directory (open in Foxglove)")
    parser.add_argument("--jobs", type=int, default=None,
                        help="worker processes to share the runs over (default: one per available CPU, "
                             "at most 8; 1 = all in this process)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def default_jobs() -> int:
    """The CLI's default ``--jobs``: the CPUs this process may run on, at most 8."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on every platform
        cpus = os.cpu_count() or 1
    return max(1, min(8, cpus))


def run(args: argparse.Namespace) -> int:
    claim_seeds = args.claim_seeds
    if claim_seeds is None:
        claim_seeds = 0 if args.runs else DEFAULT_CLAIM_SEEDS
    actuated = not args.runs if args.actuated is None else bool(args.actuated)
    config = StudyConfig(vehicle=args.vehicle, duration=args.duration, dt=args.dt, settle=args.settle,
                         seed=args.seed, gains=args.gains, claim_seeds=claim_seeds, actuated=actuated)
    try:
        specs = select_runs(args.runs)
        config.validate()
        result = run_study(specs, config, io.StringIO() if args.no_progress else sys.stderr,
                           jobs=default_jobs() if args.jobs is None else args.jobs)
    except (StudyError, ConfigError) as exc:
        print(f"compare: {exc}", file=sys.stderr)
        return 2
    print(format_report(result))
    try:
        sys.stdout.flush()  # the numbers are out before the figures are drawn
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(result.as_json(), indent=2) + "\n")
        if args.plots:
            from sim.plots import write_figures
            jobs = default_jobs() if args.jobs is None else max(1, args.jobs)
            for path in write_figures(result.logs, args.plots, jobs=jobs):
                print(f"wrote {path}", file=sys.stderr)
        if getattr(args, "mcap", None):
            from sim.mcap_export import write_study_mcaps
            for path in write_study_mcaps(result.logs, args.mcap):
                print(f"wrote {path}", file=sys.stderr)
    except OSError as exc:
        print(f"compare: cannot write the output: {exc}", file=sys.stderr)
        return 1
    return 0

