"""The ``sweep`` command: a YAML grid of Monte Carlo points (gains, start seeds, noise seeds).

``uuv-autopilot sweep GRID [--out DIR] [--scheduler tcp://HOST:PORT] [--batch N] [--no-progress]``

GRID is a sweep file or the name of one in ``config/sweeps`` (``gains_example``); its format and
the tables are in ``sim/sweep.py``. Prints a Markdown table (one row per point x path x law) and
each point's claims. ``--out DIR`` writes ``sweep_summary.csv`` (point x path x law),
``sweep_starts.csv`` (point x path x law x start), ``sweep_claims.csv`` (point x claim) and
``sweep.png`` (RMSE and speed jump against each grid key). ``--scheduler`` runs the tasks on a
``dask.distributed`` cluster (same numbers as here). A progress bar goes to stderr. Exit 2 on a
bad file or argument, 1 if an output cannot be written. Also ``python -m sim.sweep_cli``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from autopilot.config import ConfigError
from sim.distributed import DistributedError
from sim.montecarlo import MonteCarloError, fly_tasks
from sim.montecarlo_cli import write_table
from sim.sweep import (
    PLOT_NAME,
    claim_columns,
    claim_rows,
    format_markdown,
    load_sweep,
    plan_sweep,
    start_columns,
    start_rows,
    summary_columns,
    summary_rows,
    write_sweep_plot,
)

OUTPUTS = ("sweep_summary.csv", "sweep_starts.csv", "sweep_claims.csv", PLOT_NAME)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("grid", help="a sweep YAML, or the name of one in config/sweeps (gains_example)")
    parser.add_argument("--out", type=Path, help=f"write {', '.join(OUTPUTS)} into this directory")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help="run the tasks on this dask.distributed scheduler (needs the [dask] extra); "
                             "default: in this process")
    parser.add_argument("--batch", type=int, default=None, help="vehicles per task (overrides the file's)")
    parser.add_argument("--no-plot", action="store_true", help=f"with --out, do not draw {PLOT_NAME}")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    try:
        spec = load_sweep(args.grid)
        if args.batch is not None:
            if args.batch < 1:
                raise MonteCarloError(f"--batch must be a whole number >= 1, got {args.batch}")
            spec = dataclasses.replace(spec, batch=args.batch)
        plan = plan_sweep(spec)
        parts, wall = fly_tasks(args.scheduler, plan.tasks,
                                f"{len(plan.points)} points, {len(plan.tasks)} tasks", quiet=args.no_progress)
        result = plan.assemble(parts)
    except (MonteCarloError, ConfigError, DistributedError) as exc:
        print(f"sweep: {exc}", file=sys.stderr)
        return 2
    print(format_markdown(result, wall))
    if args.out:
        try:
            write_table(args.out / OUTPUTS[0], summary_rows(result), summary_columns(spec))
            write_table(args.out / OUTPUTS[1], start_rows(result), start_columns(spec))
            write_table(args.out / OUTPUTS[2], claim_rows(result), claim_columns(spec))
            if not args.no_plot:
                write_sweep_plot(result, args.out)
            print(f"wrote {args.out}/{{{','.join(OUTPUTS[:3 if args.no_plot else 4])}}}", file=sys.stderr)
        except OSError as exc:
            print(f"sweep: cannot write the output: {exc}", file=sys.stderr)
            return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m sim.sweep_cli``: the subcommand without the ``uuv-autopilot`` table."""
    parser = argparse.ArgumentParser(prog="sweep", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
