"""State-triggered cycles (issue 12): a cycle runs as soon as the state sample crossing its
deadline has been handled, with the timer as the fallback (autopilot/service/scheduler.py).

The service runs in-process against a fake vehicle on a loopback UDP socket (heartbeat armed in
MANUAL, ATTITUDE every 10 ms and LOCAL_POSITION_NED every 20 ms, stamped on its own clock). Each
cycle is recorded with the newest state stamp the session had handled when it ran: a
state-triggered service answers the state at its own deadline (stamp = t_k), where the timer
alone answers the one before it. No timing is asserted, only which state each cycle answered
and what woke it.
"""

from __future__ import annotations

import math
import socket
import time
from typing import Any

import pytest
from conftest import RunningService, service_config, udp_socket
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.service.app import CompanionService
from autopilot.service.scheduler import STAMP_TOLERANCE_S, ControlScheduler, LoopStats
from autopilot.service.vehicle_clock import VehicleClock

PERIOD = 0.01
MANUAL = 19


class FakeVehicle:
    """ArduSub as the service sees it: a heartbeat armed in MANUAL and the state streams."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx = mavlink2.MAVLink(None)
        self.rx.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.setpoints: list[Any] = []

    def send(self, msg: Any) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.mav), self.peer)

    def receive(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, TimeoutError):
                return
            self.peer = addr
            for msg in self.rx.parse_buffer(data) or []:
                if msg.get_type() == "MANUAL_CONTROL":
                    self.setpoints.append(msg)

    def heartbeat(self) -> None:
        self.send(mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
            MANUAL, mavlink2.MAV_STATE_ACTIVE, 3))

    def fly(self, seconds: float, k0: int = 0, states: bool = True, phase_ms: int = 0,
            every: int = 1) -> int:
        """Serve ``seconds`` s of wall time from stamp k0 * 10 ms; returns the next k. ``every``
        > 1 sends the state every that many ticks, stamped ``phase_ms`` after the tick's time."""
        t0 = time.monotonic()
        k = k0
        last_hb = -math.inf
        while time.monotonic() - t0 < seconds:
            due = t0 + (k - k0) * PERIOD
            while time.monotonic() < due:
                self.receive()
                time.sleep(0.0005)
            now = time.monotonic()
            if now - last_hb >= 0.5:
                last_hb = now
                self.heartbeat()
            if states and k % every == 0:
                ms = k * 10 + phase_ms
                t = ms / 1000.0
                self.send(mavlink2.MAVLink_attitude_message(ms, 0.0, 0.0, 0.05 * t, 0.0, 0.0, 0.05))
                if k % 2 == 0:
                    self.send(mavlink2.MAVLink_local_position_ned_message(
                        ms, 0.1 * t, 0.0, 5.0, 0.1, 0.0, 0.0))
            k += 1
        self.receive()
        return k


def _record_cycles(service: Any) -> list[tuple[float, float, int, int]]:
    """Wrap the service's cycle: (t, newest state stamp handled, state-, timer-triggered so far)."""
    seen: list[tuple[float, float, int, int]] = []
    newest = {"stamp": -math.inf}
    on_state = service.session.on_state

    def state(mtype: str, stamp: float, local: float) -> None:
        if mtype in ("ATTITUDE", "LOCAL_POSITION_NED"):
            newest["stamp"] = max(newest["stamp"], stamp)
        on_state(mtype, stamp, local)

    service.session.on_state = state
    cycle = service._cycle

    def recorded(t: float, local_now: float, lateness: float, dt: float | None = None) -> None:
        stats = service.stats
        seen.append((t, newest["stamp"], stats.state_triggered, stats.timer_triggered))
        cycle(t, local_now, lateness, dt)

    service._cycle = recorded
    return seen


