"""Benchmark of the ``compare`` study: wall time of the study (60 s runs at dt 0.01 s).

- ``compare paper runs (14), no plots``: the paper's runs (10 noiseless, 4 noisy of which 2
  through the estimator), metrics included, no output files, on the CLI's default workers
  (``sim.study.default_jobs``: one per CPU, so 2 on the project's machines); that is
  ``compare --claim-seeds 0 --no-actuated`` without its printing;
- ``compare paper runs (14) + plots``: the same, then the PNG figures (``sim.plots``) into a
  temporary directory;
- ``compare default study (72 runs), no plots``: the full default study (the 14, the 48 claim
  runs over 5 seeds and both V_c_dot sources, the 10 actuated runs);
- ``compare noisy claim runs (40), 1 process``: the claim runs through the estimator alone, in
  this process, so a change can be traced to the laws or to the estimator;
- ``runner + core per loop-step (trivial law, 9 loops x 2 vehicles)``: ``sim.runner.run_many``
  flying the paper's 9 loops' shape (noiseless, straight and circle as one batch per loop) with a
  law of negligible cost, per loop-step: what the runner (sensing, log, batched plant) and the
  core (``Autopilot.step``: watchdog, modes, mission reference, output) cost around the law;
- ``paper figures only (12 PNGs)``: ``sim.plots.write_figures`` of the paper runs' logs (flown
  once, in the setup), on the default workers.

Each call is seconds long, so a round is one call and there are few rounds.
"""

from __future__ import annotations

import inspect
import io
import logging
import tempfile
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from autopilot.state import Command, Estimate, Reference
from sim.bench import Case
from sim.study import StudyConfig, all_runs, claim_runs, default_jobs, run_study


def _quiet() -> None:
    logging.getLogger("autopilot.estimation").setLevel(logging.WARNING)


def _paper(plots: bool) -> Callable[[], Callable[[], object]]:
    def setup() -> Callable[[], object]:
        _quiet()
        specs = all_runs()

        def run() -> object:
            result = run_study(specs, StudyConfig(), io.StringIO(), jobs=default_jobs())
            if plots:
                from sim.plots import write_figures
                # An older tree (``bench --baseline``) draws in one process: it has no ``jobs``.
                forks = "jobs" in inspect.signature(write_figures).parameters
                jobs = {"jobs": default_jobs()} if forks else {}
                with tempfile.TemporaryDirectory() as tmp:
                    write_figures(result.logs, tmp, **jobs)
            return result
        return run
    return setup


def _default() -> Callable[[], object]:
    _quiet()
    config = StudyConfig(claim_seeds=5, actuated=True)
    return lambda: run_study(all_runs(), config, io.StringIO(), jobs=default_jobs())


def _noisy_claims() -> Callable[[], object]:
    _quiet()
    config = StudyConfig(claim_seeds=5)
    specs = [s for s in claim_runs(config) if s.noisy]
    # The claim runs' own study: run_study flies the claim runs of its config next to its specs,
    # so fly the 40 as the specs of a study without claims.
    return lambda: run_study(specs, StudyConfig(), io.StringIO(), jobs=1)


class _TrivialLaw:
    """A law of negligible cost (a PD on the pose error, body FRD N, N, N m): what a run costs
    with it is the runner's and the core's own per-step work."""

    name = "trivial"

    def reset(self) -> None:
        """Nothing to forget."""

    def step(self, estimate: Estimate, reference: Reference, dt: float,
             achieved_tau: NDArray[np.float64] | None = None) -> Command:
        """V_c = 0 and tau = 0.1 (eta_r - eta) - 0.5 nu, one internal signal."""
        e = reference.eta - estimate.eta
        tau = 0.1 * e - 0.5 * estimate.nu
        return Command(np.zeros_like(tau), tau, {"e": e})


_OVERHEAD_LOOPS, _OVERHEAD_S = 9, 10.0


def _overhead() -> Callable[[], object]:
    from autopilot.guidance.paths import paper_circle, paper_straight
    from autopilot.vehicle.model import load_vehicle
    from sim.runner import RunSetup, StackedPath, run_many

    model = load_vehicle("paper_uuv")
    path = StackedPath((paper_straight(), paper_circle()))

    def run() -> object:
        setups = [RunSetup(_TrivialLaw(), path, np.zeros((2, 6))) for _ in range(_OVERHEAD_LOOPS)]
        return run_many(model, setups, _OVERHEAD_S, 0.01)
    return run


def _figures_only() -> Callable[[], object]:
    _quiet()
    from sim.plots import write_figures
    logs = run_study(all_runs(), StudyConfig(), io.StringIO(), jobs=default_jobs()).logs
    forks = "jobs" in inspect.signature(write_figures).parameters
    jobs = {"jobs": default_jobs()} if forks else {}

    def run() -> object:
        with tempfile.TemporaryDirectory() as tmp:
            return write_figures(logs, tmp, **jobs)
    return run


CASES: list[Case] = [
    Case("compare paper runs (14), no plots", _paper(False), units=14, unit="run", number=1, repeat=3,
         warmup=False),
    Case("compare paper runs (14) + plots", _paper(True), units=14, unit="run", number=1, repeat=3,
         warmup=False),
    Case("compare default study (72 runs), no plots", _default, units=72, unit="run", number=1, repeat=1,
         warmup=False),
    Case("compare noisy claim runs (40), 1 process", _noisy_claims, units=40, unit="run", number=1,
         repeat=1, warmup=False),
    Case("runner + core per loop-step (trivial law, 9 loops x 2 vehicles)", _overhead,
         units=_OVERHEAD_LOOPS * (round(_OVERHEAD_S / 0.01) + 1), unit="loop-step", number=1, repeat=5),
    Case("paper figures only (12 PNGs)", _figures_only, units=12, unit="figure", number=1, repeat=3),
]
