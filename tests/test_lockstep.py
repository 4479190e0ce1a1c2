"""The lock-stepped SITL (issue 12): one control period of physics per setpoint received, the state
of the new time at once (ended by a SYSTEM_TIME), free-running at real time after a wall-clock
time-out; the service in lockstep (``run --lockstep``) triggers its cycles on those steps and
checks the vehicle's stamps against the stepping it drives (``LockstepClock``).

No timing is asserted: what is checked is which simulated time each step reaches and that two
flights of the same path give the same setpoints, bit for bit.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import Processes, udp_socket
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.service.scheduler import ControlScheduler, LockstepClock, LoopStats
from autopilot.service.vehicle_clock import ClockVerdict, VehicleClock
from autopilot.service.waker import make_waker
from sim.sitl import cli as sitl_cli

PERIOD = 0.01


# ------------------------------------------------------------------------------ the clock

def test_lockstep_clock_believes_the_stepping_it_drives() -> None:
    """A period per setpoint sent, plus real time (the SITL's free-run), plus 50 ms: tighter than
    the wall-clock check's 0.5 s slack, which a lock-stepped pace never reaches (so that check
    alone neither refuses nor bounds it)."""
    clock, normal = LockstepClock(PERIOD), VehicleClock()
    local = 100.0
    for c in (clock, normal):
        assert c.observe(local, 0.0) is ClockVerdict.ACCEPTED
    # 2000 steps in 0.4 s of local time: 20 s of vehicle time, 50x the wall clock
    for k in range(1, 2001):
        local += 0.0001
        clock.setpoint_sent(local)
        local += 0.0001
        assert clock.observe(local, k * PERIOD) is ClockVerdict.ACCEPTED, k
        assert normal.observe(local, k * PERIOD) is ClockVerdict.ACCEPTED, k
    # one setpoint is one period: a stamp 0.3 s ahead is refused (the wall-clock check admits it)
    clock.setpoint_sent(local + 0.0001)
    assert clock.observe(local + 0.0002, 20.3) is ClockVerdict.FUTURE
    assert normal.observe(local + 0.0002, 20.3) is ClockVerdict.ACCEPTED
    assert clock.observe(local + 0.0002, 20.0 + PERIOD) is ClockVerdict.ACCEPTED
    # with no setpoint the vehicle may only free-run at (about) real time
    assert clock.observe(local + 1.0, 20.01 + 1.0) is ClockVerdict.ACCEPTED
    assert clock.observe(local + 1.1, 21.01 + 1.0) is ClockVerdict.FUTURE
    assert clock.rate > 1.0


def test_a_lockstep_time_out_is_not_declared_while_the_step_waits_in_the_socket() -> None:
    """A service descheduled past its time-out finds the vehicle's step waiting in the socket:
    the cycle is the step's (state-triggered), not a timer cycle from the state before it."""
    sched = ControlScheduler(LockstepClock(PERIOD), PERIOD, LoopStats(), lockstep=True,
                             lockstep_timeout=0.01)
    delivered: list[bool] = []

    def pending() -> bool:   # the step's datagram waits until the event loop reads it
        if not delivered:
            asyncio.get_running_loop().call_soon(deliver)
        return not delivered

    def deliver() -> None:
        if not delivered:
            delivered.append(True)
            sched.state("SYSTEM_TIME", 0.02, time.monotonic())

    async def main() -> tuple[float, float, bool]:
        sched._waker = make_waker(asyncio.get_running_loop())
        try:
            # not right after a step (no spin): the wait times out with the datagram unread
            return await sched._lockstep_wait(0.02, False)
        finally:
            sched.close()

    sched.inbound_pending = pending
    t, _, triggered = asyncio.run(main())
    assert delivered and triggered and t == 0.02
    assert sched.stats.overruns == 0


# ------------------------------------------------------------------------------ the SITL

def _server(*extra: str) -> Any:
    parser = argparse.ArgumentParser()
    sitl_cli.add_arguments(parser)
    return sitl_cli.build_server(parser.parse_args(["--listen", "127.0.0.1:0", "--lockstep", *extra]))


