"""Unsigned spoofs against a whole running service: counted rejections, no restart, no failsafe.

The service flies the SITL vehicle (a process) over ``udpout`` through a UDP relay on loopback
(a router on the path, as mavlink-router is on a BlueOS vehicle); the relay also injects packets
that claim to be the vehicle (sysid 1, component 1, valid CRC, unsigned), from the address the
service knows as the vehicle's, as anyone on that path could. The cases are the issue's:
one ATTITUDE stamped an hour ahead; ATTITUDE stamped 1.9 s ahead every 1.5 s; a burst of ten far
positions; and, in ``udpin`` (listen) mode, forged heartbeats from another address. The clock,
the estimator and the transport each have unit tests of their own rule
(tests/test_vehicle_clock.py, tests/test_estimator.py, tests/test_link_transport.py); this shows
the rules hold together in the service.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
from conftest import free_udp_port, service_config, wait_until
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.core.modes import Mode

pytestmark = [pytest.mark.reliability, pytest.mark.integration]


class Relay:
    """Forwards datagrams between the service (on ``port``) and the vehicle at ``vehicle``, and
    lets the test inject its own toward the service, from the relay's (the vehicle's) address."""

    def __init__(self, vehicle: tuple[str, int]) -> None:
        self.vehicle = vehicle
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.service: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="relay")
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            readable, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for sock in readable:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.front:
                    self.service = addr
                    self.back.sendto(data, self.vehicle)
                elif self.service is not None:
                    self.front.sendto(data, self.service)

    def inject(self, msg: Any, mav: Any) -> None:
        assert self.service is not None
        self.front.sendto(msg.pack(mav), self.service)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.front.close()
        self.back.close()


class Forger:
    """Packs messages as the vehicle (sysid 1, component 1) would, unsigned."""

    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))

    def send(self, msg: Any, to: tuple[str, int]) -> None:
        self.sock.sendto(msg.pack(self.mav), to)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def forger() -> Iterator[Forger]:
    f = Forger()
    yield f
    f.close()


def _engaged_service(run_service: Any, sitl_process: Any, relay_to: list[Relay]) -> Any:
    sitl = sitl_process()
    relay = Relay(("127.0.0.1", sitl.port))
    relay_to.append(relay)
    config = service_config({"mavlink.url": f"udpout:127.0.0.1:{relay.port}"})
    running = run_service(config, duration=60.0)
    service = running.service
    wait_until(lambda: service.engaged, 30.0, "the service engaged on the SITL through the relay")
    time.sleep(1.0)
    return running


def _counters(service: Any) -> dict[str, int]:
    return dict(service.status(0.0).counters)


def _tracking_error(result: Any) -> float:
    """Horizontal distance (m) between the estimate and the reference of one cycle."""
    e = result.estimate.eta[:2] - result.reference.eta[:2]
    return float(math.hypot(float(e[0]), float(e[1])))


def _vehicle_ms(service: Any) -> int:
    """The vehicle's time now (ms): the newest stamp the service's clock took. (The last cycle's
    time lags it under load, and a fix stamped there is refused as stale before the gate.)"""
    latest = service.clock.latest
    return round(max(service.last_result.t, latest.vehicle if latest is not None else 0.0) * 1000.0)


@pytest.mark.timeout(120)
def test_spoofed_stamps_and_fixes_move_nothing(run_service, sitl_process, forger: Forger) -> None:
    relays: list[Relay] = []
    try:
        running = _engaged_service(run_service, sitl_process, relays)
        service, relay = running.service, relays[0]

        def send(msg: Any) -> None:
            relay.inject(msg, forger.mav)

        t_engage = service.core.mission.t_engage
        before = _counters(service)
        error_before = _tracking_error(service.last_result)
        # One ATTITUDE an hour ahead: once taken for a reboot (mission restarted, 9.7 m error).
        send(mavlink2.MAVLink_attitude_message(_vehicle_ms(service) + 3_600_000, 0, 0, 1.0, 0, 0, 0))
        # ATTITUDE 1.9 s ahead every 1.5 s: once 10 failsafe trips in 15 s.
        for _ in range(4):
            send(mavlink2.MAVLink_attitude_message(_vehicle_ms(service) + 1900, 0, 0, -2.0, 0, 0, 0))
            time.sleep(1.5)
        # Ten far positions at current stamps, at once: once past "re-initialise after 5 gated
        # fixes", latching the geofence.
        for k in range(10):
            send(mavlink2.MAVLink_local_position_ned_message(_vehicle_ms(service) + 1 + k, 80.0, -60.0, 5.0,
                                                             0, 0, 0))
        time.sleep(2.0)
        after = _counters(service)
        result = service.last_result
        assert running.stop(10.0)
    finally:
        for r in relays:
            r.close()

    assert after["stamps_future"] - before["stamps_future"] == 5, (before, after)
    # each far fix is refused: gated, or (coalesced with a genuine one in a datagram) stale or a duplicate
    refused = sum(after[k] - before[k] for k in ("gated", "stale", "duplicate"))
    assert after["gated"] - before["gated"] >= 1 and refused >= 5, (before, after)
    assert after["vehicle_reboots"] == before["vehicle_reboots"]
    assert after["estimator_resets"] == before["estimator_resets"]
    assert after["failsafe_trips"] == before["failsafe_trips"]
    assert service.core.mission.t_engage == t_engage, "the mission was restarted"
    assert result.mode is Mode.ENGAGED and not result.causes
    # ...and the estimate still follows the real vehicle (converging on the path as before),
    # nowhere near the forged (80, -60).
    x, y = (float(v) for v in result.estimate.eta[:2])
    assert math.hypot(x - 80.0, y + 60.0) > 50.0, (x, y)
    assert _tracking_error(result) < error_before + 0.5, (error_before, _tracking_error(result))


@pytest.mark.timeout(120)
def test_forged_heartbeats_in_listen_mode_divert_nothing(run_service, sitl_process, forger: Forger) -> None:
    port = free_udp_port()
    sitl_process("--out", f"127.0.0.1:{port}")
    config = service_config({"mavlink.url": f"udpin:127.0.0.1:{port}"})
    running = run_service(config, duration=60.0)
    service = running.service
    wait_until(lambda: service.engaged, 30.0, "the service engaged on the SITL (listen mode)")
    time.sleep(1.0)
    vehicle = service.endpoint.peer
    cycles0 = service.stats.cycles
    before = _counters(service)
    heartbeat = mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
        19, 4, 3)
    forger.sock.setblocking(False)
    received = 0
    n = 0
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:  # about 450 forged heartbeats a second
        forger.send(heartbeat, ("127.0.0.1", port))
        n += 1
        time.sleep(1 / 450)
        try:
            while forger.sock.recv(65535):
                received += 1  # anything the service sent the forger: a diverted setpoint
        except BlockingIOError:
            pass
    time.sleep(0.3)
    span = time.monotonic() - t0
    after = _counters(service)
    assert received == 0, f"{received} datagrams diverted to the forger"
    assert service.endpoint.peer == vehicle
    assert service.endpoint.counters.foreign_source >= 0.9 * n, (n, service.endpoint.counters.foreign_source)
    assert after["failsafe_trips"] == before["failsafe_trips"]
    assert service.last_result.mode is Mode.ENGAGED
    assert service.stats.cycles - cycles0 > 0.8 * span * config.rate
    assert running.stop(10.0)
