"""The endpoint's inbound handling: its framing of whole MAVLink 2 datagrams against pymavlink's
own parser, and where the messages go.

``MavlinkEndpoint`` frames a datagram made of whole MAVLink 2 packets from their headers and hands
each packet to pymavlink's ``decode``; anything else goes to pymavlink's byte-at-a-time parser.
Whatever the datagram (good packets, signed or not, bad CRCs, bad signatures, wrong sysids, junk,
truncations, MAVLink 1), what reaches the caller and every counter must be what the parser alone
gives: these tests feed the same datagrams to an endpoint and to one whose framing is turned off.
"""

from __future__ import annotations

from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.ardusub.signing import signing_key_from_passphrase
from autopilot.link.transport import LinkSettings, MavlinkEndpoint

VEHICLE = 1
KEY = signing_key_from_passphrase("framing-test")
OTHER_KEY = signing_key_from_passphrase("not-the-key")
PEER = ("127.0.0.1", 5760)
T0 = 1_000_000_000  # a fixed signing timestamp (10 us units): the runs are deterministic


class ParserOnly(MavlinkEndpoint):
    """The reference: every datagram through pymavlink's parser."""

    def _whole_packets(self, data: bytes) -> list[Any] | None:
        return None


def endpoints(key: bytes | None) -> tuple[MavlinkEndpoint, list[Any], MavlinkEndpoint, list[Any]]:
    got: list[Any] = []
    ref: list[Any] = []
    link = LinkSettings("udpout:127.0.0.1:14550", vehicle_sysid=VEHICLE, signing_key=key,
                        allow_unsigned=frozenset({"HEARTBEAT"}) if key else frozenset())
    fast, slow = MavlinkEndpoint(link, on_message=got.append), ParserOnly(link, on_message=ref.append)
    for ep in (fast, slow):
        ep.mav.signing.timestamp = T0
    return fast, got, slow, ref


def packer(sysid: int, key: bytes | None, link_id: int = 2) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = T0 + 1000
    return mav


def state_messages(k: int) -> list[Any]:
    """What ArduSub streams to a companion, one of each (k varies the fields)."""
    t = 1000 + 20 * k
    return [
        mavlink2.MAVLink_attitude_message(t, 0.01 * k, -0.02, 1.5 - 0.1 * k, 0.0, 0.001, 0.1),
        mavlink2.MAVLink_local_position_ned_message(t, 5.0 + k, -2.0, 1.5, 0.2, 0.0, 0.01),
        mavlink2.MAVLink_odometry_message(
            1000 * t, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD, 5.0, -2.0, 1.5,
            [1.0, 0.0, 0.0, 0.0], 0.3, 0.0, 0.0, 0.0, 0.0, 0.1, [float("nan")] + [0.0] * 20,
            [0.01] + [0.0] * 5 + [0.01] + [0.0] * 14, k % 256, mavlink2.MAV_ESTIMATOR_TYPE_VIO, 80),
        mavlink2.MAVLink_scaled_pressure2_message(t, 1013.25 + k, 0.0, 1850, 0),
        mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                           mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19, 4, 3),
        mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_INFO, f"text {k}".encode(), 0, 0),
        mavlink2.MAVLink_param_value_message(b"JS_THR_GAIN", 1.0, mavlink2.MAV_PARAM_TYPE_REAL32, 900, k),
        mavlink2.MAVLink_command_ack_message(400, 0, 0, 0, 255, 191),
    ]


# A packet: which message, from which sysid, signed with which key, and what is done to it.
packet_specs = st.tuples(
    st.integers(0, 7), st.sampled_from([VEHICLE, VEHICLE, VEHICLE, 42]),
    st.sampled_from(["none", "key", "key", "other"]),
    st.sampled_from(["as is"] * 6 + ["crc", "payload", "truncate", "v1", "junk before", "flag"]))


