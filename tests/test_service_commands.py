"""Operator commands on Zenoh (``<prefix>/command``): answered, applied, bad ones refused.

A real service (in this process, asyncio) with a real Zenoh peer on a free loopback port, and a
real client session sending the commands; no vehicle is needed for these commands.
"""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from autopilot.service.app import CompanionService, Phase
from autopilot.service.config import load_service_config
from autopilot.telemetry.view import TelemetrySubscriber, send_command
from sim.processes import free_tcp_port


@pytest.mark.integration
@pytest.mark.timeout(60)
def test_commands_are_answered_and_applied() -> None:
    zport = free_tcp_port()
    vport = free_tcp_port()  # nothing listens there: the vehicle is absent
    config = load_service_config(overrides={
        "mavlink.url": f"udpout:127.0.0.1:{vport}", "telemetry.listen": [f"tcp/127.0.0.1:{zport}"],
        "recording.directory": "", "mavlink.heartbeat_timeout": 60.0})
    service = CompanionService(config)
    thread = threading.Thread(target=lambda: asyncio.run(service.run(duration=20.0)), daemon=True)
    thread.start()
    sub = None
    try:
        deadline = time.monotonic() + 10.0
        while sub is None and time.monotonic() < deadline:
            try:
                sub = TelemetrySubscriber(f"tcp/127.0.0.1:{zport}", config.telemetry.prefix)
            except Exception:
                time.sleep(0.1)
        assert sub is not None, "the service's Zenoh endpoint never came up"
        assert send_command(sub, "pause") == 0
        assert service.paused
        time.sleep(0.1)
        assert service.phase is Phase.FAILSAFE  # no vehicle: the failsafe still takes precedence
        assert send_command(sub, "resume") == 0
        assert not service.paused
        assert send_command(sub, "clear_geofence") == 0
        assert send_command(sub, "arm") == 1  # no vehicle yet: rejected, and said so
        # A malformed command is counted, not applied, and the service keeps answering.
        sub.session.put(sub.keys.command, b'{"schema": 1, "command": "self_destruct"}')
        sub.session.put(sub.keys.command, b"\xff\x00 not json")
        time.sleep(0.3)
        assert service.telemetry is not None
        assert service.telemetry.counters.bad_commands == 2
        assert send_command(sub, "pause") == 0
    finally:
        if sub is not None:
            sub.close()
        service.stop()
        thread.join(10.0)
    assert not thread.is_alive()
