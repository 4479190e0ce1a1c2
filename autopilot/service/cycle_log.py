"""The per-cycle controller log: one CSV row per control cycle, written off the loop.

``write(row)`` only appends to a buffer; a writer thread formats and writes it and flushes every
``flush_interval`` s (default 0.5 s), so a crash loses at most that much and the loop never waits
on the disk. Columns are given at creation; values are floats (SI units, frames as named in the
column names: ``x,y,psi`` NED; ``u,v,r`` body FRD; ``tau_*`` N / N m).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Sequence


class CycleLog:
    def __init__(self, path: str | os.PathLike[str], columns: Sequence[str],
                 flush_interval: float = 0.5) -> None:
        self.columns = tuple(columns)
        self._fh = open(path, "w", buffering=1 << 16)  # noqa: SIM115 - closed in close()
        self._fh.write(",".join(self.columns) + "\n")
        self._pending: list[Sequence[float]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._interval = flush_interval
        self.rows = 0
        self._thread = threading.Thread(target=self._run, name="cycle-log", daemon=True)
        self._thread.start()

    def write(self, row: Sequence[float]) -> None:
        if len(row) != len(self.columns):
            raise ValueError(f"cycle log row has {len(row)} values for {len(self.columns)} columns")
        with self._lock:
            self._pending.append(row)

    def _drain(self) -> None:
        with self._lock:
            rows, self._pending = self._pending, []
        if rows:
            self._fh.write("".join(",".join(f"{v:.9g}" for v in r) + "\n" for r in rows))
            self.rows += len(rows)
        self._fh.flush()

    def _run(self) -> None:
        while not self._stop.wait(self._interval):
            self._drain()

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._drain()
        self._fh.close()
