"""The control loop's schedule: cycles at absolute deadlines on the vehicle's clock.

Cycle k runs at vehicle time ``t_k = k / rate`` (s); its local wall-clock moment comes from the
fitted :class:`VehicleClock`, so a SITL running faster than real time gives the same cycles. A
deadline already passed is skipped and counted as an overrun, and the skipped time is passed on
as the real ``dt``. Before the clock is fitted the loop ticks on local time so the core still
runs (and sends neutral). The waker thread (:class:`DeadlineWaker`) makes the wake-ups precise.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

import numpy as np

from autopilot.service.vehicle_clock import VehicleClock
from autopilot.service.waker import DeadlineWaker

CycleCallback = Callable[[float, float, float, float | None], None]
"""``cycle(t, local_now, lateness, dt)``: vehicle time t (s), local monotonic time (s), how late
the wake-up was (s), and dt (s) since the previous cycle (None: the nominal period)."""


def _window() -> deque[float]:
    return deque(maxlen=2000)


@dataclass
class LoopStats:
    """Loop timing: counts since start, lateness and compute time of the last 2000 cycles (s)."""

    cycles: int = 0
    overruns: int = 0
    lateness: deque[float] = field(default_factory=_window)
    compute: deque[float] = field(default_factory=_window)

    def summary(self) -> dict[str, float]:
        """Counts, and p50/p99 of lateness (ms) and compute time (us). Built on the loop's
        thread once a second: both percentiles from one partial sort per window."""
        def p50_p99(d: deque[float]) -> tuple[float, float]:
            if not d:
                return 0.0, 0.0
            a = np.array(d)
            n = a.size - 1
            i50, i99 = n // 2, (99 * n) // 100
            part = np.partition(a, (i50, i99))
            return float(part[i50]), float(part[i99])
        lat50, lat99 = p50_p99(self.lateness)
        com50, com99 = p50_p99(self.compute)
        return {"cycles": float(self.cycles), "overruns": float(self.overruns),
                "lateness_p50_ms": lat50 * 1e3, "lateness_p99_ms": lat99 * 1e3,
                "compute_p50_us": com50 * 1e6, "compute_p99_us": com99 * 1e6}


class ControlScheduler:
    """Calls ``cycle`` at every deadline of ``period`` s on ``clock`` until ``stopped()``."""

    def __init__(self, clock: VehicleClock, period: float, stats: LoopStats) -> None:
        self.clock = clock
        self.period = period
        self.stats = stats
        self._waker: DeadlineWaker | None = None
        self._waiting: asyncio.Future[None] | None = None

    def wake(self) -> None:
        """End the current wait at once (on stop)."""
        if self._waiting is not None and not self._waiting.done():
            self._waiting.set_result(None)

    def close(self) -> None:
        """Stop the waker thread."""
        if self._waker is not None:
            self._waker.close()

    async def run(self, cycle: CycleCallback, stopped: Callable[[], bool],
                  sleep: Callable[[float], Awaitable[None]]) -> None:
        """The loop (a task): wait for each deadline, then ``cycle(...)``."""
        self._waker = DeadlineWaker(asyncio.get_running_loop())
        period = self.period
        clock = self.clock
        t_next: float | None = None
        t_prev: float | None = None
        resets = clock.resets
        while not stopped():
            if not clock.fitted:
                t_next = None
                await sleep(period)
                if not stopped():
                    now = time.monotonic()
                    cycle(clock.vehicle_time(now) if clock.synced else 0.0, now, 0.0, None)
                continue
            if t_next is None or resets != clock.resets:
                resets = clock.resets
                t_prev = None
                t_next = math.ceil(clock.vehicle_time(time.monotonic()) / period) * period
            deadline = clock.local_time(t_next)
            # Always yield to the event loop, even when late: received datagrams (the state,
            # the vehicle's clock) must be handled between cycles, or a loop that falls behind
            # would starve its own inputs.
            if deadline > time.monotonic():
                self._waiting = self._waker.wait_until(deadline)
                await self._waiting
            else:
                await asyncio.sleep(0)
            if stopped():
                break
            now = time.monotonic()
            late_v = clock.vehicle_time(now) - t_next
            if late_v > period:
                missed = int(late_v // period)
                self.stats.overruns += missed
                t_next += missed * period
            dt = t_next - t_prev if t_prev is not None and t_next > t_prev else period
            cycle(t_next, now, max(0.0, now - deadline), min(dt, 10 * period))
            t_prev = t_next
            t_next += period
