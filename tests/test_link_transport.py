"""MavlinkEndpoint over real UDP sockets on 127.0.0.1: round trips, filters, counters, signing."""

from __future__ import annotations

import asyncio
import random
import socket
import threading
import time

import pytest
from conftest import async_wait_until
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.ardusub.signing import signing_key_from_passphrase, signing_timestamp_now
from autopilot.config import ConfigError, Section
from autopilot.link.commands import heartbeat
from autopilot.link.transport import EndpointAddress, LinkError, LinkSettings, MavlinkEndpoint

pytestmark = pytest.mark.integration

VEHICLE = 1
KEY = signing_key_from_passphrase("test-passphrase")
RNG = random.Random(20261214)


def noise(n: int) -> bytes:
    """Seeded random bytes."""
    return bytes(RNG.getrandbits(8) for _ in range(n))


def vehicle_packer(sysid: int = VEHICLE, key: bytes | None = None) -> mavlink2.MAVLink:
    """A pymavlink packer playing the vehicle (sysid, component 1), optionally signing."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 3
        mav.signing.timestamp = signing_timestamp_now()
    return mav


def attitude(mav: mavlink2.MAVLink, t_ms: int = 1000) -> bytes:
    msg = mavlink2.MAVLink_attitude_message(t_ms, 0.0, 0.0, 0.5, 0.0, 0.0, 0.1)
    raw = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return raw


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20.0))


def test_endpoint_url_parsing():
    assert EndpointAddress.parse("udpin:127.0.0.1:14550") == EndpointAddress("udpin", "127.0.0.1", 14550)
    for bad in ("udp:1.2.3.4:5", "udpin:127.0.0.1", "udpout:127.0.0.1:0", "udpin:h:x"):
        with pytest.raises(LinkError):
            EndpointAddress.parse(bad)
    with pytest.raises(LinkError):
        LinkSettings("udpin:127.0.0.1:0", signing_key=b"short")
    with pytest.raises(LinkError, match="NOT_A_MESSAGE"):
        LinkSettings("udpin:127.0.0.1:0", allow_unsigned=frozenset({"NOT_A_MESSAGE"}))


def test_round_trip_between_udpin_and_udpout():
    async def main():
        got_vehicle: list = []
        service = await MavlinkEndpoint.open(LinkSettings("udpin:127.0.0.1:0", vehicle_sysid=VEHICLE))
        port = service.local_address[1]
        vehicle = await MavlinkEndpoint.open(
            LinkSettings(f"udpout:127.0.0.1:{port}", source_system=VEHICLE, source_component=1,
                         vehicle_sysid=255), on_message=got_vehicle.append)
        try:
            assert not service.send(heartbeat())  # udpin: no peer before the vehicle spoke
            assert service.counters.send_dropped == 1
            assert vehicle.send(mavlink2.MAVLink_attitude_message(1234, 0.1, 0.2, 0.3, 0.0, 0.0, 0.4))
            msg = await service.recv(timeout=2.0)
            assert msg is not None and msg.get_type() == "ATTITUDE"
            assert msg.time_boot_ms == 1234 and msg.get_srcSystem() == VEHICLE
            assert msg.yaw == pytest.approx(0.3)
            # the service answers the vehicle's address, with its own ids
            assert service.send(heartbeat())
            await async_wait_until(lambda: got_vehicle)
            hb = got_vehicle[0]
            assert hb.get_type() == "HEARTBEAT" and hb.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
            assert (hb.get_srcSystem(), hb.get_srcComponent()) == (255, mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER)
            assert service.counters.packets_in == 1 and service.counters.per_type == {"ATTITUDE": 1}
            assert service.counters.packets_out == 1
        finally:
            service.close()
            vehicle.close()
    run(main())


def test_bad_datagrams_are_counted_and_never_crash(raw_socket):
    async def main():
        received: list = []
        ep = await MavlinkEndpoint.open(LinkSettings("udpin:127.0.0.1:0", vehicle_sysid=VEHICLE),
                                        on_message=received.append)
        addr = ep.local_address
        mav = vehicle_packer()
        good = attitude(mav)
        bad_crc = bytearray(attitude(mav))
        bad_crc[-1] ^= 0xFF
        try:
            raw_socket.sendto(b"\x00garbage garbage", addr)            # bad prefix
            raw_socket.sendto(good[: len(good) // 2], addr)             # truncated
            raw_socket.sendto(bytes(bad_crc), addr)                     # bad CRC
            raw_socket.sendto(attitude(vehicle_packer(sysid=42)), addr)  # wrong sysid
            raw_socket.sendto(b"\xfd" + noise(600), addr)              # random after a marker
            raw_socket.sendto(b"\xfd" * 5000, addr)                     # oversized
            raw_socket.sendto(b"", addr)                                # empty
            raw_socket.sendto(attitude(mav), addr)                      # a good one still gets through
            await async_wait_until(lambda: ep.counters.datagrams_in >= 8)
            c = ep.counters
            assert [m.get_type() for m in received] == ["ATTITUDE"]
            assert c.packets_in == 1
            assert c.wrong_sysid == 1
            assert c.bad_crc >= 1 and c.truncated >= 1 and c.oversized == 1 and c.bad_prefix >= 2
            assert c.bad_packets >= 5
        finally:
            ep.close()
    run(main())


def test_truncated_datagram_does_not_swallow_the_next(raw_socket):
    async def main():
        ep = await MavlinkEndpoint.open(LinkSettings("udpin:127.0.0.1:0", vehicle_sysid=VEHICLE))
        mav = vehicle_packer()
        try:
            for i in range(20):
                raw = attitude(mav, t_ms=i)
                raw_socket.sendto(raw[:7], ep.local_address)
                raw_socket.sendto(attitude(mav, t_ms=1000 + i), ep.local_address)
            await async_wait_until(lambda: ep.counters.datagrams_in >= 40)
            assert [m.time_boot_ms for m in ep.drain()] == [1000 + i for i in range(20)]
            assert ep.counters.truncated == 20
        finally:
            ep.close()
    run(main())


def test_flood_of_bad_and_wrong_sysid_packets(raw_socket):
    """Thousands of hostile datagrams: all counted, the queue stays bounded, good ones arrive."""
    async def main():
        ep = await MavlinkEndpoint.open(LinkSettings("udpin:127.0.0.1:0", vehicle_sysid=VEHICLE,
                                                     queue_size=64))
        good, intruder = vehicle_packer(), vehicle_packer(sysid=7)
        n = 3000
        try:
            for i in range(n):
                kind = i % 3
                if kind == 0:
                    raw_socket.sendto(noise(40), ep.local_address)
                elif kind == 1:
                    raw_socket.sendto(attitude(intruder, t_ms=i), ep.local_address)
                else:
                    raw_socket.sendto(attitude(good, t_ms=i), ep.local_address)
                if i % 100 == 99:  # let the loop read a batch, so the kernel buffer never overflows
                    await async_wait_until(lambda i=i: ep.counters.datagrams_in >= i + 1, timeout=5.0)
            c = ep.counters
            assert c.datagrams_in == n
            assert c.wrong_sysid == n // 3
            assert c.packets_in == n // 3
            assert len(ep.drain()) == 64 and c.queue_dropped == c.packets_in - 64
            # every datagram is accounted for (a random one may hold more than one bad piece)
            assert c.bad_packets >= n // 3
            assert c.packets_in + c.wrong_sysid + c.bad_packets >= c.datagrams_in
        finally:
            ep.close()
    run(main())


def test_signing_accepts_signed_and_refuses_unsigned(raw_socket):
    async def main():
        ep = await MavlinkEndpoint.open(LinkSettings("udpin:127.0.0.1:0", vehicle_sysid=VEHICLE,
                                                     signing_key=KEY))
        signed = vehicle_packer(key=KEY)
        unsigned = vehicle_packer()
        wrong_key = vehicle_packer(key=signing_key_from_passphrase("not the key"))
        try:
            raw_socket.sendto(attitude(unsigned, 1), ep.local_address)
            raw_socket.sendto(attitude(wrong_key, 2), ep.local_address)
            raw_socket.sendto(attitude(signed, 3), ep.local_address)
            replay = attitude(signed, 4)
            raw_socket.sendto(replay, ep.local_address)
            raw_socket.sendto(replay, ep.local_address)  # same timestamp again: a replay
            await async_wait_until(lambda: ep.counters.datagrams_in >= 5)
            got = ep.drain()
            assert [m.time_boot_ms for m in got] == [3, 4]
            assert all(m.get_signed() for m in got)
            assert ep.counters.unsigned == 1
            assert ep.counters.bad_signature == 2  # wrong key and replay
            # a forged packet (wrong key) with a far-future timestamp on the genuine stream must
            # not make the next genuine packet look like a replay
            wrong_key.signing.timestamp = signed.signing.timestamp + 10**9
            raw_socket.sendto(attitude(wrong_key, 5), ep.local_address)
            raw_socket.sendto(attitude(signed, 6), ep.local_address)
            await async_wait_until(lambda: ep.counters.datagrams_in >= 7)
            assert [m.time_boot_ms for m in ep.drain()] == [6]
            # what we send is signed and verifiable with the key
            assert ep.send(heartbeat())
            data, _ = raw_socket.recvfrom(512)
            assert data[2] & mavlink2.MAVLINK_IFLAG_SIGNED
            checker = vehicle_packer(key=KEY)
            msgs = checker.parse_buffer(data)
            assert msgs and msgs[0].get_type() == "HEARTBEAT" and msgs[0].get_signed()
        finally:
            ep.close()
    run(main())


def test_signing_allows_named_unsigned_types(raw_socket):
    async def main():
        ep = await MavlinkEndpoint.open(LinkSettings("udpin:127.0.0.1:0", vehicle_sysid=VEHICLE,
                                                     signing_key=KEY,
                                                     allow_unsigned=frozenset({"HEARTBEAT"})))
        mav = vehicle_packer()
        try:
            raw_socket.sendto(heartbeat().pack(mav), ep.local_address)
            raw_socket.sendto(attitude(mav), ep.local_address)
            await async_wait_until(lambda: ep.counters.datagrams_in >= 2)
            assert [m.get_type() for m in ep.drain()] == ["HEARTBEAT"]
            assert ep.counters.unsigned == 1
        finally:
            ep.close()
    run(main())


def test_callback_exception_is_counted_not_raised(raw_socket):
    async def main():
        def broken(_msg):
            raise RuntimeError("bug in a consumer")

        ep = await MavlinkEndpoint.open(LinkSettings("udpin:127.0.0.1:0"), on_message=broken)
        try:
            raw_socket.sendto(attitude(vehicle_packer()), ep.local_address)
            raw_socket.sendto(attitude(vehicle_packer()), ep.local_address)
            await async_wait_until(lambda: ep.counters.datagrams_in >= 2)
            assert ep.counters.callback_errors == 2 and ep.counters.packets_in == 2
        finally:
            ep.close()
    run(main())


def test_loop_keeps_running_under_a_flood():
    """A thread floods the port while a ticker task runs on the loop: the ticker keeps ticking and
    the vehicle's messages keep arriving, with the flood still going on."""
    async def main():
        ep = await MavlinkEndpoint.open(LinkSettings("udpin:127.0.0.1:0", vehicle_sysid=VEHICLE))
        addr = ep.local_address
        ticks = 0
        stop = threading.Event()
        flood_sent = [0]

        def flood() -> None:
            intruder = vehicle_packer(sysid=66)
            hostile = [noise(60), b"\xfd" + noise(80), attitude(intruder)]
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                end = time.monotonic() + 30.0  # bounded; the test stops it long before
                while not stop.is_set() and time.monotonic() < end:
                    s.sendto(hostile[flood_sent[0] % 3], addr)
                    flood_sent[0] += 1
                    if flood_sent[0] % 100 == 0:
                        # ~20k datagrams/s at most: a hostile peer, not this thread holding the
                        # GIL of the process under test (which would measure the GIL, not the link)
                        time.sleep(0.005)

        async def ticker() -> None:
            nonlocal ticks
            while not stop.is_set():
                await asyncio.sleep(0.01)
                ticks += 1

        flooder = threading.Thread(target=flood, daemon=True)
        tick_task = asyncio.create_task(ticker())
        good = vehicle_packer()
        flooder.start()
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
                # the vehicle streams at 100 Hz while the flood goes on; the kernel drops some of
                # its datagrams too (the socket buffer is full), so stream until 10 got through
                for i in range(2000):
                    if ep.counters.packets_in >= 10 and i >= 30:  # and >= 0.3 s of flood
                        break
                    vehicle.sendto(attitude(good, t_ms=i), addr)
                    await asyncio.sleep(0.01)
            assert ep.counters.packets_in >= 10
            assert flooder.is_alive()  # the flood was still running while all this happened
            assert ticks >= 10
            c = ep.counters
            assert c.wrong_sysid > 0 and c.bad_packets > 0
            assert {m.get_srcSystem() for m in ep.drain()} == {VEHICLE}
            print(f"flood: {flood_sent[0]} sent, {c.datagrams_in} read, ticks {ticks}, {c.packets_in} good")
        finally:
            stop.set()
            flooder.join(5.0)
            await tick_task
            ep.close()
    run(main())


