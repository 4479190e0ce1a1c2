"""flight.mcap: the typed channels of a recorded flight (autopilot.telemetry.channels, mcap_log,
autopilot.service.channel_tap).

A recorded flight's MCAP opens with the ``mcap`` reader: every channel is present, each message is
valid against its channel's JSON Schema, timestamps are on the vehicle clock, and the per-cycle
channels hold one message per cycle flown (as many as ``cycles.csv`` has rows).
"""

from __future__ import annotations

import csv
import json
from collections import Counter, defaultdict
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import jsonschema
import numpy as np
import pytest
from conftest import service_config, wait_until
from mcap.reader import make_reader

from autopilot.service.channel_tap import ChannelTap
from autopilot.telemetry.channels import (
    CHANNELS,
    NED_IN_WORLD,
    PER_CYCLE_TOPICS,
    SCHEMAS,
    CycleRecord,
    time_ns,
)
from autopilot.telemetry.mcap_log import write_run_log
from autopilot.telemetry.schema import EventSample, StatusSample, make_state

WALL_NS = 10**18  # 2001-09-09: a log time above this is a wall-clock time, not the vehicle's


def read_mcap(path: Path) -> tuple[dict[str, list[tuple[int, int, Any]]], dict[str, Any]]:
    """topic -> [(log_time, publish_time, decoded JSON)], validating every message against its
    channel's JSON Schema; and the summary's per-channel schema names."""
    by_topic: dict[str, list[tuple[int, int, Any]]] = defaultdict(list)
    validators: dict[int, Any] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None, "no summary: the file was not closed cleanly"
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "jsonschema", channel.topic
            assert channel.message_encoding == "json"
            if schema.id not in validators:
                js = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(js)
                validators[schema.id] = jsonschema.Draft202012Validator(js)
            obj = json.loads(message.data)
            validators[schema.id].validate(obj)
            by_topic[channel.topic].append((message.log_time, message.publish_time, obj))
    return by_topic, schemas


def _stamp_ns(obj: Any) -> int:
    return int(obj["timestamp"]["sec"]) * 1_000_000_000 + int(obj["timestamp"]["nsec"])


def test_schemas_are_valid_json_schemas() -> None:
    for name, schema in SCHEMAS.items():
        jsonschema.Draft202012Validator.check_schema(schema)
        assert schema.get("title", name) == name


