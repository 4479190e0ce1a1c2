"""Sweeps: a YAML grid of Monte Carlo points (gains x start draws x noise seeds), flown as batches.

A sweep file (``config/sweeps/*.yaml``; every key optional except ``grid``)::

    laws: [BB+SMC, BB+BSMC]     # flown at every point, on every path
    paths: [straight, circle]   # straight, circle or a config/paths name
    vehicles: 8                 # starts per point and path (sim.montecarlo's draw)
    radius: 10.0                # m, disc of start positions around the path's start
    duration: 30.0              # s per run
    dt: 0.01                    # s
    settle: 15.0                # s, start of the after-settle RMSE
    batch: 8                    # vehicles per task (default: all of a point's path and law)
    seeds: [0, 1]               # seeds of the start draw: one point each
    noise_seeds: [null, 7]      # null = noiseless; an integer = the paper's noise with that seed
    vehicle: paper_uuv
    gains: null                 # the base gains YAML (default config/controller.yaml)
    grid:                       # dotted keys of config/controller.yaml, each a list of values
      kinematic.k_a: [1.0, 2.0, 4.0]
      dynamic.smc.k: [[2, 2, 0.2], [4, 4, 0.4]]

is validated strictly (``autopilot.config.Section``: an unknown or mistyped key is a ConfigError
naming the file and the key; a grid value the controller refuses names ``grid.<key>``).

**Points** are the Cartesian product of the grid's lists (in file order, the last key fastest),
then ``seeds``, then ``noise_seeds``; point i is one ``MonteCarloConfig`` (its gain overrides laid
over the base gains). Every point's tasks (path x law x batch, ``sim.montecarlo.plan_montecarlo``)
go to one runner together (``sim.distributed``: here, or on a dask cluster), and the results are
split back in order, so a sweep gives the same numbers wherever it runs.

**Tables** (``summary_rows``, ``start_rows``, ``claim_rows``; all start with the point's columns
``point, <grid keys>, seed, noise_seed``): the summary has one row per point x path x law
(median / p95 / max over the starts of every metric column, ``vc_initial`` as its absolute value
as in the Monte Carlo's summary, plus the translational speed jump and the converged count); the
starts table one row per point x path x law x start (``sim.montecarlo.start_rows``); the claims
one row per point x claim (``sim.montecarlo.population_claims``).
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.config import ConfigError, Section, config_file, load_yaml
from sim.distributed import LocalRunner, TaskRunner
from sim.metrics import DEFAULT_SETTLE_S, METRIC_NAMES
from sim.montecarlo import (
    AXES,
    DEFAULT_RADIUS_M,
    STATISTICS,
    MonteCarloConfig,
    MonteCarloError,
    MonteCarloPlan,
    MonteCarloResult,
    PopulationMetrics,
    fly_batch,
    plan_montecarlo,
    population_claims,
    summarise,
)
from sim.montecarlo import start_rows as montecarlo_start_rows
from sim.runner import ProgressCallback

DEFAULT_SWEEP_VEHICLES = 20


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file (module docstring); ``grid`` is ``((dotted key, values), ...)``."""

    source: str
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    laws: tuple[str, ...] = ("BB+SMC", "BB+BSMC")
    paths: tuple[str, ...] = ("straight", "circle")
    vehicles: int = DEFAULT_SWEEP_VEHICLES
    radius: float = DEFAULT_RADIUS_M
    duration: float = 60.0
    dt: float = 0.01
    settle: float = DEFAULT_SETTLE_S
    batch: int | None = None
    seeds: tuple[int, ...] = (0,)
    noise_seeds: tuple[int | None, ...] = (None,)
    vehicle: str = "paper_uuv"
    gains: str | None = None

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.grid)


@dataclass(frozen=True)
class SweepPoint:
    """Point ``index`` of a sweep: the gain values (one per grid key), the start seed, the noise
    seed (None: noiseless)."""

    index: int
    gains: tuple[tuple[str, Any], ...]
    seed: int
    noise_seed: int | None

    def label(self) -> str:
        parts = [f"{k.rsplit('.', 1)[-1]}={_cell(v)}" for k, v in self.gains]
        parts.append(f"seed={self.seed}")
        if self.noise_seed is not None:
            parts.append(f"noise={self.noise_seed}")
        return ", ".join(parts)

    def columns(self) -> dict[str, object]:
        """The point's leading table columns: ``point``, each grid key, ``seed``, ``noise_seed``
        (empty when noiseless); a list value is written as JSON."""
        return {"point": self.index, **{k: _cell(v) for k, v in self.gains}, "seed": self.seed,
                "noise_seed": "" if self.noise_seed is None else self.noise_seed}