class _Client:
    def __init__(self, sock: Any, port: int) -> None:
        self.sock, self.addr = sock, ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=191)
        self.rx = mavlink2.MAVLink(None)
        self.rx.robust_parsing = True

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def until(self, pred: Any, timeout: float = 5.0) -> list[Any]:
        """Messages received until one satisfies ``pred`` (included)."""
        out: list[Any] = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for msg in self.rx.parse_buffer(data) or []:
                out.append(msg)
                if pred(msg):
                    return out
        raise AssertionError(f"nothing matched in {timeout} s; got {[m.get_type() for m in out][-10:]}")


def test_lockstep_sitl_steps_one_period_per_setpoint_then_free_runs() -> None:
    server = _server("--lockstep-timeout", "0.2")
    stop = threading.Event()
    thread = threading.Thread(target=server.run, args=(stop.is_set,), daemon=True)
    thread.start()
    try:
        with udp_socket(timeout=0.05) as sock:
            c = _Client(sock, server.address[1])
            c.send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            c.until(lambda m: m.get_type() == "HEARTBEAT")   # seen at t = 0, before any step
            assert server.vehicle.t == 0.0
            c.send(mavlink2.MAVLink_command_long_message(
                1, 1, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                mavlink2.MAVLINK_MSG_ID_ATTITUDE, 20000, 0, 0, 0, 0, 0))   # 50 Hz
            c.until(lambda m: m.get_type() == "COMMAND_ACK")
            time.sleep(0.5)   # no setpoint yet: it waits at t = 0 (no time-out before the first)
            assert server.vehicle.t == 0.0
            for k in range(1, 41):
                c.send(mavlink2.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
                got = c.until(lambda m: m.get_type() == "SYSTEM_TIME")
                assert got[-1].time_boot_ms == 10 * k, (k, got[-1].time_boot_ms)
                attitude = [m.time_boot_ms for m in got if m.get_type() == "ATTITUDE"]
                assert attitude == ([10 * k] if k % 2 == 0 else []), (k, attitude)  # before the mark
            assert server.lockstep_steps == 40 and server.lockstep_timeouts == 0
            # silent: after the time-out it free-runs at real time, a period per period
            c.until(lambda m: m.get_type() == "SYSTEM_TIME" and m.time_boot_ms >= 600, timeout=5.0)
            assert server.lockstep_timeouts >= 20
            c.send(mavlink2.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))  # locked again
            c.until(lambda m: m.get_type() == "SYSTEM_TIME")
            deadline = time.monotonic() + 5.0
            while server.lockstep_steps < 41 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert server.lockstep_steps == 41
    finally:
        stop.set()
        thread.join(5.0)
        server.close()


def test_the_wall_clock_heartbeat_repeats_the_last_status() -> None:
    """The lock-stepped SITL's extra heartbeat (none for a wall second) is a sign of life with
    the status of the last one: an arming shows first in the 1 Hz heartbeat of simulated time,
    wherever the machine's pace puts the wall-clock one."""
    server = _server()
    try:
        v = server.vehicle
        rx = mavlink2.MAVLink(None)
        first = rx.parse_buffer(b"".join(v.message_now(mavlink2.MAVLINK_MSG_ID_HEARTBEAT)))
        assert first and not first[0].base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        v.armed = True
        again = rx.parse_buffer(b"".join(v.repeat_heartbeat()))
        assert again and again[0].get_type() == "HEARTBEAT"
        assert (again[0].base_mode, again[0].custom_mode, again[0].system_status) == \
            (first[0].base_mode, first[0].custom_mode, first[0].system_status)
        assert again[0].get_seq() != first[0].get_seq()   # a new packet
        news = rx.parse_buffer(b"".join(v.message_now(mavlink2.MAVLINK_MSG_ID_HEARTBEAT)))
        assert news and news[0].base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        assert v.heartbeats_sent == 2
    finally:
        server.close()


def test_lockstep_period_must_be_whole_physics_steps() -> None:
    with pytest.raises(ValueError, match="whole number of physics"):
        _server("--lockstep-period", "0.0125")
    with pytest.raises(ValueError, match="--speed does not apply"):
        _server("--speed", "5")


# ------------------------------------------------------------------------------ flights

