"""Who is who on the MAVLink wire between ArduSub and its companion (ids are 1..255, unitless).

Sources: ArduSub obeys MANUAL_CONTROL and RC_CHANNELS_OVERRIDE only from its GCS system id,
``SYSID_MYGCS`` (``ArduSub/Parameters.cpp``, default 255; newer ArduPilot: ``MAV_GCS_SYSID``;
checked in ``ArduSub/GCS_MAVLink_Sub.cpp`` ``handle_message``); the vehicle itself is
``SYSID_THISMAV`` (default 1), component MAV_COMP_ID_AUTOPILOT1 (1), and its HEARTBEAT says
MAV_TYPE_SUBMARINE (``GCS_Sub::frame_type``) and MAV_AUTOPILOT_ARDUPILOTMEGA. The companion is
MAV_COMP_ID_ONBOARD_COMPUTER (191) and announces itself as MAV_TYPE_ONBOARD_CONTROLLER with
MAV_AUTOPILOT_INVALID (MAVLink common.xml: "not an autopilot"), so no GCS takes it for a vehicle.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

GCS_SYSID_DEFAULT = 255            # ArduSub SYSID_MYGCS default: the companion's own sysid
VEHICLE_SYSID_DEFAULT = 1          # ArduSub SYSID_THISMAV default
VEHICLE_COMPONENT = mavlink2.MAV_COMP_ID_AUTOPILOT1            # 1
COMPANION_COMPONENT = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER    # 191

VEHICLE_MAV_TYPE = mavlink2.MAV_TYPE_SUBMARINE
VEHICLE_AUTOPILOT = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
COMPANION_MAV_TYPE = mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
COMPANION_AUTOPILOT = mavlink2.MAV_AUTOPILOT_INVALID