def _cell(value: Any) -> object:
    return json.dumps(value) if isinstance(value, (list, tuple, dict)) else value


def resolve_sweep_file(name: str | Path) -> Path:
    """``name`` if it is a file, else ``config/sweeps/<name>.yaml`` (the bundled examples)."""
    p = Path(name)
    if p.is_file():
        return p
    bundled = config_file("sweeps", f"{name}.yaml")
    return bundled if bundled.is_file() else p


def _names(section: Section, key: str, default: Sequence[str]) -> tuple[str, ...]:
    values = section.take_list(key, list(default))
    if not values:
        raise section.error(key, "expected at least one name")
    for i, v in enumerate(values):
        if not isinstance(v, str) or not v:
            raise section.error(f"{key}[{i}]", f"expected a name, got {v!r}")
        if values.count(v) > 1:
            raise section.error(key, f"{v!r} is named twice")
    return tuple(values)


def _seeds(section: Section, key: str, default: list[Any], *, allow_null: bool) -> tuple[Any, ...]:
    values = section.take_list(key, default)
    if not values:
        raise section.error(key, "expected at least one seed")
    for i, v in enumerate(values):
        if v is None and allow_null:
            continue
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise section.error(f"{key}[{i}]", f"expected an integer >= 0{' or null' if allow_null else ''}, "
                                               f"got {v!r}")
    if len(set(values)) != len(values):
        raise section.error(key, "a seed is listed twice")
    return tuple(values)


