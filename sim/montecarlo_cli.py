"""The ``montecarlo`` command: the ``compare`` study's metrics as distributions over start poses.

``uuv-autopilot montecarlo [--vehicles N] [--radius M] [--duration S] [--dt DT] [--settle S]
[--seed N] [--paths straight,circle] [--laws CB+SMC,...] [--vehicle NAME] [--gains YAML]
[--batch N] [--noise-seed N] [--scheduler tcp://HOST:PORT] [--json PATH] [--csv PATH] [--plots DIR]
[--no-progress]``

Draws N starts per path (``sim.montecarlo``: uniform in a disc of radius M around the path's start,
heading uniform, at rest), flies every law on them as one batch of N vehicles, and prints a
Markdown table (median / p95 / max per run and axis) and the paper's claims checked start by start.
``--json`` writes ``sim.montecarlo.result_as_json``; ``--csv`` the table of every start
(``sim.montecarlo.start_rows``: one row per path x law x start); ``--plots`` writes one PNG, the
distributions of the speed jump at engage and of the after-settle RMSE per law. A progress bar
goes to stderr.

``--batch N`` splits each (path, law) population into tasks of N vehicles; ``--scheduler
tcp://HOST:PORT`` runs the tasks on that ``dask.distributed`` cluster (``sim.distributed``; the
workers need this package installed), without it they run here one after another. The numbers
are the same either way, and noiseless also whatever N (``sim.montecarlo``'s docstring).
Exit 2 on a bad argument, 1 if an output cannot be written. Also runnable as
``python -m sim.montecarlo_cli``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from autopilot.config import ConfigError
from sim.distributed import DistributedError
from sim.metrics import DEFAULT_SETTLE_S
from sim.montecarlo import (
    DEFAULT_RADIUS_M,
    DEFAULT_VEHICLES,
    START_COLUMNS,
    MonteCarloConfig,
    MonteCarloError,
    MonteCarloResult,
    fly_tasks,
    format_markdown,
    metric_columns,
    plan_montecarlo,
    result_as_json,
    start_rows,
)
from sim.study import LAWS

PLOT_NAME = "montecarlo_distributions.png"
_COLOURS = {"CB+SMC": "tab:green", "BB+SMC": "tab:cyan", "BB+SAT": "tab:blue", "BB+BSMC": "tab:red",
            "CB+SAT": "tab:olive"}


def _names(text: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(",") if n.strip())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vehicles", type=int, default=DEFAULT_VEHICLES,
                        help=f"starts per path, flown as one batch per law (default {DEFAULT_VEHICLES})")
    parser.add_argument("--radius", type=float, default=DEFAULT_RADIUS_M,
                        help=f"radius (m) of the disc of start positions around the path's start "
                             f"(default {DEFAULT_RADIUS_M:g})")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds per run (default 60)")
    parser.add_argument("--dt", type=float, default=0.01, help="control and plant step, s (default 0.01)")
    parser.add_argument("--settle", type=float, default=DEFAULT_SETTLE_S,
                        help="end of the transient for the position RMSE, s (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draw of starts (default 0)")
    parser.add_argument("--paths", type=_names, default=("straight", "circle"),
                        help="comma-separated paths: straight, circle or a config/paths name "
                             "(default straight,circle)")
    parser.add_argument("--laws", type=_names, default=LAWS,
                        help=f"comma-separated laws KIN+DYN (default {','.join(LAWS)})")
    parser.add_argument("--vehicle", default="paper_uuv", help="vehicle model (default paper_uuv)")
    parser.add_argument("--gains", help="controller gains YAML (default config/controller.yaml)")
    parser.add_argument("--batch", type=int, default=None,
                        help="vehicles per task (default: a whole population per path and law); the "
                             "noiseless numbers do not depend on it")
    parser.add_argument("--noise-seed", type=int, default=None,
                        help="fly with the paper's process and measurement noise, seeded per batch "
                             "(default: noiseless)")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help="run the tasks on this dask.distributed scheduler (needs the [dask] extra); "
                             "default: in this process")
    parser.add_argument("--json", type=Path, help="write the summaries, claims and config as JSON here")
    parser.add_argument("--csv", type=Path, help="write one row per path x law x start here (CSV)")
    parser.add_argument("--plots", type=Path, help=f"write {PLOT_NAME} into this directory")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    config = MonteCarloConfig(vehicles=args.vehicles, radius=args.radius, duration=args.duration,
                              dt=args.dt, settle=args.settle, seed=args.seed, paths=tuple(args.paths),
                              laws=tuple(law.upper() for law in args.laws), vehicle=args.vehicle,
                              gains=args.gains, batch=args.batch, noise_seed=args.noise_seed)
    try:
        plan = plan_montecarlo(config)
        parts, wall = fly_tasks(args.scheduler, plan.tasks,
                                f"{len(plan.tasks)} tasks of <= {plan.config.batch_size} vehicles",
                                quiet=args.no_progress)
        result = plan.assemble(parts)
    except (MonteCarloError, ConfigError, DistributedError) as exc:
        print(f"montecarlo: {exc}", file=sys.stderr)
        return 2
    print(format_markdown(result, wall))
    try:
        if args.json:
            data = result_as_json(result, wall)
            if args.scheduler:
                data["config"]["scheduler"] = args.scheduler  # type: ignore[index]
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(data, indent=2) + "\n")
        if args.csv:
            write_table(args.csv, start_rows(result), ["path", "law", "start", *START_COLUMNS,
                                                       *metric_columns()])
            print(f"wrote {args.csv}", file=sys.stderr)
        if args.plots:
            print(f"wrote {write_distribution_plot(result, args.plots)}", file=sys.stderr)
    except OSError as exc:
        print(f"montecarlo: cannot write the output: {exc}", file=sys.stderr)
        return 1
    return 0


def write_table(path: str | Path, rows: Sequence[Mapping[str, object]], columns: Sequence[str]) -> Path:
    """Write ``rows`` as CSV with a header of ``columns`` (every row has exactly those keys).
    Floats are written with ``repr``, so the file reads back to the same numbers, bit for bit."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(columns), extrasaction="raise", lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return out


