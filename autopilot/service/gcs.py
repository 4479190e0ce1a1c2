"""The ground-station link: a small MAVLink router between a GCS and the vehicle, which also
watches the pilot's sticks and the topside's heartbeat for the core.

``uuv-autopilot run --gcs-listen HOST:PORT`` (config ``mavlink.gcs_listen``) binds HOST:PORT (UDP).
The first packet that arrives there names the ground station's address (QGroundControl,
MAVProxy); after the GCS has been lost, the next packet names it again (a restarted GCS gets a
new port). From then on, like mavlink-router:

- every packet from the GCS goes to the vehicle as the raw bytes it arrived as (never
  re-encoded: sequence numbers and MAVLink 2 signatures stay the GCS's own), through the
  service's vehicle endpoint (:meth:`MavlinkEndpoint.send_bytes`);
- every packet the service accepts from the vehicle goes to the GCS, raw (:meth:`attach`).

Two things are not passed blindly (docs/ardusub.md, "Beside a ground station"):

- **The pilot's sticks.** MANUAL_CONTROL and RC_CHANNELS_OVERRIDE from the GCS are normalised
  (:func:`manual_control_sticks`, :func:`rc_override_sticks`) and handed to the core
  (``on_pilot_input``, i.e. ``Autopilot.observe_pilot_input``). While the core flies
  (``engaged()`` is true) they are held back, so that ArduSub gets one source of sticks; a
  deflection beyond the dead band hands control to the pilot at once (the core holds, the
  takeover packet and every later one are forwarded). While the pilot's sticks flow and the core
  does not fly, the service sends no setpoint of its own (:meth:`GcsLink.pilot_active`).
- **The topside's heartbeat.** GCS heartbeats are forwarded (ArduSub's own GCS failsafe needs
  them) and watched: none for ``timeout`` s after one was seen is a lost GCS, reported through
  ``on_topside(alive)``; the service applies ``loss_action`` (:data:`LOSS_ACTIONS`).

Times are local monotonic seconds. Everything runs on the event loop's thread.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.ardusub.rc import (
    MANUAL_AXIS_INVALID,
    MANUAL_XYR_LIMIT,
    MANUAL_Z_NEUTRAL,
    PWM_NEUTRAL,
    PWM_PER_UNIT,
    RC_FORWARD,
    RC_LATERAL,
    RC_PITCH,
    RC_ROLL,
    RC_THROTTLE,
    RC_YAW,
)
from autopilot.core.modes import Mode
from autopilot.link.transport import MavlinkEndpoint

log = logging.getLogger("autopilot.service")

LOSS_ACTIONS = ("neutral", "continue")
"""What a lost GCS does: ``neutral`` (the core holds, neutral output, and the service goes quiet
on the vehicle link: no setpoints, no heartbeat, so that ArduSub's own GCS failsafe sees the
loss), or ``continue`` (reported only; the mission goes on and ArduSub's GCS failsafe stays
blind, because the service's setpoints and heartbeat come from the GCS sysid)."""

GCS_TIMEOUT_DEFAULT = 3.0
"""s without a GCS heartbeat before the service acts (ArduSub's FS_GCS_TIMEOUT is 5 s)."""

PILOT_ACTIVE_S = 0.5
"""s after the pilot's last MANUAL_CONTROL / RC override during which, when the core does not
fly, the service leaves the vehicle to the pilot's sticks (no setpoint of its own)."""

PILOT_MESSAGES = frozenset({mavlink2.MAVLINK_MSG_ID_MANUAL_CONTROL,
                            mavlink2.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE})
_RC_STICKS = (RC_FORWARD, RC_LATERAL, RC_THROTTLE, RC_YAW, RC_PITCH, RC_ROLL)


def _unit(v: float) -> float:
    return min(max(float(v), -1.0), 1.0)


def manual_control_sticks(x: int, y: int, z: int, r: int) -> tuple[float, float, float, float]:
    """MANUAL_CONTROL axes as (x, y, z, r) in -1..1: x, y, r over +-1000, z around 500 (ArduSub's
    throttle: 0..1000, 500 neutral). An invalid axis (INT16_MAX) counts as centred."""
    def axis(v: int, centre: int, half_range: float) -> float:
        return 0.0 if v == MANUAL_AXIS_INVALID else _unit((v - centre) / half_range)
    xyr = float(MANUAL_XYR_LIMIT)
    return (axis(x, 0, xyr), axis(y, 0, xyr), axis(z, MANUAL_Z_NEUTRAL, float(MANUAL_Z_NEUTRAL)),
            axis(r, 0, xyr))


def rc_override_sticks(channels: dict[int, int]) -> tuple[float, ...]:
    """RC_CHANNELS_OVERRIDE pulses (us, by channel number) as forward, lateral, throttle, yaw,
    pitch, roll in -1..1 (``(pwm - 1500) / 400``, ArduSub's RCMAP); fields that are not pulses
    (0 release, UINT16_MAX ignore, or out of 800..2200 us) count as centred."""
    out = []
    for ch in _RC_STICKS:
        v = channels.get(ch, 0)
        out.append(_unit((v - PWM_NEUTRAL) / PWM_PER_UNIT) if 800 <= v <= 2200 else 0.0)
    return tuple(out)


def pilot_sticks(msg: mavlink2.MAVLink_message) -> tuple[float, ...] | None:
    """The normalised sticks of a MANUAL_CONTROL or RC_CHANNELS_OVERRIDE (None for others)."""
    msg_id = msg.get_msgId()
    if msg_id == mavlink2.MAVLINK_MSG_ID_MANUAL_CONTROL:
        return manual_control_sticks(msg.x, msg.y, msg.z, msg.r)
    if msg_id == mavlink2.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE:
        return rc_override_sticks({ch: int(getattr(msg, f"chan{ch}_raw")) for ch in _RC_STICKS})
    return None


def parse_host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); ValueError naming the problem."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


