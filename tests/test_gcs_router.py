"""The ground-station link (``autopilot/service/gcs.py``), the core's topside input
(``Autopilot.observe_topside``) and the SITL's GCS failsafe (``sim/sitl/gcs_failsafe.py``).

Unit tests for the stick normalisation, the hold-back rule, the topside watchdog and the
failsafe's state machine; integration tests with the SITL vehicle as a process, the service in
this process with its GCS port on a free loopback port, and a scripted ground station (pymavlink
over UDP, sysid 255) talking to the vehicle only through the service.
"""

from __future__ import annotations

import time
from typing import Any

import pytest
from conftest import UdpClient, free_udp_port, service_config, wait_until
from pymavlink.dialects.v20 import ardupilotmega as m

from autopilot.config import ConfigError
from autopilot.core.autopilot import Autopilot
from autopilot.core.modes import Mode
from autopilot.service.gcs import (
    GcsLink,
    GcsSettings,
    manual_control_sticks,
    rc_override_sticks,
)
from autopilot.service.wiring import build_autopilot
from sim.sitl.gcs_failsafe import FS_GCS_DISARM, FS_GCS_HOLD, FS_GCS_WARN_ONLY, GcsFailsafe

# ------------------------------------------------------------------------------- normalisation


def test_manual_control_is_normalised_to_unit_sticks() -> None:
    assert manual_control_sticks(0, 0, 500, 0) == (0.0, 0.0, 0.0, 0.0)
    assert manual_control_sticks(1000, -1000, 1000, 500) == (1.0, -1.0, 1.0, 0.5)
    assert manual_control_sticks(-250, 0, 0, -1000) == (-0.25, 0.0, -1.0, -1.0)
    assert manual_control_sticks(32767, 32767, 32767, 32767) == (0.0, 0.0, 0.0, 0.0)  # invalid axes
    assert manual_control_sticks(5000, 0, 500, 0)[0] == 1.0  # out of range: clamped


def test_rc_override_is_normalised_and_non_pulses_are_centred() -> None:
    # forward (ch5), lateral (ch6), throttle (ch3), yaw (ch4), pitch (ch1), roll (ch2)
    assert rc_override_sticks({5: 1900, 6: 1100, 3: 1500, 4: 1700, 1: 0, 2: 65535}) == \
        (1.0, -1.0, 0.0, 0.5, 0.0, 0.0)
    assert rc_override_sticks({}) == (0.0,) * 6


# ------------------------------------------------------------------------------ the core input


def _core(**overrides: Any) -> Autopilot:
    return build_autopilot(service_config({"telemetry.enabled": False, **overrides}))


def test_dead_band_comes_from_the_config() -> None:
    core = _core(**{"output.pilot_dead_band": 0.2})
    assert core.authority.stick_dead_band == 0.2
    assert not core.observe_pilot_input((0.15, 0.0, 0.0, 0.0))
    assert core.observe_pilot_input((0.0, 0.0, -0.25, 0.0))
    assert core.hold_reason == "pilot stick input"


def test_topside_loss_holds_and_refuses_engage_until_back() -> None:
    core = _core()
    assert not core.observe_topside(True)
    assert core.observe_topside(False)
    assert core.hold_reason == Autopilot.TOPSIDE_LOST and core.topside_lost
    assert not core.observe_topside(False)  # once per loss
    reply = core.command("engage")
    assert not reply.accepted and "ground station lost" in reply.detail
    assert core.hold_reason == Autopilot.TOPSIDE_LOST
    core.observe_topside(True)
    assert core.hold_reason == Autopilot.TOPSIDE_LOST  # back: engaging stays the operator's act
    assert core.command("engage").accepted
    assert core.hold_reason is None


def test_gcs_config_is_validated() -> None:
    cfg = service_config({"mavlink.gcs_listen": "127.0.0.1:14660", "mavlink.gcs_timeout": 2.0,
                          "mavlink.gcs_loss_action": "continue", "telemetry.enabled": False})
    assert cfg.gcs == GcsSettings("127.0.0.1:14660", 2.0, "continue")
    assert not service_config({"telemetry.enabled": False}).gcs.enabled
    for key, value in (("mavlink.gcs_listen", "nowhere"), ("mavlink.gcs_loss_action", "panic"),
                       ("mavlink.gcs_timeout", 0.0), ("output.pilot_dead_band", 0.9)):
        with pytest.raises(ConfigError, match=key.split(".")[1]):
            service_config({key: value, "telemetry.enabled": False})


# --------------------------------------------------------------------------- the hold-back rule


