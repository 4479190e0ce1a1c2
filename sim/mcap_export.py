"""``compare --mcap DIR``: one MCAP per run of the study, from its ``RunLog`` arrays.

Each file has the service's channels (``autopilot.telemetry.channels``), so the same Foxglove
layout (``docs/foxglove-layout.json``) opens an offline run and a recorded flight; the clock is
the run's time from engage. Batched logs (Monte Carlo) are written one file per vehicle.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

from autopilot.telemetry.mcap_log import write_run_log
from sim.runner import RunLog


def mcap_name(run: str) -> str:
    """A file name for a run name (``BB+BSMC noisy`` -> ``BB+BSMC_noisy.mcap``)."""
    return re.sub(r"[^A-Za-z0-9+._-]+", "_", run).strip("_") + ".mcap"


def write_study_mcaps(logs: Mapping[str, RunLog], out_dir: str | Path) -> list[Path]:
    """Write ``<out_dir>/<run>.mcap`` for every run in ``logs``; return the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name, log in logs.items():
        if log.batch_size is None:
            written.append(write_run_log(out / mcap_name(name), log, name=name))
            continue
        for i in range(log.batch_size):
            written.append(write_run_log(out / mcap_name(f"{name}_{i}"), log.vehicle(i), name=f"{name} #{i}"))
    return written