def test_settings_from_config_section():
    s = LinkSettings.from_section(Section(
        {"url": "udpin:127.0.0.1:14550", "vehicle_sysid": 2,
         "signing": {"passphrase": "secret", "allow_unsigned": ["RADIO_STATUS"]}}, "service.yaml", "mavlink"))
    assert s.vehicle_sysid == 2 and s.signing_key == signing_key_from_passphrase("secret")
    assert s.allow_unsigned == frozenset({"RADIO_STATUS"})
    for bad, key in (({"url": "tcp:1:2"}, "mavlink.url"),
                     ({"url": "udpin:127.0.0.1:1", "vehicle_sysid": 0}, "mavlink.vehicle_sysid"),
                     ({"url": "udpin:127.0.0.1:1", "signing": {"key_hex": "ab"}}, "mavlink.signing.key_hex"),
                     ({"url": "udpin:127.0.0.1:1", "sysid": 3}, "mavlink.sysid")):
        with pytest.raises(ConfigError) as err:
            LinkSettings.from_section(Section(bad, "service.yaml", "mavlink"))
        assert err.value.key == key and err.value.source == "service.yaml"


@pytest.mark.reliability
def test_udpin_locks_to_the_first_vehicle_address_heard():
    """Forged packets with the vehicle's sysid from another address (450 heartbeats/s used to
    divert 99.6% of the setpoints) are dropped and counted; the setpoints keep going home."""
    async def main():
        service = await MavlinkEndpoint.open(LinkSettings("udpin:127.0.0.1:0", vehicle_sysid=VEHICLE))
        port = service.local_address[1]
        genuine: list = []
        vehicle = await MavlinkEndpoint.open(
            LinkSettings(f"udpout:127.0.0.1:{port}", source_system=VEHICLE, source_component=1,
                         vehicle_sysid=255), on_message=genuine.append)
        forger = await MavlinkEndpoint.open(
            LinkSettings(f"udpout:127.0.0.1:{port}", source_system=VEHICLE, source_component=1,
                         vehicle_sysid=255))
        try:
            assert vehicle.send(heartbeat())
            await async_wait_until(lambda: service.counters.packets_in == 1)
            for _ in range(200):
                forger.send(heartbeat())
            await async_wait_until(lambda: service.counters.foreign_source == 200)
            assert service.counters.packets_in == 1
            assert service.peer == vehicle.local_address
            for _ in range(10):
                assert service.send(heartbeat())
            await async_wait_until(lambda: len(genuine) == 10)
        finally:
            service.close()
            vehicle.close()
            forger.close()
    run(main())
