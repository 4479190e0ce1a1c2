"""The control loop's schedule: cycles at absolute deadlines on the vehicle's clock, each run as
soon as the state sample that crosses its deadline has been handled.

Cycle k has vehicle time ``t_k = k / rate`` (s), always: the control it computes does not depend
on what woke it. Two things can wake it (both counted in :class:`LoopStats`):

- **a state sample** (state-triggered): the session tells :meth:`ControlScheduler.state` each
  ATTITUDE / LOCAL_POSITION_NED / GLOBAL_POSITION_INT it has fused; once one stamped at or past
  ``t_k`` (to the stamps' whole millisecond) has been handled, and every datagram already in the
  socket has been read too (the other messages of the same instant), the cycle runs at once. A
  setpoint so answers the state it was computed from, instead of waiting up to a period for the
  next timer deadline. A state may wake a cycle at most half a period before its deadline's
  local moment (a burst of stamps cannot run a burst of cycles);
- **the timer** (timer-triggered, the fallback): the deadline's local moment from the fitted
  :class:`VehicleClock`, plus, when a state sample is expected inside the cycle's period (its
  stamp predicted from the newest stamp and the stamps' interval), a grace that lasts until half
  a period after that stamp's moment (at most ``STATE_WAIT_MAX_FRACTION`` of a period; half a
  period while the interval is not known). The stamps' phase is the vehicle's (ArduSub's streams
  keep the phase of their request), so a state may be due anywhere inside the period: a grace of
  a fixed half period raced the state of a stream half a period out of phase, and lost about one
  cycle in seventy to the timer (issue 12, the relay's p99). A silent vehicle still gets its
  cycles (neutral setpoints, the watchdog), on time.

**Poll for the state** (``control.state_spin``, the spin window, s): the loop sleeps until a
quarter of the window before the expected state's moment, then polls the socket (yielding the CPU
between polls, never blocking) until the state has been handled or the window has passed, and
only then sleeps out the rest of the grace. The datagram is then handled the moment it lands,
not after the loop's wake-up (p99 1.63 against 1.95 ms through the relay, issue 12). It does not
make the work faster: a core that went idle runs the next milliseconds 2-3 times slower on our
machines whether or not the loop polls after it woke (docs/performance.md, "Idle cores"; what
helps there is ``control.cpu_wake_latency``). The window costs about its length in CPU per state
sample (2 ms at 50 Hz: 10 % of a core at most, a few % in practice, since the state usually lands
early in it); 0 turns it off.

Periods, graces and the early limit are vehicle seconds, turned into local ones at the clock's
rate (a SITL at ``--speed 5`` has a fifth of the local time for each).

**Straight from the datagram** (:meth:`ControlScheduler.datagram_done`, attached by the service to
its MAVLink endpoint): a state-triggered cycle runs inside the callback of the datagram whose
state crossed its deadline, as soon as that datagram has been handled whole and nothing else
waits in the socket, without a turn of the event loop in between. The cycle's time, its
overrun accounting and what it computes are the same as when the loop task runs it; the task
only moves on to the next deadline.

A deadline already passed is skipped and counted as an overrun, and the skipped time is passed on
as the real ``dt``. Before the clock is fitted the loop ticks on local time so the core still
runs (and sends neutral). The waker (``autopilot.service.waker``: a timerfd on Linux, else a
thread) makes the wake-ups precise.

**Lockstep** (``sitl.lockstep``: the SITL advances one period per setpoint, ``sim --lockstep``;
docs/architecture.md, "Lockstep"): vehicle time is driven by our own setpoints, so there is no
wall-clock deadline. Cycle k runs when the vehicle says it has reached ``t_k``: the lock-stepped
SITL ends every step with a SYSTEM_TIME (after the step's state messages), and that stamp, at or
past ``t_k``, triggers the cycle. The fallback is a wall-clock time-out (``lockstep_timeout``,
then one period per cycle while the vehicle stays silent). A stamp more than a period past
``t_k`` (the SITL free-ran after its own time-out) skips the deadlines in between as overruns.
:class:`LockstepClock` checks the stamps against the expected stepping (a period per setpoint
sent) instead of the wall clock.

A lock-stepped flight depends on vehicle time only, whatever the machine's load: nothing but
the vehicle's step runs a cycle, and a cycle's setpoint steps the vehicle. The time-out is for a
dead vehicle only: a cycle it ran would be computed from the state before the step and step the
SITL once more, so it is long (``LOCKSTEP_TIMEOUT_S``, 2 s, longer than the SITL's own 1 s,
after which it free-runs and its stamps trigger the cycles again), it is declared only once
nothing waits in the socket (a step that came while this process was descheduled is the one
cycled on), and before the first stamp the setpoint that starts the SITL is sent again only
after it (a second one would step a slow SITL twice before the flight begins).
"""

