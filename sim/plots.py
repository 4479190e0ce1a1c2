"""PNG figures of the study, matching the paper's Figures 4-12 (matplotlib, Agg backend).

Colours follow the captions: CB green, BB red (velocity commands); SMC cyan, BSMC red and SAT
blue, BSMC red (torque commands). The captions' pairings:

- Fig. 4 / 8: trajectories in the NED plane (x north up, y east right) of every run on the
  straight / circle, with the reference.
- Fig. 5 / 9: velocity commands V_c (body FRD u, v, r), CB+SMC vs BB+SMC (same dynamic law, so
  the difference is the kinematic law). The paper's Fig. 9 caption says "torque" but shows CB vs
  BB, i.e. velocity commands.
- Fig. 6 / 10: torque commands tau (X, Y, N), BB+SMC vs BB+BSMC.
- Fig. 7 / 11: torque commands, BB+SAT vs BB+BSMC.
- Fig. 12: velocity commands on the noisy circle, CB+SAT (green) vs BB+BSMC (red), through the
  estimator; ``fig12b``: their torque commands; ``fig12c``/``fig12d``: the same fed raw measurements.

A figure is written only if all of its runs are in the logs (a subset study writes fewer).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from sim.runner import RunLog

_VEL_LABELS = ("u_c (m/s)", "v_c (m/s)", "r_c (rad/s)")
_TAU_LABELS = ("tau_X (N)", "tau_Y (N)", "tau_N (N m)")
_TRAJ_COLOURS = {"CB+SMC": "tab:green", "BB+SMC": "tab:cyan", "BB+SAT": "tab:blue",
                 "BB+BSMC": "tab:red", "CB+SAT": "tab:olive"}


def _figures() -> list[tuple[str, str, str, Sequence[tuple[str, str]]]]:
    """(file stem, title, kind, [(run name, colour)]) for every figure."""
    out: list[tuple[str, str, str, Sequence[tuple[str, str]]]] = []
    for path, (traj, vel, smc, sat) in (("straight", (4, 5, 6, 7)), ("circle", (8, 9, 10, 11))):
        out.append((f"fig{traj:02d}_{path}_trajectories", f"Fig. {traj}: {path} path tracking",
                    "trajectory", [(f"{path}/{law}", c) for law, c in _TRAJ_COLOURS.items()]))
        out.append((f"fig{vel:02d}_{path}_velocity_CB_vs_BB", f"Fig. {vel}: velocity commands, {path}",
                    "velocity", [(f"{path}/CB+SMC", "tab:green"), (f"{path}/BB+SMC", "tab:red")]))
        out.append((f"fig{smc:02d}_{path}_torque_SMC_vs_BSMC", f"Fig. {smc}: torque commands, {path}",
                    "torque", [(f"{path}/BB+SMC", "tab:cyan"), (f"{path}/BB+BSMC", "tab:red")]))
        out.append((f"fig{sat:02d}_{path}_torque_SAT_vs_BSMC", f"Fig. {sat}: torque commands, {path}",
                    "torque", [(f"{path}/BB+SAT", "tab:blue"), (f"{path}/BB+BSMC", "tab:red")]))
    for scenario, (vel_stem, tq), how in (("circle-noisy", ("fig12", "fig12b"), "estimated state"),
                                          ("circle-noisy-raw", ("fig12c", "fig12d"), "raw measurements")):
        pair = [(f"{scenario}/CB+SAT", "tab:green"), (f"{scenario}/BB+BSMC", "tab:red")]
        out.append((f"{vel_stem}_{scenario}_velocity", f"Fig. 12: velocity commands under noise ({how})",
                    "velocity", pair))
        out.append((f"{tq}_{scenario}_torque", f"torque commands under noise ({how})", "torque", pair))
    return out


def write_figures(logs: Mapping[str, RunLog], out_dir: str | Path, jobs: int = 1) -> list[Path]:
    """Write every figure whose runs are all in ``logs`` (keyed by run name) as PNG; return the paths.

    ``jobs`` > 1 draws the figures in that many forked processes (each a share of them; matplotlib
    is imported there only), where the platform can fork; the files are the same either way."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = [f for f in _figures() if _drawable(logs, f)]
    import multiprocessing

    if jobs <= 1 or len(figures) <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return _write(logs, out, figures)
    ctx = multiprocessing.get_context("fork")
    parts = [figures[i::jobs] for i in range(jobs)]
    procs = [ctx.Process(target=_write, args=(logs, out, part), daemon=True) for part in parts if part]
    for proc in procs:
        proc.start()
    for proc in procs:
        proc.join()
    failed = [p.exitcode for p in procs if p.exitcode != 0]
    if failed:
        raise OSError(f"drawing the figures failed in a worker (exit code {failed[0]})")
    return [out / f"{stem}.png" for stem, _, _, _ in figures]


_Figure = tuple[str, str, str, Sequence[tuple[str, str]]]

# Fixed margins (figure fractions) where ``tight_layout`` would compute them: what it gives for
# these figures, with room for the widest tick labels. A tight layout costs about half of a
# figure's drawing time (it measures every tick label, then the save draws the figure twice).
_TRAJECTORY_MARGINS = {"left": 0.11, "right": 0.975, "bottom": 0.1, "top": 0.94}
_SERIES_MARGINS = {"left": 0.13, "right": 0.98, "bottom": 0.085, "top": 0.95, "hspace": 0.13}


def _drawable(logs: Mapping[str, RunLog], figure: _Figure) -> bool:
    """A trajectory figure needs one of its runs in ``logs``, any other figure all of them."""
    _, _, kind, runs = figure
    present = [name for name, _ in runs if name in logs]
    return bool(present) if kind == "trajectory" else len(present) == len(runs)


def _write(logs: Mapping[str, RunLog], out: Path, figures: Sequence[_Figure]) -> list[Path]:
    """Draw ``figures`` (those whose runs are in ``logs``) into ``out``; return the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []
    for stem, title, kind, runs in figures:
        present = [(name, colour) for name, colour in runs if name in logs]
        if kind == "trajectory":
            if not present:
                continue
        elif len(present) != len(runs):
            continue
        if kind == "trajectory":
            fig, ax = plt.subplots(figsize=(6, 6))
            ref = logs[present[0][0]].reference
            ax.plot(ref[:, 1], ref[:, 0], "k--", lw=1.2, label="reference")
            for name, colour in present:
                st = logs[name].state
                ax.plot(st[:, 1], st[:, 0], color=colour, lw=1.0, label=name.split("/", 1)[1])
            ax.set_xlabel("y east (m)")
            ax.set_ylabel("x north (m)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
            ax.set_title(title)
            fig.subplots_adjust(**_TRAJECTORY_MARGINS)
        else:
            fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
            labels = _VEL_LABELS if kind == "velocity" else _TAU_LABELS
            for name, colour in present:
                log = logs[name]
                series = log.velocity_command if kind == "velocity" else log.tau
                for i, ax in enumerate(axes):
                    ax.plot(log.t, series[:, i], color=colour, lw=0.8, label=name.split("/", 1)[1])
            for ax, label in zip(axes, labels, strict=True):
                ax.set_ylabel(label)
                ax.grid(True, alpha=0.3)
            axes[0].legend(fontsize=8, loc="upper right")
            axes[0].set_title(title)
            axes[-1].set_xlabel("t (s)")
            fig.subplots_adjust(**_SERIES_MARGINS)
        path = out / f"{stem}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written
