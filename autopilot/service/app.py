"""The companion service: a thin asyncio shell around the autopilot core.

The core (:class:`autopilot.core.Autopilot`: estimate -> mission reference -> hybrid law ->
allocation -> output stage, with its mode machine) makes every control decision. The service
wires it to the world (docs/architecture.md) with three parts, one module each:

- :class:`~autopilot.service.session.VehicleSession`: the MAVLink session and the vehicle's life
  cycle (measurements and heartbeats in, setpoints, stream requests and STATUSTEXT out);
- :class:`~autopilot.service.scheduler.ControlScheduler`: the cycles, at absolute deadlines on
  the vehicle's clock (MAVLink ``time_boot_ms``), missed ones counted as overruns;
- :class:`~autopilot.service.reporting.Reporter`: Zenoh telemetry and the recorders, which tap
  every cycle without blocking it.

Per cycle the service measures the state's age and the heartbeat's on its local clock, hands
them to the core (:class:`autopilot.core.autopilot.Health`), sends the core's setpoint, and
reports what the core decided. On stop: the core is stopped (neutral thrust), disarm if
configured, logs flushed.

Lock-stepped (``sitl.lockstep``, against ``sim --lockstep``) the core sees vehicle time only, so
that two flights are bit for bit the same whatever the machine's load: the state's age is
measured on vehicle time (the cycle's ``t`` minus the newest accepted state's stamp), and the
session's link and stream checks and our HEARTBEAT run from the cycles, every 0.1 s and 1 s of
vehicle time, before the cycle's setpoint (the event-loop tasks do them on the wall clock only
until the first stamp). The heartbeat's age alone stays on the local clock (3 s).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import math
import os
import threading
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.core.autopilot import Autopilot, Health, StepResult
from autopilot.core.modes import Mode
from autopilot.link.decode import VehicleStatus
from autopilot.link.tlog import TlogWriter
from autopilot.link.transport import MavlinkEndpoint
from autopilot.service.commands import CommandAnnouncer, SecurityNotices
from autopilot.service.config import ServiceConfig
from autopilot.service.cpu_latency import CpuLatencyRequest
from autopilot.service.cycle_log import CycleLog
from autopilot.service.gcs import GcsLink, build_gcs_link
from autopilot.service.reporting import CYCLE_COLUMNS, Reporter
from autopilot.service.scheduler import (
    ControlScheduler,
    LockstepClock,
    LoopStats,
    socket_pending,
)
from autopilot.service.session import CLOCK_MESSAGES, VehicleSession
from autopilot.service.streams import CHECK_PERIOD_S
from autopilot.service.vehicle_clock import VehicleClock
from autopilot.service.wiring import build_autopilot
from autopilot.telemetry.publisher import TelemetryPublisher
from autopilot.telemetry.schema import StatusSample

log = logging.getLogger(__name__)

__all__ = ["CLOCK_MESSAGES", "CYCLE_COLUMNS", "CompanionService", "Phase"]

Phase = Mode
"""The service's phase is the core's mode (``autopilot.core.modes``)."""


class CompanionService:
    """One vehicle, one core. Build it from a :class:`ServiceConfig`, then ``await run()``."""

    def __init__(self, config: ServiceConfig, run_dir: Path | None = None) -> None:
        self.config = config
        self.core: Autopilot = build_autopilot(config)
        self.period = 1.0 / config.rate
        # sitl.lockstep: the SITL's time is driven by our setpoints (docs/architecture.md, "Lockstep")
        self.clock = LockstepClock(self.period) if config.lockstep else VehicleClock()
        self.run_dir = run_dir
        self.stats = LoopStats()
        self.session = VehicleSession(config, self.core, self.clock)
        self.reporter = Reporter(config, self.session.statustext, on_command=self._command_threadsafe,
                                 on_bad_command=self._bad_command_threadsafe)
        # sitl.lockstep_timeout (s, wall): the lockstep fallback, for a dead SITL (scheduler.py)
        lockstep_timeout = config.lockstep_timeout
        self.scheduler = ControlScheduler(self.clock, self.period, self.stats, lockstep=config.lockstep,
                                          state_trigger=config.state_trigger,
                                          state_spin=config.state_spin,
                                          lockstep_timeout=lockstep_timeout)
        self.session.on_state = self.scheduler.state  # state-triggered cycles
        self._state_stamp: float | None = None   # lockstep: vehicle s of the newest state accepted
        self._state_seen: float | None = None    # lockstep: session.last_state when last looked
        self._reboots_seen = 0
        self._next_supervise = -math.inf          # lockstep: vehicle s of the next supervise()
        self._next_heartbeat = -math.inf          # lockstep: vehicle s of our next HEARTBEAT
        self._next_status = -math.inf             # lockstep: vehicle s of the next status sample
        if config.lockstep:  # the first setpoint steps the SITL: configure it first
            self.scheduler.ready = lambda: self.session.link_up
            self.session.on_state = self._lockstep_state
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop = asyncio.Event()
        self.last_result: StepResult | None = None
        self._telemetry_warning: str | None = None
        self.gcs: GcsLink | None = build_gcs_link(self)
        self.announcer = CommandAnnouncer(self.session.statustext)  # <= 1 STATUSTEXT/s on commands
        self.security = SecurityNotices(config, self.session.statustext)
        self._cpu_latency: CpuLatencyRequest | None = None   # control.cpu_wake_latency, while running

    # -- what the parts know, for callers and tests ------------------------------------------

    @property
    def phase(self) -> Mode:
        """The core's mode after the last cycle."""
        return self.core.mode

    @property
    def cpu_wake_request(self) -> CpuLatencyRequest | None:
        """The CPU wake-up latency request held while running (``control.cpu_wake_latency``;
        None when off, refused, or not running)."""
        return self._cpu_latency

    @property
    def paused(self) -> bool:
        """The operator's pause is in force (in the core)."""
        return self.core.paused

    @property
    def engaged(self) -> bool:
        """The core flew the mission in the last cycle."""
        return self.core.mode is Mode.ENGAGED

    @property
    def telemetry(self) -> TelemetryPublisher | None:
        """The Zenoh publisher (None when telemetry is off)."""
        return self.reporter.telemetry

    @property
    def tlog(self) -> TlogWriter | None:
        """The packet recorder (None when not recording)."""
        return self.reporter.tlog

    @property
    def cycle_log(self) -> CycleLog | None:
        """The per-cycle recorder (None when not recording)."""
        return self.reporter.cycle_log

    @property
    def endpoint(self) -> MavlinkEndpoint | None:
        """The MAVLink endpoint (None before ``run``)."""
        return self.session.endpoint

    @property
    def vehicle(self) -> VehicleStatus | None:
        """The vehicle's last heartbeat status."""
        return self.session.vehicle

    @property
    def counters(self) -> dict[str, int]:
        """The session's counters (reboots, reconnects, acks, rejected fields)."""
        return self.session.counters

    @property
    def last_reference(self) -> np.ndarray | None:
        """The NED reference pose of the last engaged cycle (None before the first)."""
        r = self.last_result
        return None if r is None or r.reference is None else np.asarray(r.reference.eta, dtype=float)

    def _vehicle_time(self, now: float) -> float:
        return self.clock.vehicle_time(now) if self.clock.synced else 0.0

    # -- lockstep: the core sees vehicle time only ---------------------------------------------

    def _lockstep_state(self, mtype: str, stamp: float, local: float) -> None:
        """Lockstep: a clock-stamped message (``stamp``, vehicle s) has been handled. When a
        measurement was accepted since the last one (the session's ``last_state`` moved), the
        newest state is as fresh as this stamp; then the scheduler's trigger."""
        last = self.session.last_state
        if last is not None and last != self._state_seen:
            self._state_seen = last
            self._state_stamp = stamp
        self.scheduler.state(mtype, stamp, local)

    def _lockstep_health(self, t: float, local_now: float) -> Health:
        """Lockstep: the link's health on vehicle time, so that a machine's load (a process
        descheduled between a state and the cycle) cannot trip the watchdog in one flight and
        not in the other: the state's age is ``t`` (the cycle's vehicle time, s) minus the stamp
        of the newest state accepted. A dead SITL still trips it: the fallback cycles advance
        ``t`` a period each. The heartbeat's age stays on the local clock (``link_timeout``, 3 s:
        the SITL sends one at least every wall second)."""
        if self.clock.reboots != self._reboots_seen:   # a new timeline: the old stamps say nothing
            self._reboots_seen = self.clock.reboots
            self._state_stamp = None
        session = self.session
        return Health(t, self._state_stamp, session.link_alive(local_now),
                      rates_ok=session.rates_ok(local_now))

    # -- operator commands -------------------------------------------------------------------

    def _command_threadsafe(self, command: str) -> None:
        """Zenoh thread: hop to the event loop (never touch the service from here)."""
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self.handle_command, command)

    def _bad_command_threadsafe(self, reason: str, command: str | None = None) -> None:
        """Zenoh thread: a command refused before the core; answered on the event loop."""
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self.reject_command, reason, command)

    def reject_command(self, reason: str, command: str | None = None) -> None:
        """Answer a command refused before the core: ``command`` (its name) when it was read but
        not sent by an operator; else one that could not be read (not JSON, another schema, an
        unknown name) or a rate-limited burst."""
        if command is not None:
            cause = command
        else:
            cause = "rate_limited" if reason.startswith("rate limited") else "invalid"
        self.reporter.event(self._vehicle_time(time.monotonic()), "command", cause, f"rejected: {reason}")

    def handle_command(self, command: str) -> bool:
        """An operator command (``<prefix>/command`` on Zenoh, see docs/telemetry.md): the core
        decides; this sends what it asks for and reports the answer."""
        t = self._vehicle_time(time.monotonic())
        reply = self.core.command(command)
        if reply.request is not None:
            self.session.request(reply.request)
        log.warning("operator command %s: %s", command, reply.detail)
        self.announcer.announce(command, reply.detail, reply.accepted)
        self.reporter.event(t, "command", command, reply.detail)
        return reply.accepted

    def clear_geofence(self) -> None:
        """Release the latched geofence failsafe (SIGUSR1 in ``run``), as the operator command."""
        self.handle_command("clear_geofence")

    # -- the cycle: the core steps, the shell reports ------------------------------------------

    def _cycle(self, t: float, local_now: float, lateness: float, dt: float | None = None) -> None:
        """One control cycle at vehicle time t (s); ``dt`` (s) since the previous cycle's deadline
        (the nominal period unless deadlines were skipped)."""
        c0 = time.perf_counter()
        session = self.session
        if self.config.lockstep:
            if t >= self._next_supervise or t < self._next_supervise - 2 * CHECK_PERIOD_S:
                # the link and stream checks on vehicle time (their stream re-requests move a
                # stream's phase): every CHECK_PERIOD_S of it, before the cycle
                self._next_supervise = (math.floor(t / CHECK_PERIOD_S + 1e-6) + 1) * CHECK_PERIOD_S
                session.supervise(local_now)
            if t >= self._next_heartbeat or t < self._next_heartbeat - 2.0:
                # our 1 Hz HEARTBEAT on vehicle time, before this cycle's setpoint: the SITL's
                # GCS failsafe counts it on its clock (a wall second would be 0.1..10 of its s)
                self._next_heartbeat = math.floor(t + 1e-6) + 1.0
                if self.gcs is None or not self.gcs.quiet:
                    session.heartbeat()
            health = self._lockstep_health(t, local_now)
        else:
            health = Health(local_now, session.last_state, session.link_alive(local_now),
                            rates_ok=session.rates_ok(local_now))
        if self.gcs is not None:
            self.gcs.supervise(local_now)
        result = self.core.step(t, dt or self.period, health)
        if result.estimate_error is not None:
            log.error("estimate failed: %s", result.estimate_error)
        if result.command_error is not None:
            log.warning("controller refused its input: %s", result.command_error)
        if result.failsafe is not None:
            self.reporter.failsafe(result.failsafe, t)
        if result.transition is not None:
            mission = self.core.mission
            self.reporter.mode(result.transition, t,
                               f"{self.core.controller.name} on {self.config.mission_path} "
                               f"({self.config.mission_frame}), mission time "
                               f"{mission.mission_time(t) if mission.engaged else 0.0:.2f} s")
        if self.gcs is None or self.gcs.may_send_setpoint(local_now, result.engaged):
            session.send(result.setpoint.message)
            if isinstance(self.clock, LockstepClock) and result.setpoint.message is not None:
                self.clock.setpoint_sent(time.monotonic())  # the SITL may step one period
        self.last_result = result
        compute = time.perf_counter() - c0
        self.stats.cycles += 1
        self.stats.lateness.append(lateness)
        self.stats.compute.append(compute)
        self.reporter.cycle(result, lateness, compute)
        if self.config.lockstep and (t >= self._next_status or t < self._next_status - 2.0):
            # the 1 Hz status on vehicle time, after the setpoint: a lock-stepped flight faster
            # than real time got one status in its first wall second and none later
            self._next_status = math.floor(t + 1e-6) + 1.0
            self._publish_status(t)

    def status(self, t: float) -> StatusSample:
        """The status sample at vehicle time t (s): mode, failsafe causes, counters, loop timing."""
        link = self.endpoint.counters.snapshot() if self.endpoint is not None else {}
        core = self.core
        counters = {
            "packets": int(link.get("packets_in", 0)),
            "bad_packets": int(link.get("bad_packets", 0)),
            "wrong_sysid": int(link.get("wrong_sysid", 0)),
            "unsigned": int(link.get("unsigned", 0)),
            "bad_signature": int(link.get("bad_signature", 0)),
            **self.security.counters(),
            "packets_out": int(link.get("packets_out", 0)),
            "overruns": self.stats.overruns, "cycles": self.stats.cycles,
            "failsafe_trips": core.watchdog.trips,
            **self.session.counters,
        }
        if core.estimator is not None:
            est = core.estimator.status
            counters.update({"accepted": est.accepted, "gated": est.gated, "stale": est.stale,
                             "duplicate": est.duplicate, "invalid": est.invalid,
                             "estimator_resets": est.total_resets})
        telemetry = self.reporter.telemetry
        if telemetry is not None:
            tc = telemetry.counters
            counters.update({"telemetry_dropped": tc.dropped_queue_full, "commands": tc.commands,
                             "bad_commands": tc.bad_commands, "commands_rate_limited": tc.rate_limited,
                             "commands_unauthorised": tc.unauthorised_commands,
                             "command_channel_off": tc.command_channel_off})
        loop = self.stats.summary()
        loop["rate_hz"] = self.config.rate
        loop["clock_rate"] = self.clock.rate
        loop["mission_progress"] = (core.mission.progress(t) if core.mission.engaged else 0.0)
        if self._cpu_latency is not None:   # control.cpu_wake_latency in force (s)
            loop["cpu_wake_latency_s"] = self._cpu_latency.latency_us * 1e-6
        loop.update({f"stream_{name}_hz": hz  # measured, vehicle clock (autopilot.service.streams)
                     for name, hz in self.session.stream_rates(time.monotonic()).items()})
        vehicle = self.session.vehicle
        return StatusSample(
            t=t, seq=self.reporter.next_status_seq(), mode=core.mode.value,
            vehicle_mode=vehicle.mode_name if vehicle else "",
            armed=bool(vehicle and vehicle.armed),
            failsafe=tuple(sorted(c.value for c in core.watchdog.active)),
            counters=counters, loop=loop, hold=core.hold_reason or "")

    # -- tasks -------------------------------------------------------------------------------

    async def _heartbeat_task(self) -> None:
        lockstep = self.config.lockstep
        while not self._stop.is_set():
            if lockstep and self.clock.synced:
                pass   # lockstep: the cycles send it, on vehicle time (_cycle)
            elif self.gcs is None or not self.gcs.quiet:  # a quiet service lets ArduSub see a lost GCS
                self.session.heartbeat()
            await self._sleep(1.0)

    async def _supervisor_task(self) -> None:
        """Link bookkeeping and stream checks every ``CHECK_PERIOD_S`` (the session), status at 1 Hz."""
        last_status = -math.inf
        lockstep = self.config.lockstep
        while not self._stop.is_set():
            now = time.monotonic()
            if not (lockstep and self.clock.synced):   # lockstep: the cycles supervise (_cycle)
                self.session.supervise(now)
            if now - last_status >= 1.0:
                last_status = now
                self.security.tick(self.session.vehicle is not None)
                if self._telemetry_warning is not None and self.session.vehicle is not None:
                    self.session.statustext(self._telemetry_warning, mavlink2.MAV_SEVERITY_WARNING)
                    self._telemetry_warning = None
                if not (lockstep and self.clock.synced):   # lockstep: the cycles publish it (_cycle)
                    self._publish_status(self._vehicle_time(now))
            await self._sleep(CHECK_PERIOD_S)

    def _publish_status(self, t: float) -> None:
        """The status sample at vehicle time ``t`` (s) to the telemetry and the channels."""
        sample = self.status(t)
        self.reporter.status(sample)
        log.debug("status %s", sample)

    async def _sleep(self, seconds: float) -> None:
        """Sleep ``seconds`` (local time) or until stopped; 0 still yields to the event loop."""
        if seconds <= 0.0:
            await asyncio.sleep(0)
            return
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(self._stop.wait(), timeout=seconds)

    # -- lifecycle ---------------------------------------------------------------------------

    def stop(self) -> None:
        """Ask ``run`` to finish (safe from the event loop's thread, e.g. a signal handler)."""
        self._stop.set()
        self.scheduler.wake()

    async def run(self, duration: float | None = None) -> int:
        """Run until ``stop()`` (or ``duration`` s of local time). Returns the exit code."""
        self._loop = asyncio.get_running_loop()
        self.reporter.post = self._loop.call_soon_threadsafe
        self.reporter.now = lambda: self._vehicle_time(time.monotonic())
        try:
            self.reporter.open(self.run_dir)
        except OSError as exc:
            log.error("cannot record in %s: %s", self.run_dir, exc.strerror or exc)
            self.reporter.close()
            return 1
        telemetry = self.reporter.telemetry
        if telemetry is not None:
            await self._loop.run_in_executor(None, telemetry.wait_open, 10.0)
            if telemetry.failed:
                if telemetry.settings.required:
                    log.error("telemetry: %s; stopping (telemetry.required is true; set it false to fly "
                              "without telemetry and operator commands)", telemetry.error)
                    self.reporter.close()
                    return 1
                log.warning("telemetry OFF: %s; flying without telemetry and operator commands "
                            "(telemetry.required is false)", telemetry.error)
                self.session.counters["telemetry_off"] = 1
                self._telemetry_warning = f"UUV-AP telemetry off: {telemetry.error}"[:50]
        try:
            await self.session.open(self.reporter.tlog)
        except OSError as exc:
            log.error("cannot open MAVLink endpoint %s: %s", self.config.link.url, exc)
            self._close()
            return 1
        assert self.endpoint is not None
        self.reporter.attach_link(self.endpoint)
        transport = getattr(self.endpoint, "_transport", None)
        sock = transport.get_extra_info("socket") if transport is not None else None
        if sock is not None:  # a state-triggered cycle first reads what already waits
            self.scheduler.inbound_pending = socket_pending(sock)
        # a state-triggered cycle runs straight from the datagram that crossed its deadline
        self.endpoint.on_datagram = self.scheduler.datagram_done
        self.scheduler.direct = True
        if self.gcs is not None:
            try:
                await self.gcs.open(self.endpoint)
            except OSError as exc:
                log.error("cannot open the GCS port %s: %s", self.config.gcs.listen, exc)
                self._close()
                return 1
            log.info("ground station port %s:%d (routed to the vehicle)", *self.gcs.local_address)
        log.info("MAVLink on %s (local %s:%d), sysid %d compid %d; controller %s at %.0f Hz",
                 self.config.link.url, *self.endpoint.local_address, self.config.link.source_system,
                 self.config.link.source_component, self.core.controller.name, self.config.rate)
        if self.config.lockstep:
            log.warning("sitl.lockstep: vehicle time is driven by our setpoints (a lock-stepped SITL "
                        "only, never a real vehicle)")
        tel = self.reporter.telemetry
        self.security.at_start(None if tel is None else tel.serves_commands)
        # Everything built so far (the core, the dialect's classes, numpy, zenoh) lives as long
        # as the service: out of the collector's sight (unfrozen on close), a collection in
        # flight only walks what the cycles allocate, not the whole heap (a full one costs ms).
        gc.freeze()
        self._realtime()
        if self.config.cpu_wake_latency is not None:
            self._cpu_latency = CpuLatencyRequest.hold(self.config.cpu_wake_latency)
        tasks = [asyncio.create_task(self._heartbeat_task(), name="heartbeat"),
                 asyncio.create_task(self._supervisor_task(), name="supervisor"),
                 asyncio.create_task(self.scheduler.run(self._cycle, self._stop.is_set, self._sleep),
                                     name="control")]
        t_start = time.monotonic()
        exit_code = 0
        try:
            while not self._stop.is_set():
                if duration is not None and time.monotonic() - t_start >= duration:
                    break
                if (self.session.last_heartbeat is None
                        and time.monotonic() - t_start > self.config.heartbeat_timeout):
                    log.error("no heartbeat from the vehicle in %.0f s: giving up",
                              self.config.heartbeat_timeout)
                    exit_code = 1
                    break
                for task in tasks:
                    if task.done() and task.exception() is not None:
                        raise task.exception()  # type: ignore[misc]
                await self._sleep(0.1)
        finally:
            self._stop.set()
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            await self._shutdown()
        return exit_code

    def _realtime(self) -> None:
        """``control.realtime_priority``: SCHED_FIFO for this (the loop's) thread at that
        priority, and for the process's other threads (recorders, telemetry, Zenoh) one below:
        they share the GIL with the loop, and one preempted by an ordinary process while it
        holds the GIL would stall the loop as long (a priority inversion). A warning when the
        OS refuses. Under SCHED_FIFO the loop never polls (:meth:`ControlScheduler.no_spin`)."""
        priority = self.config.realtime_priority
        if not priority:
            return
        setter = getattr(os, "sched_setscheduler", None)
        if setter is None:
            log.warning("control.realtime_priority %d: not on this platform; normal scheduling", priority)
            return
        try:
            setter(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as exc:
            log.warning("control.realtime_priority %d refused (%s: needs root or CAP_SYS_NICE); "
                        "normal scheduling", priority, exc.strerror or exc)
            return
        own = threading.get_native_id()
        others = os.sched_param(max(1, priority - 1))
        with contextlib.suppress(OSError):
            for task in os.listdir("/proc/self/task"):
                if int(task) != own:
                    with contextlib.suppress(OSError):   # a thread that just ended
                        setter(int(task), os.SCHED_FIFO, others)
        self.scheduler.no_spin()
        log.info("control loop under SCHED_FIFO, priority %d (the service's other threads %d); "
                 "it sleeps instead of polling for the state (control.state_spin off)",
                 priority, others.sched_priority)

    async def _shutdown(self) -> None:
        self.core.stop()
        t = self._vehicle_time(time.monotonic())
        neutral = self.core.step(t, self.period).setpoint
        for _ in range(3):
            self.session.send(neutral.message)
            await asyncio.sleep(0.02)
        if self.config.output.disarm_on_exit and self.session.vehicle is not None:
            self.session.disarm()
            await asyncio.sleep(0.05)
        self.reporter.status(self.status(t))
        self._close()

    def _close(self) -> None:
        gc.unfreeze()   # what the run froze is collectable again (a process that goes on)
        if self._cpu_latency is not None:
            self._cpu_latency.close()
            self._cpu_latency = None
        self.announcer.close()
        self.scheduler.close()
        if self.gcs is not None:
            self.gcs.close()
        self.session.close()
        self.reporter.close()