from __future__ import annotations

import asyncio
import bisect
import math
import os
import select
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autopilot.service.vehicle_clock import ClockSample, VehicleClock
from autopilot.service.waker import Waker, make_waker

CycleCallback = Callable[[float, float, float, float | None], None]
"""``cycle(t, local_now, lateness, dt)``: vehicle time t (s), local monotonic time (s), how late
the wake-up was (s), and dt (s) since the previous cycle (None: the nominal period)."""

STATE_TRIGGERS = frozenset({"ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"})
"""The messages whose stamp can trigger a cycle (the state the estimator fuses)."""

LOCKSTEP_TRIGGERS = frozenset({"SYSTEM_TIME"})
"""In lockstep, the end-of-step mark of the SITL (sent after the step's state messages)."""

STAMP_TOLERANCE_S = 0.0005
"""time_boot_ms is whole milliseconds: a stamp within this of ``t_k`` is at ``t_k``."""

STATE_WAIT_FRACTION = 0.5
"""The timer waits this share of a period past an expected state sample's stamp for it (past the
deadline while the stamps' interval is not known)."""

STATE_WAIT_MAX_FRACTION = 0.9
"""The timer never waits more than this share of a period past the deadline (the next cycle's
deadline follows)."""

EARLY_FRACTION = 0.5
"""A state sample may wake a cycle at most this share of a period before its deadline."""

LOCKSTEP_TIMEOUT_S = 2.0
"""Lockstep: wall-clock time-out (s) waiting for the vehicle's step before a timer cycle (a dead
or restarted SITL: module doc). Longer than the SITL's own time-out (``sim --lockstep-timeout``,
1 s), after which a SITL whose companion stalled free-runs and its stamps run the cycles; any
shorter, a SITL merely starved of CPU on a loaded machine would get a cycle computed from the
state before its step, and one step too many."""

LOCKSTEP_FREE_RUN_RATE = 1.5
"""Lockstep: the vehicle may also advance this many vehicle s per local s on its own (the SITL
free-runs at real time after its time-out), with a margin."""

LOCKSTEP_FORWARD_SLACK_S = 0.05
"""Lockstep: how far (vehicle s) a stamp may be past the expected stepping (ms rounding)."""

MAX_DRAIN_YIELDS = 64
"""At most this many event-loop turns to read datagrams already waiting before a cycle."""

STATE_SPIN_S = 0.002
"""The default ``control.state_spin`` window (local s): module doc, "Poll for the state"."""

STATE_SPIN_LEAD = 0.25
"""The spin for an expected state starts this share of the window before its moment."""

LOCKSTEP_SPIN_S = 0.002
"""Lockstep: after a setpoint, poll the socket this long (local s) for the SITL's step before
sleeping in the event loop (a wake-up from epoll costs more than the SITL's step)."""


def _window() -> deque[float]:
    return deque(maxlen=2000)


@dataclass
class LoopStats:
    """Loop timing: counts since start, lateness and compute time of the last 2000 cycles (s).
    ``state_triggered`` / ``timer_triggered``: cycles woken by the state sample crossing their
    deadline / by the timer fallback (module doc); ``cycles`` is their sum. ``from_datagram``:
    the state-triggered cycles run straight from the datagram callback
    (:meth:`ControlScheduler.datagram_done`)."""

    cycles: int = 0
    overruns: int = 0
    state_triggered: int = 0
    timer_triggered: int = 0
    from_datagram: int = 0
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
                "state_triggered": float(self.state_triggered),
                "timer_triggered": float(self.timer_triggered),
                "lateness_p50_ms": lat50 * 1e3, "lateness_p99_ms": lat99 * 1e3,
                "compute_p50_us": com50 * 1e6, "compute_p99_us": com99 * 1e6}