def test_channel_tap_writes_every_channel(tmp_path: Path) -> None:
    """Synthetic cycles, a status, an event and packets both ways, through the writer thread."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    heartbeat = mav.heartbeat_encode(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                     0, 0, 0).pack(mav)
    path = tmp_path / "flight.mcap"
    tap = ChannelTap(path)
    tap.start()
    tap.write(heartbeat, True)  # before the first cycle: waits for the clock map
    n = 250
    for k in range(n):
        t = 100.0 + 0.01 * k
        state = make_state(t, k + 1, [k * 0.01, 0.0, 0.1], [0.5, 0.0, 0.0], eta_ref=[k * 0.01 + 0.1, 0, 0.1],
                           thrust=[1.0, -1.0, 2.0, 0.5], output=[0.1, 0.2, 0.0, 0.5],
                           internals={"S": [0.0, float("nan"), 1.0]})
        tap.cycle(CycleRecord(state, np.array([1.0, 0.0, 0.2]), "MANUAL_CONTROL", False,
                              "engaged", True, False, ()))
        if k % 50 == 0:
            tap.write(heartbeat, False)
    tap.status(StatusSample(101.0, 1, "engaged", "MANUAL", True, (), {"cycles": n}, {"rate_hz": 100.0}))
    tap.event(EventSample(100.5, 1, "failsafe_enter", "stale_state"))
    tap.close()
    assert tap.dropped == 0 and tap.errors == 0
    msgs, schemas = read_mcap(path)
    assert set(schemas) == {c.topic for c in CHANNELS}
    assert {c.topic: c.schema for c in CHANNELS} == schemas
    for topic in PER_CYCLE_TOPICS:
        assert len(msgs[topic]) == n, topic
    assert len(msgs["/mavlink/in"]) == 1 and len(msgs["/mavlink/out"]) == 5
    assert msgs["/mavlink/in"][0][2]["name"] == "HEARTBEAT"
    assert msgs["/status"][0][2]["mode"] == "engaged" and msgs["/events"][0][2]["cause"] == "stale_state"
    # Vehicle clock: log time = publish time = the cycle's t; the message's timestamp too.
    for log_time, publish_time, obj in msgs["/state"]:
        assert log_time == publish_time == time_ns(obj["t"]) == _stamp_ns(obj)
    assert msgs["/state"][0][0] == time_ns(100.0)
    # The early packet is stamped by the first cycle's clock, the others near their cycle.
    packets = msgs["/mavlink/in"] + msgs["/mavlink/out"]
    assert all(abs(lt - time_ns(100.0)) < 5 * 10**9 for lt, _, _ in packets)
    static = [o for _, _, o in msgs["/tf"] if o["child_frame_id"] == "ned"]
    assert static and static[0]["parent_frame_id"] == "world"
    assert tuple(static[0]["rotation"][k] for k in "xyzw") == NED_IN_WORLD
    body = [o for _, _, o in msgs["/tf"] if o["child_frame_id"] == "base_link"]
    assert len(body) == n and body[0]["parent_frame_id"] == "ned"
    assert msgs["/reference/path"] and msgs["/reference/path"][-1][2]["frame_id"] == "ned"


def test_write_run_log_offline(tmp_path: Path) -> None:
    """``compare --mcap``'s writer: a RunLog's arrays as the same channels."""
    n = 120
    t = np.arange(n) * 0.01
    est = np.zeros((n, 6))
    est[:, 0] = t
    log = SimpleNamespace(t=t, state=est, estimate=est, reference=est[:, :3] + 0.1,
                          velocity_command=np.ones((n, 3)), tau=np.full((n, 3), 2.0),
                          internals={"S": np.zeros((n, 3))})
    path = write_run_log(tmp_path / "run.mcap", log, name="BB+BSMC")
    msgs, _ = read_mcap(path)
    assert len(msgs["/state"]) == n and len(msgs["/command/tau"]) == n
    assert msgs["/state"][-1][0] == time_ns(t[-1])
    assert msgs["/error"][0][2]["e_x"] == pytest.approx(0.1)


# ------------------------------------------------------------------------------ a real flight

@pytest.mark.integration
@pytest.mark.timeout(90)
def test_recorded_flight_mcap_matches_the_cycles(tmp_path: Path, sitl_process, run_service) -> None:
    sitl = sitl_process()
    run_dir = tmp_path / "run"
    config = service_config({"mavlink.url": f"udpout:127.0.0.1:{sitl.port}", "telemetry.enabled": False})
    running = run_service(config, duration=40.0, run_dir=run_dir)
    service = running.service
    wait_until(lambda: service.core.mode.value == "engaged", 25.0, "engaged")
    engaged_at = service.stats.cycles
    wait_until(lambda: service.stats.cycles >= engaged_at + 300, 15.0, "300 cycles engaged")
    assert running.stop(15.0)
    cycles = service.stats.cycles
    tap = service.reporter.channels
    assert tap is not None and tap.dropped == 0 and tap.errors == 0, (tap.dropped, tap.errors)

    msgs, schemas = read_mcap(run_dir / "flight.mcap")
    with open(run_dir / "cycles.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    print(f"{cycles} cycles, {len(rows)} csv rows; messages per channel: "
          f"{ {k: len(v) for k, v in sorted(msgs.items())} }")
    assert set(schemas) == {c.topic for c in CHANNELS}
    for topic in (*PER_CYCLE_TOPICS, "/tf", "/vehicle/path", "/reference/path", "/status", "/events",
                  "/mavlink/in", "/mavlink/out"):
        assert msgs[topic], f"no messages on {topic}"
    # One message per cycle flown, on each per-cycle channel.
    assert len(rows) == cycles
    for topic in PER_CYCLE_TOPICS:
        assert len(msgs[topic]) == cycles, topic
    # The vehicle clock: the state's times are the cycles' t, 10 ms apart, not wall-clock times.
    state_t = np.array([lt for lt, _, _ in msgs["/state"]]) / 1e9
    csv_t = np.array([float(r["t"]) for r in rows])
    assert np.allclose(np.sort(state_t), csv_t, atol=1e-5)
    assert np.median(np.diff(np.sort(state_t))) == pytest.approx(0.01, abs=1e-4)
    assert all(lt == pt < WALL_NS for topic in msgs for lt, pt, _ in msgs[topic])
    assert [o["seq"] for _, _, o in msgs["/state"]] == list(range(1, cycles + 1))
    modes = Counter(o["mode"] for _, _, o in msgs["/mode"])
    assert modes["engaged"] >= 300, modes
    # Raw MAVLink: every packet the tlog holds, both ways, stamped within the flight.
    tlog = service.reporter.tlog
    assert tlog is not None
    assert len(msgs["/mavlink/in"]) + len(msgs["/mavlink/out"]) == tlog.records
    names_in = Counter(o["name"] for _, _, o in msgs["/mavlink/in"])
    names_out = Counter(o["name"] for _, _, o in msgs["/mavlink/out"])
    assert names_in["HEARTBEAT"] > 0 and names_out["MANUAL_CONTROL"] > 0, (names_in, names_out)
    lo, hi = state_t.min(), state_t.max()
    late = [lt / 1e9 for lt, _, _ in msgs["/mavlink/in"] if lt / 1e9 > lo]
    assert late and max(late) < hi + 2.0
    assert all(o["local_time"] > WALL_NS / 1e9 for _, _, o in msgs["/mavlink/in"][:10])
