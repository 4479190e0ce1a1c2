"""Telemetry over a real Zenoh session on loopback, and the schema's encodings."""

from __future__ import annotations

import asyncio
import math
import queue
import socket
import time

import numpy as np
import pytest
from conftest import free_tcp_port, wait_until

from autopilot.config import ConfigError, Section
from autopilot.telemetry.publisher import TelemetryPublisher, TelemetrySettings, zenoh_config
from autopilot.telemetry.schema import (
    EventSample,
    SchemaError,
    StatusSample,
    TelemetryKeys,
    decode_event,
    decode_state,
    decode_status,
    encode_event,
    encode_state,
    encode_status,
    make_state,
)
from autopilot.telemetry.view import TelemetrySubscriber, render

PREFIX = "uuv/testvehicle"


def state(seq: int, **over):
    fields = dict(eta_ref=[1.0, 2.0, 0.1], eta_ref_dot=[0.2, 0.0, 0.0], error=[0.5, -0.1, 0.01],
                  v_c=[0.3, 0.0, 0.05], tau=[10.0, -2.0, 0.5], thrust=[1.0, 2.0, 3.0, 4.0],
                  output=[1500.0, 1600.0, 1400.0],
                  internals={"L_kin": [0.1, 0.2, 0.3], "S": [0.0, 1.0, -1.0]})
    fields.update(over)
    return make_state(0.01 * seq, seq, [0.5 * seq, 2.1, 0.09], [0.3, 0.0, 0.0], **fields)


@pytest.fixture
def publisher_and_subscriber(request):
    """A started publisher on a free loopback port, and a subscriber client connected to it."""
    encoding = getattr(request, "param", "json")
    pub = sub = None
    try:
        for _attempt in range(5):  # the free port may be taken between probe and bind: retry
            endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
            pub = TelemetryPublisher(TelemetrySettings(prefix=PREFIX, listen=(endpoint,),
                                                       encoding=encoding)).start()
            if pub.wait_open(10.0):
                break
            pub.close()
        assert pub is not None and pub.is_open, pub.error if pub else "no publisher"
        sub = TelemetrySubscriber(endpoint, PREFIX)
        time.sleep(0.3)  # let the subscription propagate to the publisher's session
        yield pub, sub
    finally:
        if sub is not None:
            sub.close()
        if pub is not None:
            pub.close()


def collect(sub: TelemetrySubscriber, n: int, timeout: float = 5.0) -> list:
    out, end = [], time.monotonic() + timeout
    while len(out) < n and time.monotonic() < end:
        try:
            out.append(sub.records.get(timeout=0.1))
        except queue.Empty:
            continue
    return out


# ----------------------------------------------------------------------------- schema
@pytest.mark.parametrize("encoding", ["json", "binary"])
def test_state_round_trips(encoding):
    s = state(7)
    back = decode_state(encode_state(s, encoding))
    assert (back.t, back.seq) == (s.t, s.seq)
    for name in ("eta", "nu", "eta_ref", "eta_ref_dot", "error", "v_c", "tau", "thrust", "output"):
        np.testing.assert_array_equal(getattr(back, name), getattr(s, name))
    assert back.internals.keys() == s.internals.keys()
    np.testing.assert_array_equal(back.internals["S"], s.internals["S"])


def test_binary_is_smaller_and_nan_is_null_in_json():
    s = state(3, tau=[math.nan, 1.0, 2.0])
    raw = encode_state(s, "json")
    assert b"NaN" not in raw and b"null" in raw  # strict JSON
    assert math.isnan(decode_state(raw).tau[0])
    assert math.isnan(decode_state(encode_state(s, "binary")).tau[0])
    assert len(encode_state(s, "binary")) < len(raw)


def test_status_and_event_round_trip():
    st = StatusSample(12.0, 4, "failsafe", "MANUAL", True, ("stale_state",), {"packets": 10, "overruns": 1},
                      {"period_s": 0.01, "jitter_p99_s": 0.002})
    assert decode_status(encode_status(st)) == st
    ev = EventSample(12.0, 2, "failsafe_enter", "stale_state", "no state for 0.6 s")
    assert decode_event(encode_event(ev)) == ev


@pytest.mark.parametrize("payload", [b"", b"{", b'{"schema": 99, "kind": "state"}', b"UUVT\x01\x01",
                                     b'{"schema": 1, "kind": "status"}', b"[1, 2]"])
def test_bad_payloads_raise_schema_error(payload):
    with pytest.raises(SchemaError):
        decode_state(payload)