class LockstepClock(VehicleClock):
    """The vehicle clock of a lock-stepped SITL: vehicle time runs as fast as our setpoints step
    it, not at a rate of the local clock. A stamp is believed when it is no further ahead of the
    newest one than ``period`` per setpoint sent since that stamp arrived, plus
    ``LOCKSTEP_FREE_RUN_RATE`` x the elapsed local time (the SITL's free-run), plus
    ``forward_slack``; everything else (reboots, reordering, the fit) is :class:`VehicleClock`'s.
    :attr:`rate` is the rate over the last second (the stream monitor's window), since the
    stepping rate follows the machine's load."""

    RATE_WINDOW_S = 1.0
    RATE_REFRESH_S = 0.1
    """The recent rate is recomputed at most this often (local s): it is read every cycle."""

    def __init__(self, period: float, **kwargs: Any) -> None:
        kwargs.setdefault("forward_slack", LOCKSTEP_FORWARD_SLACK_S)
        super().__init__(**kwargs)
        self.period = period
        self._sends: list[float] = []
        self._recent: tuple[float, float] | None = None   # (local s of the newest sample, rate)

    def setpoint_sent(self, local: float) -> None:
        """A setpoint left at local time ``local`` (s): the vehicle may step one period."""
        sends = self._sends
        sends.append(local)
        if len(sends) > 20000:   # keep the last ~10 s of local time
            del sends[:bisect.bisect_left(sends, local - 10.0)]

    def steps_since(self, local: float) -> int:
        """Setpoints sent after local time ``local`` (s)."""
        return len(self._sends) - bisect.bisect_right(self._sends, local)

    def _reachable(self, last: ClockSample, local: float, vehicle: float) -> bool:
        elapsed = max(0.0, local - last.local)
        allowed = (self.period * self.steps_since(last.local) + LOCKSTEP_FREE_RUN_RATE * elapsed
                   + self.forward_slack)
        return vehicle - last.vehicle <= allowed

    @property
    def rate(self) -> float:
        """Vehicle s per local s over about the last second (the fitted rate before that)."""
        locals_, vehicles = self._locals, self._vehicles
        if len(locals_) < 2:
            return self._rate
        last_local, last_vehicle = locals_[-1], vehicles[-1]
        recent = self._recent
        if recent is not None and 0.0 <= last_local - recent[0] < self.RATE_REFRESH_S:
            return recent[1]
        rate = self._rate
        first = bisect.bisect_left(locals_, last_local - self.RATE_WINDOW_S)
        span = last_local - locals_[first]
        if span >= 0.2 * self.RATE_WINDOW_S and last_vehicle > vehicles[first]:
            rate = (last_vehicle - vehicles[first]) / span
        self._recent = (last_local, rate)
        return rate