def _fly(state_trigger: bool, silent_s: float = 0.0, phase_ms: int = 0, every: int = 1
         ) -> tuple[list[tuple[float, float, int, int]], FakeVehicle, Any, int]:
    with udp_socket() as sock:
        sock.setblocking(False)
        port = sock.getsockname()[1]
        config = service_config({"mavlink.url": f"udpout:127.0.0.1:{port}", "telemetry.enabled": False,
                                 "control.state_trigger": state_trigger})
        service = CompanionService(config)
        seen = _record_cycles(service)   # before run(): the scheduler takes the cycle at start
        running = RunningService(service, 30.0)
        vehicle = FakeVehicle(sock)
        deadline = time.monotonic() + 20.0
        while vehicle.peer is None and time.monotonic() < deadline:  # the service talks first
            vehicle.receive()
            time.sleep(0.01)
        assert vehicle.peer is not None, "the service sent nothing"
        try:
            k = vehicle.fly(8.0, phase_ms=phase_ms, every=every)
            mark = len(seen)
            if silent_s:
                vehicle.fly(silent_s, k, states=False)
        finally:
            running.stop()
        return seen[:mark] if not silent_s else seen, vehicle, service, mark


def _answered_own_deadline(seen: list[tuple[float, float, int, int]]) -> float:
    """Share of the last 3 s of cycles that had the state stamped at their own deadline."""
    assert seen, "the service ran no cycle"
    t_end = seen[-1][0]
    window = [(t, stamp) for t, stamp, *_ in seen if t > t_end - 3.0]
    assert len(window) > 100, f"only {len(window)} cycles in the last 3 s"
    return sum(1 for t, stamp in window if stamp >= t - STAMP_TOLERANCE_S) / len(window)


@pytest.mark.integration
def test_each_state_is_answered_without_waiting_for_the_timer() -> None:
    seen, vehicle, service, _ = _fly(state_trigger=True)
    share = _answered_own_deadline(seen)
    stats = service.stats
    print(f"state-triggered: {stats.state_triggered}, timer: {stats.timer_triggered}; cycles "
          f"answering the state at their own deadline: {100 * share:.0f} %")
    assert share > 0.8, f"only {100 * share:.0f} % of the cycles answered the state at their deadline"
    assert stats.state_triggered > 4 * stats.timer_triggered
    assert stats.state_triggered + stats.timer_triggered == stats.cycles
    summary = stats.summary()
    assert summary["state_triggered"] == stats.state_triggered  # reported in the status's loop
    assert vehicle.setpoints, "no MANUAL_CONTROL came back"
    # most state-triggered cycles ran in the callback of the datagram that crossed the deadline
    # (the others: more datagrams waited, or the state came over half a period early)
    print(f"run from the datagram: {stats.from_datagram} of {stats.state_triggered}")
    assert stats.from_datagram > stats.state_triggered // 2


@pytest.mark.integration
def test_a_stream_half_a_period_out_of_phase_is_answered_by_the_cycle_that_holds_it() -> None:
    """ATTITUDE at 50 Hz stamped 5 ms after every second 100 Hz deadline (ArduSub's streams keep
    the phase of their request): the cycle whose period holds the stamp waits for it and runs
    with it. (A fixed half-period grace raced these states and the timer won about one in
    seventy, on the relay bench.)"""
    seen, _, service, _ = _fly(state_trigger=True, phase_ms=5, every=2)
    t_end = seen[-1][0]
    due = [(t, stamp) for t, stamp, *_ in seen
           if t > t_end - 3.0 and round(t / PERIOD) % 2 == 0]   # a stamp at t + 5 ms is due
    assert len(due) > 100, f"only {len(due)} cycles with a state due in the last 3 s"
    share = sum(1 for t, stamp in due if stamp >= t + 0.005 - STAMP_TOLERANCE_S) / len(due)
    print(f"out of phase: {100 * share:.0f} % of the cycles with a state due ran with it; "
          f"state-triggered {service.stats.state_triggered}, timer {service.stats.timer_triggered}")
    assert share > 0.9, f"only {100 * share:.0f} % of the cycles with a state due ran with it"


@pytest.mark.integration
def test_timer_only_loop_is_the_old_one() -> None:
    """control.state_trigger false is the old loop: every cycle on the timer. Whether the state
    stamped at a deadline is in by then is a race with its arrival (printed: about two thirds
    on an idle 2-core machine), so the share is shown, not asserted."""
    seen, _, service, _ = _fly(state_trigger=False)
    share = _answered_own_deadline(seen)
    print(f"timer only: cycles answering the state at their own deadline: {100 * share:.0f} %")
    assert service.stats.state_triggered == 0
    assert service.stats.timer_triggered == service.stats.cycles
    assert service.stats.from_datagram == 0


