"""Fuzzing the SITL vehicle: random bytes and damaged packets never crash it, and are counted.

Two levels: the protocol state machine directly (hypothesis, thousands of inputs, no sockets),
and the real process over UDP (thousands of datagrams, then it must still answer)."""

from __future__ import annotations

import math
import random
import struct
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as m
from test_sitl_protocol import Client, arm, make_vehicle, of_type

VALID_BUILDERS = (
    lambda mav: mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
    lambda mav: mav.command_long_send(1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 1e4, 0, 0, 0, 0, 0),
    lambda mav: mav.param_set_send(1, 1, b"FS_PILOT_TIMEOUT", 2.0, 9),
    lambda mav: mav.param_request_read_send(1, 1, b"SYSID_MYGCS", -1),
    lambda mav: mav.manual_control_send(1, 500, -200, 500, 100, 0),
    lambda mav: mav.rc_channels_override_send(1, 1, 1500, 1500, 1500, 1600, 1700, 1400, 0, 0),
    lambda mav: mav.set_mode_send(1, 1, 19),
    lambda mav: mav.timesync_send(0, 42),
    lambda mav: mav.heartbeat_send(6, 8, 0, 0, 0),
    lambda mav: mav.param_request_list_send(1, 1),
)
NAN_BUILDERS = (
    lambda mav: mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, math.nan, 0, 0, 0, 0, 0, 0),
    lambda mav: mav.command_long_send(1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, math.nan, math.inf,
                                      0, 0, 0, 0, 0),
    lambda mav: mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0, math.nan, math.nan, 0, 0, 0, 0, 0),
    lambda mav: mav.param_set_send(1, 1, b"FS_PILOT_TIMEOUT", math.nan, 9),
    lambda mav: mav.param_set_send(1, 1, b"SYSID_MYGCS", -math.inf, 4),
)


pytestmark = pytest.mark.reliability


def valid_packets(sysid: int = 255) -> list[bytes]:
    client = Client(sysid)
    out = []
    for build in VALID_BUILDERS:
        build(client.mav)
        out.append(client.take())
    return out


def nan_packets() -> list[bytes]:
    client = Client()
    out = []
    for build in NAN_BUILDERS:
        build(client.mav)
        out.append(client.take())
    return out


def mutate(pkt: bytes, rng: random.Random) -> bytes:
    """One damaged copy of a valid packet: bad CRC, truncated, wrong length, junk or unknown id."""
    b = bytearray(pkt)
    kind = rng.randrange(6)
    if kind == 0:                                   # flip a byte anywhere after the magic
        i = rng.randrange(1, len(b))
        b[i] ^= rng.randrange(1, 256)
    elif kind == 1:                                 # truncated
        b = b[: rng.randrange(1, len(b))]
    elif kind == 2:                                 # wrong payload length byte
        b[1] = (b[1] + rng.randrange(1, 255)) % 256
    elif kind == 3:                                 # trailing junk
        b += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
    elif kind == 4:                                 # a message id nobody knows
        b[7:10] = rng.randrange(20000, 1 << 24).to_bytes(3, "little")
    else:                                           # MAVLink 1 magic with a v2 body
        b[0] = 0xFE
    return bytes(b)


SHARED = make_vehicle()


@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400) | st.builds(lambda b, body: b + body, st.sampled_from([b"\xfd", b"\xfe"]),
                                           st.binary(max_size=300)))
def test_random_bytes_never_raise(data: bytes) -> None:
    before = SHARED.counters.datagrams
    SHARED.handle_datagram(data)
    SHARED.step(0.005)
    assert SHARED.counters.datagrams == before + 1
    assert not SHARED.armed


