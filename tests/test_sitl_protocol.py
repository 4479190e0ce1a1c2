"""Unit tests of the SITL vehicle's protocol state machine (sim/sitl/vehicle.py), no sockets.

A client MAVLink object packs the packets a GCS would send; the vehicle answers with bytes that a
second client parser decodes. Time only moves with ``vehicle.step(dt)``.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from sim.plant import plant_for_vehicle
from sim.sitl import build_mixer, frame_config_of
from sim.sitl.vehicle import SitlConfig, SitlVehicle

DT = 0.005
KEY = bytes(range(32))


class Client:
    """A GCS (sysid 255 by default) that packs packets to bytes and parses the vehicle's."""

    def __init__(self, sysid: int = 255, key: bytes | None = None) -> None:
        self.packets: list[bytes] = []
        self.mav = m.MAVLink(self, sysid, 190)
        self.rx = m.MAVLink(None, 254, 1)
        self.rx.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 2
            self.mav.signing.timestamp = 1000
            self.rx.signing.secret_key = key

    def write(self, data: bytes) -> None:
        self.packets.append(bytes(data))

    def take(self) -> bytes:
        out = b"".join(self.packets)
        self.packets = []
        return out

    def parse(self, datagrams: list[bytes]) -> list[m.MAVLink_message]:
        msgs = []
        for d in datagrams:
            msgs.extend(self.rx.parse_buffer(d) or [])
        return msgs


def make_vehicle(name: str = "bluerov2", **config) -> SitlVehicle:
    plant, layout = plant_for_vehicle(name)
    return SitlVehicle(plant, build_mixer(layout), SitlConfig(frame_config=frame_config_of(layout), **config))


def send(vehicle: SitlVehicle, client: Client, build) -> list[m.MAVLink_message]:
    build(client.mav)
    out = []
    for pkt in client.packets:
        out += vehicle.handle_datagram(pkt)
    client.packets = []
    return client.parse(out)


def run(vehicle: SitlVehicle, client: Client, seconds: float) -> list[m.MAVLink_message]:
    out: list[bytes] = []
    for _ in range(round(seconds / DT)):
        out += vehicle.step(DT)
    return client.parse(out)


def of_type(msgs, name: str):
    return [x for x in msgs if x.get_type() == name]


def arm(vehicle: SitlVehicle, client: Client, value: float = 1.0):
    return send(vehicle, client, lambda mav: mav.command_long_send(
        1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, value, 0, 0, 0, 0, 0, 0))


@pytest.fixture()
def vehicle() -> SitlVehicle:
    return make_vehicle()


@pytest.fixture()
def gcs() -> Client:
    return Client()


def test_heartbeat_once_a_second_with_ardusub_identity(vehicle, gcs) -> None:
    assert len(of_type(run(vehicle, gcs, 0.5), "HEARTBEAT")) == 1   # one at boot
    beats = of_type(run(vehicle, gcs, 3.0), "HEARTBEAT")
    assert len(beats) == 3
    hb = beats[-1]
    assert (hb.type, hb.autopilot) == (m.MAV_TYPE_SUBMARINE, m.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.custom_mode == 19     # ArduSub MANUAL
    assert hb.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == m.MAV_STATE_STANDBY
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)


def test_arm_and_disarm_are_acked_and_shown_in_the_heartbeat(vehicle, gcs) -> None:
    ack = of_type(arm(vehicle, gcs), "COMMAND_ACK")[0]
    assert (ack.command, ack.result) == (m.MAV_CMD_COMPONENT_ARM_DISARM, m.MAV_RESULT_ACCEPTED)
    assert (ack.target_system, ack.target_component) == (255, 190)
    hb = of_type(run(vehicle, gcs, 1.0), "HEARTBEAT")[-1]
    assert hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == m.MAV_STATE_ACTIVE
    assert of_type(arm(vehicle, gcs, 0.0), "COMMAND_ACK")[0].result == m.MAV_RESULT_ACCEPTED
    hb = of_type(run(vehicle, gcs, 1.0), "HEARTBEAT")[-1]
    assert not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    nan = of_type(arm(vehicle, gcs, math.nan), "COMMAND_ACK")[0]
    assert nan.result == m.MAV_RESULT_DENIED and vehicle.counters.bad_field == 1