@pytest.mark.integration
def test_silent_vehicle_still_gets_neutral_on_the_timer() -> None:
    seen, vehicle, _, mark = _fly(state_trigger=True, silent_s=2.0)
    _, _, state_before, timer_before = seen[mark]
    _, _, state_after, timer_after = seen[-1]
    print(f"silent 2 s: {timer_after - timer_before} timer-triggered cycles, "
          f"{state_after - state_before} state-triggered")
    assert state_after == state_before, "a cycle was state-triggered with no state coming"
    assert timer_after - timer_before > 50, "the timer did not keep the loop going"
    late = vehicle.setpoints[-20:]
    assert all((m.x, m.y, m.r, m.z) == (0, 0, 0, 500) for m in late), \
        f"not neutral after the watchdog: {[(m.x, m.y, m.z, m.r) for m in late]}"


# ------------------------------------------------------------------ the scheduler on its own

class _Clock(VehicleClock):
    """A fitted clock at rate 1: vehicle time = local time - offset."""

    def __init__(self, offset: float) -> None:
        super().__init__()
        for i in range(40):
            self.observe(offset + i * 0.1, i * 0.1)


def test_expects_state_from_the_stamps_interval() -> None:
    sched = ControlScheduler(_Clock(time.monotonic() - 10.0), PERIOD, LoopStats())
    assert sched.expects_state(1.0)  # nothing known yet: wait the grace for one
    for k in range(10):  # a 50 Hz stream on a 100 Hz loop: every second cycle has a state
        sched.state("ATTITUDE", 0.02 * k, 0.0)
    assert sched.expects_state(0.20) and not sched.expects_state(0.19)
    assert sched.expects_state(0.22) and not sched.expects_state(0.21)
    assert not sched.expects_state(0.40)  # stopped for 4 intervals: a silent vehicle
    sched.state("SYSTEM_TIME", 5.0, 0.0)  # not a state message: ignored
    assert sched.expects_state(0.20)


def test_the_grace_lasts_past_the_expected_stamp_whatever_the_streams_phase() -> None:
    """ArduSub's streams keep the phase of their request: a 50 Hz ATTITUDE may be due half a
    period after a 100 Hz deadline. The timer waits until half a period past the expected stamp
    (at most 0.9 of a period), so it does not race the state it waits for."""
    sched = ControlScheduler(_Clock(time.monotonic() - 10.0), PERIOD, LoopStats())
    assert sched.state_grace(1.0) == pytest.approx(0.5 * PERIOD)   # the interval not known yet
    for k in range(10):   # stamps in phase with the deadlines
        sched.state("ATTITUDE", 0.02 * k, 0.0)
    assert sched.state_grace(0.20) == pytest.approx(0.5 * PERIOD)
    assert sched.state_grace(0.21) == 0.0   # no state due in this cycle: the timer at once
    out = ControlScheduler(_Clock(time.monotonic() - 10.0), PERIOD, LoopStats())
    for k in range(10):   # half a period out of phase: due 5 ms after the deadline
        out.state("ATTITUDE", 0.005 + 0.02 * k, 0.0)
    assert out.expected_stamp(0.20) == pytest.approx(0.205)
    assert out.state_grace(0.20) == pytest.approx(0.9 * PERIOD)   # past 5 ms, capped
    assert out.state_grace(0.21) == 0.0
    for k in range(10):   # due 2 ms after it
        out.state("ATTITUDE", 1.002 + 0.02 * k, 0.0)
    assert out.state_grace(1.20) == pytest.approx(0.002 + 0.5 * PERIOD)
    timer_only = ControlScheduler(_Clock(time.monotonic() - 10.0), PERIOD, LoopStats(),
                                  state_trigger=False)
    assert timer_only.state_grace(1.0) == 0.0


