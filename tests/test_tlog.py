"""The .tlog recorder: written by TlogWriter, read back by pymavlink's own log reader."""

from __future__ import annotations

import asyncio
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.link.commands import heartbeat, statustext
from autopilot.link.encode import manual_control
from autopilot.link.tlog import TlogWriter
from autopilot.link.transport import LinkSettings, MavlinkEndpoint


def read_with_mavutil(path, monkeypatch) -> list[tuple[float, mavlink2.MAVLink_message]]:
    # mavutil picks its dialect from $MAVLINK20 at connection time; set it only for this test
    monkeypatch.setenv("MAVLINK20", "1")
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    try:
        while (msg := conn.recv_msg()) is not None:
            if msg.get_type() != "BAD_DATA":
                out.append((msg._timestamp, msg))
    finally:
        conn.close()
    return out


def test_records_read_back_by_mavutil(tmp_path, monkeypatch):
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=191)
    sent = [heartbeat(), manual_control(1, 0.5, 0.0, -0.5).message, statustext("hello")]
    times = iter([1_700_000_000.0, 1_700_000_000.25, 1_700_000_001.5])
    path = tmp_path / "logs" / "flight.tlog"
    with TlogWriter(path, clock=lambda: next(times)) as tlog:
        for msg in sent:
            tlog.write(msg.pack(mav))
            mav.seq += 1
    raw = path.read_bytes()
    assert struct.unpack(">Q", raw[:8])[0] == 1_700_000_000_000_000  # big-endian microseconds
    back = read_with_mavutil(path, monkeypatch)
    assert [m.get_type() for _, m in back] == ["HEARTBEAT", "MANUAL_CONTROL", "STATUSTEXT"]
    assert [t for t, _ in back] == pytest.approx([1_700_000_000.0, 1_700_000_000.25, 1_700_000_001.5])
    assert (back[1][1].x, back[1][1].r) == (500, -500)
    assert back[2][1].text == "hello"
    assert tlog.records == 3


def test_flushes_without_close(tmp_path):
    path = tmp_path / "live.tlog"
    tlog = TlogWriter(path, flush_interval_s=0.05)
    try:
        tlog.write(heartbeat().pack(mavlink2.MAVLink(None, 255, 191)))
        for _ in range(200):  # bounded wait: the writer thread opens the file, flushes every 50 ms
            if path.exists() and path.stat().st_size > 0:
                break
            asyncio.run(asyncio.sleep(0.01))
        assert path.stat().st_size == 8 + len(heartbeat().pack(mavlink2.MAVLink(None, 255, 191)))
    finally:
        tlog.close()


def test_endpoint_records_in_and_out(tmp_path, monkeypatch):
    path = tmp_path / "link.tlog"

    async def main():
        with TlogWriter(path) as tlog:
            service = await MavlinkEndpoint.open(LinkSettings("udpin:127.0.0.1:0"), recorder=tlog)
            vehicle = await MavlinkEndpoint.open(LinkSettings(
                f"udpout:127.0.0.1:{service.local_address[1]}", source_system=1, source_component=1,
                vehicle_sysid=None))
            try:
                vehicle.send(mavlink2.MAVLink_attitude_message(10, 0, 0, 0.2, 0, 0, 0))
                assert await service.recv(timeout=2.0) is not None
                service.send(manual_control(1, 0.1, 0.2, 0.3).message)
                assert await vehicle.recv(timeout=2.0) is not None
            finally:
                service.close()
                vehicle.close()

    asyncio.run(asyncio.wait_for(main(), 10.0))
    back = read_with_mavutil(path, monkeypatch)
    assert [(m.get_type(), m.get_srcSystem()) for _, m in back] == [("ATTITUDE", 1), ("MANUAL_CONTROL", 255)]