def test_keys_and_settings_validation():
    keys = TelemetryKeys("uuv/bluerov2")
    assert (keys.state, keys.status, keys.events, keys.alive) == (
        "uuv/bluerov2/state", "uuv/bluerov2/status", "uuv/bluerov2/events", "uuv/bluerov2/alive")
    for bad in ("", "uuv/", "uuv/*", "/uuv"):
        with pytest.raises(ValueError):
            TelemetryKeys(bad)
    with pytest.raises(ConfigError, match=r"telemetry\.lisen"):
        TelemetrySettings.from_section(Section({"lisen": []}, "service.yaml", "telemetry"))
    s = TelemetrySettings.from_section(Section(
        {"connect": ["tcp/127.0.0.1:7448"], "encoding": "binary", "usrpwd": {"user": "u", "password": "p"},
         "zenoh": {"scouting/multicast/enabled": True}}, "service.yaml", "telemetry"))
    assert s.connect == ("tcp/127.0.0.1:7448",) and s.encoding == "binary"
    cfg = zenoh_config(s)
    assert cfg.get_json("scouting/multicast/enabled") == "false"  # forced off, whatever is passed
    assert "tcp/127.0.0.1:7447" in cfg.get_json("listen/endpoints")
    assert '"u"' in cfg.get_json("transport/auth/usrpwd/user")


def test_render_is_plain_text():
    text = render(state(2), StatusSample(1.0, 1, "engaged", "MANUAL", True), None)
    assert "seq 2" in text and "engaged" in text and "failsafe none" in text


# ----------------------------------------------------------------------------- live Zenoh
@pytest.mark.integration
@pytest.mark.parametrize("publisher_and_subscriber", ["json", "binary"], indirect=True)
def test_subscriber_receives_states_with_increasing_seq(publisher_and_subscriber):
    pub, sub = publisher_and_subscriber
    for seq in range(50):
        pub.publish_state(state(seq))
    got = collect(sub, 50)
    seqs = [r.record.seq for r in got if r.key == f"{PREFIX}/state"]
    assert len(seqs) >= 45  # DROP congestion may lose a few; never reorder
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert got[0].record.internals["L_kin"][2] == pytest.approx(0.3)


@pytest.mark.integration
def test_queryable_answers_latest_and_token_is_alive(publisher_and_subscriber):
    pub, sub = publisher_and_subscriber
    assert sub.alive()
    for seq in range(5):
        pub.publish_state(state(seq))
    pub.publish_status(StatusSample(0.05, 1, "engaged", "MANUAL", True, (), {"packets": 5}))
    pub.publish_event(EventSample(0.05, 1, "failsafe_clear", "stale_state"))
    got = collect(sub, 7)
    assert {r.key for r in got} == {f"{PREFIX}/state", f"{PREFIX}/status", f"{PREFIX}/events"}
    latest = {r.key: r.record for r in sub.latest()}
    assert latest[f"{PREFIX}/latest/state"].seq == 4
    assert latest[f"{PREFIX}/latest/status"].mode == "engaged"
    assert pub.counters.queries >= 1


@pytest.mark.integration
def test_token_disappears_when_publisher_closes(publisher_and_subscriber):
    pub, sub = publisher_and_subscriber
    assert sub.alive()
    pub.close()
    wait_until(lambda: not sub.alive(timeout=0.5), 5.0, "the liveliness token to disappear")
    assert not sub.alive(timeout=0.5)


@pytest.mark.integration
def test_misconfigured_zenoh_never_raises_into_the_caller():
    pub = TelemetryPublisher(TelemetrySettings(prefix=PREFIX, listen=("bogus/127.0.0.1:1",))).start()
    try:
        for seq in range(1000):  # returns at once whatever Zenoh does: it only appends to a deque
            pub.publish_state(state(seq))
        assert not pub.wait_open(10.0) and pub.failed and "Zenoh" in (pub.error or "")
        pub.publish_status(StatusSample(0.0, 0, "engaged"))
        c = pub.counters
        assert c.published == 0 and c.dropped_not_open + c.dropped_queue_full == 1001
    finally:
        pub.close()


@pytest.mark.integration
def test_full_queue_drops_oldest_and_counts():
    # listener on a port that is certainly taken: we hold it bound, so open fails
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        pub = TelemetryPublisher(TelemetrySettings(prefix=PREFIX, listen=(f"tcp/127.0.0.1:{port}",),
                                                   queue_size=4))
        # not started: the queue fills and the oldest samples go
        for seq in range(10):
            pub.publish_state(state(seq))
        assert pub.counters.dropped_queue_full == 6 and pub.counters.queued == 10
        pub.start()
        assert not pub.wait_open(10.0)
        assert pub.counters.dropped_not_open == 4  # what was queued is discarded, counted
        pub.close()


@pytest.mark.integration
def test_records_hop_to_asyncio(publisher_and_subscriber):
    pub, sub = publisher_and_subscriber

    async def main():
        records = sub.to_asyncio(asyncio.get_running_loop())
        await asyncio.sleep(0.3)  # let the new subscription reach the publisher
        for seq in range(3):
            pub.publish_state(state(seq))
        got = [await asyncio.wait_for(records.get(), 5.0) for _ in range(3)]
        return [r.record.seq for r in got]

    assert asyncio.run(main()) == [0, 1, 2]
