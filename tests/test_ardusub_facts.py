"""The ArduSub facts (autopilot.ardusub) are written once and used by both ends of the link."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.ardusub import modes, outputs, rc, signing
from autopilot.core.output import OUTPUT_STAGES
from autopilot.link import transport
from autopilot.service.config import OutputConfig
from sim.plant import plant_for_vehicle
from sim.sitl import build_mixer, frame_config_of
from sim.sitl.vehicle import SitlConfig, SitlVehicle

KEY = bytes(range(32))


def test_modes_are_ardusub_mode_h_numbers() -> None:
    assert {m.name: int(m) for m in modes.ArduSubMode} == {
        "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "CIRCLE": 7,
        "SURFACE": 9, "POSHOLD": 16, "MANUAL": 19}
    assert modes.ardusub_mode_name(19) == "MANUAL" and modes.ardusub_mode_name(5) == "MODE_5"
    assert modes.is_ardusub_mode(16) and not modes.is_ardusub_mode(5)


def test_pwm_and_channel_facts() -> None:
    assert (rc.PWM_MIN, rc.PWM_NEUTRAL, rc.PWM_MAX, rc.PWM_PER_UNIT) == (1100, 1500, 1900, 400)
    assert rc.PWM_NEUTRAL - rc.PWM_PER_UNIT == rc.PWM_MIN
    assert rc.PWM_NEUTRAL + rc.PWM_PER_UNIT == rc.PWM_MAX
    roles = (rc.RC_PITCH, rc.RC_ROLL, rc.RC_THROTTLE, rc.RC_YAW, rc.RC_FORWARD, rc.RC_LATERAL)
    assert roles == (1, 2, 3, 4, 5, 6)


def test_output_kinds_are_one_list() -> None:
    assert tuple(OUTPUT_STAGES) == outputs.OUTPUTS
    assert OutputConfig().kind == outputs.DEFAULT_OUTPUT in outputs.OUTPUTS


def _signed(sender: mavlink2.MAVLink) -> bytes:
    return sender.attitude_encode(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(sender)


@pytest.mark.parametrize("receiver_of", ["service", "sitl"])
def test_one_signing_fix_a_forged_future_packet_does_not_lock_the_stream_out(receiver_of: str) -> None:
    if receiver_of == "service":
        rx = transport.MavlinkEndpoint(transport.LinkSettings("udpin:127.0.0.1:0", signing_key=KEY)).mav
    else:
        plant, layout = plant_for_vehicle("bluerov2")
        rx = SitlVehicle(plant, build_mixer(layout), SitlConfig(
            frame_config=frame_config_of(layout), signing_key=KEY))._mav
    assert isinstance(rx, signing.SafeSigningMAVLink)
    rx.robust_parsing = True
    genuine = mavlink2.MAVLink(None, 1, 1)
    forger = mavlink2.MAVLink(None, 1, 1)
    signing.setup_signing(genuine, KEY, timestamp=signing.signing_timestamp_now())
    signing.setup_signing(forger, bytes(32), timestamp=signing.signing_timestamp_now() + 10**12)
    assert rx.parse_buffer(_signed(genuine))[0].get_type() == "ATTITUDE"
    assert rx.parse_buffer(_signed(forger))[0].get_type() == "BAD_DATA"
    assert rx.parse_buffer(_signed(genuine))[0].get_type() == "ATTITUDE"


def test_sitl_heartbeat_sets_the_guided_flag_as_ardusub() -> None:
    plant, layout = plant_for_vehicle("bluerov2")
    vehicle = SitlVehicle(plant, build_mixer(layout), SitlConfig(frame_config=frame_config_of(layout)))
    for mode in modes.ArduSubMode:
        vehicle.mode = int(mode)
        guided = bool(vehicle.heartbeat().base_mode & mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED)
        assert guided == (mode in modes.GUIDED_FLAG_MODES)