def test_message_intervals_give_exact_rates_on_the_simulated_clock(vehicle, gcs) -> None:
    rates = {m.MAVLINK_MSG_ID_ATTITUDE: 50, m.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 20,
             m.MAVLINK_MSG_ID_ODOMETRY: 10, m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 5,
             m.MAVLINK_MSG_ID_SYS_STATUS: 2, m.MAVLINK_MSG_ID_SYSTEM_TIME: 1,
             m.MAVLINK_MSG_ID_SCALED_PRESSURE2: 4, m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 8}
    for msg_id, hz in rates.items():
        acks = send(vehicle, gcs, lambda mav, i=msg_id, h=hz: mav.command_long_send(
            1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, i, 1e6 / h, 0, 0, 0, 0, 0))
        assert of_type(acks, "COMMAND_ACK")[0].result == m.MAV_RESULT_ACCEPTED
    counts = Counter(x.get_msgId() for x in run(vehicle, gcs, 4.0))
    for msg_id, hz in rates.items():
        assert counts[msg_id] == pytest.approx(4 * hz, abs=1), m.mavlink_map[msg_id].msgname
    send(vehicle, gcs, lambda mav: mav.command_long_send(
        1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, m.MAVLINK_MSG_ID_ATTITUDE, -1, 0, 0, 0, 0, 0))
    assert not of_type(run(vehicle, gcs, 1.0), "ATTITUDE")
    denied = send(vehicle, gcs, lambda mav: mav.command_long_send(
        1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, m.MAVLINK_MSG_ID_WIND_COV, 1e5, 0, 0, 0, 0, 0))
    assert of_type(denied, "COMMAND_ACK")[0].result == m.MAV_RESULT_DENIED


def test_request_data_stream_for_older_clients(vehicle, gcs) -> None:
    send(vehicle, gcs, lambda mav: mav.request_data_stream_send(1, 1, m.MAV_DATA_STREAM_POSITION, 5, 1))
    counts = Counter(x.get_type() for x in run(vehicle, gcs, 2.0))
    assert counts["GLOBAL_POSITION_INT"] == 10 and counts["LOCAL_POSITION_NED"] == 10
    assert counts["ATTITUDE"] == 0


