"""Stream ownership: a GCS's REQUEST_DATA_STREAM resets the companion's rates on a shared link
(ArduPilot's ``handle_request_data_stream``, modelled in ``sim/sitl/stream_rates.py``), and the
service notices and asks again (``autopilot/service/streams.py``).

Unit tests of the monitor (pure, times passed in) and of the SITL vehicle (no sockets), then the
issue's "Done when" over real UDP: the SITL as a process, the service in-process, a scripted
GCS sending REQUEST_DATA_STREAM at 4 Hz every 5 s.
"""

from __future__ import annotations

import itertools
import time
from collections import Counter
from collections.abc import Callable

import pytest
from conftest import service_config
from pymavlink.dialects.v20 import ardupilotmega as m

from autopilot.config import ConfigError
from autopilot.service.streams import StreamMonitor
from sim.plant import plant_for_vehicle
from sim.sitl import build_mixer, frame_config_of, stream_rates
from sim.sitl.vehicle import SitlConfig, SitlVehicle

ASKED = {"ATTITUDE": 50.0, "LOCAL_POSITION_NED": 25.0, "ODOMETRY": 25.0, "SYS_STATUS": 1.0}
MINS = {"ATTITUDE": 10.0, "LOCAL_POSITION_NED": 5.0}


def feed(mon: StreamMonitor, name: str, hz: float, t0: float, t1: float, *,
         on_tick: Callable[[float], None] | None = None, tick: float = 0.1) -> None:
    """Arrivals of ``name`` at ``hz`` (local) in [t0, t1); ``on_tick(t)`` every ``tick`` s."""
    n_msgs = round((t1 - t0) * hz)
    times = [t0 + i / hz for i in range(n_msgs)]
    next_tick = t0
    for t in times:
        while on_tick is not None and next_tick <= t:
            on_tick(next_tick)
            next_tick += tick
        mon.arrived(name, t)
    while on_tick is not None and next_tick < t1:
        on_tick(next_tick)
        next_tick += tick


# ------------------------------------------------------------------------------- the monitor

def test_monitor_measures_rates_on_the_vehicle_clock() -> None:
    mon = StreamMonitor(ASKED, MINS)
    feed(mon, "ATTITUDE", 50.0, 0.0, 2.0)
    feed(mon, "BATTERY_STATUS", 5.0, 0.0, 2.0)       # not asked: ignored
    assert mon.rate("ATTITUDE", 2.0) == pytest.approx(50.0, abs=1.0)
    assert mon.rate("ATTITUDE", 2.0, clock_rate=2.0) == pytest.approx(25.0, abs=0.5)  # SITL at x2
    assert mon.rate("BATTERY_STATUS", 2.0) == 0.0 and "BATTERY_STATUS" not in mon.names
    assert mon.total("ATTITUDE") == 100
    assert mon.rate("ATTITUDE", 3.5) == 0.0           # nothing in the last window


def test_start_up_is_a_wait_not_a_shortfall() -> None:
    mon = StreamMonitor(ASKED, MINS)
    mon.requested(0.0)
    for t in (0.0, 1.0, 5.0, 30.0):                   # nothing ever arrived
        assert mon.rates_ok(t) and not mon.check(t).short
    feed(mon, "ATTITUDE", 50.0, 30.0, 30.5)
    assert mon.rates_ok(30.5) and not mon.check(30.5).short   # window not full since the first
    feed(mon, "ATTITUDE", 50.0, 30.5, 32.0)
    assert mon.rates_ok(32.0) and not mon.check(32.0).short


