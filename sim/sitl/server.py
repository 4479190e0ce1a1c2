"""The SITL vehicle's UDP loop: moves datagrams, keeps the pace of the simulated clock.

The simulated clock advances in fixed physics steps ``dt = 1 / rate``; step k is due at wall time
``start + k dt / speed`` (monotonic clock). Between steps the loop waits on the socket and hands
every datagram to the vehicle (``SitlVehicle.handle_datagram``); at each step it runs the vehicle
(``SitlVehicle.step``), records the truth and sends what the vehicle produced. If the machine
cannot keep up, the pace is re-based rather than bursting to catch up (counted in ``overruns``).

Peers: ``udpin``-style, the vehicle answers whoever talked to it in the last ``PEER_TIMEOUT``
seconds (up to ``MAX_PEERS``; only a sender of valid MAVLink becomes one, and a full table
refuses newcomers rather than dropping its peers), and ``udpout``-style it always sends to the
``out`` address.
Everything the vehicle sends goes to every peer (a MAVLink link is a broadcast medium); the
packets of one step (or of one reply) go out together, in order, in as few datagrams of at most
``MAX_DATAGRAM`` bytes as they fit in, as ArduPilot's UDP link batches them (:func:`coalesce`):
one wake-up of the companion per step instead of one per message.

**Lockstep** (``lockstep`` = a control period, ``sim --lockstep``): the simulated clock advances
one period (``--lockstep-period``, default 0.01 s = the service's 100 Hz; the physics substeps at
its own ``1 / rate`` inside it) per setpoint received (MANUAL_CONTROL, RC_CHANNELS_OVERRIDE,
SET_POSITION_TARGET_LOCAL_NED: ``SitlVehicle.setpoints_received``; the scripted pilot's do not
count), and the state for the new time goes out at once, ended by a SYSTEM_TIME stamped with it
(the end-of-step mark the service's lockstep cycles wait for). Datagrams are read one at a time
up to the next setpoint, so each setpoint is flown for exactly its own period. Without a
setpoint for ``lockstep_timeout`` s of wall time (1 s) the vehicle free-runs at real time, a
period per period, until one arrives: a dead companion still meets the override expiry (3 s of
simulated time) and the failsafes on a clock that moves. The time-out is the one place where the
wall clock enters a lock-stepped flight, so it is long: a companion merely starved of CPU on a
loaded machine (tens of ms, a few hundred at worst) is waited for, and the socket is read once
more before the time-out is declared (a setpoint that came while this process was descheduled
is the one stepped on). Before its first setpoint the vehicle waits at t = 0 (answering each new
peer with a HEARTBEAT), so that the companion's stream requests, arming and mode all land at
t = 0 and a flight is reproducible from boot. Slower than real time, the 1 Hz HEARTBEAT of
simulated time would be rarer than a peer's link time-out on its own clock: a lock-stepped
vehicle then also sends one when none went out for a wall second, repeating the status of the
last one (``SitlVehicle.repeat_heartbeat``), so that where the machine's pace puts it in the
simulated time changes nothing the companion learns. Flights are then deterministic and as
fast as the two processes allow; ``--speed`` does not apply.

``ScriptedPilot``: inputs on the simulated clock (arm, MANUAL_CONTROL, RC overrides), fed to the
vehicle as MAVLink packets from the GCS id before the step they are due at. Real UDP inputs arrive
at wall-clock moments; scripted ones make a run reproducible at any ``--speed``.
"""

from __future__ import annotations

import json
import logging
import math
import os
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.ardusub.rc import RC_IGNORE
from autopilot.ardusub.signing import setup_signing
from sim.sitl.truth import TruthRecorder
from sim.sitl.vehicle import SitlVehicle

log = logging.getLogger(__name__)