def test_telemetry_follows_the_simulated_clock_and_frames(vehicle, gcs) -> None:
    for msg_id in (m.MAVLINK_MSG_ID_ATTITUDE, m.MAVLINK_MSG_ID_ODOMETRY, m.MAVLINK_MSG_ID_SYSTEM_TIME,
                   m.MAVLINK_MSG_ID_SCALED_PRESSURE2, m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        send(vehicle, gcs, lambda mav, i=msg_id: mav.command_long_send(
            1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, i, 1e6, 0, 0, 0, 0, 0))
    msgs = run(vehicle, gcs, 2.0)
    att = of_type(msgs, "ATTITUDE")
    assert [a.time_boot_ms for a in att] == [1000, 2000]
    odo = of_type(msgs, "ODOMETRY")[-1]
    assert odo.time_usec == 2_000_000
    assert (odo.frame_id, odo.child_frame_id) == (m.MAV_FRAME_LOCAL_NED, m.MAV_FRAME_BODY_FRD)
    assert math.isnan(odo.velocity_covariance[0])  # no noise configured: covariance unknown
    st = of_type(msgs, "SYSTEM_TIME")[-1]
    assert st.time_boot_ms == 2000
    depth = (of_type(msgs, "SCALED_PRESSURE2")[-1].press_abs * 100 - 101325) / (997 * 9.80665)
    assert depth == pytest.approx(vehicle.plant.depth, abs=0.01)
    gpi = of_type(msgs, "GLOBAL_POSITION_INT")[-1]
    assert gpi.relative_alt == -5000 and gpi.lat == round(47.3667e7)


def test_commands_autopilot_version_timesync_and_unknown(vehicle, gcs) -> None:
    msgs = send(vehicle, gcs, lambda mav: mav.command_long_send(
        1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
    version = of_type(msgs, "AUTOPILOT_VERSION")[0]
    assert version.capabilities & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.capabilities & m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    assert of_type(msgs, "COMMAND_ACK")[0].result == m.MAV_RESULT_ACCEPTED
    unknown = send(vehicle, gcs, lambda mav: mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
    assert of_type(unknown, "COMMAND_ACK")[0].result == m.MAV_RESULT_UNSUPPORTED
    other = send(vehicle, gcs, lambda mav: mav.command_long_send(7, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
    assert other == [] and vehicle.counters.not_for_us == 1
    run(vehicle, gcs, 1.5)
    sync = of_type(send(vehicle, gcs, lambda mav: mav.timesync_send(0, 123456789)), "TIMESYNC")[0]
    assert sync.ts1 == 123456789 and sync.tc1 == pytest.approx(1.5e9, abs=1e6)


def test_set_mode_by_command_and_by_message(vehicle, gcs) -> None:
    ack = of_type(send(vehicle, gcs, lambda mav: mav.command_long_send(
        1, 1, m.MAV_CMD_DO_SET_MODE, 0, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2, 0, 0, 0, 0, 0)),
        "COMMAND_ACK")[0]
    assert ack.result == m.MAV_RESULT_ACCEPTED
    assert of_type(run(vehicle, gcs, 1.0), "HEARTBEAT")[-1].custom_mode == 2
    send(vehicle, gcs, lambda mav: mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4))
    assert of_type(run(vehicle, gcs, 1.0), "HEARTBEAT")[-1].custom_mode == 4
    bad = of_type(send(vehicle, gcs, lambda mav: mav.command_long_send(
        1, 1, m.MAV_CMD_DO_SET_MODE, 0, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 55, 0, 0, 0, 0, 0)),
        "COMMAND_ACK")[0]
    assert bad.result == m.MAV_RESULT_DENIED and vehicle.mode == 4


def test_parameters_list_read_and_set(vehicle, gcs) -> None:
    values = of_type(send(vehicle, gcs, lambda mav: mav.param_request_list_send(1, 1)), "PARAM_VALUE")
    names = {p.param_id for p in values}
    assert {"FRAME_CONFIG", "SYSID_MYGCS", "FS_PILOT_TIMEOUT", "MOT_1_DIRECTION", "MOT_6_DIRECTION",
            "SERVO1_FUNCTION", "SERVO6_FUNCTION"} <= names
    assert all(p.param_count == len(values) for p in values)
    assert sorted(p.param_index for p in values) == list(range(len(values)))
    by_name = {p.param_id: p.param_value for p in values}
    assert by_name["FRAME_CONFIG"] == 1 and by_name["SYSID_MYGCS"] == 255 and by_name["SERVO3_FUNCTION"] == 35
    read = of_type(send(vehicle, gcs, lambda mav: mav.param_request_read_send(1, 1, b"FS_PILOT_TIMEOUT", -1)),
                   "PARAM_VALUE")[0]
    assert read.param_value == 3.0 and read.param_type == m.MAV_PARAM_TYPE_REAL32
    index = of_type(send(vehicle, gcs, lambda mav: mav.param_request_read_send(1, 1, b"", read.param_index)),
                    "PARAM_VALUE")[0]
    assert index.param_id == "FS_PILOT_TIMEOUT"
    ok = of_type(send(vehicle, gcs, lambda mav: mav.param_set_send(1, 1, b"SERVO2_FUNCTION", 52, 4)),
                 "PARAM_VALUE")[0]
    assert ok.param_value == 52 and vehicle.params["SERVO2_FUNCTION"] == 52
    for name, value in ((b"FRAME_CONFIG", 2), (b"MOT_1_DIRECTION", 0), (b"FS_PILOT_TIMEOUT", math.nan),
                        (b"SYSID_MYGCS", 300), (b"SERVO1_FUNCTION", 45)):
        msgs = send(vehicle, gcs, lambda mav, n=name, v=value: mav.param_set_send(1, 1, n, v, 9))
        if isinstance(value, float) and math.isnan(value):   # ArduPilot: PARAM_ERROR only
            assert not of_type(msgs, "PARAM_VALUE")
            assert of_type(msgs, "PARAM_ERROR")[0].error == m.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
            continue
        refused = of_type(msgs, "PARAM_VALUE")[0]
        assert refused.param_value == vehicle.params[name.decode()]   # unchanged value echoed
        assert of_type(msgs, "STATUSTEXT")[0].text == f"Param write denied ({name.decode()})"
        assert of_type(msgs, "PARAM_ERROR")[0].error == m.MAV_PARAM_ERROR_PERMISSION_DENIED
    assert vehicle.counters.bad_field == 5


def _forward(mav, x=1000, y=0, z=500, r=0):
    mav.manual_control_send(1, x, y, z, r, 0)


def test_forward_and_yaw_sticks_give_the_vectored_pattern(vehicle, gcs) -> None:
    arm(vehicle, gcs)
    send(vehicle, gcs, _forward)
    run(vehicle, gcs, 0.01)
    # full stick x pilot gain 0.5 = +-200 us; forward factors (-1, -1, +1, +1) on M1-M4
    np.testing.assert_array_equal(vehicle.pwm, [1300, 1300, 1700, 1700, 1500, 1500])
    send(vehicle, gcs, lambda mav: _forward(mav, x=0, r=1000))
    run(vehicle, gcs, 0.01)
    np.testing.assert_array_equal(vehicle.pwm, [1700, 1300, 1300, 1700, 1500, 1500])
    send(vehicle, gcs, lambda mav: _forward(mav, x=0, y=-500))
    run(vehicle, gcs, 0.01)
    np.testing.assert_array_equal(vehicle.pwm, [1400, 1600, 1400, 1600, 1500, 1500])


def test_manual_control_becomes_ardusubs_truncated_rc_overrides(vehicle, gcs) -> None:
    """ArduSub's joystick.cpp: each channel constrain_int16(stick x scale + base), a float
    truncated to whole microseconds (not rounded), the throttle scaled by JS_THR_GAIN too."""
    arm(vehicle, gcs)
    send(vehicle, gcs, lambda mav: mav.manual_control_send(1, 7, -7, 307, 3, 0))
    # x 7 * 0.2 = 1.4 us -> 1501; y -1.4 us -> 1498.6 -> 1498; z (307 - 500) * 0.4 = -77.2 -> 1422;
    # r 0.6 us -> 1500
    assert [vehicle.rc_channel(ch) for ch in (5, 6, 3, 4)] == [1501, 1498, 1422, 1500]
    send(vehicle, gcs, lambda mav: mav.param_set_send(1, 1, b"JS_THR_GAIN", 2.0, 9))
    send(vehicle, gcs, lambda mav: mav.manual_control_send(1, 0, 0, 600, 0, 0))
    assert vehicle.rc_channel(3) == 1580   # 1500 + 100 * 0.8 * 0.5 * 2


def test_sticks_ignored_when_disarmed_or_from_another_sysid(vehicle, gcs) -> None:
    send(vehicle, gcs, _forward)
    run(vehicle, gcs, 0.1)
    assert np.all(vehicle.pwm == 1500) and vehicle.counters.while_disarmed == 1
    arm(vehicle, gcs)
    intruder = Client(sysid=42)
    send(vehicle, intruder, _forward)
    send(vehicle, intruder, lambda mav: mav.rc_channels_override_send(1, 1, 0, 0, 0, 0, 1900, 0, 0, 0))
    run(vehicle, gcs, 0.1)
    assert np.all(vehicle.pwm == 1500) and vehicle.counters.wrong_sysid == 2
    send(vehicle, gcs, lambda mav: mav.param_set_send(1, 1, b"SYSID_MYGCS", 42, 4))
    send(vehicle, intruder, _forward)
    run(vehicle, gcs, 0.01)
    assert vehicle.pwm[0] == 1300


def test_overrides_expire_after_three_seconds(vehicle, gcs) -> None:
    arm(vehicle, gcs)
    send(vehicle, gcs, lambda mav: mav.rc_channels_override_send(
        1, 1, 65535, 65535, 65535, 65535, 1700, 65535, 65535, 65535))
    run(vehicle, gcs, 2.9)
    np.testing.assert_array_equal(vehicle.pwm[:4], [1300, 1300, 1700, 1700])
    msgs = run(vehicle, gcs, 0.2)
    assert np.all(vehicle.pwm == 1500)
    assert any("Lost manual control" in s.text for s in of_type(msgs, "STATUSTEXT"))
    assert of_type(run(vehicle, gcs, 1.0), "HEARTBEAT")[-1].system_status == m.MAV_STATE_CRITICAL


def test_rc_override_release_and_ignore(vehicle, gcs) -> None:
    arm(vehicle, gcs)
    send(vehicle, gcs, lambda mav: mav.rc_channels_override_send(1, 1, 0, 0, 0, 1600, 1700, 0, 0, 0))
    assert vehicle.rc_channel(4) == 1600 and vehicle.rc_channel(5) == 1700
    send(vehicle, gcs, lambda mav: mav.rc_channels_override_send(
        1, 1, 65535, 65535, 65535, 0, 65535, 65535, 65535, 65535))
    assert vehicle.rc_channel(4) is None and vehicle.rc_channel(5) == 1700


def test_pilot_input_failsafe_after_fs_pilot_timeout(vehicle, gcs) -> None:
    send(vehicle, gcs, lambda mav: mav.param_set_send(1, 1, b"FS_PILOT_TIMEOUT", 1.0, 9))
    arm(vehicle, gcs)
    send(vehicle, gcs, _forward)
    run(vehicle, gcs, 0.9)
    assert vehicle.pwm[0] == 1300 and not vehicle.pilot_failsafe
    run(vehicle, gcs, 0.2)
    assert np.all(vehicle.pwm == 1500) and vehicle.pilot_failsafe
    send(vehicle, gcs, _forward)
    run(vehicle, gcs, 0.01)
    assert vehicle.pwm[0] == 1300 and not vehicle.pilot_failsafe


def test_passthrough_sends_the_rc_channel_to_one_thruster(vehicle, gcs) -> None:
    send(vehicle, gcs, lambda mav: mav.param_set_send(1, 1, b"SERVO1_FUNCTION", 51, 4))  # RCIN1
    arm(vehicle, gcs)
    send(vehicle, gcs, lambda mav: mav.rc_channels_override_send(1, 1, 1750, 0, 0, 0, 0, 0, 0, 0))
    run(vehicle, gcs, 0.01)
    np.testing.assert_array_equal(vehicle.pwm, [1750, 1500, 1500, 1500, 1500, 1500])
    np.testing.assert_allclose(vehicle.plant.steady_wrench(vehicle.pwm),
                               vehicle.plant.thrusters.allocation[:, 0]
                               * vehicle.plant.thrusters.command(vehicle.pwm)[0])


def test_signing_refuses_unsigned_and_wrongly_signed_packets() -> None:
    vehicle = make_vehicle(signing_key=KEY, signing_timestamp_at_boot=500)
    plain, wrong, good = Client(), Client(key=bytes(32)), Client(key=KEY)
    assert arm(vehicle, plain) == [] and arm(vehicle, wrong) == []
    assert vehicle.counters.bad_signature == 2 and not vehicle.armed
    acks = of_type(arm(vehicle, good), "COMMAND_ACK")
    assert acks and acks[0].result == m.MAV_RESULT_ACCEPTED and vehicle.armed
    out = vehicle.step(DT) + vehicle.step(DT)
    assert out and all(p[2] & m.MAVLINK_IFLAG_SIGNED for p in out)


def test_garbage_and_damaged_packets_are_counted_and_reported(vehicle, gcs) -> None:
    vehicle.handle_datagram(b"\x00\x01garbage\xff" * 3)
    gcs.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    pkt = bytearray(gcs.take())
    bad_crc = bytes(pkt[:-1]) + bytes([pkt[-1] ^ 0xFF])
    vehicle.handle_datagram(bad_crc)
    vehicle.handle_datagram(bytes(pkt[:12]))                       # truncated
    short = bytes(pkt[:1]) + bytes([pkt[1] - 3]) + bytes(pkt[2:])  # wrong length byte
    vehicle.handle_datagram(short)
    unknown = bytearray(pkt)
    unknown[7:10] = (60000).to_bytes(3, "little")                  # a message id nobody knows
    vehicle.handle_datagram(bytes(unknown))
    c = vehicle.counters
    assert c.bad_prefix >= 1 and c.bad_crc >= 1 and c.truncated >= 1 and c.unknown_message == 1
    assert not vehicle.armed
    msgs = run(vehicle, gcs, 0.1)
    report = [s.text for s in of_type(msgs, "STATUSTEXT")]
    assert report and report[0].startswith("SITL rx bad")
    assert "crc" in vehicle.status_line() and f"bad={c.rejected}" in vehicle.status_line()
    assert of_type(arm(vehicle, gcs), "COMMAND_ACK")[0].result == m.MAV_RESULT_ACCEPTED


def test_sensor_noise_is_reported_seeded_and_declared_in_odometry() -> None:
    from sim.plant import PAPER_SENSOR_NOISE_VARIANCE, SensorNoise

    def odometry(seed: int) -> list[m.MAVLink_message]:
        vehicle = make_vehicle(sensor_noise=SensorNoise(PAPER_SENSOR_NOISE_VARIANCE, seed))
        gcs = Client()
        send(vehicle, gcs, lambda mav: mav.command_long_send(
            1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, m.MAVLINK_MSG_ID_ODOMETRY, 1e4, 0, 0, 0, 0, 0))
        return of_type(run(vehicle, gcs, 2.0), "ODOMETRY")

    a, b, c = odometry(1), odometry(1), odometry(2)
    xs = np.array([o.x for o in a])
    assert len(xs) == 200 and np.std(xs) == pytest.approx(0.01, rel=0.25)   # truth is x = 0
    assert [o.vx for o in a] == [o.vx for o in b] and [o.vx for o in a] != [o.vx for o in c]
    assert a[0].pose_covariance[0] == pytest.approx(1e-4)
    assert a[0].velocity_covariance[0] == pytest.approx(1e-2)
    assert a[0].velocity_covariance[20] == pytest.approx(1e-3)