@dataclass(frozen=True)
class GcsSettings:
    """``mavlink.gcs_listen`` (HOST:PORT, "" = no GCS link), ``mavlink.gcs_timeout`` (s) and
    ``mavlink.gcs_loss_action`` (:data:`LOSS_ACTIONS`)."""

    listen: str = ""
    timeout: float = GCS_TIMEOUT_DEFAULT
    loss_action: str = "neutral"

    @property
    def enabled(self) -> bool:
        return bool(self.listen)


@dataclass
class GcsCounters:
    """What the GCS link moved and held back, since it opened."""

    from_gcs: int = 0
    to_vehicle: int = 0
    to_gcs: int = 0
    held_back: int = 0
    pilot_inputs: int = 0
    takeovers: int = 0
    bad_datagrams: int = 0
    topside_losses: int = 0


class GcsLink(asyncio.DatagramProtocol):
    """The GCS endpoint of the service (module docstring). ``engaged()``: whether the core flies
    now (the pilot's sticks are then held back); ``on_pilot_input(sticks)``: the core's
    ``observe_pilot_input`` (True: the pilot took over); ``on_topside(alive, now)``: a change of
    the topside's state (lost, or back after a loss)."""

    def __init__(self, settings: GcsSettings, engaged: Callable[[], bool],
                 on_pilot_input: Callable[[tuple[float, ...]], bool],
                 on_topside: Callable[[bool, float], None]) -> None:
        self.settings = settings
        self.engaged = engaged
        self.on_pilot_input = on_pilot_input
        self.on_topside = on_topside
        self.counters = GcsCounters()
        self.gcs_address: tuple[str, int] | None = None
        self.last_heartbeat: float | None = None
        self.last_pilot_input: float | None = None
        self.first_takeover: float | None = None
        self.lost = False
        self.vehicle: MavlinkEndpoint | None = None
        self._transport: asyncio.DatagramTransport | None = None
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True

    # -- life cycle -----------------------------------------------------------------------------

    async def open(self, vehicle: MavlinkEndpoint) -> None:
        """Bind the GCS port and attach to the vehicle endpoint (OSError if it cannot bind)."""
        host, port = parse_host_port(self.settings.listen)
        loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(lambda: self, local_addr=(host, port))
        self.attach(vehicle)

    def attach(self, vehicle: MavlinkEndpoint) -> None:
        """Forward what ``vehicle`` accepts to the GCS (chained before its own callback)."""
        self.vehicle = vehicle
        inner = vehicle.on_message

        def tap(msg: mavlink2.MAVLink_message) -> None:
            self.to_gcs(bytes(msg.get_msgbuf()))
            if inner is not None:
                inner(msg)

        vehicle.on_message = tap

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound (host, port) of the GCS port."""
        if self._transport is None:
            raise OSError("GCS link is not open")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport  # type: ignore[assignment]

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None

    def error_received(self, exc: Exception) -> None:
        log.debug("GCS socket error: %s", exc)

    # -- GCS -> vehicle -------------------------------------------------------------------------

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        now = time.monotonic()
        try:
            messages = self._parser.parse_buffer(data) or []
        except Exception:  # a parser bug must never take the service down
            messages = []
        self._parser.buf = bytearray()
        self._parser.buf_index = 0
        self._parser.expected_length = mavlink2.HEADER_LEN_V1 + 2
        good = [m for m in messages
                if m.get_msgId() not in (mavlink2.MAVLINK_MSG_ID_BAD_DATA, mavlink2.MAVLINK_MSG_ID_UNKNOWN)]
        if not good:
            self.counters.bad_datagrams += 1
            return
        if self.gcs_address is None or self.lost:
            if self.gcs_address != addr:
                log.info("ground station at %s:%d", *addr)
            self.gcs_address = addr
        elif addr != self.gcs_address:
            self.counters.bad_datagrams += 1  # a second GCS: one learned address, as a router's udpin
            return
        for msg in good:
            self.counters.from_gcs += 1
            if msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
                self._heartbeat(now)
            sticks = pilot_sticks(msg)
            if sticks is not None and not self._pilot_input(sticks, now):
                self.counters.held_back += 1
                continue
            if self.vehicle is not None and self.vehicle.send_bytes(bytes(msg.get_msgbuf())):
                self.counters.to_vehicle += 1

    def _pilot_input(self, sticks: tuple[float, ...], now: float) -> bool:
        """The core sees the sticks; True if they go on to the vehicle (the core does not fly,
        or the pilot has just taken over)."""
        self.counters.pilot_inputs += 1
        flying = self.engaged()
        took = self.on_pilot_input(sticks)
        if flying and took:
            self.counters.takeovers += 1
            if self.first_takeover is None:
                self.first_takeover = now
            log.warning("pilot stick input (%s): control to the pilot",
                        ", ".join(f"{v:+.2f}" for v in sticks))
        if flying and not took:
            return False
        self.last_pilot_input = now
        return True

    def _heartbeat(self, now: float) -> None:
        self.last_heartbeat = now
        if self.lost:
            self.lost = False
            self.on_topside(True, now)

    # -- vehicle -> GCS -------------------------------------------------------------------------

    def to_gcs(self, raw: bytes) -> None:
        """Raw bytes from the vehicle to the GCS (nothing before the GCS has spoken)."""
        if self._transport is None or self.gcs_address is None or self._transport.is_closing():
            return
        try:
            self._transport.sendto(raw, self.gcs_address)
        except OSError:
            return
        self.counters.to_gcs += 1

    # -- the topside ----------------------------------------------------------------------------

    def supervise(self, now: float) -> None:
        """Once per cycle: a GCS seen once and silent for ``timeout`` s is lost."""
        if (not self.lost and self.last_heartbeat is not None
                and now - self.last_heartbeat >= self.settings.timeout):
            self.lost = True
            self.counters.topside_losses += 1
            self.on_topside(False, now)

    @property
    def quiet(self) -> bool:
        """The service must say nothing from the GCS sysid to the vehicle (lost GCS, ``neutral``)."""
        return self.lost and self.settings.loss_action == "neutral"

    def pilot_active(self, now: float) -> bool:
        """The pilot's sticks reached the vehicle within :data:`PILOT_ACTIVE_S`."""
        return self.last_pilot_input is not None and now - self.last_pilot_input < PILOT_ACTIVE_S

    def may_send_setpoint(self, now: float, engaged: bool) -> bool:
        """Whether the service sends its own setpoint this cycle: not while quiet, and not while
        the core does not fly and the pilot's sticks flow (one source of sticks)."""
        if self.quiet:
            return False
        return engaged or not self.pilot_active(now)


