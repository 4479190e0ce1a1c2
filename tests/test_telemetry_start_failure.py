"""A Zenoh start failure (here: the port is taken) is either fatal with one clear error or an
explicit, reported degraded mode (``telemetry.required``): never a silent flight without an
operator channel."""

from __future__ import annotations

import socket
import time

import pytest
from conftest import service_config, wait_until

pytestmark = [pytest.mark.reliability, pytest.mark.integration]


@pytest.fixture
def taken_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    yield s.getsockname()[1]
    s.close()


@pytest.mark.timeout(60)
def test_a_required_telemetry_that_cannot_start_stops_the_service(taken_port: int, run_service,
                                                                   caplog) -> None:
    config = service_config({"telemetry.listen": [f"tcp/127.0.0.1:{taken_port}"],
                             "telemetry.required": True})
    running = run_service(config, duration=20.0)
    wait_until(lambda: not running.thread.is_alive(), 20.0, "the service to stop")
    assert running.result == 1
    assert any("telemetry" in r.getMessage() and "stopping" in r.getMessage() for r in caplog.records)


@pytest.mark.timeout(60)
def test_an_optional_telemetry_that_cannot_start_is_a_reported_degraded_mode(taken_port: int,
                                                                            run_service) -> None:
    config = service_config({"telemetry.listen": [f"tcp/127.0.0.1:{taken_port}"],
                             "telemetry.required": False})
    running = run_service(config, duration=20.0)
    service = running.service
    wait_until(lambda: service.counters.get("telemetry_off") == 1, 20.0, "the degraded mode to be reported")
    time.sleep(0.5)
    assert running.thread.is_alive()  # it flies on
    assert service.status(0.0).counters["telemetry_off"] == 1
    assert running.stop(10.0)