def test_a_drop_is_asked_again_at_once_then_every_grace_and_reported_once() -> None:
    mon = StreamMonitor(ASKED, MINS)
    mon.requested(0.0)
    asked_at: list[float] = []
    episodes: list[bool] = []

    def tick(t: float) -> None:
        check = mon.check(t)
        for short in check.short:
            assert short.name == "ATTITUDE" and short.asked_hz == 50.0
            asked_at.append(t)
            episodes.append(short.new_episode)
            mon.requested(t, (short.name,))

    feed(mon, "ATTITUDE", 50.0, 0.0, 3.0, on_tick=tick)
    assert not asked_at
    feed(mon, "ATTITUDE", 4.0, 3.0, 6.0, on_tick=tick)        # a GCS took it to 4 Hz
    assert asked_at and asked_at[0] - 3.0 <= 0.3              # 2 s target, with room
    gaps = [b - a for a, b in itertools.pairwise(asked_at)]
    assert all(g >= mon.grace - 1e-9 for g in gaps)           # no request storm while it stays low
    assert episodes[0] and not any(episodes[1:]) and mon.episodes == 1
    assert not mon.rates_ok(6.0) and mon.low(6.0) == ("ATTITUDE",)   # 4 Hz < the 10 Hz minimum
    recovered: list[str] = []

    def tick2(t: float) -> None:
        check = mon.check(t)
        recovered.extend(check.recovered)
        assert not check.short or t - 6.0 < 1.0

    feed(mon, "ATTITUDE", 50.0, 6.0, 9.0, on_tick=tick2)
    assert recovered == ["ATTITUDE"] and mon.rates_ok(9.0)


def test_rates_ok_follows_the_minimum_and_resets_with_the_vehicle() -> None:
    mon = StreamMonitor(ASKED, MINS)
    feed(mon, "LOCAL_POSITION_NED", 25.0, 0.0, 2.0)
    assert mon.rates_ok(2.0)
    feed(mon, "LOCAL_POSITION_NED", 4.0, 2.0, 4.0)
    assert not mon.rates_ok(4.0)
    assert mon.rates_ok(4.0) is (mon.low(4.0) == ())
    mon.reset()                                              # vehicle rebooted: a wait again
    assert mon.rates_ok(10.0)


def test_min_rates_config_is_validated() -> None:
    assert service_config({"telemetry.enabled": False}).min_rates == MINS
    cfg = service_config({"telemetry.enabled": False, "mavlink.min_rates": {"ODOMETRY": 5}})
    assert cfg.min_rates == {"ODOMETRY": 5.0}
    for value, key in (({"ATTITUDE": 60}, "mavlink.min_rates.ATTITUDE"),
                       ({"NOT_A_MESSAGE": 1}, "mavlink.min_rates.NOT_A_MESSAGE"),
                       ({"BATTERY_STATUS": 1}, "mavlink.min_rates.BATTERY_STATUS"),
                       ({"ATTITUDE": "fast"}, "mavlink.min_rates.ATTITUDE")):
        with pytest.raises(ConfigError) as info:
            service_config({"telemetry.enabled": False, "mavlink.min_rates": value})
        assert key in str(info.value)


# --------------------------------------------------------------------- the SITL (no sockets)

DT = 0.005


class Gcs:
    """Packs a GCS's packets (sysid 255) and parses the vehicle's answers."""

    def __init__(self) -> None:
        self.packets: list[bytes] = []
        self.mav = m.MAVLink(self, 255, 190)
        self.rx = m.MAVLink(None, 254, 1)
        self.rx.robust_parsing = True

    def write(self, data: bytes) -> None:
        self.packets.append(bytes(data))

    def send(self, vehicle: SitlVehicle, build: Callable[[m.MAVLink], None]) -> list[m.MAVLink_message]:
        build(self.mav)
        out: list[bytes] = []
        for pkt in self.packets:
            out += vehicle.handle_datagram(pkt)
        self.packets = []
        return self.parse(out)

    def parse(self, datagrams: list[bytes]) -> list[m.MAVLink_message]:
        return [x for d in datagrams for x in (self.rx.parse_buffer(d) or [])]

    def run(self, vehicle: SitlVehicle, seconds: float) -> Counter[str]:
        out: list[bytes] = []
        for _ in range(round(seconds / DT)):
            out += vehicle.step(DT)
        return Counter(x.get_type() for x in self.parse(out))


def make_vehicle() -> SitlVehicle:
    plant, layout = plant_for_vehicle("bluerov2")
    return SitlVehicle(plant, build_mixer(layout), SitlConfig(frame_config=frame_config_of(layout)))


def set_interval(gcs: Gcs, vehicle: SitlVehicle, msg_id: int, hz: float) -> None:
    acks = gcs.send(vehicle, lambda mav: mav.command_long_send(
        1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0))
    assert [a.result for a in acks if a.get_type() == "COMMAND_ACK"] == [m.MAV_RESULT_ACCEPTED]


