"""The companion service: an asyncio daemon that flies the vehicle with the hybrid controller.

Data flow per control cycle (DESIGN.md): measurements (MAVLink, decoded, fused as they arrive)
-> estimate predicted to the cycle's vehicle time -> mission reference -> hybrid law (V_c, tau)
-> thruster allocation -> output stage (MANUAL_CONTROL / RC override / passthrough) -> UDP.
Telemetry (Zenoh) and the recorders tap every cycle without blocking it.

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
import enum
import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.allocation import load_allocator
from autopilot.control.registry import build_controller
from autopilot.service.cycle_log import CycleLog
from autopilot.estimation import Outcome, StateEstimator
from autopilot.guidance import load_path
from autopilot.link import commands
from autopilot.link.decode import VehicleStatus, decode_heartbeat, decode_measurements
from autopilot.link.tlog import TlogWriter
from autopilot.link.transport import MavlinkEndpoint
from autopilot.core.mission import Mission
from autopilot.core.output import Setpoint, build_output
from autopilot.core.safety import FailsafeCause, Transition, Watchdog
from autopilot.service.config import ServiceConfig
from autopilot.state import Estimate, NonFiniteInputError
from autopilot.telemetry.publisher import TelemetryPublisher
from autopilot.telemetry.schema import EventSample, StateSample, StatusSample
from autopilot.vehicle.model import wrap_angle
from autopilot.service.vehicle_clock import VehicleClock
from autopilot.service.waker import DeadlineWaker

log = logging.getLogger(__name__)

#: Messages whose ``time_boot_ms`` feeds the vehicle clock.
CLOCK_MESSAGES = frozenset({"ATTITUDE", "LOCAL_POSITION_NED", "SYSTEM_TIME", "GLOBAL_POSITION_INT"})
CYCLE_COLUMNS = (
    "t", "x", "y", "psi", "u", "v", "r", "x_ref", "y_ref", "psi_ref",
    "u_c", "v_c", "r_c", "tau_x", "tau_y", "tau_n", "ach_x", "ach_y", "ach_n",
    "engaged", "failsafe", "lateness_ms", "compute_us",
)


class Phase(enum.Enum):
    WAITING_VEHICLE = "waiting_vehicle"
    WAITING_ESTIMATE = "waiting_estimate"
    DISARMED = "disarmed"
    ENGAGED = "engaged"
    PAUSED = "paused"
    FAILSAFE = "failsafe"
    STOPPED = "stopped"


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
    """One vehicle, one controller. Build it from a :class:`ServiceConfig`, then ``await run()``."""

    def __init__(self, config: ServiceConfig, run_dir: Path | None = None) -> None:
        self.config = config
        self.model = config.model()
        self.controller = build_controller(config.controller, self.model, config.gains)
        self.estimator = StateEstimator(self.model, config.estimator)
        self.allocator = load_allocator(config.vehicle, config.allocation)
        self.output = build_output(config.output.kind, self.allocator,
                                   config.link.vehicle_sysid or 1,
                                   pilot_gain=config.output.pilot_gain,
                                   channels=config.output.passthrough_channels)
        self.mission = Mission(load_path(config.mission_path), config.mission_frame)
        self.watchdog = Watchdog(config.state_timeout, config.geofence)
        self.clock = VehicleClock()
        self.period = 1.0 / config.rate
        self.run_dir = run_dir
        self.phase = Phase.WAITING_VEHICLE
        self.vehicle: VehicleStatus | None = None
        self.endpoint: MavlinkEndpoint | None = None
        self.telemetry = (TelemetryPublisher(config.telemetry, on_command=self._command_threadsafe)
                          if config.telemetry.enabled else None)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._waker: DeadlineWaker | None = None
        self._waiting: asyncio.Future[None] | None = None
        self.paused = False
        self.tlog: TlogWriter | None = None
        self.cycle_log: CycleLog | None = None
        self.stats = LoopStats()
        self.counters: dict[str, int] = {"measurements_rejected": 0, "vehicle_reboots": 0,
                                         "reconnects": 0, "acks": 0, "nacks": 0}
        self.engaged = False
        self._seq = 0
        self._status_seq = 0
        self._event_seq = 0
        self._last_heartbeat: float | None = None
        self._last_state: float | None = None
        self._last_stream_request = -math.inf
        self._link_up = False
        self._clock_reboots_seen = 0
        self._output_finite = True
        self._achieved = np.zeros(3)
        self._last_setpoint: Setpoint = self.output.neutral()
        self._stop = asyncio.Event()
        self.last_reference: np.ndarray | None = None

    # -- inbound -----------------------------------------------------------------------------

    def _on_message(self, msg: mavlink2.MAVLink_message) -> None:
        now = time.monotonic()
        mtype = msg.get_type()
        if mtype == "HEARTBEAT":
            status = decode_heartbeat(msg)
            if status is not None:
                self.vehicle = status
                self._last_heartbeat = now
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
            if self.estimator.add(m) is Outcome.ACCEPTED:
                self._last_state = now

    def _command_threadsafe(self, command: str) -> None:
        """Zenoh thread: hop to the event loop (never touch the service from here)."""
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self.handle_command, command)

    def handle_command(self, command: str) -> bool:
        """An operator command (``<prefix>/command`` on Zenoh, see the telemetry schema)."""
        t = self.clock.vehicle_time(time.monotonic()) if self.clock.synced else 0.0
        ts, tc = self._target()
        accepted, detail = True, "accepted"
        if command == "clear_geofence":
            self.clear_geofence()
        elif command == "pause":
            self.paused = True
        elif command == "resume":
            self.paused = False
        elif command in ("arm", "disarm"):
            if self.vehicle is None:
                accepted, detail = False, "rejected: no vehicle yet"
            else:
                self._send(commands.arm_disarm(ts, tc, command == "arm"))
        else:
            accepted, detail = False, "rejected: unknown command"
        log.warning("operator command %s: %s", command, detail)
        self._statustext(f"UUV-AP {command}: {detail}"[:50], mavlink2.MAV_SEVERITY_NOTICE)
        self._event(t, "command", command, detail)
        return accepted

    def _on_vehicle_reboot(self) -> None:
        """The vehicle's clock ran backwards: it restarted. Start the estimate and mission anew."""
        self._clock_reboots_seen = self.clock.reboots
        self.counters["vehicle_reboots"] += 1
        log.warning("vehicle clock went backwards: vehicle restarted; re-initialising")
        self.estimator.reset()
        self._disengage()
        self.mission = Mission(self.mission.base, self.mission.frame)
        self._last_stream_request = -math.inf

    # -- outbound helpers --------------------------------------------------------------------

    def _send(self, msg: mavlink2.MAVLink_message) -> None:
        if self.endpoint is not None:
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

    # -- the cycle ---------------------------------------------------------------------------

    def _disengage(self) -> None:
        self.engaged = False

    def _engage(self, est: Estimate, t: float) -> None:
        self.controller.reset()
        if not self.mission.engaged:
            self.mission.engage(est.eta, t)
            log.info("engaged %s on %s (%s) at t=%.2f s", self.controller.name,
                     self.config.mission_path, self.config.mission_frame, t)
        else:
            log.info("re-engaged at t=%.2f s (mission time %.2f s)", t, self.mission.mission_time(t))
        self.engaged = True

    def _on_transition(self, tr: Transition, t: float) -> None:
        for cause in tr.raised:
            log.warning("FAILSAFE %s: neutral thrust", cause.value)
            self._statustext(f"UUV-AP failsafe: {cause.value}", mavlink2.MAV_SEVERITY_CRITICAL)
            self._event(t, "failsafe_enter", cause.value)
        for cause in tr.cleared:
            log.warning("failsafe %s cleared", cause.value)
            self._statustext(f"UUV-AP cleared: {cause.value}", mavlink2.MAV_SEVERITY_NOTICE)
            self._event(t, "failsafe_clear", cause.value)

    def _cycle(self, t: float, local_now: float, lateness: float, dt: float | None = None) -> None:
        """One control cycle at vehicle time t (s); ``dt`` (s) since the previous cycle's deadline
        (the nominal period unless deadlines were skipped)."""
        c0 = time.perf_counter()
        est: Estimate | None = None
        if self.estimator.valid:
            try:
                est = self.estimator.estimate_at(t)
            except Exception:  # a failing estimator is a failsafe, never a crash
                log.exception("estimate failed")
        link_alive = (self._last_heartbeat is not None
                      and local_now - self._last_heartbeat < self.config.link_timeout)
        position = (float(est.eta[0]), float(est.eta[1])) if est is not None else None
        tr = self.watchdog.evaluate(local_now=local_now, last_state_local=self._last_state,
                                    estimate_valid=est is not None,
                                    output_finite=self._output_finite, position=position,
                                    link_alive=link_alive)
        if tr is not None:
            self._on_transition(tr, t)
        armed = bool(self.vehicle and self.vehicle.armed)
        if self.watchdog.tripped or not armed or est is None or self.paused:
            self._disengage()
        elif not self.engaged:
            self._engage(est, t)

        command = None
        ref = None
        setpoint = None
        retry_output = FailsafeCause.OUTPUT_NOT_FINITE in self.watchdog.active
        if est is not None and self.mission.engaged and (self.engaged or retry_output):
            if retry_output:
                self.controller.reset()
            ref = self.mission.reference(t)
            try:
                command = self.controller.step(est, ref, dt or self.period, achieved_tau=self._achieved)
                self._output_finite = bool(np.all(np.isfinite(command.tau)))
            except NonFiniteInputError as exc:
                log.warning("controller refused its input: %s", exc)
                self._output_finite = False
                command = None
            if self.engaged and self._output_finite and command is not None:
                allocation = self.allocator.allocate(command.tau)
                setpoint = self.output.setpoint(allocation)
        if setpoint is None:
            setpoint = self.output.neutral()
        if not np.all(np.isfinite(setpoint.achieved_tau)):
            setpoint = self.output.neutral()
        self._send(setpoint.message)
        self._last_setpoint = setpoint
        self._achieved = setpoint.achieved_tau
        if self.estimator.valid:
            self.estimator.set_input(setpoint.achieved_tau, t)
        self.phase = (Phase.FAILSAFE if self.watchdog.tripped else Phase.ENGAGED if self.engaged
                      else Phase.PAUSED if self.paused
                      else Phase.WAITING_ESTIMATE if est is None else Phase.DISARMED)
        compute = time.perf_counter() - c0
        self.stats.cycles += 1
        self.stats.lateness.append(lateness)
        self.stats.compute.append(compute)
        self._publish_cycle(t, est, ref, command, setpoint, lateness, compute)

    def _publish_cycle(self, t: float, est: Estimate | None, ref: Any, command: Any,
                       setpoint: Setpoint, lateness: float, compute: float) -> None:
        self._seq += 1
        zero = np.zeros(3)
        eta = est.eta if est is not None else zero
        nu = est.nu if est is not None else zero
        eta_ref = ref.eta if ref is not None else eta
        eta_ref_dot = ref.eta_dot if ref is not None else zero
        self.last_reference = eta_ref
        error = np.array([eta_ref[0] - eta[0], eta_ref[1] - eta[1],
                          float(wrap_angle(eta_ref[2] - eta[2]))])
        v_c = command.velocity if command is not None else zero
        tau = command.tau if command is not None and self.engaged else zero
        if self.telemetry is not None:
            internals = ({k: np.asarray(v, dtype=float) for k, v in command.internals.items()
                          if np.size(v) == 3} if command is not None else {})
            self.telemetry.publish_state(StateSample(
                t=t, seq=self._seq, eta=eta, nu=nu, eta_ref=eta_ref, eta_ref_dot=eta_ref_dot,
                error=error, v_c=v_c, tau=tau, thrust=setpoint.thrusts,
                output=np.asarray(setpoint.values, dtype=float), internals=internals))
        if self.cycle_log is not None:
            self.cycle_log.write([t, *eta, *nu, *eta_ref, *v_c, *tau, *setpoint.achieved_tau,
                                  float(self.engaged), float(self.watchdog.tripped),
                                  lateness * 1e3, compute * 1e6])

    def status(self, t: float) -> StatusSample:
        link = self.endpoint.counters.snapshot() if self.endpoint is not None else {}
        est = self.estimator.status
        counters = {
            "packets": int(link.get("packets_in", 0)),
            "bad_packets": int(link.get("bad_packets", 0)),
            "wrong_sysid": int(link.get("wrong_sysid", 0)),
            "unsigned": int(link.get("unsigned", 0)),
            "packets_out": int(link.get("packets_out", 0)),
            "accepted": est.accepted, "gated": est.gated, "stale": est.stale,
            "duplicate": est.duplicate, "invalid": est.invalid,
            "estimator_resets": est.total_resets,
            "overruns": self.stats.overruns, "cycles": self.stats.cycles,
            "failsafe_trips": self.watchdog.trips,
            **self.counters,
        }
        if self.telemetry is not None:
            counters["telemetry_dropped"] = int(self.telemetry.counters.snapshot().get(
                "dropped_queue_full", 0))
        loop = self.stats.summary()
        loop["rate_hz"] = self.config.rate
        loop["clock_rate"] = self.clock.rate
        loop["mission_progress"] = (self.mission.progress(t) if self.mission.engaged else 0.0)
        self._status_seq += 1
        return StatusSample(
            t=t, seq=self._status_seq, mode=self.phase.value,
            vehicle_mode=self.vehicle.mode_name if self.vehicle else "",
            armed=bool(self.vehicle and self.vehicle.armed),
            failsafe=tuple(sorted(c.value for c in self.watchdog.active)),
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
        log.warning("geofence failsafe cleared by command")
        self.watchdog.clear_geofence()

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
                 self.config.link.source_component, self.controller.name, self.config.rate)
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
        neutral = self.output.neutral()
        for _ in range(3):
            self._send(neutral.message)
            await asyncio.sleep(0.02)
        if self.config.output.disarm_on_exit and self.vehicle is not None:
            ts, tc = self._target()
            self._send(commands.arm_disarm(ts, tc, False))
            await asyncio.sleep(0.05)
        self.phase = Phase.STOPPED
        if self.telemetry is not None:
            t = self.clock.vehicle_time(time.monotonic()) if self.clock.synced else 0.0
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