PEER_TIMEOUT = 10.0       # s wall: forget a udpin peer that went quiet
MAX_PEERS = 8
MAX_DATAGRAMS_PER_WAIT = 2000
MAX_DATAGRAM = 1200       # bytes: the packets of one step or reply go out together, up to this
MAX_LAG = 0.25            # s wall behind schedule before re-basing the pace
LOCKSTEP_TIMEOUT = 1.0    # s wall without a setpoint before a lock-stepped vehicle free-runs
LOCKSTEP_POLL = 0.05      # s wall: a lock-stepped wait checks should_stop this often
LOCKSTEP_HEARTBEAT_WALL = 1.0  # s wall: a lock-stepped vehicle heartbeats at least this often
LOCKSTEP_SPIN = 0.002     # s wall: a lock-stepped vehicle polls this long for the next setpoint
GCS_COMPONENT = 190       # MAV_COMP_ID_MISSIONPLANNER, the scripted pilot's component


@dataclass(frozen=True)
class ScriptEvent:
    """One scripted input at simulated time ``t`` (s): ``kind`` is "arm", "disarm", "manual"
    (``values`` = x, y, z, r as MANUAL_CONTROL) or "rc" (``values`` = chan1..8 as
    RC_CHANNELS_OVERRIDE); repeated every ``every`` s until ``until`` when both are given."""

    t: float
    kind: str
    values: tuple[int, ...] = ()
    every: float = 0.0
    until: float = 0.0

    def times(self) -> list[float]:
        if self.every > 0 and self.until > self.t:
            n = math.floor((self.until - self.t) / self.every + 1e-9)
            return [self.t + i * self.every for i in range(n + 1)]
        return [self.t]


def load_script(path: str | Path) -> list[ScriptEvent]:
    """A JSON list of events, e.g. ``[{"t": 0, "arm": true}, {"t": 0.1, "manual": [600, 0, 500,
    0], "every": 0.1, "until": 2.0}, {"t": 3, "rc": [0, 0, 0, 1600, 1500, 1500, 0, 0]}]``."""
    raw = json.loads(Path(path).read_text())
    if not isinstance(raw, list):
        raise ValueError(f"{path}: expected a JSON list of events")
    events: list[ScriptEvent] = []
    for i, item in enumerate(raw):
        if not isinstance(item, dict) or "t" not in item:
            raise ValueError(f"{path}: event {i}: expected an object with a time 't'")
        t = float(item["t"])
        every, until = float(item.get("every", 0.0)), float(item.get("until", 0.0))
        if "arm" in item:
            events.append(ScriptEvent(t, "arm" if item["arm"] else "disarm"))
        elif "manual" in item:
            events.append(ScriptEvent(t, "manual", tuple(int(v) for v in item["manual"]), every, until))
        elif "rc" in item:
            events.append(ScriptEvent(t, "rc", tuple(int(v) for v in item["rc"]), every, until))
        else:
            raise ValueError(f"{path}: event {i}: expected one of 'arm', 'manual', 'rc'")
    return events


class ScriptedPilot:
    """Turns script events into MAVLink packets from the GCS, due on the simulated clock."""

    def __init__(self, events: list[ScriptEvent], gcs_system_id: int, target_system: int,
                 signing_key: bytes | None = None, signing_timestamp: int = 0) -> None:
        self._due = sorted(((t, e) for e in events for t in e.times()), key=lambda te: te[0])
        self._next = 0
        self._target = target_system
        self._packets: list[bytes] = []
        self._mav = mavlink.MAVLink(self, gcs_system_id, GCS_COMPONENT)
        if signing_key is not None:
            setup_signing(self._mav, signing_key, link_id=1, timestamp=signing_timestamp)

    def write(self, data: bytes) -> None:
        self._packets.append(bytes(data))

    def due(self, t: float) -> list[bytes]:
        """Packets of every event due at or before simulated time ``t`` (s)."""
        while self._next < len(self._due) and self._due[self._next][0] <= t + 1e-9:
            e = self._due[self._next][1]
            self._next += 1
            if e.kind in ("arm", "disarm"):
                self._mav.send(self._mav.command_long_encode(
                    self._target, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                    1.0 if e.kind == "arm" else 0.0, 0, 0, 0, 0, 0, 0))
            elif e.kind == "manual":
                x, y, z, r = (list(e.values) + [0, 0, 500, 0][len(e.values):])[:4]
                self._mav.send(self._mav.manual_control_encode(self._target, x, y, z, r, 0))
            else:
                ch = (list(e.values) + [RC_IGNORE] * 8)[:8]
                self._mav.send(self._mav.rc_channels_override_encode(self._target, 1, *ch))
        out, self._packets = self._packets, []
        return out