def parse_sweep(data: Mapping[str, Any], source: str) -> SweepSpec:
    """Validate a sweep mapping (module docstring); ConfigError names ``source`` and the key."""
    root = Section(data, source)
    grid_section = root.take_section("grid")
    grid: list[tuple[str, tuple[Any, ...]]] = []
    grid_keys = grid_section.keys()  # a Section is not iterable
    for key in grid_keys:
        values = grid_section.take_list(key)
        parts = key.split(".")
        if not values:
            raise grid_section.error(key, "expected a non-empty list of values")
        if any(not p for p in parts) or parts[0] not in ("kinematic", "dynamic"):
            raise grid_section.error(key, "expected a dotted key of config/controller.yaml under "
                                          "kinematic or dynamic (kinematic.k_a)")
        grid.append((key, tuple(values)))
    grid_section.done()
    keys = [k for k, _ in grid]
    for a in keys:
        for b in keys:
            if a != b and b.startswith(a + "."):
                raise ConfigError(source, f"grid.{b}", f"overlaps grid.{a}")
    batch = root.take_raw("batch", None)
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or batch < 1):
        raise root.error("batch", f"expected a whole number >= 1 of vehicles per task or null, got {batch!r}")
    gains = root.take_raw("gains", None)
    if gains is not None and not isinstance(gains, str):
        raise root.error("gains", f"expected the path of a gains YAML or null, got {gains!r}")
    spec = SweepSpec(
        source=source, grid=tuple(grid),
        laws=tuple(n.upper() for n in _names(root, "laws", SweepSpec.laws)),
        paths=_names(root, "paths", SweepSpec.paths),
        vehicles=root.take_int("vehicles", DEFAULT_SWEEP_VEHICLES, min=1),
        radius=root.take_float("radius", DEFAULT_RADIUS_M, min=0.0),
        duration=root.take_float("duration", 60.0, positive=True),
        dt=root.take_float("dt", 0.01, positive=True),
        settle=root.take_float("settle", DEFAULT_SETTLE_S, min=0.0),
        batch=batch,
        seeds=_seeds(root, "seeds", [0], allow_null=False),
        noise_seeds=_seeds(root, "noise_seeds", [None], allow_null=True),
        vehicle=root.take_str("vehicle", "paper_uuv"),
        gains=gains)
    root.done()
    _check_names(spec)
    for point in expand(spec):
        _check_point(spec, point)
    return spec


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (a path, or a name in config/sweeps)."""
    p = resolve_sweep_file(path)
    return parse_sweep(load_yaml(p), str(p))


def expand(spec: SweepSpec) -> list[SweepPoint]:
    """The sweep's points: the product of the grid's lists (file order, last key fastest), then
    the seeds, then the noise seeds."""
    keys = spec.grid_keys
    combos = itertools.product(*(values for _, values in spec.grid), spec.seeds, spec.noise_seeds)
    return [SweepPoint(i, tuple(zip(keys, combo[:len(keys)], strict=True)), combo[-2], combo[-1])
            for i, combo in enumerate(combos)]


def point_config(spec: SweepSpec, point: SweepPoint) -> MonteCarloConfig:
    """The Monte Carlo of one point."""
    return MonteCarloConfig(vehicles=spec.vehicles, radius=spec.radius, duration=spec.duration,
                            dt=spec.dt, settle=spec.settle, seed=point.seed, paths=spec.paths,
                            laws=spec.laws, vehicle=spec.vehicle, gains=spec.gains,
                            gain_overrides=point.gains, batch=spec.batch, noise_seed=point.noise_seed)


def _check_names(spec: SweepSpec) -> None:
    """The laws are buildable names and the base gains file validates (ConfigError otherwise)."""
    from autopilot.control.registry import controller_names, controller_settings

    for law in spec.laws:
        if law not in controller_names():
            raise ConfigError(spec.source, "laws", f"unknown controller {law!r}; known: "
                                                   f"{', '.join(controller_names())}")
    try:
        base, source = MonteCarloConfig(gains=spec.gains).gains_mapping()
        controller_settings(base, source)
    except ConfigError as exc:
        raise ConfigError(spec.source, "gains", str(exc)) from exc


def _check_point(spec: SweepSpec, point: SweepPoint) -> None:
    """The point's gains validate (ConfigError ``<file>: grid.<key>: ...`` otherwise) and its
    Monte Carlo config is sound (ConfigError naming the sweep key)."""
    from autopilot.control.registry import controller_settings

    config = point_config(spec, point)
    flags = {"--vehicles": "vehicles", "--radius": "radius", "--duration": "duration", "--dt": "dt",
             "--settle": "settle", "--batch": "batch", "unknown path": "paths", "named twice": "laws"}
    try:
        config.validate()
    except MonteCarloError as exc:
        text = str(exc)
        key = next((k for flag, k in flags.items()
                    if text.startswith(flag + " ") or (not flag.startswith("--") and flag in text)), "<root>")
        raise ConfigError(spec.source, key, str(exc)) from exc
    if not point.gains:
        return
    try:
        gains, _ = config.gains_mapping()
        controller_settings(gains, spec.source)
    except ConfigError as exc:
        for key, value in point.gains:
            if exc.key == key or exc.key.startswith((key + ".", key + "[")) or key.startswith(exc.key + "."):
                raise ConfigError(spec.source, f"grid.{key}", f"{exc.problem} (value {value!r})") from exc
        raise


@dataclass(frozen=True)
class SweepResult:
    """Every point's Monte Carlo, ``results[i]`` of ``points[i]``."""

    spec: SweepSpec
    points: tuple[SweepPoint, ...]
    results: tuple[MonteCarloResult, ...]


@dataclass(frozen=True)
class SweepPlan:
    """A sweep split into tasks: each point's plan, and all their tasks in point order."""

    spec: SweepSpec
    points: tuple[SweepPoint, ...]
    plans: tuple[MonteCarloPlan, ...]

    @property
    def tasks(self) -> list[Any]:
        return [t for plan in self.plans for t in plan.tasks]

    @property
    def work(self) -> int:
        return sum(plan.work for plan in self.plans)

    def assemble(self, parts: Sequence[PopulationMetrics]) -> SweepResult:
        results = []
        start = 0
        for plan in self.plans:
            results.append(plan.assemble(parts[start:start + len(plan.tasks)]))
            start += len(plan.tasks)
        if start != len(parts):
            raise ValueError(f"{len(parts)} results for {start} tasks")
        return SweepResult(self.spec, self.points, tuple(results))


def plan_sweep(spec: SweepSpec) -> SweepPlan:
    points = tuple(expand(spec))
    return SweepPlan(spec, points, tuple(plan_montecarlo(point_config(spec, p)) for p in points))


def run_sweep(spec: SweepSpec, progress: ProgressCallback | None = None,
              runner: TaskRunner | None = None) -> SweepResult:
    """Fly every point (``plan_sweep``) on ``runner`` (default: in this process)."""
    plan = plan_sweep(spec)
    tasks = plan.tasks
    parts = (runner or LocalRunner()).run(fly_batch, tasks, [t.work for t in tasks], progress)
    return plan.assemble(parts)


