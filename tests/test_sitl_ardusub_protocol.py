"""Unit tests of the SITL's ArduSub protocol answers (no sockets): home, capabilities, status
messages and the battery model, the mission/fence/rally protocol, MAVFTP NAKs, the parameters
ArduSub has and ArduPilot's PARAM_SET / PARAM_REQUEST_READ answers. See docs/ardusub.md."""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m
from test_sitl_protocol import Client, arm, make_vehicle, of_type, run, send

from sim.sitl import ftp
from sim.sitl.battery import Battery
from sim.sitl.mission import UPLOAD_TIMEOUT_S
from sim.sitl.vehicle import SitlVehicle


@pytest.fixture()
def vehicle() -> SitlVehicle:
    return make_vehicle()


@pytest.fixture()
def gcs() -> Client:
    return Client()


def command(vehicle, gcs, cmd, *p):
    params = (list(p) + [0.0] * 7)[:7]
    return send(vehicle, gcs, lambda mav: mav.command_long_send(1, 1, cmd, 0, *params))


def test_home_position_by_command_and_by_request_message(vehicle, gcs) -> None:
    msgs = command(vehicle, gcs, m.MAV_CMD_GET_HOME_POSITION)
    home = of_type(msgs, "HOME_POSITION")[0]
    assert (home.latitude, home.longitude, home.altitude) == (round(47.3667e7), round(8.55e7), 400000)
    assert of_type(msgs, "COMMAND_ACK")[0].result == m.MAV_RESULT_ACCEPTED
    for msg_id in (m.MAVLINK_MSG_ID_HOME_POSITION, m.MAVLINK_MSG_ID_BATTERY_STATUS,
                   m.MAVLINK_MSG_ID_VFR_HUD, m.MAVLINK_MSG_ID_EKF_STATUS_REPORT):
        once = command(vehicle, gcs, m.MAV_CMD_REQUEST_MESSAGE, msg_id)
        assert [x.get_msgId() for x in once if x.get_type() != "COMMAND_ACK"] == [msg_id]
    assert not [x for x in run(vehicle, gcs, 2.0) if x.get_type() == "HOME_POSITION"]  # once only