def write_distribution_plot(result: MonteCarloResult, out_dir: str | Path) -> Path:
    """One PNG (matplotlib, Agg): per path (columns), box plots per law of the speed jump
    ``max(|u_c|, |v_c|)`` at engage (m/s, body FRD; BB's bound dashed) and of the after-settle RMS
    position error (m, NED, log scale; the convergence threshold dotted). Boxes span the quartiles,
    whiskers the 5th-95th percentiles, dots the starts beyond."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.study import CONVERGED_M

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = result.config.paths
    fig, axes = plt.subplots(2, len(paths), figsize=(5.5 * len(paths), 8), squeeze=False)
    for col, path in enumerate(paths):
        laws = [law for law in result.config.laws if f"{path}/{law}" in result.metrics]
        pops = [result.metrics[f"{path}/{law}"] for law in laws]
        rows = (([p.speed_jump for p in pops], "max(|u_c|, |v_c|) at engage (m/s)"),
                ([np.maximum(p.pos_rmse_after_settle, 1e-9) for p in pops],
                 f"pos RMSE after {result.config.settle:g} s (m)"))
        for row, (data, label) in enumerate(rows):
            ax = axes[row][col]
            box = ax.boxplot(data, whis=(5, 95), patch_artist=True, sym=".")
            ax.set_xticks(range(1, len(laws) + 1), laws, rotation=20)
            for patch, law in zip(box["boxes"], laws, strict=True):
                patch.set_facecolor(_COLOURS.get(law, "tab:gray"))
                patch.set_alpha(0.6)
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
            if row == 0:
                ax.set_title(f"{path}: {result.config.vehicles} starts within {result.config.radius:g} m")
                bound = result.jump_bound.get(path)
                if bound is not None:
                    ax.axhline(bound[0], color="k", ls="--", lw=1, label="BB bound |V_r| + k_a(B_1+B_2)")
                    ax.legend(fontsize=8, loc="upper left")
            else:
                ax.set_yscale("log")
                ax.axhline(CONVERGED_M, color="k", ls=":", lw=1, label=f"{CONVERGED_M:g} m")
                ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    path_out = out / PLOT_NAME
    fig.savefig(path_out, dpi=110)
    plt.close(fig)
    return path_out


def main(argv: list[str] | None = None) -> int:
    """``python -m sim.montecarlo_cli``: the subcommand without the ``uuv-autopilot`` table."""
    parser = argparse.ArgumentParser(prog="montecarlo", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
