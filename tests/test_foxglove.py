"""The Foxglove live view (autopilot.telemetry.foxglove): a client speaking
``foxglove.websocket.v1`` reads serverInfo and advertise, subscribes, and receives the state at the
loop rate from a real flight (the SITL vehicle as a process, the service in-process)."""

from __future__ import annotations

import itertools
import json
import struct
import time
from typing import Any

import jsonschema
import pytest
from conftest import service_config, wait_until
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

from autopilot.telemetry.channels import CHANNELS, ChannelMessage
from autopilot.telemetry.foxglove import SUBPROTOCOL, FoxgloveServer, parse_address

LOOP_RATE_HZ = 100.0


def _connect(port: int) -> ClientConnection:
    return connect(f"ws://127.0.0.1:{port}", subprotocols=[Subprotocol(SUBPROTOCOL)], open_timeout=5.0)


def _handshake(ws: ClientConnection) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """serverInfo, then advertise: (the server info, topic -> channel)."""
    assert ws.subprotocol == SUBPROTOCOL
    info = json.loads(ws.recv(timeout=5.0))
    assert info["op"] == "serverInfo" and "time" in info["capabilities"]
    adv = json.loads(ws.recv(timeout=5.0))
    assert adv["op"] == "advertise"
    channels = {c["topic"]: c for c in adv["channels"]}
    return info, channels


def _receive(ws: ClientConnection, seconds: float) -> list[bytes]:
    """The binary frames received in ``seconds``."""
    out = []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        try:
            frame = ws.recv(timeout=left)
        except TimeoutError:
            break
        if isinstance(frame, bytes):
            out.append(frame)
    return out


def _messages(frames: list[bytes]) -> list[tuple[int, int, bytes]]:
    return [(*struct.unpack_from("<IQ", f, 1), f[13:]) for f in frames if f[0] == 0x01]


def test_parse_address() -> None:
    assert parse_address("127.0.0.1:9000") == ("127.0.0.1", 9000)
    assert parse_address(":0") == ("127.0.0.1", 0)
    assert parse_address("localhost") == ("localhost", 8765)
    with pytest.raises(ValueError):
        parse_address("127.0.0.1:http")


@pytest.mark.timeout(30)
def test_server_protocol_subscribe_unsubscribe() -> None:
    server = FoxgloveServer("127.0.0.1", 0)
    _, port = server.start()
    try:
        with _connect(port) as ws:
            _, channels = _handshake(ws)
            assert set(channels) == {c.topic for c in CHANNELS}
            for c in channels.values():
                assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
                jsonschema.Draft202012Validator.check_schema(json.loads(c["schema"]))
            wait_until(lambda: server.clients == 1, 5.0, "the client registered")
            ws.send(json.dumps({"op": "subscribe",
                                "subscriptions": [{"id": 7, "channelId": channels["/events"]["id"]}]}))
            time.sleep(0.2)  # the subscribe is handled on the server's loop
            ev = ChannelMessage("/events", 123_000_000_000, b'{"x":1}')
            other = ChannelMessage("/status", 123_000_000_000, b'{"y":2}')
            server.publish([ev, other], time_ns=123_000_000_000)
            frames = _receive(ws, 1.0)
            assert (7, 123_000_000_000, b'{"x":1}') in _messages(frames)
            assert len(_messages(frames)) == 1
            assert any(f[0] == 0x02 and struct.unpack_from("<Q", f, 1)[0] == 123_000_000_000
                       for f in frames)
            ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [7]}))
            time.sleep(0.2)
            server.publish([ev])
            assert _messages(_receive(ws, 0.5)) == []
    finally:
        server.close()


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_live_state_at_the_loop_rate(sitl_process, run_service) -> None:
    sitl = sitl_process()
    config = service_config({"mavlink.url": f"udpout:127.0.0.1:{sitl.port}", "telemetry.enabled": False,
                             "foxglove.listen": "127.0.0.1:0"})
    running = run_service(config, duration=40.0)
    service = running.service
    wait_until(lambda: service.reporter.channels is not None
               and service.reporter.channels.server is not None, 10.0, "the Foxglove server")
    server = service.reporter.channels.server
    assert server.address is not None and server.address[0] == "127.0.0.1"
    wait_until(lambda: service.stats.cycles > 50, 25.0, "the control loop running")
    with _connect(server.address[1]) as ws:
        _, channels = _handshake(ws)
        state_id = channels["/state"]["id"]
        pose_id = channels["/vehicle/pose"]["id"]
        assert channels["/vehicle/pose"]["schemaName"] == "foxglove.PoseInFrame"
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": state_id}, {"id": 2, "channelId": pose_id}]}))
        _receive(ws, 0.5)  # let the subscription settle
        cycles0, t0 = service.stats.cycles, time.monotonic()
        frames = _receive(ws, 3.0)
        wall = time.monotonic() - t0
        cycles = service.stats.cycles - cycles0
    running.stop(15.0)
    msgs = _messages(frames)
    state = [(ts, json.loads(payload)) for sub, ts, payload in msgs if sub == 1]
    poses = [ts for sub, ts, _ in msgs if sub == 2]
    assert len(state) > 10, f"{len(state)} state messages in {wall:.1f} s"
    span = (state[-1][0] - state[0][0]) / 1e9  # vehicle-clock seconds
    rate = (len(state) - 1) / span
    seqs = [o["seq"] for _, o in state]
    print(f"{len(state)} state messages over {span:.2f} s of vehicle time: {rate:.1f} Hz "
          f"({cycles} cycles in {wall:.2f} s wall); {server.dropped} dropped")
    # Every cycle arrives (no gaps in seq), on the loop's deadlines 10 ms apart in vehicle time (a
    # deadline missed on a loaded machine is skipped, so the mean rate may sit a little lower).
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    gaps = sorted(b[0] - a[0] for a, b in itertools.pairwise(state))
    assert gaps[len(gaps) // 2] == pytest.approx(1e9 / LOOP_RATE_HZ, abs=0.5e6)
    assert rate == pytest.approx(LOOP_RATE_HZ, rel=0.1)
    assert all(ts == round(o["t"] * 1e9) for ts, o in state)
    assert len(poses) == len(state) or abs(len(poses) - len(state)) <= 2
    # Generous wall-clock bound: most of the cycles flown in the window reached the client.
    assert len(state) >= 0.5 * cycles
    time_frames = [f for f in frames if f[0] == 0x02]
    assert time_frames, "no time frames"


def test_run_flag_and_config() -> None:
    import argparse

    from autopilot.config import ConfigError
    from autopilot.service.cli import add_arguments, overrides_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert "foxglove.listen" not in overrides_from_args(parser.parse_args([]))
    assert overrides_from_args(parser.parse_args(["--foxglove"]))["foxglove.listen"] == "127.0.0.1:8765"
    assert overrides_from_args(parser.parse_args(["--no-mcap"]))["recording.mcap"] is False
    assert service_config().foxglove is None
    assert service_config({"foxglove.listen": "127.0.0.1:9001"}).foxglove == ("127.0.0.1", 9001)
    with pytest.raises(ConfigError, match=r"foxglove\.listen"):
        service_config({"foxglove.listen": "127.0.0.1:notaport"})