def test_autopilot_version_has_ardusub_capabilities_and_protocol_version_is_unsupported(vehicle, gcs) -> None:
    msgs = command(vehicle, gcs, m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    version = of_type(msgs, "AUTOPILOT_VERSION")[0]
    for cap in ("MAVLINK2", "MISSION_INT", "COMMAND_INT", "PARAM_FLOAT", "FTP", "MISSION_FENCE",
                "MISSION_RALLY", "SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET"):
        assert version.capabilities & getattr(m, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    # ArduPilot has no MAV_CMD_REQUEST_PROTOCOL_VERSION handler (and its dialect no PROTOCOL_VERSION).
    ack = of_type(command(vehicle, gcs, m.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1), "COMMAND_ACK")[0]
    assert ack.result == m.MAV_RESULT_UNSUPPORTED


def test_status_streams_battery_sag_and_rc_channels(vehicle, gcs) -> None:
    for msg_id in (m.MAVLINK_MSG_ID_VFR_HUD, m.MAVLINK_MSG_ID_BATTERY_STATUS, m.MAVLINK_MSG_ID_SYS_STATUS,
                   m.MAVLINK_MSG_ID_SCALED_PRESSURE, m.MAVLINK_MSG_ID_SCALED_PRESSURE2,
                   m.MAVLINK_MSG_ID_RC_CHANNELS, m.MAVLINK_MSG_ID_EKF_STATUS_REPORT):
        ack = of_type(command(vehicle, gcs, m.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 2e5), "COMMAND_ACK")[0]
        assert ack.result == m.MAV_RESULT_ACCEPTED, msg_id
    idle = run(vehicle, gcs, 1.0)
    bat = of_type(idle, "BATTERY_STATUS")[-1]
    assert 16.0 < bat.voltages[0] / 1000 <= 16.8 and bat.voltages[1] == 65535
    assert bat.battery_remaining == 100 and bat.current_battery == 100     # 1 A electronics
    sys_status = of_type(idle, "SYS_STATUS")[-1]
    assert sys_status.voltage_battery == bat.voltages[0]
    assert sys_status.onboard_control_sensors_health & m.MAV_SYS_STATUS_SENSOR_BATTERY
    assert of_type(idle, "SCALED_PRESSURE")[-1].press_abs == pytest.approx(1013.25)
    assert of_type(idle, "SCALED_PRESSURE2")[-1].press_abs > 1013.25   # 5 m of water
    assert of_type(idle, "VFR_HUD")[-1].alt == pytest.approx(-vehicle.state.depth)
    ekf = of_type(idle, "EKF_STATUS_REPORT")[-1]
    assert ekf.flags & m.EKF_POS_HORIZ_ABS and ekf.flags & m.EKF_ATTITUDE and ekf.velocity_variance < 1
    assert of_type(idle, "RC_CHANNELS")[-1].chan5_raw == 0
    arm(vehicle, gcs)
    for _ in range(20):
        send(vehicle, gcs, lambda mav: mav.manual_control_send(1, 1000, 0, 500, 0, 0))
        loaded = run(vehicle, gcs, 0.25)
    rc = of_type(loaded, "RC_CHANNELS")[-1]
    assert rc.chan5_raw == 1700 and rc.chan3_raw == 1500       # the overrides in force
    sag = of_type(loaded, "BATTERY_STATUS")[-1]
    assert sag.current_battery > 1000                            # > 10 A with four thrusters at half
    assert sag.voltages[0] < bat.voltages[0] - 200               # sags under load
    assert sag.current_consumed > bat.current_consumed


def test_battery_model() -> None:
    b = Battery()
    assert b.thruster_current([1500, 1520, 1480]) == 0.0        # dead band
    assert b.thruster_current([1900]) == pytest.approx(24.0)
    b.step([1900] * 6, 3600.0, armed=True)                      # an hour at full throttle
    assert b.consumed_mah > 18000 and b.remaining_percent() == 0 and b.voltage < 12.8


def test_mission_fence_rally_lists_upload_and_clear(vehicle, gcs) -> None:
    counts = {t: of_type(send(vehicle, gcs, lambda mav, t=t: mav.mission_request_list_send(1, 1, t)),
                         "MISSION_COUNT")[0].count for t in range(3)}
    assert counts == {0: 1, 1: 0, 2: 0}                           # item 0 of the mission is home
    home = of_type(send(vehicle, gcs, lambda mav: mav.mission_request_int_send(1, 1, 0, 0)),
                   "MISSION_ITEM_INT")[0]
    assert (home.command, home.x, home.z) == (m.MAV_CMD_NAV_WAYPOINT, round(47.3667e7), 400.0)
    unsupported = send(vehicle, gcs, lambda mav: mav.mission_request_list_send(1, 1, 7))
    assert of_type(unsupported, "MISSION_ACK")[0].type == m.MAV_MISSION_UNSUPPORTED
    upload = send(vehicle, gcs, lambda mav: mav.mission_count_send(1, 1, 3, 0))
    req = of_type(upload, "MISSION_REQUEST_INT")[0]
    assert (req.seq, req.target_system, req.target_component) == (0, 255, 190)
    busy = send(vehicle, gcs, lambda mav: mav.mission_request_list_send(1, 1, 0))
    assert of_type(busy, "MISSION_ACK")[0].type == m.MAV_MISSION_DENIED
    replies = []
    for seq in range(3):
        replies = send(vehicle, gcs, lambda mav, s=seq: mav.mission_item_int_send(
            1, 1, s, m.MAV_FRAME_GLOBAL_RELATIVE_ALT, m.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
            473667000 + s, 85500000, -2.0, 0))
    assert of_type(replies, "MISSION_ACK")[0].type == m.MAV_MISSION_ACCEPTED
    assert of_type(replies, "STATUSTEXT")[0].text == "Flight plan received"
    assert vehicle.missions.count(0) == 3
    download = send(vehicle, gcs, lambda mav: mav.mission_request_int_send(1, 1, 2, 0))
    item2 = of_type(download, "MISSION_ITEM_INT")[0]
    assert item2.x == 473667002
    fence = send(vehicle, gcs, lambda mav: mav.mission_count_send(1, 1, 1, 1))
    bad = send(vehicle, gcs, lambda mav: mav.mission_item_int_send(
        1, 1, 0, 0, m.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0, 0, 0, 1))
    assert of_type(fence, "MISSION_REQUEST_INT")
    assert of_type(bad, "MISSION_ACK")[0].type == m.MAV_MISSION_UNSUPPORTED
    cleared = send(vehicle, gcs, lambda mav: mav.mission_clear_all_send(1, 1, 0))
    assert of_type(cleared, "MISSION_ACK")[0].type == m.MAV_MISSION_ACCEPTED
    assert vehicle.missions.count(0) == 0
    arm(vehicle, gcs)                                               # home set again at arming
    assert vehicle.missions.count(0) == 1


def test_mission_upload_retries_after_1_s_and_cancels_after_8_s(vehicle, gcs) -> None:
    send(vehicle, gcs, lambda mav: mav.mission_count_send(1, 1, 2, 2))
    retries = of_type(run(vehicle, gcs, 3.1), "MISSION_REQUEST_INT")
    assert [r.seq for r in retries] == [0, 0, 0]
    late = run(vehicle, gcs, UPLOAD_TIMEOUT_S)
    assert of_type(late, "MISSION_ACK")[0].type == m.MAV_MISSION_OPERATION_CANCELLED
    again = send(vehicle, gcs, lambda mav: mav.mission_request_list_send(1, 1, 2))
    assert of_type(again, "MISSION_COUNT")[0].count == 0


def test_mavftp_open_gets_file_not_found_nak(vehicle, gcs) -> None:
    name = b"@PARAM/param.pck?withdefaults=1"
    payload = struct.pack("<HBBBBBxI", 7, 3, ftp.OP_OPEN_FILE_RO, len(name), 0, 0, 0) + name
    padded = list(payload.ljust(251, b"\0"))
    msgs = send(vehicle, gcs, lambda mav: mav.file_transfer_protocol_send(0, 1, 1, padded))
    reply = of_type(msgs, "FILE_TRANSFER_PROTOCOL")[0]
    seq, session, opcode, size, req = struct.unpack_from("<HBBBB", bytes(reply.payload))
    assert (seq, session, opcode, size, req) == (8, 3, ftp.OP_NAK, 1, ftp.OP_OPEN_FILE_RO)
    assert reply.payload[12] == ftp.ERR_FILE_NOT_FOUND
    assert (reply.target_system, reply.target_component) == (255, 190)
    term = ftp.reply_payload(struct.pack("<HBBBBBxI", 9, 3, ftp.OP_TERMINATE_SESSION, 0, 0, 0, 0))
    assert term is not None and term[3] == ftp.OP_ACK
    trunc = ftp.reply_payload(struct.pack("<HBBBBBxI", 9, 3, ftp.OP_TRUNCATE_FILE, 0, 0, 0, 0))
    assert trunc is not None and (trunc[3], trunc[12]) == (ftp.OP_NAK, ftp.ERR_FAIL)
    assert ftp.reply_payload(struct.pack("<HBBBBBxI", 9, 3, ftp.OP_ACK, 0, 0, 0, 0)) is None


def test_ardusub_parameters_with_defaults(vehicle, gcs) -> None:
    listed = send(vehicle, gcs, lambda mav: mav.param_request_list_send(1, 1))
    values = {p.param_id: p for p in of_type(listed, "PARAM_VALUE")}
    expected = {"JS_GAIN_DEFAULT": 0.5, "JS_GAIN_MAX": 1.0, "JS_GAIN_MIN": 0.25, "JS_GAIN_STEPS": 4,
                "SYSID_THISMAV": 1, "SYSID_MYGCS": 255, "FS_PILOT_TIMEOUT": 3.0, "FS_PILOT_INPUT": 2,
                "FS_LEAK_ENABLE": 1, "RC_OVERRIDE_TIME": 3.0, "FRAME_CONFIG": 1, "MOT_1_DIRECTION": 1,
                "SERVO1_FUNCTION": 33, "BATT_CAPACITY": 18000}
    for name, value in expected.items():
        assert values[name].param_value == pytest.approx(value), name
    assert values["JS_GAIN_STEPS"].param_type == m.MAV_PARAM_TYPE_INT8
    assert values["BATT_CAPACITY"].param_type == m.MAV_PARAM_TYPE_INT32
    assert sorted(p.param_index for p in values.values()) == list(range(len(values)))


def test_param_set_and_read_answers_as_ardupilot(vehicle, gcs) -> None:
    unknown = send(vehicle, gcs, lambda mav: mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1, 9))
    assert not of_type(unknown, "PARAM_VALUE")
    err = of_type(unknown, "PARAM_ERROR")[0]
    assert (err.param_id, err.error) == ("NO_SUCH_PARAM", m.MAV_PARAM_ERROR_DOES_NOT_EXIST)
    assert err.target_system == 255
    read = send(vehicle, gcs, lambda mav: mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1))
    assert of_type(read, "PARAM_ERROR")[0].error == m.MAV_PARAM_ERROR_DOES_NOT_EXIST
    denied = send(vehicle, gcs, lambda mav: mav.param_set_send(1, 1, b"FRAME_CONFIG", 2, 2))
    assert of_type(denied, "PARAM_VALUE")[0].param_value == 1
    assert of_type(denied, "STATUSTEXT")[0].text == "Param write denied (FRAME_CONFIG)"
    ok = of_type(send(vehicle, gcs, lambda mav: mav.param_set_send(1, 1, b"JS_GAIN_DEFAULT", 0.8, 9)),
                 "PARAM_VALUE")[0]
    assert ok.param_value == pytest.approx(0.8) and ok.param_index == 65535   # ArduPilot's -1
    assert vehicle.config.pilot_gain == 0.5     # JS_GAIN_DEFAULT acts at the next boot only


