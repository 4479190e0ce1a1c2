"""The companion service: a thin asyncio shell around the autopilot core.

The core (:class:`autopilot.core.Autopilot`: estimate -> mission reference -> hybrid law ->
allocation -> output stage, with its mode machine) makes every control decision; this module
only wires it to the world (docs/architecture.md): the MAVLink session (decoded measurements and
heartbeats in, the core's setpoint out), the scheduler on the vehicle's clock, and reporting
(STATUSTEXT, Zenoh telemetry, the recorders), which tap every cycle without blocking it.

Clocks: the control loop runs at ``control.rate`` Hz on the *vehicle's* clock (MAVLink
``time_boot_ms``), with absolute deadlines ``t_k = k / rate``; the wall-clock moment of each
deadline comes from the fitted :class:`VehicleClock`, so a SITL vehicle running faster than real
time gives the same cycles. Missed deadlines are skipped and counted as overruns. The watchdog's
timeouts are in local (monotonic) time: a dead vehicle's clock stops, ours does not.

Safety: the watchdog (:mod:`autopilot.core.safety`) forces neutral thrust at once on stale state, an
invalid estimate, a non-finite command, a geofence breach or a lost link, reports it on MAVLink
(STATUSTEXT) and Zenoh (event + status), and re-engages (controller reset, soft start again)
only when every cause is gone; the geofence latches until ``clear_geofence()`` (SIGUSR1 in
``run``). On stop: neutral thrust, disarm if configured, logs flushed.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.core.autopilot import Autopilot, Health, StepResult, VehicleRequest
from autopilot.core.modes import Mode, ModeTransition
from autopilot.core.safety import Transition
from autopilot.estimation import Outcome
from autopilot.link import commands
from autopilot.link.decode import VehicleStatus, decode_heartbeat, decode_measurements
from autopilot.link.tlog import TlogWriter
from autopilot.link.transport import MavlinkEndpoint
from autopilot.service.config import ServiceConfig
from autopilot.service.cycle_log import CycleLog
from autopilot.service.vehicle_clock import VehicleClock
from autopilot.service.waker import DeadlineWaker
from autopilot.service.wiring import build_autopilot
from autopilot.telemetry.publisher import TelemetryPublisher
from autopilot.telemetry.schema import EventSample, StateSample, StatusSample
from autopilot.vehicle.model import wrap_angle

log = logging.getLogger(__name__)

#: Messages whose ``time_boot_ms`` feeds the vehicle clock.
CLOCK_MESSAGES = frozenset({"ATTITUDE", "LOCAL_POSITION_NED", "SYSTEM_TIME", "GLOBAL_POSITION_INT"})
CYCLE_COLUMNS = (
    "t", "x", "y", "psi", "u", "v", "r", "x_ref", "y_ref", "psi_ref",
    "u_c", "v_c", "r_c", "tau_x", "tau_y", "tau_n", "ach_x", "ach_y", "ach_n",
    "engaged", "failsafe", "lateness_ms", "compute_us",
)


Phase = Mode
"""The service's phase is the core's mode (``autopilot.core.modes``)."""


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
        def pct(d: deque[float], q: float) -> float:
            return float(np.percentile(np.fromiter(d, float), q)) if d else 0.0
        return {"cycles": float(self.cycles), "overruns": float(self.overruns),
                "lateness_p50_ms": pct(self.lateness, 50) * 1e3,
                "lateness_p99_ms": pct(self.lateness, 99) * 1e3,
                "compute_p50_us": pct(self.compute, 50) * 1e6,
                "compute_p99_us": pct(self.compute, 99) * 1e6}


class CompanionService:
    """One vehicle, one core. Build it from a :class:`ServiceConfig`, then ``await run()``."""

    def __init__(self, config: ServiceConfig, run_dir: Path | None = None) -> None:
        self.config = config
        self.core: Autopilot = build_autopilot(config)
        self.clock = VehicleClock()
        self.period = 1.0 / config.rate
        self.run_dir = run_dir
        self.vehicle: VehicleStatus | None = None
        self.endpoint: MavlinkEndpoint | None = None
        self.telemetry = (TelemetryPublisher(config.telemetry, on_command=self._command_threadsafe)
                          if config.telemetry.enabled else None)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._waker: DeadlineWaker | None = None
        self._waiting: asyncio.Future[None] | None = None
        self.tlog: TlogWriter | None = None
        self.cycle_log: CycleLog | None = None
        self.stats = LoopStats()
        self.counters: dict[str, int] = {"measurements_rejected": 0, "vehicle_reboots": 0,
                                         "reconnects": 0, "acks": 0, "nacks": 0}
        self._seq = 0
        self._status_seq = 0
        self._event_seq = 0
        self._last_heartbeat: float | None = None
        self._last_state: float | None = None
        self._last_stream_request = -math.inf
        self._link_up = False
        self._clock_reboots_seen = 0
        self._stop = asyncio.Event()
        self.last_result: StepResult | None = None

    # -- what the core decided, for callers and tests -----------------------------------------

    @property
    def phase(self) -> Mode:
        """The core's mode after the last cycle."""
        return self.core.mode

    @property
    def paused(self) -> bool:
        """The operator's pause is in force (in the core)."""
        return self.core.paused

    @property
    def engaged(self) -> bool:
        """The core flew the mission in the last cycle."""
        return self.core.mode is Mode.ENGAGED

    # -- inbound -----------------------------------------------------------------------------

    def _on_message(self, msg: mavlink2.MAVLink_message) -> None:
        now = time.monotonic()
        mtype = msg.get_type()
        if mtype == "HEARTBEAT":
            status = decode_heartbeat(msg)
            if status is not None:
                self.vehicle = status
                self._last_heartbeat = now
                self.core.observe_vehicle(status.armed)
            return
        if mtype == "COMMAND_ACK":
            self.counters["acks" if msg.result == mavlink2.MAV_RESULT_ACCEPTED else "nacks"] += 1
            return
        if mtype in CLOCK_MESSAGES:
            self.clock.add(now, msg.time_boot_ms / 1000.0)
            if self.clock.reboots != self._clock_reboots_seen:
                self._on_vehicle_reboot()
        decoded = decode_measurements(msg)
        if decoded.rejected:
            self.counters["measurements_rejected"] += len(decoded.rejected)
            log.debug("rejected fields in %s: %s", mtype, decoded.rejected)
        for m in decoded.measurements:
            if self.core.add_measurement(m) is Outcome.ACCEPTED:
                self._last_state = now

    def _command_threadsafe(self, command: str) -> None:
        """Zenoh thread: hop to the event loop (never touch the service from here)."""
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self.handle_command, command)

    def handle_command(self, command: str) -> bool:
        """An operator command (``<prefix>/command`` on Zenoh, see docs/telemetry.md): the core
        decides; this sends what it asks for and reports the answer."""
        t = self.clock.vehicle_time(time.monotonic()) if self.clock.synced else 0.0
        reply = self.core.command(command)
        if reply.request is not None:
            ts, tc = self._target()
            self._send(commands.arm_disarm(ts, tc, reply.request is VehicleRequest.ARM))
        if command == "clear_geofence" and reply.accepted:
            log.warning("geofence failsafe cleared by command")
        log.warning("operator command %s: %s", command, reply.detail)
        self._statustext(f"UUV-AP {command}: {reply.detail}"[:50], mavlink2.MAV_SEVERITY_NOTICE)
        self._event(t, "command", command, reply.detail)
        return reply.accepted

    def _on_vehicle_reboot(self) -> None:
        """The vehicle's clock ran backwards: it restarted. The core starts its estimate and
        mission anew; the streams are requested again."""
        self._clock_reboots_seen = self.clock.reboots
        self.counters["vehicle_reboots"] += 1
        log.warning("vehicle clock went backwards: vehicle restarted; re-initialising")
        self.core.vehicle_rebooted()
        self._last_stream_request = -math.inf

    # -- outbound helpers --------------------------------------------------------------------

    def _send(self, msg: mavlink2.MAVLink_message | None) -> None:
        if self.endpoint is not None and msg is not None:
            self.endpoint.send(msg)

    def _target(self) -> tuple[int, int]:
        sysid = self.vehicle.sysid if self.vehicle else (self.config.link.vehicle_sysid or 1)
        return sysid, 1

    def _statustext(self, text: str, severity: int) -> None:
        self._send(commands.statustext(text, severity))

    def _event(self, t: float, event: str, cause: str = "", detail: str = "") -> None:
        if self.telemetry is not None:
            self._event_seq += 1
            self.telemetry.publish_event(EventSample(t, self._event_seq, event, cause, detail))

    def _configure_vehicle(self, now: float) -> None:
        """Request the streams we need, set the mode and arm (at start and after a reconnect)."""
        ts, tc = self._target()
        for name, rate in self.config.streams.items():
            self._send(commands.request_message_interval(ts, tc, name, rate))
        self._last_stream_request = now
        self._send(commands.set_mode(ts, tc, self.config.output.mode))
        if self.config.output.arm:
            self._send(commands.arm_disarm(ts, tc, True))

    # -- the cycle: the core steps, the shell reports ------------------------------------------

    def _report_failsafe(self, tr: Transition, t: float) -> None:
        for cause in tr.raised:
            log.warning("FAILSAFE %s: neutral thrust", cause.value)
            self._statustext(f"UUV-AP failsafe: {cause.value}", mavlink2.MAV_SEVERITY_CRITICAL)
            self._event(t, "failsafe_enter", cause.value)
        for cause in tr.cleared:
            log.warning("failsafe %s cleared", cause.value)
            self._statustext(f"UUV-AP cleared: {cause.value}", mavlink2.MAV_SEVERITY_NOTICE)
            self._event(t, "failsafe_clear", cause.value)

    def _report_mode(self, tr: ModeTransition, t: float) -> None:
        if tr.engage:
            mission = self.core.mission
            log.info("engaged %s on %s (%s) at t=%.2f s, mission time %.2f s",
                     self.core.controller.name, self.config.mission_path, self.config.mission_frame,
                     t, mission.mission_time(t) if mission.engaged else 0.0)
        else:
            log.info("mode %s -> %s at t=%.2f s: %s", tr.source.value, tr.target.value, t, tr.reason)
        self._event(t, "mode", tr.target.value, tr.reason)

    def _cycle(self, t: float, local_now: float, lateness: float, dt: float | None = None) -> None:
        """One control cycle at vehicle time t (s); ``dt`` (s) since the previous cycle's deadline
        (the nominal period unless deadlines were skipped)."""
        c0 = time.perf_counter()
        link_alive = (self._last_heartbeat is not None
                      and local_now - self._last_heartbeat < self.config.link_timeout)
        result = self.core.step(t, dt or self.period, Health(local_now, self._last_state, link_alive))
        if result.estimate_error is not None:
            log.error("estimate failed: %s", result.estimate_error)
        if result.command_error is not None:
            log.warning("controller refused its input: %s", result.command_error)
        if result.failsafe is not None:
            self._report_failsafe(result.failsafe, t)
        if result.transition is not None:
            self._report_mode(result.transition, t)
        self._send(result.setpoint.message)
        self.last_result = result
        compute = time.perf_counter() - c0
        self.stats.cycles += 1
        self.stats.lateness.append(lateness)
        self.stats.compute.append(compute)
        self._publish_cycle(result, lateness, compute)

    @property
    def last_reference(self) -> np.ndarray | None:
        """The NED reference pose of the last engaged cycle (None before the first)."""
        r = self.last_result
        return None if r is None or r.reference is None else np.asarray(r.reference.eta, dtype=float)

    def _publish_cycle(self, result: StepResult, lateness: float, compute: float) -> None:
        self._seq += 1
        zero = np.zeros(3)
        est, ref, command, setpoint, t = (result.estimate, result.reference, result.command,
                                          result.setpoint, result.t)
        eta = est.eta if est is not None else zero
        nu = est.nu if est is not None else zero
        eta_ref = ref.eta if ref is not None else eta
        eta_ref_dot = ref.eta_dot if ref is not None else zero
        error = np.array([eta_ref[0] - eta[0], eta_ref[1] - eta[1],
                          float(wrap_angle(eta_ref[2] - eta[2]))])
        v_c = command.velocity if command is not None else zero
        tau = result.tau_sent
        failsafe = bool(result.causes) and result.mode is Mode.FAILSAFE
        if self.telemetry is not None:
            internals = ({k: np.asarray(v, dtype=float) for k, v in command.internals.items()
                          if np.size(v) == 3} if command is not None else {})
            self.telemetry.publish_state(StateSample(
                t=t, seq=self._seq, eta=eta, nu=nu, eta_ref=eta_ref, eta_ref_dot=eta_ref_dot,
                error=error, v_c=v_c, tau=tau, thrust=setpoint.thrusts,
                output=np.asarray(setpoint.values, dtype=float), internals=internals))
        if self.cycle_log is not None:
            self.cycle_log.write([t, *eta, *nu, *eta_ref, *v_c, *tau, *setpoint.achieved_tau,
                                  float(result.engaged), float(failsafe),
                                  lateness * 1e3, compute * 1e6])

    def status(self, t: float) -> StatusSample:
        link = self.endpoint.counters.snapshot() if self.endpoint is not None else {}
        core = self.core
        est = core.estimator.status if core.estimator is not None else None
        counters = {
            "packets": int(link.get("packets_in", 0)),
            "bad_packets": int(link.get("bad_packets", 0)),
            "wrong_sysid": int(link.get("wrong_sysid", 0)),
            "unsigned": int(link.get("unsigned", 0)),
            "packets_out": int(link.get("packets_out", 0)),
            "overruns": self.stats.overruns, "cycles": self.stats.cycles,
            "failsafe_trips": core.watchdog.trips,
            **self.counters,
        }
        if est is not None:
            counters.update({"accepted": est.accepted, "gated": est.gated, "stale": est.stale,
                             "duplicate": est.duplicate, "invalid": est.invalid,
                             "estimator_resets": est.total_resets})
        if self.telemetry is not None:
            counters["telemetry_dropped"] = int(self.telemetry.counters.snapshot().get(
                "dropped_queue_full", 0))
        loop = self.stats.summary()
        loop["rate_hz"] = self.config.rate
        loop["clock_rate"] = self.clock.rate
        loop["mission_progress"] = (core.mission.progress(t) if core.mission.engaged else 0.0)
        self._status_seq += 1
        return StatusSample(
            t=t, seq=self._status_seq, mode=core.mode.value,
            vehicle_mode=self.vehicle.mode_name if self.vehicle else "",
            armed=bool(self.vehicle and self.vehicle.armed),
            failsafe=tuple(sorted(c.value for c in core.watchdog.active)),
            counters=counters, loop=loop)

    # -- tasks -------------------------------------------------------------------------------

    async def _heartbeat_task(self) -> None:
        while not self._stop.is_set():
            self._send(commands.heartbeat())
            await self._sleep(1.0)

    async def _supervisor_task(self) -> None:
        """Link bookkeeping at 2 Hz: (re)configure the vehicle, status at 1 Hz."""
        last_status = -math.inf
        while not self._stop.is_set():
            now = time.monotonic()
            alive = (self._last_heartbeat is not None
                     and now - self._last_heartbeat < self.config.link_timeout)
            if alive and not self._link_up:
                self._link_up = True
                if self.counters["reconnects"] or self._last_stream_request > -math.inf:
                    log.info("vehicle link back")
                self.counters["reconnects"] += 1
                self._configure_vehicle(now)
            elif not alive and self._link_up:
                self._link_up = False
                log.warning("vehicle link lost (no heartbeat for %.1f s)", self.config.link_timeout)
            elif alive and (self._last_state is None or now - self._last_state > 2.0) \
                    and now - self._last_stream_request > 2.0:
                self._configure_vehicle(now)
            if now - last_status >= 1.0:
                last_status = now
                t = self.clock.vehicle_time(now) if self.clock.synced else 0.0
                sample = self.status(t)
                if self.telemetry is not None:
                    self.telemetry.publish_status(sample)
                log.debug("status %s", sample)
            await self._sleep(0.5)

    async def _sleep(self, seconds: float) -> None:
        """Sleep ``seconds`` (local time) or until stopped; 0 still yields to the event loop."""
        if seconds <= 0.0:
            await asyncio.sleep(0)
            return
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(self._stop.wait(), timeout=seconds)

    async def _control_task(self) -> None:
        period = self.period
        t_next: float | None = None
        t_prev: float | None = None
        resets = self.clock.resets
        while not self._stop.is_set():
            if not self.clock.fitted:
                t_next = None
                await self._sleep(period)
                if not self._stop.is_set():
                    now = time.monotonic()
                    t = self.clock.vehicle_time(now) if self.clock.synced else 0.0
                    self._cycle(t, now, 0.0)
                continue
            if t_next is None or resets != self.clock.resets:
                resets = self.clock.resets
                t_prev = None
                t_next = math.ceil(self.clock.vehicle_time(time.monotonic()) / period) * period
            deadline = self.clock.local_time(t_next)
            # Always yield to the event loop, even when late: received datagrams (the state,
            # the vehicle's clock) must be handled between cycles, or a loop that falls behind
            # would starve its own inputs. The waker thread makes the wake-up precise.
            if self._waker is not None and deadline > time.monotonic():
                self._waiting = self._waker.wait_until(deadline)
                await self._waiting
            else:
                await asyncio.sleep(0)
            if self._stop.is_set():
                break
            now = time.monotonic()
            late_v = self.clock.vehicle_time(now) - t_next
            if late_v > period:
                missed = int(late_v // period)
                self.stats.overruns += missed
                t_next += missed * period
            dt = t_next - t_prev if t_prev is not None and t_next > t_prev else period
            self._cycle(t_next, now, max(0.0, now - deadline), min(dt, 10 * period))
            t_prev = t_next
            t_next += period

    # -- lifecycle ---------------------------------------------------------------------------

    def stop(self) -> None:
        self._stop.set()
        if self._waiting is not None and not self._waiting.done():
            self._waiting.set_result(None)

    def clear_geofence(self) -> None:
        """Release the latched geofence failsafe (SIGUSR1 in ``run``), as the operator command."""
        self.handle_command("clear_geofence")

    def _open_recorders(self) -> None:
        if self.run_dir is None:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.config.record_tlog:
            self.tlog = TlogWriter(self.run_dir / "service.tlog")
        if self.config.record_cycles:
            self.cycle_log = CycleLog(self.run_dir / "cycles.csv", CYCLE_COLUMNS)

    async def run(self, duration: float | None = None) -> int:
        """Run until ``stop()`` (or ``duration`` s of local time). Returns the exit code."""
        self._loop = asyncio.get_running_loop()
        self._waker = DeadlineWaker(self._loop)
        self._open_recorders()
        if self.telemetry is not None:
            self.telemetry.start()
        try:
            self.endpoint = await MavlinkEndpoint.open(self.config.link, on_message=self._on_message,
                                                       recorder=self.tlog)
        except OSError as exc:
            log.error("cannot open MAVLink endpoint %s: %s", self.config.link.url, exc)
            self._close()
            return 1
        log.info("MAVLink on %s (local %s:%d), sysid %d compid %d; controller %s at %.0f Hz",
                 self.config.link.url, *self.endpoint.local_address, self.config.link.source_system,
                 self.config.link.source_component, self.core.controller.name, self.config.rate)
        tasks = [asyncio.create_task(self._heartbeat_task(), name="heartbeat"),
                 asyncio.create_task(self._supervisor_task(), name="supervisor"),
                 asyncio.create_task(self._control_task(), name="control")]
        t_start = time.monotonic()
        exit_code = 0
        try:
            while not self._stop.is_set():
                if duration is not None and time.monotonic() - t_start >= duration:
                    break
                if (self._last_heartbeat is None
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

    async def _shutdown(self) -> None:
        self.core.stop()
        t = self.clock.vehicle_time(time.monotonic()) if self.clock.synced else 0.0
        neutral = self.core.step(t, self.period).setpoint
        for _ in range(3):
            self._send(neutral.message)
            await asyncio.sleep(0.02)
        if self.config.output.disarm_on_exit and self.vehicle is not None:
            ts, tc = self._target()
            self._send(commands.arm_disarm(ts, tc, False))
            await asyncio.sleep(0.05)
        if self.telemetry is not None:
            self.telemetry.publish_status(self.status(t))
        self._close()

    def _close(self) -> None:
        if self._waker is not None:
            self._waker.close()
        if self.endpoint is not None:
            self.endpoint.close()
        if self.tlog is not None:
            self.tlog.close()
        if self.cycle_log is not None:
            self.cycle_log.close()
        if self.telemetry is not None:
            self.telemetry.close()
