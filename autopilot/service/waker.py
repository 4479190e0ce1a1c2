"""Precise wake-ups for an asyncio loop: a thread sleeps to each absolute deadline.

The default event loop rounds its timeouts up to whole milliseconds (epoll), so a control loop
that sleeps with ``asyncio.sleep`` wakes 1-2 ms late: at 500 cycles per second (a SITL vehicle
at 5x) that is most of the period. :class:`DeadlineWaker` sleeps in a thread with
``time.sleep`` (nanosecond timer) and resolves the awaited future with
``call_soon_threadsafe``, which wakes the loop at once (docs/ardusub.md: p99 ~0.4 ms against ~2.3 ms).
One consumer at a time awaits one deadline; times are local monotonic seconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time


def _resolve(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


class DeadlineWaker:
    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._cond = threading.Condition()
        self._pending: tuple[float, asyncio.Future[None]] | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="deadline-waker", daemon=True)
        self._thread.start()

    def wait_until(self, deadline: float) -> asyncio.Future[None]:
        """A future (of the loop) resolved at local monotonic time ``deadline``; at once if past."""
        fut: asyncio.Future[None] = self._loop.create_future()
        if self._closed or deadline <= time.monotonic():
            fut.set_result(None)
            return fut
        with self._cond:
            self._pending = (deadline, fut)
            self._cond.notify()
        return fut

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                deadline, fut = self._pending  # type: ignore[misc]
                self._pending = None
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            try:
                self._loop.call_soon_threadsafe(_resolve, fut)
            except RuntimeError:  # the loop is closed: nobody waits any more
                return

    def close(self) -> None:
        with self._cond:
            self._closed = True
            pending, self._pending = self._pending, None
            self._cond.notify()
        if pending is not None:
            with contextlib.suppress(RuntimeError):  # the loop is closed: nobody waits any more
                self._loop.call_soon_threadsafe(_resolve, pending[1])
        self._thread.join(timeout=2.0)