def test_rc_override_time_zero_disables_and_minus_one_keeps_overrides(vehicle, gcs) -> None:
    arm(vehicle, gcs)
    send(vehicle, gcs, lambda mav: mav.param_set_send(1, 1, b"RC_OVERRIDE_TIME", -1, 9))
    send(vehicle, gcs, lambda mav: mav.rc_channels_override_send(1, 1, 0, 0, 0, 0, 1700, 0, 0, 0))
    run(vehicle, gcs, 2.5)
    # pilot input on another channel keeps the pilot-input failsafe away; ch5 is not refreshed
    send(vehicle, gcs, lambda mav: mav.rc_channels_override_send(1, 1, 0, 0, 0, 0, 65535, 1600, 0, 0))
    run(vehicle, gcs, 1.0)
    assert vehicle.rc_channel(5) == 1700                        # older than 3 s: never expires
    send(vehicle, gcs, lambda mav: mav.param_set_send(1, 1, b"RC_OVERRIDE_TIME", 0, 9))
    assert vehicle.rc_channel(5) is None                         # overrides disabled


def test_every_command_long_is_acked(vehicle, gcs) -> None:
    for cmd in (m.MAV_CMD_DO_SET_SERVO, m.MAV_CMD_PREFLIGHT_CALIBRATION, m.MAV_CMD_DO_MOTOR_TEST, 31010):
        acks = of_type(command(vehicle, gcs, cmd), "COMMAND_ACK")
        assert len(acks) == 1 and acks[0].command == cmd and acks[0].result == m.MAV_RESULT_UNSUPPORTED