def coalesce(packets: list[bytes], limit: int = MAX_DATAGRAM) -> list[bytes]:
    """The packets joined, in order, into as few datagrams of at most ``limit`` bytes as they
    fit in (a packet is never split; one longer than ``limit`` goes alone)."""
    if len(packets) < 2:
        return packets
    out: list[bytes] = []
    chunk: list[bytes] = []
    size = 0
    for pkt in packets:
        if chunk and size + len(pkt) > limit:
            out.append(b"".join(chunk))
            chunk, size = [], 0
        chunk.append(pkt)
        size += len(pkt)
    out.append(b"".join(chunk))
    return out


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); raises ValueError with the reason."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def process_cpu_seconds(pid: int | None = None) -> float:
    """User + system CPU time (s) of a process from /proc/<pid>/stat (Linux)."""
    stat = Path(f"/proc/{pid or os.getpid()}/stat").read_text()
    fields = stat[stat.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class SitlServer:
    """Runs a ``SitlVehicle`` on a UDP socket at ``speed`` times real time."""

    def __init__(self, vehicle: SitlVehicle, listen: tuple[str, int] | None,
                 out: tuple[str, int] | None = None, speed: float = 1.0, rate: float = 200.0,
                 truth: TruthRecorder | None = None, script: ScriptedPilot | None = None,
                 duration: float | None = None,
                 status: Callable[[str], None] | None = None,
                 lockstep: float | None = None, lockstep_timeout: float = LOCKSTEP_TIMEOUT) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be > 0, got {speed}")
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"physics rate must be > 0 Hz, got {rate}")
        self.substeps = 0
        if lockstep is not None:
            if not (math.isfinite(lockstep) and lockstep > 0):
                raise ValueError(f"lockstep period must be > 0 s, got {lockstep}")
            self.substeps = round(lockstep * rate)
            if self.substeps < 1 or abs(self.substeps / rate - lockstep) > 1e-9:
                raise ValueError(f"lockstep period {lockstep:g} s must be a whole number of physics "
                                 f"steps (1/{rate:g} s)")
            if not (math.isfinite(lockstep_timeout) and lockstep_timeout > 0):
                raise ValueError(f"lockstep time-out must be > 0 s, got {lockstep_timeout}")
        self.lockstep = lockstep
        self.lockstep_timeout = lockstep_timeout
        self.lockstep_steps = 0
        """Lockstep: periods stepped on a setpoint."""
        self.lockstep_timeouts = 0
        """Lockstep: periods free-run because no setpoint came in time."""
        self._consumed = 0
        self._heartbeat_wall = -math.inf
        self._heartbeats_seen = 0
        self.vehicle = vehicle
        self.speed = speed
        self.dt = 1.0 / rate
        self.truth = truth
        self.script = script
        self.duration = duration
        self.status = status
        self.out = out
        self.overruns = 0
        self.send_errors = 0
        self._peers: dict[tuple[str, int], float] = {}
        self.peers_refused = 0
        family = socket.AF_INET6 if listen and ":" in listen[0] else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        if listen is not None:
            self.sock.bind(listen)
        self.address: tuple[str, int] = self.sock.getsockname()[:2]

    def close(self) -> None:
        self.sock.close()

    def _send(self, packets: list[bytes]) -> None:
        if not packets:
            return
        now = time.monotonic()
        for addr, heard in list(self._peers.items()):
            if now - heard > PEER_TIMEOUT:
                del self._peers[addr]
        targets = list(self._peers)
        if self.out is not None and self.out not in self._peers:
            targets.append(self.out)
        datagrams = coalesce(packets)
        for addr in targets:
            for data in datagrams:
                try:
                    self.sock.sendto(data, addr)
                except OSError:
                    self.send_errors += 1

    def _drain(self, until_setpoint: bool = False) -> bool:
        """Hand every waiting datagram to the vehicle; with ``until_setpoint``, stop after the
        first one that held a setpoint (True then)."""
        vehicle = self.vehicle
        for _ in range(MAX_DATAGRAMS_PER_WAIT):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return False
            except OSError:  # e.g. ICMP port unreachable reported on a later recv
                self.send_errors += 1
                continue
            addr = addr[:2]
            before = vehicle.setpoints_received
            replies = vehicle.handle_datagram(data)
            if addr in self._peers:
                self._peers[addr] = time.monotonic()
            elif self.vehicle.last_datagram_valid:
                # A sender becomes a peer only by speaking valid MAVLink, and a full table keeps
                # the peers it has (they leave after PEER_TIMEOUT of silence): garbage from many
                # ports cannot push the ground station or the companion out.
                if len(self._peers) < MAX_PEERS:
                    self._peers[addr] = time.monotonic()
                    if self.lockstep is not None and self.lockstep_steps + self.lockstep_timeouts == 0:
                        # still at t = 0, waiting for the first setpoint: let the newcomer
                        # see the vehicle (its link comes up, it configures, then it steps)
                        replies += vehicle.message_now(mavlink.MAVLINK_MSG_ID_HEARTBEAT)
                else:
                    self.peers_refused += 1
            self._send(replies)
            if until_setpoint and vehicle.setpoints_received > before:
                return True
        return False

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Run until ``should_stop()`` or until ``duration`` simulated seconds have passed."""
        if self.lockstep is not None:
            self._run_lockstep(should_stop)
            return
        wall0 = time.monotonic()
        step = 0
        next_status = wall0 + 1.0
        cpu0, cpu_wall0 = process_cpu_seconds(), wall0
        while not should_stop():
            if self.duration is not None and self.vehicle.t >= self.duration - 1e-9:
                break
            deadline = wall0 + (step + 1) * self.dt / self.speed
            while True:
                wait = deadline - time.monotonic()
                if wait <= 0:
                    break
                readable, _, _ = select.select([self.sock], [], [], wait)
                if readable:
                    self._drain()
            self._drain()
            if self.script is not None:
                for pkt in self.script.due(self.vehicle.t):
                    self._send(self.vehicle.handle_datagram(pkt))
            packets = self.vehicle.step(self.dt)
            step += 1
            self._send(packets)
            if self.truth is not None:  # after the send: the companion computes meanwhile
                self.truth.record(self.vehicle.state, self.vehicle.pwm,
                                  self.vehicle.plant.current.at(self.vehicle.t))
            now = time.monotonic()
            if now - deadline > MAX_LAG:
                self.overruns += 1
                wall0 = now - step * self.dt / self.speed
            if self.status is not None and now >= next_status:
                cpu = process_cpu_seconds()
                load = (cpu - cpu0) / max(now - cpu_wall0, 1e-9)
                cpu0, cpu_wall0 = cpu, now
                self.status(f"{self.vehicle.status_line()} peers={len(self._peers)} "
                            f"overruns={self.overruns} cpu={100 * load:.0f}%")
                next_status = now + 1.0

    # -- lockstep --------------------------------------------------------------------------------

    def _step_period(self) -> None:
        """One lockstep period: the physics substeps (scripted inputs before each), the truth,
        then everything produced, ended by the SYSTEM_TIME of the new time."""
        v = self.vehicle
        packets: list[bytes] = []
        truth: list[tuple[Any, Any, Any]] = []
        for _ in range(self.substeps):
            if self.script is not None:
                before = v.setpoints_received
                for pkt in self.script.due(v.t):
                    packets += v.handle_datagram(pkt)
                self._consumed += v.setpoints_received - before  # the script's do not step
            packets += v.step(self.dt)
            if self.truth is not None:
                truth.append((v.state, v.pwm, v.plant.current.at(v.t)))
        now = time.monotonic()
        if v.heartbeats_sent != self._heartbeats_seen:
            self._heartbeats_seen = v.heartbeats_sent
            self._heartbeat_wall = now
        elif now - self._heartbeat_wall >= LOCKSTEP_HEARTBEAT_WALL:
            # slower than real time (a heavy physics rate, a loaded machine) the 1 Hz of simulated
            # time is rarer than a peer's link time-out on its own clock: a sign of life each wall
            # second, with the last heartbeat's status (news only ever come on simulated time)
            self._heartbeat_wall = now
            packets += v.repeat_heartbeat()
            self._heartbeats_seen = v.heartbeats_sent
        packets += v.message_now(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME)
        self._send(packets)
        if self.truth is not None:  # after the send: the companion computes meanwhile
            for state, pwm, current in truth:
                self.truth.record(state, pwm, current)

    def _run_lockstep(self, should_stop: Callable[[], bool]) -> None:
        """A period per setpoint; free-running at real time after ``lockstep_timeout`` s of wall
        time without one (module doc)."""
        v = self.vehicle
        period = float(self.lockstep or 0.0)
        self._consumed = v.setpoints_received
        waited_from = time.monotonic()
        free_next: float | None = None   # wall time of the next free-run period (None: locked)
        next_status = waited_from + 1.0
        cpu0, cpu_wall0 = process_cpu_seconds(), waited_from
        while not should_stop():
            if self.duration is not None and v.t >= self.duration - 1e-9:
                break
            got = v.setpoints_received > self._consumed or self._drain(until_setpoint=True)
            deadline = free_next if free_next is not None else waited_from + self.lockstep_timeout
            if self.lockstep_steps + self.lockstep_timeouts == 0:
                deadline = math.inf   # t = 0 until the first setpoint: a reproducible start
            if not got and self.lockstep_steps and free_next is None:
                # the companion answers within a millisecond or two: poll for it (yielding the
                # CPU) before sleeping in select, whose wake-up costs more than the wait
                spin_end = time.monotonic() + LOCKSTEP_SPIN
                while not got and time.monotonic() < spin_end:
                    os.sched_yield()
                    got = self._drain(until_setpoint=True)
            while not got and not should_stop():
                wait = deadline - time.monotonic()
                if wait <= 0:
                    break
                readable, _, _ = select.select([self.sock], [], [], min(wait, LOCKSTEP_POLL))
                if readable:
                    got = self._drain(until_setpoint=True)
            if not got and not should_stop():
                # descheduled past the deadline, a setpoint may have come meanwhile: it is the
                # one to step on (only a companion silent for the whole time-out is timed out)
                got = self._drain(until_setpoint=True)
            if got:
                self._consumed += 1
                self.lockstep_steps += 1
                free_next = None
            elif should_stop():
                break
            else:
                self.lockstep_timeouts += 1
                now = time.monotonic()
                free_next = (now if now - deadline > MAX_LAG else deadline) + period
            self._step_period()
            now = time.monotonic()
            waited_from = now
            if self.status is not None and now >= next_status:
                cpu = process_cpu_seconds()
                load = (cpu - cpu0) / max(now - cpu_wall0, 1e-9)
                cpu0, cpu_wall0 = cpu, now
                self.status(f"{v.status_line()} peers={len(self._peers)} lockstep "
                            f"steps={self.lockstep_steps} timeouts={self.lockstep_timeouts} "
                            f"cpu={100 * load:.0f}%")
                next_status = now + 1.0
