"""The pilot has authority, end to end: a second ground station (a separate process) disarms
the vehicle mid-flight and stops its streams; the service must step back, say why, and never arm
the vehicle again by itself (issue: it used to re-arm after any 2 s state gap or reconnect).

The SITL vehicle runs as a process at 5x real time, the service in this process (its core is
inspected directly), its Zenoh telemetry read by a real subscriber; loopback only.
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import connect_subscriber, service_config, wait_until

from autopilot.core.modes import Mode
from autopilot.telemetry.schema import EventSample

SPEED = 5.0
WATCH_VEHICLE_S = 30.0
SCRIPT = Path(__file__).parent / "scripts" / "pilot_gcs.py"


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_a_pilot_disarm_holds_the_service_and_the_vehicle_stays_disarmed(sitl_process, run_service) -> None:
    sitl = sitl_process("--speed", str(SPEED))
    config = service_config({"mavlink.url": f"udpout:127.0.0.1:{sitl.port}"})
    running = run_service(config, duration=90.0)
    service = running.service
    wait_until(lambda: service.phase is Mode.ENGAGED, 30.0, "the service engaging")
    sub = connect_subscriber(config.telemetry.listen[0], config.telemetry.prefix, timeout=10.0)
    try:
        gcs = subprocess.run([sys.executable, str(SCRIPT), str(sitl.port), str(WATCH_VEHICLE_S), str(SPEED)],
                             capture_output=True, text=True, timeout=90.0)
        lines = [json.loads(ln) for ln in gcs.stdout.splitlines() if ln.startswith("{")]
        assert gcs.returncode == 0, gcs.stderr[-2000:]
        result = lines[-1]["result"]
        # the vehicle stayed disarmed for the whole watch (30 s of vehicle time), heartbeats seen
        assert result["stayed_disarmed"], lines
        assert result["heartbeats_seen"] >= 10
        # the service says it is held by the pilot, on its status and as an event
        assert service.phase is Mode.HELD
        assert service.core.hold_reason == "disarmed by the pilot"
        status = service.status(0.0)
        assert status.mode == "held" and status.hold == "disarmed by the pilot"
        assert not status.armed
        events = []
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            try:
                rec = sub.records.get(timeout=0.1).record
            except queue.Empty:
                continue
            if isinstance(rec, EventSample) and rec.event == "mode":
                events.append((rec.cause, rec.detail))
        assert ("held", "disarmed by the pilot") in events, events
        latest = sub.latest(timeout=2.0)
        statuses = [r.record for r in latest if getattr(r.record, "mode", None) == "held"]
        assert statuses, "the status on Zenoh does not say held"
    finally:
        sub.close()
    assert running.stop(10.0)