def _cycles(record: Path) -> np.ndarray:
    files = sorted(record.glob("*/cycles.csv"))
    assert files, f"no cycle log under {record}"
    return np.genfromtxt(files[-1], delimiter=",", names=True)


def _sent_setpoints(record: Path) -> list[tuple[int, int, int, int]]:
    """(x, y, z, r) of every MANUAL_CONTROL the service sent, from its tlog."""
    tlog = sorted(record.glob("*/service.tlog"))[-1]
    log = mavutil.mavlink_connection(str(tlog))
    out = []
    while (msg := log.recv_match(type="MANUAL_CONTROL")) is not None:
        out.append((msg.x, msg.y, msg.z, msg.r))
    return out


def _fly(procs: Processes, tmp: Path, seconds: float) -> tuple[Any, Any, Path]:
    record = tmp / "rec"
    sitl = procs.sitl("--duration", str(seconds), lockstep=True)
    service = procs.service("--no-mcap", vehicle_port=sitl.port, record=record, lockstep=True,
                            duration=120.0)
    return sitl, service, record


def _assert_same_flights(runs: list[tuple[Any, Any, Path]], seconds: float) -> None:
    """The cycles of the flights proper (vehicle time up to the SITL's end at ``seconds``: after
    it the service waits for its time-out, then cycles on the wall clock), their wrench and pose,
    and every MANUAL_CONTROL sent by then are equal, bit for bit."""
    a, b = (_cycles(r) for _, _, r in runs)
    engaged = [np.flatnonzero(c["engaged"] > 0.5) for c in (a, b)]
    assert engaged[0].size > 500 and engaged[1].size > 500
    assert a["t"][engaged[0][0]] == b["t"][engaged[1][0]], "engaged at different vehicle times"
    assert np.array_equal(a["t"][:engaged[0][0]], b["t"][:engaged[1][0]]), "different start-ups"
    n = int(min(np.count_nonzero(a["t"] <= seconds + 1e-6), np.count_nonzero(b["t"] <= seconds + 1e-6)))
    assert n > 100 * seconds - 5, (n, a["t"][-3:], b["t"][-3:])
    for col in ("t", "tau_x", "tau_y", "tau_n", "x", "y", "psi", "engaged", "failsafe"):
        assert np.array_equal(a[col][:n], b[col][:n]), f"{col} differs at cycle " \
            f"{int(np.argmax(a[col][:n] != b[col][:n]))}"
    gaps = np.diff(a["t"][1:n])   # after the first (unsynced) cycle at t = 0
    assert np.all(np.abs(gaps - PERIOD) < 1e-6), "lockstep cycles skipped a period"
    sa, sb = (_sent_setpoints(r) for _, _, r in runs)
    m = n - 1   # one per cycle (the last one's races the SITL's end)
    assert len(sa) >= m and len(sb) >= m and sa[:m] == sb[:m], "the MANUAL_CONTROL traces differ"


@pytest.mark.integration
@pytest.mark.slow
def test_two_lockstep_flights_give_identical_setpoints(tmp_path: Path) -> None:
    """Two flights of the paper circle at once (each slows the other: the machine's load must not
    matter), 8 s of vehicle time each: the same cycles, the same wrench, the same MANUAL_CONTROL."""
    runs = []
    with Processes(tmp_path) as procs:
        for name in ("a", "b"):
            (tmp_path / name).mkdir()
            runs.append(_fly(procs, tmp_path / name, 8.0))
        for sitl, service, _ in runs:
            sitl.proc.wait(120.0)
            assert service.alive(), service.text()[-2000:]
            assert service.stop() == 0
    _assert_same_flights(runs, 8.0)


def _stall(pids: list[int], done: threading.Event, pause: float = 0.3, between: float = 0.3) -> None:
    """Until ``done``: stop each process in turn (SIGSTOP) for ``pause`` s of wall time, then let it
    go on (SIGCONT) for ``between`` s: a machine so loaded that one process or the other gets no
    CPU for a while, each stall longer than the time-outs lockstep once had (0.1 and 0.2 s)."""
    k = 0
    while not done.wait(between):
        pid = pids[k % len(pids)]
        k += 1
        try:
            os.kill(pid, signal.SIGSTOP)
        except ProcessLookupError:
            continue
        try:
            done.wait(pause)
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)