def build(specs: list[tuple[int, int, str, str]], k: int) -> bytes:
    out = b""
    for index, sysid, signer, damage in specs:
        key = {"none": None, "key": KEY, "other": OTHER_KEY}[signer]
        mav = packer(sysid, key)
        msg = state_messages(k)[index]
        v1 = damage == "v1" and msg.id < 256   # MAVLink 1 carries 8-bit message ids only
        raw = bytearray(msg.pack(mav, force_mavlink1=v1))
        if damage == "crc":
            raw[-14 if key else -1] ^= 0x5A
        elif damage == "payload":
            raw[10] ^= 0x01
        elif damage == "truncate":
            raw = raw[: max(3, len(raw) // 2)]
        elif damage == "junk before":
            raw = bytearray(b"\x00\x13\x37") + raw
        elif damage == "flag":
            raw[2] |= 0x04   # an incompat flag nobody knows
        out += bytes(raw)
    return out


def seen(messages: list[Any]) -> list[tuple[str, str, bool, int, int]]:
    """What a caller reads of each message (fields by repr: a NaN field equals itself)."""
    return [(m.get_type(), repr(m.to_dict()), bool(getattr(m, "_signed", False)), m.get_srcSystem(),
             m.get_seq()) for m in messages]


def same_handling(datagrams: list[bytes], key: bytes | None) -> None:
    fast, got, slow, ref = endpoints(key)
    for data in datagrams:
        fast.datagram_received(data, PEER)
        slow.datagram_received(data, PEER)
    assert seen(got) == seen(ref)
    assert fast.counters.snapshot() == slow.counters.snapshot()
    assert fast.mav.signing.timestamp == slow.mav.signing.timestamp
    assert [bytes(m.get_msgbuf()) for m in got] == [bytes(m.get_msgbuf()) for m in ref]


@settings(max_examples=120, deadline=None, derandomize=True)
@given(st.lists(st.lists(packet_specs, min_size=1, max_size=5), min_size=1, max_size=6),
       st.sampled_from([None, KEY]))
def test_any_datagram_is_handled_as_pymavlinks_parser_handles_it(datagrams, key) -> None:
    same_handling([build(specs, k) for k, specs in enumerate(datagrams)], key)


def test_a_state_datagram_is_framed_and_gives_every_message_with_its_fields() -> None:
    fast, got, _, _ = endpoints(None)
    mav = packer(VEHICLE, None)
    data = b"".join(m.pack(mav) for m in state_messages(3)[:4])
    assert fast._whole_packets(data) is not None   # the framed path, not the parser's
    fast.datagram_received(data, PEER)
    assert [m.get_type() for m in got] == ["ATTITUDE", "LOCAL_POSITION_NED", "ODOMETRY", "SCALED_PRESSURE2"]
    assert got[2].child_frame_id == mavlink2.MAV_FRAME_BODY_FRD
    assert abs(got[2].velocity_covariance[6] - 0.01) < 1e-9   # float32 on the wire
    assert abs(got[0].yaw - 1.2) < 1e-6 and got[3].temperature == 1850
    assert fast.counters.packets_in == 4 and fast.counters.bad_packets == 0


def test_refusals_inside_a_framed_datagram_are_counted_by_cause() -> None:
    """Bad CRC, an unsigned and a badly signed packet between good ones, on a signed link."""
    fast, got, _, _ = endpoints(KEY)
    good, bad = packer(VEHICLE, KEY), packer(VEHICLE, OTHER_KEY)
    crc = bytearray(state_messages(0)[0].pack(good))
    crc[-14] ^= 0xFF
    data = (state_messages(0)[1].pack(good) + bytes(crc) + state_messages(0)[2].pack(packer(VEHICLE, None))
            + state_messages(0)[3].pack(bad) + state_messages(1)[0].pack(good))
    assert endpoints(KEY)[0]._whole_packets(data) is not None   # a probe: decoding has effects
    same_handling([data], KEY)
    fast.datagram_received(data, PEER)
    c = fast.counters
    assert [m.get_type() for m in got] == ["LOCAL_POSITION_NED", "ATTITUDE"]
    assert (c.bad_crc, c.unsigned, c.bad_signature, c.packets_in) == (1, 1, 1, 2)


def test_irregular_datagrams_go_to_the_parser() -> None:
    fast, _, _, _ = endpoints(None)
    mav = packer(VEHICLE, None)
    good = state_messages(0)[0].pack(mav)
    v1 = state_messages(0)[0].pack(mav, force_mavlink1=True)
    for data in (good[:-1], b"\x00" + good, good + b"\x00", v1, good + good[:5]):
        assert fast._whole_packets(data) is None, data


def test_an_endpoint_with_a_callback_hands_over_every_message_and_queues_none() -> None:
    """The service reads its messages from the callback: a queue beside it would fill and then
    count every later message as dropped."""
    got: list[Any] = []
    ep = MavlinkEndpoint(LinkSettings("udpout:127.0.0.1:14550", queue_size=8), on_message=got.append)
    mav = packer(VEHICLE, None)
    for k in range(20):
        ep.datagram_received(state_messages(k)[0].pack(mav), PEER)
    assert len(got) == 20 and ep.drain() == []
    assert ep.counters.queue_dropped == 0 and ep.counters.packets_in == 20
    queued = MavlinkEndpoint(LinkSettings("udpout:127.0.0.1:14550", queue_size=8))
    for k in range(20):
        queued.datagram_received(state_messages(k)[0].pack(mav), PEER)
    assert [m.time_boot_ms for m in queued.drain()] == [1000 + 20 * k for k in range(12, 20)]
    assert queued.counters.queue_dropped == 12
