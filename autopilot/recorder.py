"""Recording that cannot hurt the flight: a bounded queue drained by a writer thread.

The control loop only appends to a bounded deque (never blocks, never raises, never does I/O).
A writer thread opens the file, writes what is queued and flushes every ``flush_interval`` s.
Whatever the disk does, the flight goes on:

- **full disk, read-only file system, any write error**: the recorder disables itself at the
  first failure. It says so once through ``on_failure(reason)``, and the service turns that into
  an event and a STATUSTEXT. It drops what is queued and takes no more.
- **stalled disk** (a write or an open that does not return): the queue stays bounded (records
  beyond ``max_pending`` are dropped and counted), and :meth:`close` gives up after ``timeout``
  s, leaving the stuck daemon thread behind, so shutdown never waits on the disk.
- **memory**: at most ``max_pending`` records wait at any time.

Subclasses say how to open the file (:meth:`_open`) and how to encode a batch of records
(:meth:`_encode`).

The writer thread shares the GIL with the control loop: it encodes and writes a batch
``chunk`` records at a time (:attr:`BackgroundRecorder.chunk`) and yields the GIL between
chunks (``time.sleep(0)``), so the loop thread, woken by its timer or a datagram, waits for at
most one chunk's encoding instead of the whole half second's (issue 12: the 1 kHz loop).
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

log = logging.getLogger(__name__)

FailureCallback = Callable[[str], None]
"""Called once, from the writer thread, with a one-line reason, when a recorder disables itself."""


class BackgroundRecorder:
    """A file written by its own thread from a bounded queue (module docstring)."""

    chunk = 64
    """Records encoded and written between two yields of the GIL (a subclass may change it)."""

    def __init__(self, path: str | Path, *, flush_interval: float = 0.5, max_pending: int = 100_000,
                 on_failure: FailureCallback | None = None, name: str = "recorder") -> None:
        if not 0 < flush_interval <= 5.0:
            raise ValueError(f"flush_interval must be in (0, 5] s, got {flush_interval}")
        if max_pending < 1:
            raise ValueError(f"max_pending must be >= 1, got {max_pending}")
        self.path = Path(path)
        self.name = name
        self.on_failure = on_failure
        self.failed: str | None = None
        self.dropped = 0
        self.records = 0
        self._interval = flush_interval
        self._max_pending = max_pending
        self._pending: collections.deque[Any] = collections.deque()
        self._stop = threading.Event()
        self._done = threading.Event()
        self._file: IO[Any] | None = None
        self._thread = threading.Thread(target=self._run, name=f"{name}:{self.path.name}", daemon=True)
        self._thread.start()

    # -- the loop's side ------------------------------------------------------------------------

    def put(self, record: Any) -> None:
        """Queue one record; never blocks, never raises (dropped and counted when full or off)."""
        if self.failed is not None or self._stop.is_set():
            self.dropped += 1
            return
        if len(self._pending) >= self._max_pending:
            self.dropped += 1
            return
        self._pending.append(record)

    @property
    def pending(self) -> int:
        """Records queued and not written yet."""
        return len(self._pending)

    def stop(self) -> None:
        """Ask the writer thread to write out what is queued and close (returns at once)."""
        self._stop.set()

    def close(self, timeout: float = 1.5) -> bool:
        """Write out what is queued, close the file; True if done within ``timeout`` s (else the
        writer thread is stuck on the disk and is left behind: shutdown does not wait for it)."""
        self._stop.set()
        done = self._done.wait(max(0.0, timeout))
        if not done:
            log.error("%s %s: the disk did not answer within %.1f s; %d records not written",
                      self.name, self.path, timeout, len(self._pending))
        return done

    # -- what a recorder writes -----------------------------------------------------------------

    def _open(self) -> IO[Any]:
        """Open the file (on the writer thread)."""
        raise NotImplementedError

    def _encode(self, records: list[Any]) -> Any:
        """The bytes or text for a batch of records."""
        raise NotImplementedError

    def _header(self) -> Any:
        """What the file starts with (None: nothing)."""
        return None

    # -- the writer thread ----------------------------------------------------------------------

    def _fail(self, what: str, exc: BaseException) -> None:
        why = getattr(exc, "strerror", None) or exc
        reason = f"{self.name} {self.path}: {what} failed ({why}): recording off"
        self.failed = reason
        self.dropped += len(self._pending)
        self._pending.clear()
        log.error("%s", reason)
        if self.on_failure is not None:
            try:
                self.on_failure(reason)
            except Exception:  # a broken callback must not stop the recorder's own shutdown
                log.exception("%s: failure callback", self.name)

    def _write_pending(self) -> None:
        if self._file is None or self.failed is not None:
            return
        pending, chunk = self._pending, max(1, self.chunk)
        try:
            while pending:
                batch = [pending.popleft() for _ in range(min(chunk, len(pending)))]
                self._file.write(self._encode(batch))
                self.records += len(batch)
                if pending:
                    time.sleep(0)   # let the control loop have the GIL between chunks
            self._file.flush()
        except (OSError, ValueError) as exc:
            self._fail("write", exc)

    def _run(self) -> None:
        try:
            try:
                self._file = self._open()
                header = self._header()
                if header is not None:
                    self._file.write(header)
            except (OSError, ValueError) as exc:
                self._fail("open", exc)
                return
            while not self._stop.wait(self._interval):
                self._write_pending()
            self._write_pending()
        finally:
            if self._file is not None:
                try:
                    self._file.close()
                except (OSError, ValueError) as exc:
                    if self.failed is None:
                        self._fail("close", exc)
            self._done.set()
