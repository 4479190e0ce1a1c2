"""The SITL vehicle's status messages beyond the state ones (``sim.sitl.streams``), as ArduSub
fills them. Each builder takes plain values and returns a pymavlink message.

Sources (ArduPilot tree):

- VFR_HUD: ``GCS_MAVLINK::send_vfr_hud`` (libraries/GCS_MAVLink/GCS_Common.cpp) with Sub's
  overrides in ArduSub/GCS_Mavlink.cpp: ``alt`` is the barometric altitude, negative under water
  (``vfr_hud_alt``), throttle in percent, heading 0..360 deg, climb positive up.
- BATTERY_STATUS: ``GCS_MAVLINK::send_battery_status`` / AP_BattMonitor: id 0, no cell voltages
  on an analog monitor, so the pack voltage goes in ``voltages[0]`` and the other cells are
  UINT16_MAX; temperature INT16_MAX (unknown); consumed mAh and energy in hJ (36 per Wh).
- SCALED_PRESSURE: ArduSub's first barometer is the autopilot board's (inside the enclosure, at
  about one atmosphere); SCALED_PRESSURE2 is the external depth sensor (``send_scaled_pressure``
  for each baro instance).
- RC_CHANNELS: ``GCS_MAVLINK::send_rc_channels``: RC input as the autopilot sees it, overrides
  included (a BlueROV2 has no receiver: what is in force is the overrides); rssi 255 = unknown.
- EKF_STATUS_REPORT: ``NavEKF3::send_status_report``: the EKF_*_flags of a healthy solution and
  its variances normalised by their gates (below 1 = healthy).
- HOME_POSITION: ``GCS_MAVLINK::send_home_position``: sent only when home is set, position in
  degE7 and mm MSL plus home's NED offset from the EKF origin, quaternion (1, 0, 0, 0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from pymavlink.dialects.v20 import ardupilotmega as mavlink

M = mavlink
UINT16_MAX = 65535
INT16_MAX = 32767
RC_CHANNEL_FIELDS = 18
RC_CHANCOUNT = 16                 # ArduPilot NUM_RC_CHANNELS
BOARD_PRESSURE_HPA = 1013.25      # inside the enclosure
BOARD_TEMPERATURE_CDEG = 3000     # cdegC, a warm electronics tube
WATER_TEMPERATURE_CDEG = 1500     # cdegC, the depth sensor's reading

EKF_HEALTHY_FLAGS = (M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_VELOCITY_VERT
                     | M.EKF_POS_HORIZ_REL | M.EKF_POS_HORIZ_ABS | M.EKF_POS_VERT_ABS
                     | M.EKF_PRED_POS_HORIZ_REL | M.EKF_PRED_POS_HORIZ_ABS)
"""Attitude, horizontal and vertical velocity, relative and absolute horizontal position, absolute
vertical position, and the predicted horizontal positions: what a healthy EKF3 reports."""


def vfr_hud(mav: mavlink.MAVLink, speed: float, heading_rad: float, throttle_percent: int,
            depth: float, climb: float) -> mavlink.MAVLink_message:
    heading = round(math.degrees(heading_rad)) % 360
    return mav.vfr_hud_encode(float(speed), float(speed), heading, int(throttle_percent),
                              -float(depth), float(climb))


def battery_status(mav: mavlink.MAVLink, voltage_v: float, current_a: float, consumed_mah: float,
                   consumed_wh: float, remaining_percent: int) -> mavlink.MAVLink_message:
    voltages = [min(round(voltage_v * 1000.0), UINT16_MAX - 1)] + [UINT16_MAX] * 9
    return mav.battery_status_encode(
        0, M.MAV_BATTERY_FUNCTION_UNKNOWN, M.MAV_BATTERY_TYPE_UNKNOWN, INT16_MAX, voltages,
        round(current_a * 100.0), round(consumed_mah), round(consumed_wh * 36.0),
        int(remaining_percent), 0, M.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)


def scaled_pressure(mav: mavlink.MAVLink, time_boot_ms: int) -> mavlink.MAVLink_message:
    return mav.scaled_pressure_encode(time_boot_ms, BOARD_PRESSURE_HPA, 0.0, BOARD_TEMPERATURE_CDEG, 0)


def rc_channels(mav: mavlink.MAVLink, time_boot_ms: int,
                channels: Mapping[int, int]) -> mavlink.MAVLink_message:
    """``channels``: channel number (1-based) -> pulse (us) in force; the others read 0."""
    raw = [int(channels.get(ch, 0)) for ch in range(1, RC_CHANNEL_FIELDS + 1)]
    return mav.rc_channels_encode(time_boot_ms, RC_CHANCOUNT, *raw, 255)


def ekf_status_report(mav: mavlink.MAVLink) -> mavlink.MAVLink_message:
    return mav.ekf_status_report_encode(EKF_HEALTHY_FLAGS, 0.02, 0.02, 0.01, 0.03, 0.0, 0.0)


def home_position(mav: mavlink.MAVLink, lat_deg: float, lon_deg: float, alt_msl_m: float,
                  time_usec: int) -> mavlink.MAVLink_message:
    return mav.home_position_encode(
        round(lat_deg * 1e7), round(lon_deg * 1e7), round(alt_msl_m * 1000.0), 0.0, 0.0, 0.0,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, time_usec)


__all__ = ["EKF_HEALTHY_FLAGS", "battery_status", "ekf_status_report", "home_position",
           "rc_channels", "scaled_pressure", "vfr_hud"]