class _Vehicle:
    """Stands in for the vehicle endpoint: records the raw bytes sent."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []
        self.on_message = None

    def send_bytes(self, raw: bytes) -> bool:
        self.sent.append(raw)
        return True


class _Gcs:
    """Packs what a ground station (sysid 255, compid 190) sends."""

    def __init__(self, key: bytes | None = None) -> None:
        self.mav = m.MAVLink(None, 255, 190)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 1
            self.mav.signing.timestamp = 1

    def manual(self, x: int = 0, y: int = 0, z: int = 500, r: int = 0) -> bytes:
        return bytes(m.MAVLink_manual_control_message(1, x, y, z, r, 0).pack(self.mav))

    def heartbeat(self) -> bytes:
        return bytes(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
                     .pack(self.mav))


def _link(engaged: list[bool], dead_band: float = 0.05,
          action: str = "neutral") -> tuple[GcsLink, _Vehicle, list]:
    events: list[tuple[str, Any]] = []

    def on_pilot(sticks: tuple[float, ...]) -> bool:
        took = max(abs(v) for v in sticks) > dead_band
        events.append(("sticks", took))
        if took:
            engaged[0] = False  # the core holds
        return took

    link = GcsLink(GcsSettings("127.0.0.1:0", 1.0, action), lambda: engaged[0], on_pilot,
                   lambda alive, now: events.append(("topside", alive)))
    vehicle = _Vehicle()
    link.attach(vehicle)  # type: ignore[arg-type]
    return link, vehicle, events


def test_sticks_are_held_back_while_engaged_and_a_deflection_takes_over() -> None:
    engaged = [True]
    link, vehicle, events = _link(engaged)
    gcs = _Gcs(key=bytes(range(32)))
    beat = gcs.heartbeat()
    link.datagram_received(beat, ("127.0.0.1", 5000))
    assert vehicle.sent == [beat]  # forwarded raw: the signature kept
    centred = gcs.manual(20, -30, 510, 0)
    link.datagram_received(centred, ("127.0.0.1", 5000))
    assert vehicle.sent == [beat] and link.counters.held_back == 1  # in the dead band: held back
    assert link.may_send_setpoint(time.monotonic(), engaged=True)
    takeover = gcs.manual(600, 0, 500, 0)
    link.datagram_received(takeover, ("127.0.0.1", 5000))
    assert vehicle.sent[-1] == takeover and link.counters.takeovers == 1
    after = gcs.manual(0, 0, 500, 0)
    link.datagram_received(after, ("127.0.0.1", 5000))
    assert vehicle.sent[-1] == after  # the pilot has control: every stick goes on
    assert not link.may_send_setpoint(time.monotonic(), engaged=False)  # one source of sticks
    assert events == [("sticks", False), ("sticks", True), ("sticks", False)]
    # another address is not the learned GCS: dropped
    link.datagram_received(gcs.heartbeat(), ("127.0.0.1", 5001))
    assert vehicle.sent[-1] == after


def test_topside_loss_makes_the_service_quiet_and_back_lifts_it() -> None:
    engaged = [False]
    link, _vehicle, events = _link(engaged)
    link.supervise(time.monotonic() + 100.0)
    assert not link.lost  # never seen: never lost (as ArduSub)
    link.datagram_received(_Gcs().heartbeat(), ("127.0.0.1", 5000))
    t0 = link.last_heartbeat
    assert t0 is not None
    link.supervise(t0 + 0.9)
    assert not link.lost and not link.quiet
    link.supervise(t0 + 1.0)
    assert link.lost and link.quiet and not link.may_send_setpoint(t0 + 1.0, engaged=True)
    link.supervise(t0 + 2.0)
    assert events == [("topside", False)]
    link.datagram_received(_Gcs().heartbeat(), ("127.0.0.1", 5002))  # a restarted GCS, new port
    assert not link.lost and link.gcs_address == ("127.0.0.1", 5002)
    assert events == [("topside", False), ("topside", True)]
    cont, _, _ = _link([True], action="continue")
    cont.datagram_received(_Gcs().heartbeat(), ("127.0.0.1", 5000))
    cont.supervise(time.monotonic() + 5.0)
    assert cont.lost and not cont.quiet


# ------------------------------------------------------------------------- the SITL's failsafe


def test_sitl_gcs_failsafe_follows_ardusub() -> None:
    params = {"FS_GCS_ENABLE": FS_GCS_DISARM, "FS_GCS_TIMEOUT": 5.0, "SYSID_MYGCS": 255}
    fs = GcsFailsafe()
    assert fs.check(100.0, params, armed=True).disarm is False  # never seen
    fs.seen(10.0)
    assert fs.check(14.9, params, armed=True) == fs.check(14.95, params, armed=True)
    out = fs.check(15.0, params, armed=True)
    assert out.disarm and out.warning == "MYGCS: 255, heartbeat lost" and fs.active
    again = fs.check(15.1, params, armed=True)
    assert not again.disarm and again.warning is None  # once; the warning every 30 s
    assert fs.check(46.0, params, armed=False).warning is not None
    fs.seen(50.0)
    assert not fs.check(50.1, params, armed=True).disarm and not fs.active
    hold = GcsFailsafe()
    hold.seen(0.0)
    assert hold.check(6.0, {**params, "FS_GCS_ENABLE": FS_GCS_HOLD}, armed=False).mode is None
    assert hold.check(6.1, {**params, "FS_GCS_ENABLE": FS_GCS_HOLD}, armed=True).mode == 2  # ALT_HOLD
    warn = GcsFailsafe()
    warn.seen(0.0)
    out = warn.check(6.0, {**params, "FS_GCS_ENABLE": FS_GCS_WARN_ONLY}, armed=True)
    assert out.warning and not out.disarm and out.mode is None
    off = GcsFailsafe()
    off.seen(0.0)
    assert off.check(60.0, {**params, "FS_GCS_ENABLE": 0}, armed=True).warning is None


# ------------------------------------------------------------------------------ integration


class ScriptedGcs(UdpClient):
    """A ground station on the service's GCS port: heartbeats at 2 Hz, sticks at 20 Hz."""

    def __init__(self, port: int) -> None:
        super().__init__(port, sysid=255)
        self.sticks: tuple[int, int, int, int] | None = None
        self.silent = False
        self._next_beat = 0.0
        self._next_stick = 0.0

    def tick(self) -> None:
        if self.silent:
            return
        now = time.monotonic()
        if now >= self._next_beat:
            self._next_beat = now + 0.5
            self.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if self.sticks is not None and now >= self._next_stick:
            self._next_stick = now + 0.05
            self.mav.manual_control_send(1, *self.sticks, 0)

    def pump(self, seconds: float) -> list[Any]:
        out: list[Any] = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.tick()
            out.extend(self.receive(0.02))
        return out

    def until(self, predicate: Any, timeout: float, what: str) -> float:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.tick()
            self.receive(0.02)
            if predicate():
                return time.monotonic()
        raise AssertionError(f"timed out ({timeout} s) waiting for {what}")


