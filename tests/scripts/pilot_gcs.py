"""A second ground station, as a separate process: the pilot at the topside.

``python pilot_gcs.py PORT VEHICLE_SECONDS SPEED``: talks to the SITL vehicle at 127.0.0.1:PORT
as sysid 254 (a GCS that is not the companion), sends heartbeats, waits until the vehicle is
armed, DISARMs it, then stops the vehicle's streams (REQUEST_DATA_STREAM, all, stop), and then
watches the vehicle's heartbeats for VEHICLE_SECONDS of vehicle time (SPEED vehicle s per wall s).
It prints one JSON line per event and, at the end, ``{"result": ...}`` with whether the vehicle
stayed disarmed. Loopback only; every wait is bounded.
"""

from __future__ import annotations

import json
import socket
import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


def say(**kw: object) -> None:
    print(json.dumps(kw), flush=True)


def main() -> int:
    port, vehicle_s, speed = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    peer = ("127.0.0.1", port)
    mav = mavlink2.MAVLink(None, srcSystem=254, srcComponent=190)
    rx = mavlink2.MAVLink(None)
    rx.robust_parsing = True

    def send(msg: mavlink2.MAVLink_message) -> None:
        sock.sendto(msg.pack(mav), peer)

    def heartbeat() -> None:
        send(mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID,
                                                0, 0, 0, 3))

    def poll(seconds: float) -> list[mavlink2.MAVLink_message]:
        out, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = sock.recv(65535)
            except TimeoutError:
                continue
            out.extend(m for m in (rx.parse_buffer(data) or []) if m.get_srcSystem() == 1)
        return out

    def armed_in(msgs: list[mavlink2.MAVLink_message]) -> bool | None:
        beats = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
        if not beats:
            return None
        return bool(beats[-1].base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    deadline = time.monotonic() + 30.0
    while True:  # wait for the companion to have armed the vehicle
        heartbeat()
        if armed_in(poll(0.3)):
            break
        if time.monotonic() > deadline:
            say(result={"error": "the vehicle was never armed"})
            return 2
    poll(2.0 / speed)  # let it fly a little
    send(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                               0, 0, 0, 0, 0, 0, 0))
    say(event="disarm_sent")
    poll(1.0 / speed)
    send(mavlink2.MAVLink_request_data_stream_message(1, 1, mavlink2.MAV_DATA_STREAM_ALL, 0, 0))
    say(event="streams_stopped")
    watched_from = time.monotonic()
    ever_armed, beats = False, 0
    while time.monotonic() - watched_from < vehicle_s / speed:
        heartbeat()
        msgs = poll(0.25)
        state = armed_in(msgs)
        if state is not None:
            beats += 1
            ever_armed = ever_armed or state
    say(result={"stayed_disarmed": not ever_armed, "heartbeats_seen": beats,
                "watched_wall_s": time.monotonic() - watched_from})
    return 0


if __name__ == "__main__":
    sys.exit(main())