def _resolve(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


def socket_pending(sock: Any) -> Callable[[], bool]:
    """A check that datagrams wait on ``sock`` (a socket or anything with ``fileno()``)."""
    def pending() -> bool:
        try:
            readable, _, _ = select.select([sock], [], [], 0)
        except (OSError, ValueError):   # closed
            return False
        return bool(readable)
    return pending


class ControlScheduler:
    """Calls ``cycle`` for every deadline of ``period`` s on ``clock`` until ``stopped()``; see
    the module doc. ``lockstep``: the vehicle's time is driven by our setpoints;
    ``inbound_pending``: says whether datagrams wait in the link's socket (read before a
    state-triggered cycle); ``state_trigger`` false: the timer only (``control.state_trigger``,
    the loop before issue 12; lockstep always triggers on the vehicle's steps); ``state_spin``
    (local s, 0 = off): the window polled for an expected state (``control.state_spin``, module
    doc)."""

    def __init__(self, clock: VehicleClock, period: float, stats: LoopStats, *,
                 lockstep: bool = False, inbound_pending: Callable[[], bool] | None = None,
                 lockstep_timeout: float = LOCKSTEP_TIMEOUT_S, state_trigger: bool = True,
                 state_spin: float = 0.0) -> None:
        self.clock = clock
        self.period = period
        self.stats = stats
        self.lockstep = lockstep
        self.inbound_pending = inbound_pending
        self.lockstep_timeout = lockstep_timeout
        self.state_trigger = state_trigger or lockstep
        if not (math.isfinite(state_spin) and state_spin >= 0.0):
            raise ValueError(f"state_spin must be >= 0 s, got {state_spin}")
        self.state_spin = state_spin
        self.lockstep_spin = LOCKSTEP_SPIN_S
        """Lockstep: how long (local s) to poll for the vehicle's step after a setpoint."""
        self._triggers = (LOCKSTEP_TRIGGERS if lockstep else STATE_TRIGGERS) if self.state_trigger \
            else frozenset()
        self._waker: Waker | None = None
        self._waiting: asyncio.Future[None] | None = None
        self._target: float | None = None
        self._newest = -math.inf          # vehicle s: newest trigger stamp handled
        self._newest_local = -math.inf    # local s: when it was handled
        self._intervals: deque[float] = deque(maxlen=16)
        self._stamp_resets = clock.resets
        self.direct = False
        """True when :meth:`datagram_done` is called after every inbound datagram (the service's
        endpoint): a state-triggered cycle then runs straight from the datagram callback."""
        self._cycle: CycleCallback | None = None
        self._stopped: Callable[[], bool] = lambda: False
        self._t_prev: float | None = None
        self._ran_direct: float | None = None   # vehicle s of the cycle run from a datagram
        self._direct_error: BaseException | None = None
        self.ready: Callable[[], bool] | None = None
        """Lockstep: no cycle (no setpoint, so no step of the SITL) until this is true (the
        session has configured the vehicle: its stream requests, arming and mode then land
        before the first step, at t = 0, and a flight is reproducible from boot)."""

    # -- inputs ------------------------------------------------------------------------------

    def state(self, mtype: str, stamp: float, local: float) -> None:
        """The session handled (fused) a ``mtype`` message stamped ``stamp`` (vehicle s) at local
        time ``local`` (s): wake the waiting cycle if the stamp crosses its deadline."""
        if mtype not in self._triggers:
            return
        if self.clock.resets != self._stamp_resets:   # a new timeline: forget the old stamps
            self._stamp_resets = self.clock.resets
            self._newest = -math.inf
            self._intervals.clear()
        if stamp > self._newest:
            if self._newest > -math.inf and stamp - self._newest > STAMP_TOLERANCE_S:
                self._intervals.append(stamp - self._newest)
            self._newest = stamp
            self._newest_local = local
        target = self._target
        if target is not None and stamp >= target - STAMP_TOLERANCE_S and not self._direct_wait:
            self.wake()

    @property
    def _direct_wait(self) -> bool:
        """The current wait may end in :meth:`datagram_done` (a timed, state-triggered wait with
        the endpoint's datagram hook attached)."""
        return self.direct and not self.lockstep and self.state_trigger

    def datagram_done(self) -> None:
        """An inbound datagram has been handled whole (all its messages fused). If its state
        crossed the awaited deadline, run that cycle here and now, unless more datagrams wait in
        the socket (the next one's call decides) or the deadline is more than
        ``EARLY_FRACTION`` of a period ahead (the loop task waits for it then)."""
        target = self._target
        if target is None or not self._direct_wait or not self._crossed(target):
            return
        pending = self.inbound_pending
        if pending is not None and pending():
            return
        cycle = self._cycle
        if cycle is None or self._stopped() or self._ran_direct is not None:
            self.wake()
            return
        clock, period = self.clock, self.period
        deadline = clock.local_time(target)
        now = time.monotonic()
        if deadline - self._local(EARLY_FRACTION * period) > now:
            self.wake()   # too early: the loop task waits for the earliest moment
            return
        self._target = None   # one cycle per deadline, whatever arrives next
        t = self._skip_missed(target, now)
        self._ran_direct = t
        self.stats.from_datagram += 1
        try:
            self._run_cycle(cycle, t, now, max(0.0, now - deadline), True)
        except BaseException as exc:   # re-raised by the loop task: a failing cycle stops the service
            self._direct_error = exc
        finally:
            self.wake()

    def wake(self) -> None:
        """End the current wait at once (on stop, or on the state sample awaited)."""
        if self._waiting is not None and not self._waiting.done():
            self._waiting.set_result(None)

    def no_spin(self) -> None:
        """Sleep instead of polling (both spins off): for a loop under SCHED_FIFO, whose
        ``sched_yield`` yields to nothing of lower priority, so a poll would starve the core's
        ordinary processes, the SITL among them, for its whole window."""
        self.state_spin = 0.0
        self.lockstep_spin = 0.0

    def close(self) -> None:
        """Stop the waker (its timerfd or thread)."""
        if self._waker is not None:
            self._waker.close()

    # -- helpers -----------------------------------------------------------------------------

    def _crossed(self, t: float) -> bool:
        return self._newest >= t - STAMP_TOLERANCE_S

    def expected_stamp(self, t: float) -> float | None:
        """The stamp (vehicle s) of the state sample expected in ``[t, t + period)``, from the
        newest stamp and the shortest recent interval between stamps; None when none is expected
        there (or the stamps stopped for four intervals: a silent vehicle's cycles are not
        delayed). While the interval is not known yet, ``t`` (one may come at any moment)."""
        if not self._intervals or self._newest == -math.inf:
            return t
        step = min(self._intervals)
        if t - self._newest > 4.0 * step + self.period:   # the stream stopped: nothing to wait for
            return None
        n = max(1, math.ceil((t - STAMP_TOLERANCE_S - self._newest) / step))
        stamp = self._newest + n * step
        return max(t, stamp) if stamp < t + self.period - STAMP_TOLERANCE_S else None

    def expects_state(self, t: float) -> bool:
        """A state sample is expected with a stamp in ``[t, t + period)`` (:meth:`expected_stamp`)."""
        return self.expected_stamp(t) is not None

    def state_grace(self, t: float) -> float:
        """How long (vehicle s) past ``t``'s deadline the timer waits for the state sample expected
        in the cycle's period (0 when none is): until ``STATE_WAIT_FRACTION`` of a period past
        its stamp, at most ``STATE_WAIT_MAX_FRACTION`` of a period."""
        return self._grace(t, self._awaited_stamp(t))

    def _awaited_stamp(self, t: float) -> float | None:
        """The expected stamp the timer waits for in ``t``'s period (None: none, or timer only)."""
        return self.expected_stamp(t) if self.state_trigger else None

    def _grace(self, t: float, stamp: float | None) -> float:
        """:meth:`state_grace` for the awaited ``stamp`` (vehicle s) already predicted."""
        if stamp is None:
            return 0.0
        period = self.period
        return min(stamp - t + STATE_WAIT_FRACTION * period, STATE_WAIT_MAX_FRACTION * period)

    def _local(self, vehicle_s: float) -> float:
        """A span of vehicle time (s) in local seconds, at the clock's rate."""
        rate = self.clock.rate
        return vehicle_s / rate if rate > 0 else vehicle_s

    async def _wait(self, t: float, local_deadline: float) -> None:
        """Until a trigger stamp at or past ``t`` is handled, or local ``local_deadline``. The
        waker times a real vehicle's deadlines (precise); a lockstep time-out needs no
        precision and is the event loop's own timer (no thread hand-off per cycle). A future
        resolved by a state sample is dropped by the waker when it next looks."""
        assert self._waker is not None
        self._target = t
        handle: asyncio.TimerHandle | None = None
        if self.lockstep:
            loop = asyncio.get_running_loop()
            self._waiting = fut = loop.create_future()
            handle = loop.call_at(loop.time() + max(0.0, local_deadline - time.monotonic()),
                                  _resolve, fut)
        else:
            self._waiting = self._waker.wait_until(local_deadline)
        try:
            await self._waiting
        finally:
            self._target = None
            if handle is not None:
                handle.cancel()

    def _waiting_on(self, t: float) -> bool:
        """Nothing has ended the wait for ``t`` yet (its state, a cycle run from a datagram, an
        error of one, or a stop)."""
        return not (self._crossed(t) or self._ran_direct is not None
                    or self._direct_error is not None or self._stopped())

    def _spin_window(self, stamp: float | None, end: float) -> tuple[float, float] | None:
        """The local moments (s) between which to poll for the state awaited at ``stamp``
        (vehicle s, :meth:`_awaited_stamp`; ``state_spin``: from ``STATE_SPIN_LEAD`` of the window
        before its moment), ending at the grace's ``end`` at the latest; None when no state is
        awaited or the spin is off."""
        window = self.state_spin
        if window <= 0.0 or self.inbound_pending is None or stamp is None:
            return None
        start = self.clock.local_time(stamp) - STATE_SPIN_LEAD * window
        stop = min(start + window, end)
        return (start, stop) if stop > start else None

    async def _spin(self, t: float, until: float) -> None:
        """Poll the socket until the state (in lockstep: the step) crossing ``t`` has been
        handled or local ``until``; the CPU is yielded between polls, and the event loop turns
        whenever a datagram waits. With the datagram hook (:meth:`datagram_done`) the spin lasts
        until a datagram has run the cycle: the crossing state's datagram, or the last of those
        waiting behind it. Both spins, for an expected state and for the lock-stepped SITL's
        step."""
        pending = self.inbound_pending
        assert pending is not None
        self._target = t
        direct = self._direct_wait
        try:
            while time.monotonic() < until:
                if self._ran_direct is not None or self._direct_error is not None or self._stopped():
                    break
                crossed = self._crossed(t)
                if crossed and not direct:
                    break
                if pending():
                    # the loop reads it; once the state has crossed ``t``, the datagrams of the
                    # same instant still waiting are read too, and the last one runs the cycle
                    # (datagram_done), as it does when the loop sleeps instead of polling
                    await asyncio.sleep(0)
                elif crossed:
                    break   # the datagram did not run it (too early): the loop task decides
                else:
                    os.sched_yield()
        finally:
            self._target = None

    async def _drain(self) -> None:
        """Let the event loop read what already waits in the socket (the other state messages
        of the same instant) before the cycle."""
        pending = self.inbound_pending
        if pending is None:
            return
        for _ in range(MAX_DRAIN_YIELDS):
            if not pending():
                return
            await asyncio.sleep(0)

    async def _read_pending(self) -> bool:
        """Lockstep, at a time-out: let the event loop read what waits in the socket (this process
        may have been descheduled past the time-out while the vehicle's step came in). True when
        something was waiting (so the time-out is not declared yet)."""
        pending = self.inbound_pending
        if pending is None or not pending():
            return False
        for _ in range(MAX_DRAIN_YIELDS):
            await asyncio.sleep(0)
            if not pending():
                break
        return True

    def _skip_missed(self, t_next: float, now: float) -> float:
        """``t_next`` moved past the deadlines already gone by at local ``now`` (counted as
        overruns)."""
        period = self.period
        late_v = self.clock.vehicle_time(now) - t_next
        if late_v > period:
            missed = int(late_v // period)
            self.stats.overruns += missed
            t_next += missed * period
        return t_next

    def _run_cycle(self, cycle: CycleCallback, t: float, now: float, lateness: float,
                   triggered: bool) -> None:
        """Count the cycle at vehicle time ``t`` (s) by what woke it and run it; ``dt`` since the
        previous one (at most ten periods)."""
        period, stats = self.period, self.stats
        if triggered:
            stats.state_triggered += 1
        else:
            stats.timer_triggered += 1
        t_prev = self._t_prev
        dt = t - t_prev if t_prev is not None and t > t_prev else period
        self._t_prev = t
        cycle(t, now, lateness, min(dt, 10 * period))

    # -- the loop ----------------------------------------------------------------------------

    async def run(self, cycle: CycleCallback, stopped: Callable[[], bool],
                  sleep: Callable[[float], Awaitable[None]]) -> None:
        """The loop (a task): wait for each cycle's trigger, then ``cycle(...)`` (or let
        :meth:`datagram_done` run it)."""
        self._waker = make_waker(asyncio.get_running_loop())
        self._cycle, self._stopped = cycle, stopped
        period = self.period
        clock = self.clock
        stats = self.stats
        t_next: float | None = None
        resets = clock.resets
        last_triggered = True
        unsynced_sent = -math.inf
        while not stopped():
            if not (clock.synced if self.lockstep else clock.fitted):
                t_next = None
                await sleep(period)
                if self.lockstep:
                    if clock.synced or (self.ready is not None and not self.ready()):
                        continue   # synced meanwhile: the next cycle is on the vehicle's steps
                    # one setpoint steps the SITL once: wait for its first stamp rather than step
                    # it again (a second step would depend on the machine's pace)
                    if (time.monotonic() - unsynced_sent < self.lockstep_timeout
                            or await self._read_pending()):
                        continue
                    unsynced_sent = time.monotonic()
                if not stopped():
                    now = time.monotonic()
                    stats.timer_triggered += 1
                    cycle(clock.vehicle_time(now) if clock.synced else 0.0, now, 0.0, None)
                continue
            if t_next is None or resets != clock.resets:
                resets = clock.resets
                self._t_prev = None
                if self.lockstep:
                    latest = clock.latest
                    assert latest is not None  # synced
                    t_next = math.ceil((latest.vehicle - STAMP_TOLERANCE_S) / period) * period
                else:
                    t_next = math.ceil(clock.vehicle_time(time.monotonic()) / period) * period
            if self.lockstep:
                t_next, lateness, last_triggered = await self._lockstep_wait(t_next, last_triggered)
            else:
                waited = await self._timed_wait(t_next)
                if self._direct_error is not None:
                    error, self._direct_error = self._direct_error, None
                    raise error
                if waited is None:   # run from the datagram that crossed it
                    assert self._ran_direct is not None
                    t_next, self._ran_direct = self._ran_direct + period, None
                    continue
                t_next, lateness, last_triggered = waited
            if stopped():
                break
            self._run_cycle(cycle, t_next, time.monotonic(), lateness, last_triggered)
            t_next += period

    async def _timed_wait(self, t_next: float) -> tuple[float, float, bool] | None:
        """A real vehicle (or a free-running SITL): the state sample crossing ``t_next``, or the
        timer; returns (the cycle's vehicle time, lateness s, state-triggered), or None when
        :meth:`datagram_done` ran the cycle meanwhile."""
        clock, period = self.clock, self.period
        deadline = clock.local_time(t_next)
        # Always yield to the event loop, even when late: received datagrams (the state,
        # the vehicle's clock) must be handled between cycles, or a loop that falls behind
        # would starve its own inputs.
        if self._crossed(t_next):
            await asyncio.sleep(0)
        else:
            stamp = self._awaited_stamp(t_next)
            end = deadline + self._local(self._grace(t_next, stamp))
            spin = self._spin_window(stamp, end)
            if spin is not None:
                if spin[0] > time.monotonic():
                    await self._wait(t_next, spin[0])
                if self._waiting_on(t_next):
                    await self._spin(t_next, spin[1])
            if self._waiting_on(t_next):
                if end > time.monotonic():
                    await self._wait(t_next, end)
                else:
                    await asyncio.sleep(0)
        if self._ran_direct is not None or self._direct_error is not None:
            return None
        triggered = self._crossed(t_next)
        if triggered:
            earliest = deadline - self._local(EARLY_FRACTION * period)
            if earliest > time.monotonic():   # never more than half a period early
                assert self._waker is not None
                await self._waker.wait_until(earliest)
            await self._drain()
        now = time.monotonic()
        t_next = self._skip_missed(t_next, now)
        return t_next, max(0.0, now - deadline), triggered

    async def _lockstep_wait(self, t_next: float, last_triggered: bool) -> tuple[float, float, bool]:
        """Lockstep: the vehicle's end-of-step stamp at or past ``t_next``, or the wall-clock
        time-out (then a period per cycle while the vehicle is silent)."""
        period = self.period
        fallback = time.monotonic() + (self.lockstep_timeout if last_triggered else period)
        pending = self.inbound_pending
        if not self._crossed(t_next) and last_triggered and pending is not None and self.lockstep_spin > 0:
            # the SITL answers within a millisecond or two: poll for its step (its SYSTEM_TIME
            # crosses t_next) before sleeping in the event loop, whose wake-up costs more
            await self._spin(t_next, time.monotonic() + self.lockstep_spin)
        if self._crossed(t_next):
            await asyncio.sleep(0)
        else:
            await self._wait(t_next, fallback)
            while not self._crossed(t_next) and not self._stopped() and await self._read_pending():
                if time.monotonic() < fallback:   # woken early (stop, another stamp): wait on
                    await self._wait(t_next, fallback)
        now = time.monotonic()
        if not self._crossed(t_next):
            return t_next, max(0.0, now - fallback), False
        ahead = self._newest - t_next
        if ahead > period - STAMP_TOLERANCE_S:   # the vehicle stepped past deadlines on its own
            missed = int((ahead + STAMP_TOLERANCE_S) // period)
            self.stats.overruns += missed
            t_next += missed * period
        return t_next, max(0.0, now - self._newest_local), True
