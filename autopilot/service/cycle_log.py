"""The per-cycle controller log: one CSV row per control cycle, written off the loop.

``write(row)`` only queues (bounded); a writer thread formats, writes and flushes every
``flush_interval`` s (default 0.5 s), so a crash loses at most that much, the loop never waits on
the disk, and a disk that fails or stalls turns this recorder off without touching the flight
(:class:`autopilot.recorder.BackgroundRecorder`). Columns are given at creation; values
are floats (SI units, frames as named in the column names: ``x,y,psi`` NED; ``u,v,r`` body FRD;
``tau_*`` N / N m).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import IO, Any

from autopilot.recorder import BackgroundRecorder, FailureCallback


class CycleLog(BackgroundRecorder):
    """``cycles.csv``: a header of ``columns``, then one row of floats per :meth:`write`."""

    def __init__(self, path: str | os.PathLike[str], columns: Sequence[str],
                 flush_interval: float = 0.5, max_pending: int = 20_000,
                 on_failure: FailureCallback | None = None) -> None:
        self.columns = tuple(columns)
        self._row_format = ",".join(["%.9g"] * len(self.columns)) + "\n"
        super().__init__(os.fspath(path), flush_interval=flush_interval, max_pending=max_pending,
                         on_failure=on_failure, name="cycle log")

    @property
    def rows(self) -> int:
        """Rows written to the file so far."""
        return self.records

    def write(self, row: Sequence[float]) -> None:
        """Queue one row (as many values as columns: a programming error otherwise)."""
        if len(row) != len(self.columns):
            raise ValueError(f"cycle log row has {len(row)} values for {len(self.columns)} columns")
        self.put(row)

    def _open(self) -> IO[Any]:
        return open(self.path, "w", buffering=1 << 16)

    def _header(self) -> str:
        return ",".join(self.columns) + "\n"

    def _encode(self, records: list[Any]) -> str:
        # one C-level format per row (the writer thread holds the GIL meanwhile)
        fmt = self._row_format
        return "".join([fmt % tuple(r) for r in records])
