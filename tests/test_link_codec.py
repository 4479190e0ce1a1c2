"""Decoding MAVLink into measurements and encoding setpoints into ArduSub messages."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.ardusub.modes import ArduSubMode
from autopilot.ardusub.rc import RC_IGNORE
from autopilot.estimation.measurements import MeasurementKind
from autopilot.link import commands, decode, encode

NAN = float("nan")


def wire(msg: mavlink2.MAVLink_message) -> mavlink2.MAVLink_message:
    """Pack as a sysid-255 companion and parse back: what a receiver sees on the wire."""
    tx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=191)
    rx = mavlink2.MAVLink(None)
    out = rx.parse_buffer(msg.pack(tx))
    assert out and len(out) == 1
    return out[0]


def from_vehicle(msg: mavlink2.MAVLink_message) -> mavlink2.MAVLink_message:
    tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    return mavlink2.MAVLink(None).parse_buffer(msg.pack(tx))[0]


def odometry(child_frame: int = mavlink2.MAV_FRAME_BODY_FRD, vx: float = 0.5, vy: float = -0.2,
             r: float = 0.1, vel_cov: list[float] | None = None) -> mavlink2.MAVLink_message:
    cov = vel_cov if vel_cov is not None else [NAN] * 21
    return from_vehicle(mavlink2.MAVLink_odometry_message(
        2_500_000, mavlink2.MAV_FRAME_LOCAL_FRD, child_frame, 1.0, 2.0, 0.0, [1, 0, 0, 0],
        vx, vy, 0.0, 0.0, 0.0, r, [NAN] * 21, cov))


# ----------------------------------------------------------------------------- decode
def test_local_position_ned_is_position_on_vehicle_clock():
    d = decode.decode_measurements(from_vehicle(
        mavlink2.MAVLink_local_position_ned_message(12_345, 3.0, -4.0, 1.0, 0, 0, 0)))
    (m,) = d.measurements
    assert m.kind is MeasurementKind.POSITION and m.t == pytest.approx(12.345)
    np.testing.assert_allclose(m.value, [3.0, -4.0])
    assert m.source == "LOCAL_POSITION_NED:1"


def test_attitude_gives_wrapped_heading_and_yaw_rate():
    d = decode.decode_measurements(from_vehicle(
        mavlink2.MAVLink_attitude_message(2000, 0.0, 0.0, 3.5, 0.0, 0.0, -0.25)))
    kinds = {m.kind: m for m in d.measurements}
    assert kinds[MeasurementKind.HEADING].value[0] == pytest.approx(3.5 - 2 * math.pi, abs=1e-6)
    assert kinds[MeasurementKind.YAW_RATE].value[0] == pytest.approx(-0.25)
    assert all(m.t == pytest.approx(2.0) for m in d.measurements)


def test_odometry_body_velocity_with_covariance():
    cov = [NAN] * 21
    cov[0], cov[6] = 0.01, 0.04
    d = decode.decode_measurements(odometry(vel_cov=cov))
    kinds = {m.kind: m for m in d.measurements}
    vel = kinds[MeasurementKind.BODY_VELOCITY]
    assert vel.t == pytest.approx(2.5)
    np.testing.assert_allclose(vel.value, [0.5, -0.2], rtol=1e-6)
    np.testing.assert_allclose(vel.variance, [0.01, 0.04], rtol=1e-6)
    assert kinds[MeasurementKind.YAW_RATE].value[0] == pytest.approx(0.1)
    assert decode.decode_measurements(odometry()).measurements[0].variance is None


def test_odometry_in_a_non_body_frame_is_rejected():
    d = decode.decode_measurements(odometry(child_frame=mavlink2.MAV_FRAME_LOCAL_NED))
    assert [m.kind for m in d.measurements] == [MeasurementKind.YAW_RATE]
    assert "not body-fixed" in d.rejected[0]


@pytest.mark.parametrize("msg", [
    mavlink2.MAVLink_local_position_ned_message(1, NAN, 0.0, 0.0, 0, 0, 0),
    mavlink2.MAVLink_attitude_message(1, 0.0, 0.0, NAN, 0.0, 0.0, float("inf")),
])
def test_non_finite_fields_are_rejected_with_a_reason(msg):
    d = decode.decode_measurements(from_vehicle(msg))
    assert d.measurements == () and d.rejected
    assert all("non-finite" in r for r in d.rejected)


def test_non_finite_velocity_keeps_the_yaw_rate():
    d = decode.decode_measurements(odometry(vx=NAN))
    assert [m.kind for m in d.measurements] == [MeasurementKind.YAW_RATE]
    assert "non-finite velocity" in d.rejected[0]


def test_other_messages_decode_to_nothing():
    assert decode.decode_measurements(commands.heartbeat()) == decode.Decoded()


def test_heartbeat_status():
    hb = from_vehicle(mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
        ArduSubMode.MANUAL, mavlink2.MAV_STATE_ACTIVE, 3))
    s = decode.decode_heartbeat(hb)
    assert s is not None and s.armed and s.mode_name == "MANUAL" and s.custom_mode == 19
    assert (s.sysid, s.compid, s.vehicle_type) == (1, 1, mavlink2.MAV_TYPE_SUBMARINE)
    disarmed = from_vehicle(mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2, mavlink2.MAV_STATE_STANDBY, 3))
    assert decode.decode_heartbeat(disarmed).armed is False
    assert decode.decode_heartbeat(disarmed).mode_name == "ALT_HOLD"
    assert decode.decode_heartbeat(commands.heartbeat(), component=None) is None  # not a vehicle
    camera = mavlink2.MAVLink(None, srcSystem=1, srcComponent=100)
    hb_camera = mavlink2.MAVLink(None).parse_buffer(hb.pack(camera))[0]
    assert decode.decode_heartbeat(hb_camera) is None
    assert decode.decode_heartbeat(hb_camera, component=None).compid == 100


# ----------------------------------------------------------------------------- encode
def test_manual_control_on_the_wire():
    e = encode.manual_control(1, 0.5, -0.25, 1.0)
    m = wire(e.message)
    assert (m.target, m.x, m.y, m.z, m.r, m.buttons) == (1, 500, -250, 500, 1000, 0)
    assert not e.clamped and not e.nonfinite


def test_manual_control_clamps_and_neutralizes():
    e = encode.manual_control(1, 3.0, -7.0, 0.1)
    assert (e.message.x, e.message.y, e.message.r) == (1000, -1000, 100) and e.clamped
    n = encode.manual_control(1, 0.3, NAN, 0.2)
    assert (n.message.x, n.message.y, n.message.z, n.message.r) == (0, 0, 500, 0) and n.nonfinite
    neutral = wire(encode.manual_control_neutral(1))
    assert (neutral.x, neutral.y, neutral.z, neutral.r) == (0, 0, 500, 0)


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True),
       st.floats(allow_nan=True, allow_infinity=True))
def test_every_output_is_in_range(f, lat, r):
    m = encode.manual_control(1, f, lat, r).message
    assert all(isinstance(v, int) and -1000 <= v <= 1000 for v in (m.x, m.y, m.r)) and m.z == 500
    o = encode.rc_override(1, 1, f, lat, r).message
    assert all(1100 <= v <= 1900 for v in (o.chan4_raw, o.chan5_raw, o.chan6_raw))
    p = encode.passthrough_pwm(1, 1, encode.PassthroughLayout((1, 2, 3)), [f * 1e3, lat, r]).message
    assert all(1100 <= v <= 1900 for v in (p.chan1_raw, p.chan2_raw, p.chan3_raw))


def test_rc_override_channels_on_the_wire():
    m = wire(encode.rc_override(1, 1, forward=1.0, lateral=-0.5, yaw=0.25).message)
    assert (m.chan4_raw, m.chan5_raw, m.chan6_raw) == (1600, 1900, 1300)
    ignored = [m.chan1_raw, m.chan2_raw, m.chan3_raw, m.chan7_raw, m.chan8_raw] + \
        [getattr(m, f"chan{i}_raw") for i in range(9, 19)]
    assert all(v == RC_IGNORE for v in ignored)
    n = encode.rc_override(1, 1, float("inf"), 0.0, 0.0)
    assert n.nonfinite and (n.message.chan4_raw, n.message.chan5_raw, n.message.chan6_raw) == (1500,) * 3
    rel = wire(encode.rc_release(1, 1))
    assert (rel.chan4_raw, rel.chan5_raw, rel.chan6_raw, rel.chan1_raw) == (0, 0, 0, RC_IGNORE)
    with pytest.raises(ValueError):
        encode.rc_release(1, 1, channels=(9,))


def test_passthrough_pwm_layout_and_values():
    layout = encode.PassthroughLayout((9, 10, 11, 12))
    e = encode.passthrough_pwm(1, 1, layout, [1500.4, 1899.6, 2500.0, 900.0])
    m = wire(e.message)
    assert (m.chan9_raw, m.chan10_raw, m.chan11_raw, m.chan12_raw) == (1500, 1900, 1900, 1100)
    assert e.clamped and m.chan1_raw == RC_IGNORE
    n = encode.passthrough_pwm(1, 1, layout, [1600.0, NAN, 1400.0, 1500.0])
    assert n.nonfinite and [getattr(n.message, f"chan{c}_raw") for c in layout.channels] == [1500] * 4
    with pytest.raises(ValueError):
        encode.passthrough_pwm(1, 1, layout, [1500.0])
    for bad in ((), (1, 1), (0,), (19,)):
        with pytest.raises(ValueError):
            encode.PassthroughLayout(bad)


# ----------------------------------------------------------------------------- commands
def test_command_helpers_on_the_wire():
    m = wire(commands.request_message_interval(1, 1, "ATTITUDE", 50.0))
    assert m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
    assert (m.param1, m.param2) == (mavlink2.MAVLINK_MSG_ID_ATTITUDE, 20_000)
    assert wire(commands.request_message_interval(1, 1, 32, 0.0)).param2 == -1
    arm = wire(commands.arm_disarm(1, 1, True))
    assert arm.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM and (arm.param1, arm.param2) == (1, 0)
    assert wire(commands.arm_disarm(1, 1, False, force=True)).param2 == commands.FORCE_ARM_MAGIC
    mode = wire(commands.set_mode(1, 1, ArduSubMode.ALT_HOLD))
    assert mode.command == mavlink2.MAV_CMD_DO_SET_MODE and (mode.param1, mode.param2) == (1, 2)
    text = wire(commands.statustext("failsafe: no fresh state " * 4, mavlink2.MAV_SEVERITY_CRITICAL))
    assert text.severity == mavlink2.MAV_SEVERITY_CRITICAL and len(text.text) == 50
    assert text.text.startswith("failsafe: no fresh state")
    hb = wire(commands.heartbeat())
    assert hb.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER and hb.autopilot == mavlink2.MAV_AUTOPILOT_INVALID
    with pytest.raises(ValueError):
        commands.request_message_interval(1, 1, "NOPE", 1.0)
    with pytest.raises(ValueError):
        commands.request_message_interval(1, 1, "ATTITUDE", NAN)