def test_thousands_of_mutated_packets_are_counted_and_the_vehicle_still_answers() -> None:
    rng = random.Random(5)
    vehicle = make_vehicle()
    gcs = Client()
    packets = valid_packets()
    for _ in range(3000):
        vehicle.handle_datagram(mutate(rng.choice(packets), rng))
    for pkt in nan_packets() * 20:
        vehicle.handle_datagram(pkt)
    c = vehicle.counters
    assert c.bad_crc > 300 and c.truncated > 300 and c.unknown_message > 300 and c.bad_prefix > 300
    assert c.bad_field >= 100           # every NaN/inf field refused and counted
    assert vehicle.params["FS_PILOT_TIMEOUT"] in (2.0, 3.0) and vehicle.params["SYSID_MYGCS"] == 255
    for _ in range(1200):
        vehicle.step(0.005)             # the 5 s STATUSTEXT report fires within 6 s
    vehicle.handle_datagram(b"\xfd\x00junk")
    texts = []
    for _ in range(1200):
        texts += [x.text for x in of_type(gcs.parse(vehicle.step(0.005)), "STATUSTEXT")]
    assert any(t.startswith("SITL rx bad") for t in texts)
    assert of_type(arm(vehicle, gcs), "COMMAND_ACK")[0].result == m.MAV_RESULT_ACCEPTED


@pytest.mark.integration
def test_udp_fuzzing_leaves_the_process_running_and_answering(sitl_process, udp_clients) -> None:
    rng = random.Random(11)
    proc = sitl_process("-v")
    gcs = udp_clients(proc.port)
    fuzzer = udp_clients(proc.port, sysid=255)
    packets = valid_packets()
    datagrams: list[bytes] = []
    for i in range(2000):
        n = rng.randrange(0, 300)
        head = bytes([rng.choice((0xFD, 0xFE, rng.randrange(256)))]) if i % 2 else b""
        datagrams.append(head + rng.randbytes(n))
    datagrams += [mutate(rng.choice(packets), rng) for _ in range(2000)]
    datagrams += nan_packets() * 20
    datagrams += [b"", b"\xfd" * 65000, struct.pack("<BBBBBBBHB", 0xFD, 255, 0, 0, 0, 255, 0, 0, 0)]
    rng.shuffle(datagrams)
    for start in range(0, len(datagrams), 50):       # paced so the socket buffer keeps up
        for d in datagrams[start:start + 50]:
            fuzzer.sock.sendto(d, fuzzer.addr)
        time.sleep(0.01)
    assert proc.proc.poll() is None, proc.stderr_text()
    ack = gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == m.MAV_RESULT_ACCEPTED
    gcs.interval(m.MAVLINK_MSG_ID_SYS_STATUS, 10)
    status = gcs.latest("SYS_STATUS", 0.5)
    assert status.errors_count1 > 1000         # malformed: prefix, CRC, length, truncated
    assert status.errors_count3 > 100          # unknown message ids
    assert status.errors_count4 >= 50          # NaN / inf / out-of-range fields
    assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
    gcs.wait_for(lambda x: x.get_type() == "STATUSTEXT" and x.text.startswith("SITL rx bad"), 6.0)
    assert proc.stop() == 0
    lines = [ln for ln in proc.stderr_text().splitlines() if " bad=" in ln]
    assert lines and int(lines[-1].split(" bad=")[1].split()[0]) > 1000


@pytest.mark.integration
def test_strangers_cannot_push_the_peers_out(sitl_process, udp_clients) -> None:
    """Garbage from many ports makes no peer, and a full peer table keeps its peers: the ground
    station keeps getting the vehicle's messages however many strangers talk to the SITL."""
    rng = random.Random(3)
    proc = sitl_process()
    gcs = udp_clients(proc.port)
    gcs.interval(m.MAVLINK_MSG_ID_ATTITUDE, 20)
    assert gcs.latest("ATTITUDE", 2.0) is not None
    strangers = [udp_clients(proc.port, sysid=200 + i) for i in range(30)]
    for s in strangers[:20]:  # garbage only: never a peer
        for _ in range(20):
            s.sock.sendto(rng.randbytes(rng.randrange(1, 200)), s.addr)
    for i, s in enumerate(strangers[20:]):  # valid MAVLink from 10 more ports: the table fills
        s.sock.sendto(valid_packets(sysid=220 + i)[0], s.addr)
    time.sleep(0.3)
    gcs.receive(0.2)  # what was queued while the strangers talked
    got = gcs.receive(1.0)
    assert sum(1 for x in got if x.get_type() == "ATTITUDE") >= 10
    assert proc.proc.poll() is None
