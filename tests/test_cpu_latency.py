"""control.cpu_wake_latency: the Linux PM QoS request the service holds while it runs."""

from __future__ import annotations

import logging
import os
import struct
from pathlib import Path

import pytest
from conftest import service_config, wait_until

from autopilot.service.config import load_service_config
from autopilot.service.cpu_latency import DEVICE, CpuLatencyRequest, current_target_us


def test_the_request_is_the_latency_in_whole_microseconds_as_a_native_int32(tmp_path: Path) -> None:
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    request = CpuLatencyRequest.hold(25e-6, device)
    assert request is not None and request.held and request.latency_us == 25
    assert device.read_bytes() == struct.pack("=i", 25)
    request.close()
    request.close()   # idempotent
    assert not request.held
    assert CpuLatencyRequest.microseconds(0.0) == 0
    assert CpuLatencyRequest.microseconds(1e9) == 2**31 - 1
    for bad in (-1e-6, float("nan")):
        with pytest.raises(ValueError):
            CpuLatencyRequest.microseconds(bad)


def test_a_missing_or_refused_device_is_a_warning_and_no_request(tmp_path: Path, caplog) -> None:
    caplog.set_level(logging.WARNING, logger="autopilot.service.cpu_latency")
    assert CpuLatencyRequest.hold(0.0, tmp_path / "absent") is None
    assert "cannot open" in caplog.text and "absent" in caplog.text
    read_only = tmp_path / "read-only"
    read_only.write_bytes(b"")
    read_only.chmod(0o400)
    if os.geteuid() != 0:   # root opens a read-only file all the same
        caplog.clear()
        assert CpuLatencyRequest.hold(0.0, read_only) is None
        assert "needs root" in caplog.text


def test_the_config_key_reaches_the_service_config() -> None:
    assert load_service_config(overrides={"control.cpu_wake_latency": 0}).cpu_wake_latency == 0.0
    assert load_service_config(overrides={"control.cpu_wake_latency": 5e-5}).cpu_wake_latency == 5e-5


@pytest.mark.skipif(not os.access(DEVICE, os.W_OK), reason="needs root and /dev/cpu_dma_latency")
def test_the_kernel_holds_the_request_until_it_is_closed() -> None:
    before = current_target_us()
    assert before is not None
    request = CpuLatencyRequest.hold(3e-6)
    assert request is not None
    try:
        target = current_target_us()
        assert target is not None and target <= 3   # the strictest request held (others may hold 0)
    finally:
        request.close()
    after = current_target_us()
    assert after is not None and (after > 3 or before <= 3)


@pytest.mark.integration
@pytest.mark.timeout(60)
@pytest.mark.skipif(not os.access(DEVICE, os.W_OK), reason="needs root and /dev/cpu_dma_latency")
def test_the_service_holds_the_request_while_it_runs_and_withdraws_it_at_the_end(run_service) -> None:
    config = service_config({"control.cpu_wake_latency": 4e-6, "telemetry.enabled": False})
    running = run_service(config, duration=2.0)
    wait_until(lambda: running.service.cpu_wake_request is not None, 15.0, "the request")
    request = running.service.cpu_wake_request
    assert request is not None and request.held and request.latency_us == 4
    target = current_target_us()
    assert target is not None and target <= 4
    assert running.service.status(0.0).loop["cpu_wake_latency_s"] == pytest.approx(4e-6)  # operators see it
    assert running.stop(15.0)
    assert not request.held and running.service.cpu_wake_request is None


def test_without_the_key_the_service_asks_nothing(run_service) -> None:
    running = run_service(service_config({"telemetry.enabled": False}), duration=0.5)
    assert running.stop(15.0)
    assert running.service.cpu_wake_request is None
    assert "cpu_wake_latency_s" not in running.service.status(0.0).loop
