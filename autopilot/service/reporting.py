"""Reporting: what the core decided, told to the world without slowing the loop.

- MAVLink STATUSTEXT (through the session's ``statustext``) for failsafe and mode changes;
- Zenoh telemetry (``autopilot.telemetry``): the state every cycle, events on change, the
  status at 1 Hz; publishing only queues (a worker thread sends);
- the recorders: ``cycles.csv`` (one row per control cycle) and the tlog (every packet in and
  out, written by the link endpoint);
- ``flight.mcap`` and the Foxglove live view (``autopilot.service.channel_tap``): the same
  cycles, status, events and raw packets as typed channels, encoded in a writer thread.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.core.autopilot import StepResult
from autopilot.core.modes import Mode, ModeTransition
from autopilot.core.safety import Transition
from autopilot.link.tlog import TlogWriter
from autopilot.link.transport import MavlinkEndpoint
from autopilot.service.channel_tap import ChannelTap
from autopilot.service.config import ServiceConfig
from autopilot.service.cycle_log import CycleLog
from autopilot.telemetry.channels import CycleRecord
from autopilot.telemetry.publisher import TelemetryPublisher
from autopilot.telemetry.schema import EventSample, StateSample, StatusSample
from autopilot.vehicle.model import wrap_angle_float

log = logging.getLogger("autopilot.service")

CYCLE_COLUMNS = (
    "t", "x", "y", "psi", "u", "v", "r", "x_ref", "y_ref", "psi_ref",
    "u_c", "v_c", "r_c", "tau_x", "tau_y", "tau_n", "ach_x", "ach_y", "ach_n",
    "engaged", "failsafe", "lateness_ms", "compute_us",
    "z", "z_ref", "w", "w_c", "Z", "ach_Z",
)
"""The columns of ``cycles.csv`` (NED m/rad, body FRD m/s, rad/s, N, N m; ms; us). The depth
columns (``z``, ``z_ref`` m and ``w``, ``w_c`` m/s NED down; ``Z``, ``ach_Z`` the commanded and
achieved heave force, N body FRD z) are NaN without a depth channel (``control.depth: off``)."""


def depth_values(result: StepResult) -> tuple[float, float, float, float, float, float]:
    """(z, z_ref, w, w_c, Z, achieved Z) of a cycle (m, m, m/s, m/s, N, N; NED down / body FRD z),
    NaN where the cycle has none."""
    nan = math.nan
    depth, ref = result.depth, result.reference
    heave = result.command.heave if result.command is not None and result.engaged else None
    return (nan if depth is None else depth.z, nan if ref is None or ref.depth is None else ref.depth.z,
            nan if depth is None else depth.w, nan if heave is None else heave.w_c,
            nan if heave is None else heave.Z,
            result.setpoint.achieved_heave if heave is not None else nan)

StatusText = Callable[[str, int], None]

_ZERO = np.zeros(3)
_ZERO.flags.writeable = False   # shared by every cycle without an estimate: never written


def _floats(v: Any) -> Any:
    """A 3-vector's values as Python floats, cheaply (one C call for an array)."""
    return v.tolist() if type(v) is np.ndarray else v


