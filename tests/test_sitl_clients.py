"""Real ground-station software against the SITL process: MAVProxy's and MAVSDK's start-up.

Each client talks to the SITL through a recording UDP relay on 127.0.0.1 (free ports, bounded
loops), so the test sees every request and every answer with its time, whatever the client logs.
Skipped with the reason when the client is not installed (``pip install MAVProxy mavsdk``).
"""

from __future__ import annotations

import contextlib
import importlib.util
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import LOOPBACK, wait_until
from pymavlink.dialects.v20 import ardupilotmega as m

pytestmark = pytest.mark.integration

MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))


class Relay:
    """UDP relay client <-> SITL on loopback that decodes and timestamps every packet."""

    def __init__(self, sitl_port: int) -> None:
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind((LOOPBACK, 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind((LOOPBACK, 0))
        self.port = self.front.getsockname()[1]
        self.sitl = (LOOPBACK, sitl_port)
        self.client: tuple[str, int] | None = None
        self.to_vehicle: list[tuple[float, Any]] = []
        self.from_vehicle: list[tuple[float, Any]] = []
        self._rx_up = m.MAVLink(None)
        self._rx_down = m.MAVLink(None)
        for mav in (self._rx_up, self._rx_down):
            mav.robust_parsing = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.t0 = time.monotonic()
        self._thread.start()

    def _run(self) -> None:
        import select
        while not self._stop.is_set():
            ready, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                now = time.monotonic() - self.t0
                if sock is self.front:
                    self.client = addr
                    self.back.sendto(data, self.sitl)
                    msgs, log = self._rx_up.parse_buffer(data) or [], self.to_vehicle
                elif self.client is not None:
                    self.front.sendto(data, self.client)
                    msgs, log = self._rx_down.parse_buffer(data) or [], self.from_vehicle
                else:
                    continue
                log.extend((now, x) for x in msgs if x.get_type() != "BAD_DATA")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.front.close()
        self.back.close()

    def sent(self, kind: str, **fields: Any) -> list[tuple[float, Any]]:
        return [(t, x) for t, x in list(self.to_vehicle) if x.get_type() == kind
                and all(getattr(x, k, None) == v for k, v in fields.items())]

    def received(self, kind: str, **fields: Any) -> list[tuple[float, Any]]:
        return [(t, x) for t, x in list(self.from_vehicle) if x.get_type() == kind
                and all(getattr(x, k, None) == v for k, v in fields.items())]


@contextlib.contextmanager
def relay_to(port: int) -> Iterator[Relay]:
    relay = Relay(port)
    try:
        yield relay
    finally:
        relay.close()


@pytest.mark.timeout(60)
@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install MAVProxy)")
def test_mavproxy_start_up_completes_in_3_s_with_no_repeated_request(sitl_process, tmp_path) -> None:
    sitl = sitl_process()
    with relay_to(sitl.port) as relay:
        # Headless: no console or map module, only what a start-up uses; loopback only. MAVProxy
        # 1.8 fetches parameters (MAVFTP first) and home by itself; the mission, fence and rally
        # lists are what a user (or MAVProxy's map/console) asks once the vehicle is detected.
        argv = [sys.executable, str(MAVPROXY), f"--master=udpout:{LOOPBACK}:{relay.port}",
                "--default-modules=param,wp,fence,rally,ftp,cmdlong,mode",
                f"--state-basedir={tmp_path}", f"--logfile={tmp_path / 'mav.tlog'}"]
        proc = subprocess.Popen(argv, cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT)
        try:
            first = wait_until(lambda: relay.to_vehicle, 20.0, "MAVProxy's first packet")
            t_start = relay.to_vehicle[0][0]
            wait_until(lambda: relay.received("HEARTBEAT"), 5.0, "the vehicle's heartbeat")
            time.sleep(0.2)
            assert proc.stdin is not None
            proc.stdin.write(b"wp list\nfence list\nrally list\n")
            proc.stdin.flush()

            def params_done() -> bool:
                values = {x.param_id for _, x in relay.received("PARAM_VALUE")}
                counts = {x.param_count for _, x in relay.received("PARAM_VALUE")}
                return bool(counts) and len(values) == max(counts)

            def done() -> bool:
                return (params_done() and bool(relay.received("HOME_POSITION"))
                        and all(relay.received("MISSION_COUNT", mission_type=t) for t in range(3))
                        and bool(relay.received("MISSION_ITEM_INT", mission_type=0)))

            wait_until(done, 10.0, "MAVProxy's start-up (params, mission, fence, rally, home)")
            t_done = max(max(t for t, _ in relay.received(kind)) for kind in
                         ("HOME_POSITION", "MISSION_COUNT", "MISSION_ITEM_INT"))
            t_params = max(t for t, _ in relay.received("PARAM_VALUE"))
            assert max(t_done, t_params) - t_start < 3.0, (t_start, t_done, t_params, first)
            time.sleep(1.0)   # a repeated request would show here
        finally:
            proc.terminate()
            try:
                out = proc.communicate(timeout=10)[0].decode(errors="replace")
            except subprocess.TimeoutExpired:
                proc.kill()
                out = proc.communicate()[0].decode(errors="replace")
    # MAVFTP (@PARAM/param.pck) got a NAK at once, then one PARAM_REQUEST_LIST.
    opens = relay.sent("FILE_TRANSFER_PROTOCOL")
    assert opens and opens[0][1].payload[3] == 4                     # OpenFileRO
    nak = relay.received("FILE_TRANSFER_PROTOCOL")[0][1].payload
    assert (nak[3], nak[5], nak[12]) == (129, 4, 10)                 # NAK, OpenFileRO, FileNotFound
    assert len(relay.sent("PARAM_REQUEST_LIST")) == 1
    assert not relay.sent("PARAM_REQUEST_READ"), "MAVProxy had to re-fetch missing parameters"
    for mission_type in range(3):
        assert len(relay.sent("MISSION_REQUEST_LIST", mission_type=mission_type)) == 1, mission_type
    assert Counter(x.seq for _, x in relay.sent("MISSION_REQUEST_INT", mission_type=0)) == {0: 1}
    assert len(relay.sent("COMMAND_LONG", command=m.MAV_CMD_GET_HOME_POSITION)) == 1
    assert "Received" in out and "parameters" in out, out


MAVSDK_AVAILABLE = importlib.util.find_spec("mavsdk") is not None


@pytest.mark.timeout(90)
@pytest.mark.skipif(not MAVSDK_AVAILABLE, reason="mavsdk is not installed (pip install mavsdk)")
def test_mavsdk_connects_sets_rates_and_reads_telemetry(sitl_process, udp_clients) -> None:
    import asyncio

    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.telemetry.telemetry import TelemetryAsync

    sitl = sitl_process()
    # MAVSDK asks for ATTITUDE, GLOBAL_POSITION_INT and BATTERY_STATUS but expects SYS_STATUS to
    # stream by itself; with ArduSub's SRn_EXT_STAT = 0 it does not, and MAVSDK's health stays
    # "not calibrated" (checked below). Another GCS on the link asks for it, as QGC would.
    other_gcs = udp_clients(sitl.port)
    other_gcs.interval(m.MAVLINK_MSG_ID_SYS_STATUS, 2.0)
    with relay_to(sitl.port) as relay:

        async def first(gen: Any) -> Any:
            async for item in gen:
                return item
            return None

        async def session() -> dict[str, Any]:
            # mavsdk 4 is the native binding (no mavsdk_server process); "udpout://" sends to the
            # relay on loopback, as a GCS sends to a vehicle's port.
            config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(config) as sdk:
                await sdk.add_any_connection(f"udpout://{LOOPBACK}:{relay.port}")
                system = await sdk.first_autopilot(timeout_s=10.0)
                assert system is not None, "MAVSDK found no autopilot"
                telemetry = TelemetryAsync(system)
                await telemetry.set_rate_attitude_euler(10.0)
                await telemetry.set_rate_position(5.0)
                await telemetry.set_rate_battery(2.0)
                return {"attitude": await first(telemetry.subscribe_attitude_euler()),
                        "position": await first(telemetry.subscribe_position()),
                        "battery": await first(telemetry.subscribe_battery()),
                        "health": await health_settled(telemetry)}

        async def health_settled(telemetry: Any) -> Any:
            # The first health update is MAVSDK's default (all false) until SYS_STATUS and
            # HOME_POSITION arrive: take the last update within 3 s.
            last = None

            async def collect() -> None:
                nonlocal last
                async for health in telemetry.subscribe_health():
                    last = health

            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(collect(), timeout=3.0)
            return last

        out = asyncio.run(asyncio.wait_for(session(), timeout=45.0))
    assert out["attitude"].yaw_deg == pytest.approx(0.0, abs=1.0)
    assert out["position"].latitude_deg == pytest.approx(47.3667, abs=1e-4)
    assert out["position"].relative_altitude_m < 0.0                  # under water
    assert 12.0 < out["battery"].voltage_v < 17.0
    assert out["battery"].remaining_percent > 90.0
    health = out["health"]
    assert relay.received("SYS_STATUS")
    assert health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok, health
    assert health.is_magnetometer_calibration_ok and health.is_home_position_ok, health
    requested = {int(x.param1) for _, x in relay.sent("COMMAND_LONG", command=m.MAV_CMD_REQUEST_MESSAGE)}
    assert {m.MAVLINK_MSG_ID_AUTOPILOT_VERSION, m.MAVLINK_MSG_ID_HOME_POSITION} <= requested
    acks = relay.received("COMMAND_ACK")
    assert acks and all(a.result != m.MAV_RESULT_UNSUPPORTED or a.command not in (
        m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAV_CMD_REQUEST_MESSAGE) for _, a in acks)
