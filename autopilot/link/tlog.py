"""A MAVLink telemetry log (.tlog) recorder, as MAVProxy writes it.

Format: a sequence of records, each an 8-byte big-endian unsigned timestamp (microseconds since
the Unix epoch, wall clock, the time the bytes passed through the link) followed by the raw bytes
of one MAVLink packet, with no other framing. pymavlink reads it back with
``mavutil.mavlink_connection("file.tlog")`` and ``mavlogdump.py``.

:class:`TlogWriter` never does file I/O on the caller's thread: ``write`` appends the record to a
bounded queue (non-blocking) and a writer thread moves the records to the file and flushes it
every ``flush_interval_s`` (default 0.5 s), so a crash loses at most that much. If the disk falls
behind by ``max_pending`` records, new records are dropped and counted (``dropped``); a write
that fails turns the recorder off (``failed``) and the flight goes on
(:class:`autopilot.recorder.BackgroundRecorder`).
"""

from __future__ import annotations

import logging
import os
import struct
import time
from collections.abc import Callable
from typing import IO, Any

from autopilot.recorder import BackgroundRecorder, FailureCallback

log = logging.getLogger(__name__)

_STAMP = struct.Struct(">Q")


def tlog_record(raw: bytes, t_s: float) -> bytes:
    """One .tlog record: big-endian uint64 microseconds of ``t_s`` (s, Unix time) + ``raw``."""
    return _STAMP.pack(max(0, int(t_s * 1e6))) + raw


class TlogWriter(BackgroundRecorder):
    """Records raw MAVLink packets in and out to a .tlog file from a background thread."""

    def __init__(self, path: str | os.PathLike[str], *, flush_interval_s: float = 0.5,
                 clock: Callable[[], float] = time.time, max_pending: int = 200_000,
                 on_failure: FailureCallback | None = None) -> None:
        if not 0 < flush_interval_s <= 1.0:
            raise ValueError(f"flush_interval_s must be in (0, 1] s, got {flush_interval_s}")
        self._clock = clock
        self.bytes_written = 0
        super().__init__(os.fspath(path), flush_interval=flush_interval_s, max_pending=max_pending,
                         on_failure=on_failure, name="tlog")

    @property
    def write_errors(self) -> int:
        """1 once a write failed (the recorder is then off), else 0."""
        return int(self.failed is not None)

    def write(self, raw: bytes) -> None:
        """Queue one packet, time-stamped now; never blocks, never raises."""
        self.put(tlog_record(raw, self._clock()))

    def _open(self) -> IO[Any]:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        return open(self.path, "ab")

    def _encode(self, records: list[Any]) -> bytes:
        data = b"".join(records)
        self.bytes_written += len(data)
        return data

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close(timeout=5.0)