@pytest.mark.integration
@pytest.mark.slow
def test_stalled_processes_do_not_change_a_lockstep_flight(tmp_path: Path) -> None:
    """Flight b's SITL and service are stopped in turn for 0.3 s of wall time every 0.6 s, from
    start-up to the end (before and after the first step, while either waits for the other);
    flight a flies undisturbed beside it. Both depend on vehicle time only: the same start-up,
    cycles, wrench and MANUAL_CONTROL, bit for bit, and no lockstep time-out on either side."""
    runs = []
    done = threading.Event()
    with Processes(tmp_path) as procs:
        for name in ("a", "b"):
            (tmp_path / name).mkdir()
            runs.append(_fly(procs, tmp_path / name, 6.0))
        sitl_b, service_b, _ = runs[1]
        staller = threading.Thread(target=_stall, args=([sitl_b.pid, service_b.pid], done), daemon=True)
        staller.start()
        try:
            for sitl, _, _ in runs:
                sitl.proc.wait(180.0)
        finally:
            done.set()
            staller.join(5.0)
        for sitl, service, _ in runs:
            assert service.alive(), service.text()[-2000:]
            assert service.stop() == 0
            assert ", 0 free-run" in sitl.text(), sitl.text()[-1000:]
    _assert_same_flights(runs, 6.0)


def _sim_flags(*flags: str) -> list[str]:
    """``flags`` that this SITL knows (``--plant`` arrives with the 6-DOF model)."""
    parser = argparse.ArgumentParser()
    sitl_cli.add_arguments(parser)
    known = {opt for action in parser._actions for opt in action.option_strings}
    out: list[str] = []
    for flag in flags:
        name, _, value = flag.partition("=")
        if name in known:
            out += [name, value]
    return out


@pytest.mark.integration
@pytest.mark.slow
def test_lockstep_flight_agrees_with_the_offline_run(tmp_path: Path) -> None:
    """Noise off, lock-stepped: the live flight's wrench is the offline run's (``sim.runner`` with
    the service's measurement schedule, as the demo's offline reference), once the SITL's
    thruster lag (0.1 s by default; the offline plant has none) is made negligible (1 ms, physics
    at 1 kHz, 3-DOF plant). Both truncate MANUAL_CONTROL to ArduSub's whole-microsecond RC
    overrides (5 stick units at the pilot gain 0.5; ``core.output.manual_axis_mix``); what remains
    is the residual lag, about 0.02 N median (0.2-0.5 N while the offline model mixed the sticks
    unrounded). With the default lag the two differ by ~9 N median (see the report of issue 12)."""
    from autopilot.service.config import load_service_config
    from autopilot.service.wiring import build_autopilot
    from sim.runner import RunSetup, run_many
    from sim.schedule import MeasurementSchedule

    record = tmp_path / "rec"
    with Processes(tmp_path) as procs:
        sitl = procs.sitl("--duration", "10", "--thruster-lag", "0.001", "--rate", "1000",
                          *_sim_flags("--plant=3dof"), lockstep=True)
        service = procs.service("--no-mcap", vehicle_port=sitl.port, record=record, lockstep=True,
                                duration=120.0)
        sitl.proc.wait(120.0)
        assert service.stop() == 0
    c = _cycles(record)
    live = c[np.flatnonzero(c["engaged"] > 0.5)[0]:]
    config = load_service_config(None, {})
    core = build_autopilot(config)
    setup = RunSetup.of(core, schedule=MeasurementSchedule.from_streams(config.streams))
    log = run_many(config.model(), [setup], 9.0, 1.0 / config.rate)[0]
    offline = log.internals.get("tau_cmd", log.tau)
    n = min(len(live), len(log.t))
    assert n > 800
    tau = np.stack([live["tau_x"], live["tau_y"], live["tau_n"]], -1)[:n]
    d = np.abs(tau - offline[:n])
    print(f"live vs offline wrench: median {np.median(d, 0)}, max {d.max(0)} (N, N, N m)")
    assert np.all(d[:3] <= 1e-3 * (1.0 + np.abs(tau[:3]))), (tau[:3], offline[:3])
    assert np.all(np.median(d, 0) < [0.1, 0.1, 0.02]), np.median(d, 0)