def test_the_spin_window_brackets_the_expected_state_and_ends_with_the_grace() -> None:
    """``control.state_spin``: the loop polls from a quarter of the window before the expected
    stamp's local moment, for the window, never past the grace; off at 0, and never negative."""
    clock = _Clock(time.monotonic() - 10.0)
    sched = ControlScheduler(clock, PERIOD, LoopStats(), state_spin=0.002)
    sched.inbound_pending = lambda: False
    for k in range(10):
        sched.state("ATTITUDE", 0.005 + 0.02 * k, 0.0)
    moment = clock.local_time(0.205)
    end = clock.local_time(0.20) + sched.state_grace(0.20)
    start, stop = sched._spin_window(sched._awaited_stamp(0.20), end)
    assert start == pytest.approx(moment - 0.0005) and stop == pytest.approx(moment + 0.0015)
    assert sched._spin_window(sched._awaited_stamp(0.20), moment) == pytest.approx((moment - 0.0005, moment))
    assert sched._spin_window(sched._awaited_stamp(0.21), end) is None   # no state due in that period
    off = ControlScheduler(clock, PERIOD, LoopStats())
    off.inbound_pending = lambda: False
    assert off._spin_window(off._awaited_stamp(0.20), end) is None
    with pytest.raises(ValueError, match="state_spin"):
        ControlScheduler(clock, PERIOD, LoopStats(), state_spin=-1.0)
    sched.no_spin()   # under SCHED_FIFO: a poll would starve the core's ordinary processes
    assert sched._spin_window(sched._awaited_stamp(0.20), end) is None and sched.lockstep_spin == 0.0


class _Pending:
    def __init__(self) -> None:
        self.waiting = False

    def __call__(self) -> bool:
        return self.waiting


def _direct_scheduler() -> tuple[ControlScheduler, list[tuple[float, float | None]], _Pending]:
    """A scheduler on a fitted clock (:class:`_Clock`), attached to a datagram hook as the
    service does; its cycles are recorded as (t, dt)."""
    sched = ControlScheduler(_Clock(time.monotonic() - 10.0), PERIOD, LoopStats())
    pending = _Pending()
    sched.inbound_pending = pending
    sched.direct = True
    ran: list[tuple[float, float | None]] = []
    sched._cycle = lambda t, now, lateness, dt: ran.append((t, dt))
    return sched, ran, pending


def test_a_crossing_datagram_runs_its_cycle_in_the_callback() -> None:
    import asyncio

    async def scenario() -> tuple[list[tuple[float, float | None]], ControlScheduler]:
        sched, ran, pending = _direct_scheduler()
        sched._waker = None
        loop = asyncio.get_running_loop()
        now_v = sched.clock.vehicle_time(time.monotonic())
        t = math.ceil(now_v / PERIOD) * PERIOD - PERIOD   # a deadline just gone by
        sched._target = t
        sched._waiting = loop.create_future()
        sched.state("ATTITUDE", t - 0.002, 0.0)   # before the deadline: nothing
        sched.datagram_done()
        assert not ran
        pending.waiting = True                     # crosses it, but more datagrams wait
        sched.state("ATTITUDE", t, 0.0)
        assert not sched._waiting.done(), "in direct mode the datagram hook decides, not state()"
        sched.datagram_done()
        assert not ran
        pending.waiting = False                    # the last datagram of the instant
        sched.datagram_done()
        assert len(ran) == 1 and ran[0][0] >= t - 1e-9
        assert sched._waiting.done(), "the loop task is told the cycle ran"
        assert sched._ran_direct == ran[0][0] and sched._target is None
        sched.datagram_done()                      # one cycle per deadline
        return ran, sched

    ran, sched = asyncio.run(scenario())
    assert len(ran) == 1
    assert sched.stats.state_triggered == 1 and sched.stats.from_datagram == 1
    assert sched.stats.timer_triggered == 0


def test_a_datagram_over_half_a_period_early_leaves_the_cycle_to_the_loop() -> None:
    import asyncio

    async def scenario() -> tuple[list[tuple[float, float | None]], bool]:
        sched, ran, _ = _direct_scheduler()
        loop = asyncio.get_running_loop()
        now_v = sched.clock.vehicle_time(time.monotonic())
        t = math.ceil(now_v / PERIOD) * PERIOD + 3 * PERIOD   # three periods ahead
        sched._target = t
        sched._waiting = loop.create_future()
        sched.state("ATTITUDE", t, 0.0)   # a stamp at the deadline, but far too early locally
        sched.datagram_done()
        return ran, sched._waiting.done()

    ran, woken = asyncio.run(scenario())
    assert not ran, "a cycle ran more than half a period before its deadline"
    assert woken, "the loop task was not woken to wait for the earliest moment"