def test_sitl_sr_parameters_default_to_zero_and_nothing_streams() -> None:
    vehicle, gcs = make_vehicle(), Gcs()
    assert {n: vehicle.params[n] for n in vehicle.params if n.startswith("SR0_")} == \
        {f"SR0_{g}": 0.0 for g in stream_rates.SR_GROUPS}
    assert set(gcs.run(vehicle, 2.0)) == {"HEARTBEAT"}
    # newer ArduPilot's ArduSub defaults would stream at boot, group by group:
    current = stream_rates.defaults(0, stream_rates.ARDUSUB_CURRENT_DEFAULTS)
    boot = stream_rates.boot_intervals(0, current.__getitem__)
    assert boot[m.MAVLINK_MSG_ID_ATTITUDE] == 0.1 and boot[m.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == 0.333
    assert boot[m.MAVLINK_MSG_ID_SYS_STATUS] == 0.5


def test_request_data_stream_resets_what_set_message_interval_set() -> None:
    vehicle, gcs = make_vehicle(), Gcs()
    set_interval(gcs, vehicle, m.MAVLINK_MSG_ID_ATTITUDE, 50.0)
    set_interval(gcs, vehicle, m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 25.0)
    set_interval(gcs, vehicle, m.MAVLINK_MSG_ID_ODOMETRY, 25.0)
    counts = gcs.run(vehicle, 2.0)
    assert (counts["ATTITUDE"], counts["LOCAL_POSITION_NED"], counts["ODOMETRY"]) == (100, 50, 50)
    # MAVProxy: REQUEST_DATA_STREAM(ALL, 4 Hz) on the same link: every group goes to 4 Hz
    gcs.send(vehicle, lambda mav: mav.request_data_stream_send(1, 0, m.MAV_DATA_STREAM_ALL, 4, 1))
    counts = gcs.run(vehicle, 2.0)
    assert (counts["ATTITUDE"], counts["LOCAL_POSITION_NED"], counts["ODOMETRY"]) == (8, 8, 8)
    assert counts["SYS_STATUS"] == 8 and counts["SYSTEM_TIME"] == 8 and counts["GLOBAL_POSITION_INT"] == 8
    assert vehicle.params["SR0_EXTRA1"] == 4 and vehicle.params["SR0_POSITION"] == 4
    assert vehicle.params["SR0_PARAMS"] == 0                # ALL leaves the internal PARAMS alone
    read = [x for x in gcs.send(vehicle, lambda mav: mav.param_request_read_send(1, 1, b"SR0_EXTRA1", -1))
            if x.get_type() == "PARAM_VALUE"]
    assert read and read[0].param_value == 4
    # the last request wins, per message: the companion's SET_MESSAGE_INTERVAL takes it back
    set_interval(gcs, vehicle, m.MAVLINK_MSG_ID_ATTITUDE, 50.0)
    counts = gcs.run(vehicle, 2.0)
    assert counts["ATTITUDE"] == 100 and counts["LOCAL_POSITION_NED"] == 8


def test_request_data_stream_groups_stops_and_ignored_requests() -> None:
    vehicle, gcs = make_vehicle(), Gcs()
    set_interval(gcs, vehicle, m.MAVLINK_MSG_ID_ATTITUDE, 50.0)
    # one group only: POSITION at 3 Hz (1000 // 3 = 333 ms), ATTITUDE (EXTRA1) untouched
    gcs.send(vehicle, lambda mav: mav.request_data_stream_send(1, 1, m.MAV_DATA_STREAM_POSITION, 3, 1))
    got = [x for x in gcs.send(vehicle, lambda mav: mav.command_long_send(
        1, 1, m.MAV_CMD_GET_MESSAGE_INTERVAL, 0, m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0, 0, 0, 0, 0, 0))
        if x.get_type() == "MESSAGE_INTERVAL"]
    assert got and got[0].interval_us == 333_000
    assert gcs.run(vehicle, 1.0)["ATTITUDE"] == 50
    # start_stop other than 0/1 and an unknown stream id are ignored; RAW_CONTROLLER has no messages
    for stream_id, rate, start_stop in ((m.MAV_DATA_STREAM_EXTRA1, 1, 2), (77, 1, 1),
                                        (m.MAV_DATA_STREAM_RAW_CONTROLLER, 1, 1)):
        gcs.send(vehicle, lambda mav, a=(stream_id, rate, start_stop):
                 mav.request_data_stream_send(1, 1, a[0], a[1], a[2]))
        assert gcs.run(vehicle, 1.0)["ATTITUDE"] == 50
    # start_stop 0: the group stops (interval 0 removes its messages)
    gcs.send(vehicle, lambda mav: mav.request_data_stream_send(1, 1, m.MAV_DATA_STREAM_EXTRA1, 10, 0))
    counts = gcs.run(vehicle, 1.0)
    assert counts["ATTITUDE"] == 0 and counts["LOCAL_POSITION_NED"] == 3
    assert vehicle.params["SR0_EXTRA1"] == 0


def test_group_interval_is_arduPilots_integer_milliseconds() -> None:
    assert stream_rates.group_interval(0) is None
    assert stream_rates.group_interval(4) == 0.25
    assert stream_rates.group_interval(3) == 0.333
    assert stream_rates.group_interval(-5) == 60.0
    big = stream_rates.request_data_stream(0, m.MAV_DATA_STREAM_EXTRA1, 40000, 1)  # int16 wrap
    assert big is not None and big.params == {"SR0_EXTRA1": 40000.0 - 65536}


# ------------------------------------------------------------------ the "Done when"

GCS_PERIOD_S = 5.0
EPISODES = 3
WINDOW_S = 0.5
RECOVER_WITHIN_S = 2.0


@pytest.mark.integration
def test_service_takes_its_streams_back_from_a_gcs_every_time(sitl_process, run_service, udp_clients) -> None:
    """MAVProxy-like GCS on the same link (the SITL's one socket): REQUEST_DATA_STREAM(ALL, 4 Hz)
    every 5 s. After each, the service's ATTITUDE rate (per 0.5 s window) is back above 90% of
    the 50 Hz it asked within 2 s. The SITL runs at --speed 1: rates are per vehicle second."""
    sitl = sitl_process("--speed", "1")
    config = service_config({"mavlink.url": f"udpout:127.0.0.1:{sitl.port}", "telemetry.enabled": False,
                             "output.arm": False})
    running = run_service(config, duration=60.0)
    session = running.service.session
    gcs = udp_clients(sitl.port, sysid=255)
    gcs.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    samples: list[tuple[float, int]] = []

    def sample_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            samples.append((time.monotonic(), session.streams.total("ATTITUDE")))
            time.sleep(0.02)

    def window_rate(t0: float) -> float | None:
        """ATTITUDE Hz received by the service in [t0, t0 + WINDOW_S] (None: not sampled yet)."""
        inside = [(t, n) for t, n in samples if t0 <= t <= t0 + WINDOW_S]
        if len(inside) < 2 or inside[-1][0] - inside[0][0] < 0.9 * WINDOW_S:
            return None
        return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])

    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        sample_for(0.6)
        rate = window_rate(samples[-1][0] - WINDOW_S - 0.01)
        if rate is not None and rate >= 0.9 * 50.0 and session.streams.rates_ok(time.monotonic()):
            break
    else:
        raise AssertionError(f"no ATTITUDE at 50 Hz: {session.stream_rates(time.monotonic())}")
    rerequests0 = session.counters["stream_rerequests"]
    recoveries: list[float] = []
    dips: list[float] = []
    for _ in range(EPISODES):
        t_req = time.monotonic()
        gcs.mav.request_data_stream_send(1, 0, m.MAV_DATA_STREAM_ALL, 4, 1)
        gcs.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        sample_for(GCS_PERIOD_S)
        starts = [t for t, _ in samples if t_req <= t <= t_req + GCS_PERIOD_S - WINDOW_S]
        rates = [(t - t_req, r) for t in starts if (r := window_rate(t)) is not None]
        dips.append(min(r for _, r in rates))
        back = [dt + WINDOW_S for dt, r in rates if r >= 0.9 * 50.0]
        assert back, f"ATTITUDE never back above 45 Hz after the GCS's request: {rates[-5:]}"
        recoveries.append(back[0])
    assert running.service.session.link_up
    assert max(recoveries) <= RECOVER_WITHIN_S, f"recovery times {recoveries} s"
    # the trap is real: each request cut the stream
    assert max(dips) < 0.9 * 50.0, f"the GCS never took the stream: window minima {dips} Hz"
    assert session.counters["stream_rerequests"] - rerequests0 >= EPISODES
    assert session.counters["stream_shortfalls"] >= EPISODES
    loop = running.service.status(0.0).loop
    assert loop["stream_ATTITUDE_hz"] >= 0.9 * 50.0