def _start(sitl_process: Any, run_service: Any, **overrides: Any) -> tuple[Any, Any, ScriptedGcs]:
    sitl = sitl_process()
    gport = free_udp_port()
    config = service_config({"mavlink.url": f"udpout:127.0.0.1:{sitl.port}", "telemetry.enabled": False,
                             "mavlink.gcs_listen": f"127.0.0.1:{gport}", "mavlink.gcs_timeout": 1.0,
                             **overrides})
    running = run_service(config, duration=40.0)
    service = running.service
    wait_until(lambda: service.gcs is not None and service.gcs._transport is not None, 10.0, "the GCS port")
    gcs = ScriptedGcs(gport)
    return running, service, gcs


def _record_events(service: Any) -> list[tuple[str, str, int]]:
    """Wrap the reporter's ``event``: (event, cause, cycle count) of each, on the loop thread."""
    seen: list[tuple[str, str, int]] = []
    inner = service.reporter.event

    def event(t: float, name: str, cause: str = "", detail: str = "") -> None:
        seen.append((name, cause, service.stats.cycles))
        inner(t, name, cause, detail)

    service.reporter.event = event
    return seen


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_gcs_through_the_service_and_the_pilot_takes_over(sitl_process, run_service) -> None:
    running, service, gcs = _start(sitl_process, run_service)
    try:
        events = _record_events(service)
        # (a) the GCS's heartbeat and a parameter read go through, and the answers come back
        gcs.tick()
        value = gcs.wait_for(lambda x: x.get_type() == "PARAM_VALUE" and x.param_id == "FS_GCS_ENABLE",
                             timeout=5.0, every=lambda: (gcs.tick(), gcs.mav.param_request_read_send(
                                 1, 1, b"FS_GCS_ENABLE", -1)))
        assert value.param_value == FS_GCS_DISARM
        assert any(x.get_type() == "HEARTBEAT" and x.get_srcSystem() == 1 for x in gcs.pump(1.2))
        assert service.gcs.counters.to_gcs > 0 and service.gcs.last_heartbeat is not None
        gcs.interval(m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 20.0)  # a COMMAND_LONG, acked through us

        # (b) engaged: centred sticks are held back; a deflection hands control to the pilot
        gcs.sticks = (10, -10, 500, 0)
        gcs.until(lambda: service.phase is Mode.ENGAGED, 25.0, "the service to engage")
        gcs.pump(0.5)
        assert service.phase is Mode.ENGAGED and service.gcs.counters.held_back > 0
        gcs.sticks = (600, 0, 500, 0)
        gcs.until(lambda: service.phase is Mode.HELD, 2.0, "the pilot's takeover")
        assert service.core.hold_reason == "pilot stick input"
        takeover = [c for name, cause, c in events if (name, cause) == ("gcs", "takeover")]
        held = [c for name, cause, c in events if (name, cause) == ("mode", "held")]
        assert takeover and held
        # the HELD transition is reported in the very next cycle after the takeover packet
        assert held[0] - takeover[0] == 0, (takeover, held)
        # the pilot's sticks now reach the vehicle, and only theirs: forward 600 at gain 0.5 is
        # 0.3 of full forward, +-120 us on the vectored mixer's horizontal thrusters
        servo = [x for x in gcs.pump(1.0) if x.get_type() == "SERVO_OUTPUT_RAW"]
        assert servo, "no SERVO_OUTPUT_RAW through the service"
        last = servo[-1]
        pwm = (last.servo1_raw, last.servo2_raw, last.servo3_raw, last.servo4_raw)
        assert all(abs(p - q) <= 10 for p, q in zip(pwm, (1380, 1380, 1620, 1620), strict=True)), pwm
    finally:
        gcs.close()
    assert running.stop(10.0)


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_silent_gcs_neutral_quiet_and_the_sitl_gcs_failsafe_disarms(sitl_process, run_service) -> None:
    running, service, gcs = _start(sitl_process, run_service)
    sent: list[tuple[float, str]] = []
    try:
        events = _record_events(service)
        inner_send = service.session.send

        def send(msg: Any) -> None:
            if msg is not None:
                sent.append((time.monotonic(), msg.get_type()))
            inner_send(msg)

        service.session.send = send
        gcs.tick()
        gcs.mav.param_set_send(1, 1, b"FS_GCS_TIMEOUT", 1.5, m.MAV_PARAM_TYPE_REAL32)
        value = gcs.wait_for(lambda x: x.get_type() == "PARAM_VALUE" and x.param_id == "FS_GCS_TIMEOUT",
                             timeout=5.0, every=gcs.tick)
        assert abs(value.param_value - 1.5) < 1e-6
        gcs.until(lambda: service.phase is Mode.ENGAGED, 25.0, "the service to engage")
        assert service.vehicle is not None and service.vehicle.armed
        # the GCS goes silent (it still listens)
        gcs.silent = True
        t_silent = time.monotonic()
        wait_until(lambda: service.core.hold_reason == Autopilot.TOPSIDE_LOST, 3.0, "the GCS loss")
        t_lost = time.monotonic()
        last_beat = service.gcs.last_heartbeat
        assert last_beat is not None and last_beat <= t_silent
        # lost after gcs_timeout (1 s) of silence since the last heartbeat, not before
        assert t_lost - last_beat >= 0.95, t_lost - last_beat
        assert t_lost - t_silent <= 2.0, t_lost - t_silent
        assert service.gcs.quiet
        # the core's mode follows the hold reason at its next step (one 100 Hz cycle; slack for
        # a loaded machine, where the test thread can read between the two)
        wait_until(lambda: service.phase is Mode.HELD, 0.5, "the held phase")
        assert ("gcs", "lost") in [(n, c) for n, c, _ in events]
        # ArduSub's own failsafe sees the loss: the SITL warns and disarms (FS_GCS_ENABLE 2)
        texts: list[str] = []
        end = time.monotonic() + 6.0
        while time.monotonic() < end and not any("heartbeat lost" in t for t in texts):
            texts += [x.text for x in gcs.receive(0.05) if x.get_type() == "STATUSTEXT"]
        assert any(t == "MYGCS: 255, heartbeat lost" for t in texts), texts
        wait_until(lambda: service.vehicle is not None and not service.vehicle.armed, 3.0,
                   "a disarmed vehicle")
        quiet_from = t_lost + 0.05  # one cycle, plus slack for the loop thread
        late = [kind for t, kind in sent if t > quiet_from and kind in ("MANUAL_CONTROL", "HEARTBEAT")]
        assert not late, late[:5]
        assert any(kind == "MANUAL_CONTROL" for t, kind in sent if t < t_lost)
    finally:
        gcs.close()
    assert running.stop(10.0)
