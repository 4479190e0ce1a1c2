"""Benchmarks of the service's link and telemetry layers (per message / per sample costs).

- ``parse_buffer x100 telemetry``: pymavlink parsing of a typical 100-message mix (ATTITUDE,
  LOCAL_POSITION_NED, ODOMETRY, HEARTBEAT) one datagram at a time, as the endpoint does;
- ``endpoint datagram_received``: the same through :class:`MavlinkEndpoint` (filters, counters,
  queue) without sockets;
- ``endpoint flood``: what a hostile datagram costs the loop (half random, half wrong sysid);
- ``decode measurements``: MAVLink message -> Measurement;
- ``encode+pack MANUAL_CONTROL``: encoder plus pymavlink pack (what leaves every cycle);
- ``telemetry state JSON`` (baseline) vs ``telemetry state binary``;
- ``publish_state() into the queue``: the control loop's cost of publishing (no session).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.link.decode import decode_measurements
from autopilot.link.encode import manual_control
from autopilot.link.transport import LinkSettings, MavlinkEndpoint
from autopilot.telemetry.publisher import TelemetryPublisher, TelemetrySettings
from autopilot.telemetry.schema import encode_state, make_state
from sim.bench import Case

NAN = float("nan")


def _telemetry_datagrams(n: int = 100) -> list[bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for i in range(n):
        kind = i % 10
        if kind < 4:
            msg = mavlink2.MAVLink_attitude_message(i * 10, 0.01, -0.02, 0.5, 0.0, 0.0, 0.1)
        elif kind < 8:
            msg = mavlink2.MAVLink_local_position_ned_message(i * 10, 1.0 + i, 2.0, 0.5, 0.1, 0.0, 0.0)
        elif kind == 8:
            msg = mavlink2.MAVLink_odometry_message(
                i * 10_000, mavlink2.MAV_FRAME_LOCAL_FRD, mavlink2.MAV_FRAME_BODY_FRD, 1.0, 2.0, 0.0,
                [1, 0, 0, 0], 0.5, 0.0, 0.0, 0.0, 0.0, 0.1, [NAN] * 21, [NAN] * 21)
        else:
            msg = mavlink2.MAVLink_heartbeat_message(12, 3, 129, 19, 4, 3)
        out.append(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


def _parse_case():
    data = _telemetry_datagrams()
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True

    def run() -> None:
        for d in data:
            mav.parse_buffer(d)
    return run


def _endpoint_case():
    data = _telemetry_datagrams()
    ep = MavlinkEndpoint(LinkSettings("udpin:127.0.0.1:0", queue_size=128))
    addr = ("127.0.0.1", 14550)

    def run() -> None:
        for d in data:
            ep.datagram_received(d, addr)
        ep.drain()
    return run


def _garbage_case():
    import random

    rng = random.Random(1)
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    intruder = mavlink2.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0).pack(mav)
    data = [bytes(rng.getrandbits(8) for _ in range(40)) for _ in range(50)] + [intruder] * 50
    ep = MavlinkEndpoint(LinkSettings("udpin:127.0.0.1:0", vehicle_sysid=1))
    ep._warn = lambda *_a: None  # type: ignore[method-assign]  # keep the rate-limited warning out of the timing
    addr = ("127.0.0.1", 14550)

    def run() -> None:
        for d in data:
            ep.datagram_received(d, addr)
    return run


def _decode_case():
    rx = mavlink2.MAVLink(None)
    msgs = [m for d in _telemetry_datagrams() for m in rx.parse_buffer(d)]

    def run() -> None:
        for m in msgs:
            decode_measurements(m)
    return run


def _manual_control_case():
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=191)

    def run() -> bytes:
        return manual_control(1, 0.31, -0.12, 0.05).message.pack(mav)
    return run


def _state():
    return make_state(12.34, 1234, [1.0, 2.0, 0.3], [0.5, 0.0, 0.01], eta_ref=[1.1, 2.0, 0.3],
                      eta_ref_dot=[0.5, 0.0, 0.0], error=[0.1, 0.0, 0.0], v_c=[0.6, 0.0, 0.0],
                      tau=[12.0, 0.3, 0.1], thrust=[3.0, 3.0, -3.0, -3.0], output=[60.0, 0.0, 5.0],
                      internals={"L_kin": [0.1, 0.0, 0.0], "S": [0.01, 0.0, math.pi]})


def _encode_case(encoding: str):
    def setup():
        s = _state()
        return lambda: encode_state(s, encoding)
    return setup


def _publish_case():
    # never started: measures exactly the caller's side (lock, deque append, drop-oldest)
    pub = TelemetryPublisher(TelemetrySettings(queue_size=256))
    s = _state()
    return lambda: pub.publish_state(s)


CASES: list[Case] = [
    Case("parse_buffer x100 telemetry", _parse_case, units=100, unit="msg"),
    Case("endpoint datagram_received x100", _endpoint_case, units=100, unit="msg",
         baseline="parse_buffer x100 telemetry"),
    Case("endpoint flood x100 (random bytes + wrong sysid)", _garbage_case, units=100, unit="datagram"),
    Case("decode measurements x100", _decode_case, units=100, unit="msg"),
    Case("encode+pack MANUAL_CONTROL", _manual_control_case, unit="msg"),
    Case("telemetry state JSON", _encode_case("json"), unit="sample"),
    Case("telemetry state binary", _encode_case("binary"), unit="sample", baseline="telemetry state JSON"),
    Case("publish_state() into the queue", _publish_case, unit="sample"),
]