# --- tables ---------------------------------------------------------------------------------------------

def point_columns(spec: SweepSpec) -> list[str]:
    return ["point", *spec.grid_keys, "seed", "noise_seed"]


def summary_columns(spec: SweepSpec) -> list[str]:
    cols = [*point_columns(spec), "path", "law", "vehicles", "converged"]
    for name in METRIC_NAMES:
        names = [f"{name}_{a}" for a in AXES[name]] if name in AXES else [name]
        cols.extend(f"{n}_{stat}" for n in names for stat in STATISTICS)
    return [*cols, *(f"speed_jump_{stat}" for stat in STATISTICS)]


def summary_rows(result: SweepResult) -> list[dict[str, object]]:
    """One row per point x path x law: ``summary_columns`` (module docstring)."""
    rows: list[dict[str, object]] = []
    for point, mc in zip(result.points, result.results, strict=True):
        for name, m in mc.metrics.items():
            path, law = name.split("/", 1)
            row: dict[str, object] = {**point.columns(), "path": path, "law": law, "vehicles": m.size,
                                      "converged": int(m.converged.sum())}
            for key, s in m.summary().items():
                for stat in STATISTICS:
                    value = np.atleast_1d(getattr(s, stat))
                    names = [f"{key}_{a}" for a in AXES[key]] if key in AXES else [key]
                    row.update({f"{n}_{stat}": float(v) for n, v in zip(names, value, strict=True)})
            jump = summarise(m.speed_jump)
            row.update({f"speed_jump_{stat}": float(getattr(jump, stat)) for stat in STATISTICS})
            rows.append(row)
    return rows


def start_columns(spec: SweepSpec) -> list[str]:
    from sim.montecarlo import START_COLUMNS, metric_columns

    return [*point_columns(spec), "path", "law", "start", *START_COLUMNS, *metric_columns()]


def start_rows(result: SweepResult) -> list[dict[str, object]]:
    """One row per point x path x law x start: the point's columns, then the Monte Carlo's."""
    return [{**point.columns(), **row} for point, mc in zip(result.points, result.results, strict=True)
            for row in montecarlo_start_rows(mc)]


def claim_columns(spec: SweepSpec) -> list[str]:
    return [*point_columns(spec), "claim", "verdict", "evidence"]


def claim_rows(result: SweepResult) -> list[dict[str, object]]:
    """One row per point x claim over its population (verdict yes / partly / NO / not measured)."""
    return [{**point.columns(), "claim": c.text, "verdict": c.verdict, "evidence": c.evidence}
            for point, mc in zip(result.points, result.results, strict=True) for c in population_claims(mc)]


def _fmt(x: float) -> str:
    a = abs(x)
    if a != 0 and (a < 0.01 or a >= 1e4):
        return f"{x:.2e}"
    return f"{x:.3g}" if a < 1 else f"{x:.2f}" if a < 100 else f"{x:.0f}"


