"""The ``montecarlo`` command: the ``compare`` study's metrics as distributions over start poses.

``uuv-autopilot montecarlo [--vehicles N] [--radius M] [--duration S] [--dt DT] [--settle S]
[--seed N] [--paths straight,circle] [--laws CB+SMC,...] [--vehicle NAME] [--gains YAML]
[--json PATH] [--plots DIR] [--no-progress]``

Draws N starts per path (``sim.montecarlo``: uniform in a disc of radius M around the path's start,
heading uniform, at rest), flies every law on them as one batch of N vehicles, and prints a
Markdown table (median / p95 / max per run and axis) and the paper's claims checked start by start.
``--json`` writes ``sim.montecarlo.result_as_json``; ``--plots`` writes one PNG, the distributions
of the speed jump at engage and of the after-settle RMSE per law. A progress bar goes to stderr.
Exit 2 on a bad argument, 1 if an output cannot be written. Also runnable as
``python -m sim.montecarlo_cli``.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path

import numpy as np

from autopilot.config import ConfigError
from sim.metrics import DEFAULT_SETTLE_S
from sim.montecarlo import (
    DEFAULT_RADIUS_M,
    DEFAULT_VEHICLES,
    MonteCarloConfig,
    MonteCarloError,
    MonteCarloResult,
    format_markdown,
    result_as_json,
    run_montecarlo,
)
from sim.study import LAWS, ProgressBar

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
    parser.add_argument("--json", type=Path, help="write the summaries, claims and config as JSON here")
    parser.add_argument("--plots", type=Path, help=f"write {PLOT_NAME} into this directory")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    config = MonteCarloConfig(vehicles=args.vehicles, radius=args.radius, duration=args.duration,
                              dt=args.dt, settle=args.settle, seed=args.seed, paths=tuple(args.paths),
                              laws=tuple(law.upper() for law in args.laws), vehicle=args.vehicle,
                              gains=args.gains)
    try:
        config.validate()
        steps = (round(config.duration / config.dt) + 1) * len(config.paths) * len(config.laws)
        bar = ProgressBar(steps, io.StringIO() if args.no_progress else sys.stderr,
                          label=f"{len(config.paths) * len(config.laws)} batches of {config.vehicles}")
        t0 = time.perf_counter()
        try:
            result = run_montecarlo(config, progress=bar.report)
        finally:
            bar.finish()
        wall = time.perf_counter() - t0
    except (MonteCarloError, ConfigError) as exc:
        print(f"montecarlo: {exc}", file=sys.stderr)
        return 2
    print(format_markdown(result, wall))
    try:
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(result_as_json(result, wall), indent=2) + "\n")
        if args.plots:
            print(f"wrote {write_distribution_plot(result, args.plots)}", file=sys.stderr)
    except OSError as exc:
        print(f"montecarlo: cannot write the output: {exc}", file=sys.stderr)
        return 1
    return 0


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