class Reporter:
    """Telemetry and recorders of one service. ``statustext(text, severity)`` sends on MAVLink."""

    def __init__(self, config: ServiceConfig, statustext: StatusText,
                 on_command: Callable[[str], None] | None = None,
                 on_bad_command: Callable[[str, str | None], None] | None = None) -> None:
        self.config = config
        self.statustext = statustext
        self.telemetry = (TelemetryPublisher(config.telemetry, on_command=on_command,
                                             on_bad_command=on_bad_command)
                          if config.telemetry.enabled else None)
        self.tlog: TlogWriter | None = None
        self.cycle_log: CycleLog | None = None
        self.channels: ChannelTap | None = None
        self.post: Callable[[Callable[[], None]], object] | None = None
        """Run a callable on the event loop from another thread (set by the service)."""
        self.now: Callable[[], float] = lambda: 0.0
        """The vehicle time (s) for events raised off the loop (set by the service)."""
        self._seq = 0
        self._status_seq = 0
        self._event_seq = 0

    def open(self, run_dir: Path | None) -> None:
        """Start the telemetry worker and open the recorders in ``run_dir`` (None: no recording)."""
        if run_dir is not None:
            run_dir.mkdir(parents=True, exist_ok=True)
            if self.config.record_tlog:
                self.tlog = TlogWriter(run_dir / "service.tlog", on_failure=self._recorder_failed)
            if self.config.record_cycles:
                self.cycle_log = CycleLog(run_dir / "cycles.csv", CYCLE_COLUMNS,
                                          on_failure=self._recorder_failed)
        mcap_path = run_dir / "flight.mcap" if run_dir is not None and self.config.record_mcap else None
        if mcap_path is not None or self.config.foxglove is not None:
            self.channels = ChannelTap(mcap_path, self.config.foxglove)
            self.channels.start()
        if self.telemetry is not None:
            self.telemetry.start()

    def attach_link(self, endpoint: MavlinkEndpoint | None) -> None:
        """Tap the endpoint's raw packets, both directions, for ``/mavlink/in`` and ``/mavlink/out``."""
        if endpoint is not None and self.channels is not None:
            endpoint.packet_taps.append(self.channels.write)

    def _recorder_failed(self, reason: str) -> None:
        """A recorder turned itself off (its writer thread): say so on the event loop."""
        def report() -> None:
            self.statustext(f"UUV-AP recording off: {reason.split(':', 1)[0]}"[:50],
                            mavlink2.MAV_SEVERITY_WARNING)
            self.event(self.now(), "recording", "off", reason)
        if self.post is not None:
            self.post(report)

    def close(self, timeout: float = 1.8) -> None:
        """Flush and close the recorders and the telemetry session; the recorders together get
        ``timeout`` s (a stalled disk does not hold up shutdown)."""
        recorders = [r for r in (self.tlog, self.cycle_log) if r is not None]
        for r in recorders:
            r.stop()
        deadline = time.monotonic() + timeout
        for r in recorders:
            r.close(deadline - time.monotonic())
        if self.channels is not None:
            self.channels.close()
        if self.telemetry is not None:
            self.telemetry.close()

    def event(self, t: float, event: str, cause: str = "", detail: str = "") -> None:
        """One event on ``<prefix>/events`` (vehicle time t, s)."""
        if self.telemetry is not None or self.channels is not None:
            self._event_seq += 1
            sample = EventSample(t, self._event_seq, event, cause, detail)
            if self.telemetry is not None:
                self.telemetry.publish_event(sample)
            if self.channels is not None:
                self.channels.event(sample)

    def status(self, sample: StatusSample) -> None:
        """The 1 Hz status on ``<prefix>/status``."""
        if self.telemetry is not None:
            self.telemetry.publish_status(sample)
        if self.channels is not None:
            self.channels.status(sample)

    def next_status_seq(self) -> int:
        """The sequence number of the next status sample."""
        self._status_seq += 1
        return self._status_seq

    def failsafe(self, tr: Transition, t: float) -> None:
        """A change of the watchdog's causes: log, STATUSTEXT and an event per cause."""
        for cause in tr.raised:
            log.warning("FAILSAFE %s: neutral thrust", cause.value)
            self.statustext(f"UUV-AP failsafe: {cause.value}", mavlink2.MAV_SEVERITY_CRITICAL)
            self.event(t, "failsafe_enter", cause.value)
        for cause in tr.cleared:
            log.warning("failsafe %s cleared", cause.value)
            self.statustext(f"UUV-AP cleared: {cause.value}", mavlink2.MAV_SEVERITY_NOTICE)
            self.event(t, "failsafe_clear", cause.value)

    def mode(self, tr: ModeTransition, t: float, detail: str) -> None:
        """A change of the core's mode: log and an event (``mode``, the new mode, the reason);
        stepping back (leaving ``engaged``, or held by the pilot) also on STATUSTEXT."""
        if tr.engage:
            log.info("engaged %s, at t=%.2f s", detail, t)
        else:
            log.info("mode %s -> %s at t=%.2f s: %s", tr.source.value, tr.target.value, t, tr.reason)
        if tr.target is Mode.HELD:
            log.warning("held by the pilot: %s; send engage to fly again", tr.reason)
        if tr.disengage or tr.target is Mode.HELD:
            severity = (mavlink2.MAV_SEVERITY_WARNING if tr.target is Mode.HELD
                        else mavlink2.MAV_SEVERITY_NOTICE)
            self.statustext(f"UUV-AP {tr.target.value}: {tr.reason}"[:50], severity)
        self.event(t, "mode", tr.target.value, tr.reason)

    def cycle(self, result: StepResult, lateness: float, compute: float) -> None:
        """One cycle's state sample and cycle-log row (after the setpoint was sent: nothing here
        delays it). Only what a consumer takes is built: the telemetry sample when telemetry or
        the channels are on, the row when ``cycles.csv`` is recorded."""
        self._seq += 1
        publish = self.telemetry is not None or self.channels is not None
        cycle_log = self.cycle_log
        if not publish and cycle_log is None:
            return
        est, ref, command, setpoint, t = (result.estimate, result.reference, result.command,
                                          result.setpoint, result.t)
        eta = est.eta if est is not None else _ZERO
        nu = est.nu if est is not None else _ZERO
        eta_ref = ref.eta if ref is not None else eta
        v_c = command.velocity if command is not None else _ZERO
        tau = result.tau_sent
        failsafe = bool(result.causes) and result.mode is Mode.FAILSAFE
        if publish:
            eta_ref_dot = ref.eta_dot if ref is not None else _ZERO
            error = np.array([eta_ref[0] - eta[0], eta_ref[1] - eta[1],
                              wrap_angle_float(float(eta_ref[2] - eta[2]))])
            internals = ({k: np.asarray(v, dtype=float) for k, v in command.internals.items()
                          if np.size(v) == 3} if command is not None else {})
            if result.depth is not None:  # the depth channel, as two 3-vector internals (schema)
                z, z_ref, w, w_c, Z, _ = depth_values(result)
                internals["depth"] = np.array([z, z_ref, w])
                internals["heave"] = np.array([w_c, Z, setpoint.achieved_heave])
            sample = StateSample(
                t=t, seq=self._seq, eta=eta, nu=nu, eta_ref=eta_ref, eta_ref_dot=eta_ref_dot,
                error=error, v_c=v_c, tau=tau, thrust=setpoint.thrusts,
                output=np.asarray(setpoint.values, dtype=float), internals=internals)
            if self.telemetry is not None:
                self.telemetry.publish_state(sample)
            if self.channels is not None:
                self.channels.cycle(CycleRecord(
                    sample, setpoint.achieved_tau,
                    setpoint.message.get_type() if setpoint.message is not None else "",
                    setpoint.scaled, result.mode.value, result.engaged, failsafe,
                    tuple(sorted(c.value for c in result.causes))))
        if cycle_log is not None:
            cycle_log.write([t, *_floats(eta), *_floats(nu), *_floats(eta_ref), *_floats(v_c),
                             *_floats(tau), *_floats(setpoint.achieved_tau),
                             float(result.engaged), float(failsafe),
                             lateness * 1e3, compute * 1e6, *depth_values(result)])