def format_markdown(result: SweepResult, wall_time_s: float | None = None) -> str:
    """The summary as Markdown: one row per point x path x law (after-settle RMSE median / p95 /
    max, speed jump p95, reversals/s median X/Y/N, converged), then per point the measured claims."""
    spec = result.spec
    head = ["point", *spec.grid_keys, "seed", "noise", "path", "law", "pos RMSE after settle med/p95/max (m)",
            "speed jump p95 (m/s)", "reversals/s median X/Y/N", "converged"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for point, mc in zip(result.points, result.results, strict=True):
        for name, m in mc.metrics.items():
            path, law = name.split("/", 1)
            rmse = summarise(m.pos_rmse_after_settle)
            rev = np.median(m.tau_reversals_per_s, axis=0)
            cells = [str(point.index), *(str(_cell(v)) for _, v in point.gains), str(point.seed),
                     "-" if point.noise_seed is None else str(point.noise_seed), path, law,
                     "/".join(_fmt(float(getattr(rmse, s))) for s in STATISTICS),
                     _fmt(float(np.percentile(m.speed_jump, 95.0))), "/".join(_fmt(float(v)) for v in rev),
                     f"{int(m.converged.sum())}/{m.size}"]
            lines.append("| " + " | ".join(cells) + " |")
    timing = f", {wall_time_s:.1f} s wall time" if wall_time_s is not None else ""
    out = [*lines, "",
           f"{len(result.points)} points x {len(spec.paths)} paths x {len(spec.laws)} laws, {spec.vehicles} "
           f"starts each (disc of {spec.radius:g} m), {spec.duration:g} s at dt {spec.dt:g} s on "
           f"{spec.vehicle}, settle {spec.settle:g} s{timing}", "", "## Claims per point"]
    for point, mc in zip(result.points, result.results, strict=True):
        claims = population_claims(mc)
        measured = [c for c in claims if c.verdict != "not measured"]
        out.append(f"### point {point.index}: {point.label()}")
        out.extend(c.line() for c in measured)
        if len(measured) < len(claims):
            out.append(f"- ({len(claims) - len(measured)} claims not measured: their laws are not "
                       f"in the sweep)")
    return "\n".join(out)


# --- the plot -------------------------------------------------------------------------------------------

PLOT_NAME = "sweep.png"


def _axis_values(values: Sequence[Any]) -> tuple[list[float], list[str] | None]:
    """x positions for a grid key's values: the numbers themselves, else their indices with labels."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
        return [float(v) for v in values], None
    return [float(i) for i in range(len(values))], [str(_cell(v)) for v in values]


def write_sweep_plot(result: SweepResult, out_dir: str | Path) -> Path:
    """One PNG (matplotlib, Agg): per grid key (rows) and path (columns), the median after-settle
    RMS position error (m, log scale; whiskers to the p95) against the key's value, one line per
    law and combination of the other keys, seeds and noise seeds (a single point: one column of
    markers per law). A second row per key: the p95 of the speed jump at engage (m/s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = result.spec
    keys = spec.grid_keys or ("seed",)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2 * len(keys), len(spec.paths),
                             figsize=(5.5 * len(spec.paths), 7.2 * len(keys)), squeeze=False)
    for k_row, key in enumerate(keys):
        values = list(dict(spec.grid)[key]) if key in spec.grid_keys else list(spec.seeds)
        xs, labels = _axis_values(values)
        for col, path in enumerate(spec.paths):
            series: dict[str, list[tuple[float, float, float, float]]] = {}
            for point, mc in zip(result.points, result.results, strict=True):
                gains = dict(point.gains)
                value = gains.get(key, point.seed)
                x = xs[next(i for i, v in enumerate(values) if v == value)]
                others = [f"{k.rsplit('.', 1)[-1]}={_cell(v)}" for k, v in point.gains if k != key]
                if key != "seed" and len(spec.seeds) > 1:
                    others.append(f"seed={point.seed}")
                if len(spec.noise_seeds) > 1:
                    others.append("noiseless" if point.noise_seed is None else f"noise={point.noise_seed}")
                for law in spec.laws:
                    m = mc.metrics[f"{path}/{law}"]
                    rmse = np.maximum(m.pos_rmse_after_settle, 1e-9)
                    label = law + (f" ({', '.join(others)})" if others else "")
                    series.setdefault(label, []).append((x, float(np.median(rmse)),
                                                         float(np.percentile(rmse, 95.0)),
                                                         float(np.percentile(m.speed_jump, 95.0))))
            top, bottom = axes[2 * k_row][col], axes[2 * k_row + 1][col]
            for label, pts in series.items():
                pts.sort()
                px = [p[0] for p in pts]
                med = np.array([p[1] for p in pts])
                p95 = np.array([p[2] for p in pts])
                top.errorbar(px, med, yerr=[np.zeros_like(med), p95 - med], marker="o", capsize=3,
                             label=label)
                bottom.plot(px, [p[3] for p in pts], marker="s", label=label)
            top.set_yscale("log")
            top.set_ylabel(f"pos RMSE after {spec.settle:g} s (m)")
            top.set_title(f"{path}: median, whisker to p95 ({spec.vehicles} starts)")
            bottom.set_ylabel("p95 speed jump at engage (m/s)")
            for ax in (top, bottom):
                ax.set_xlabel(key)
                ax.grid(True, alpha=0.3)
                if labels is not None:
                    ax.set_xticks(xs, labels, rotation=15)
            top.legend(fontsize=7)
    fig.tight_layout()
    path_out = out / PLOT_NAME
    fig.savefig(path_out, dpi=100)
    plt.close(fig)
    return path_out


__all__ = ["SweepPlan", "SweepPoint", "SweepResult", "SweepSpec", "claim_rows", "expand",
           "format_markdown", "load_sweep", "parse_sweep", "plan_sweep", "point_config", "run_sweep",
           "start_rows", "summary_rows", "write_sweep_plot"]