class _Service(Protocol):
    """What :func:`build_gcs_link` needs of the service (``CompanionService``)."""

    config: Any
    core: Any
    session: Any
    reporter: Any

    def _vehicle_time(self, now: float) -> float: ...


def build_gcs_link(service: _Service) -> GcsLink | None:
    """The service's GCS link (None when ``mavlink.gcs_listen`` is empty), wired to its core
    (``observe_pilot_input``, ``observe_topside``) and its reporting: a Zenoh event ``gcs`` with
    cause ``takeover`` (the core's ``held`` transition says it on STATUSTEXT), ``lost`` or ``back``
    (log, STATUSTEXT through the session and the event)."""
    settings: GcsSettings = service.config.gcs
    if not settings.enabled:
        return None
    core = service.core

    def engaged() -> bool:
        return bool(core.mode is Mode.ENGAGED and core.hold_reason is None)

    def on_pilot_input(sticks: tuple[float, ...]) -> bool:
        flying = engaged()
        took = bool(core.observe_pilot_input(sticks))
        if flying and took:
            t = service._vehicle_time(time.monotonic())
            service.reporter.event(t, "gcs", "takeover", "pilot stick input beyond the dead band")
        return took

    def on_topside(alive: bool, now: float) -> None:
        t = service._vehicle_time(now)
        neutral = settings.loss_action == "neutral"
        if not alive:
            if neutral:
                core.observe_topside(False)
                detail = "neutral, held; quiet so that ArduSub's GCS failsafe sees it"
            else:
                detail = "mission continues (loss action continue)"
            log.error("ground station lost (no heartbeat for %.1f s): %s", settings.timeout, detail)
            service.session.statustext(f"UUV-AP GCS lost: {'neutral' if neutral else 'continue'}",
                                       mavlink2.MAV_SEVERITY_CRITICAL)
            service.reporter.event(t, "gcs", "lost", detail)
        else:
            if neutral:
                core.observe_topside(True)
            detail = "send engage to fly again" if neutral else "the mission went on"
            log.warning("ground station back: %s", detail)
            service.session.statustext("UUV-AP GCS back", mavlink2.MAV_SEVERITY_NOTICE)
            service.reporter.event(t, "gcs", "back", detail)

    return GcsLink(settings, engaged, on_pilot_input, on_topside)
