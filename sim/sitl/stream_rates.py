"""ArduSub's per-link stream rates (``SRn_*``) and what a REQUEST_DATA_STREAM does to them.

ArduPilot keeps, for every MAVLink link ("channel", one per serial port: SR0_ for SERIAL0, SR1_
for SERIAL1, ...), one rate per stream *group* (``streamRates[]``) and one interval per message
(the deferred-message buckets). The facts modelled here, with their sources in the ArduPilot tree:

- **Groups and their messages**: ``libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp``
  (``STREAM_*_msgs``, ``all_stream_entries``; older: ``GCS_MAVLINK_Sub::data_stream_send`` in
  ``ArduSub/GCS_Mavlink.cpp``). Of the messages this SITL can send: RAW_SENS has SCALED_PRESSURE2,
  EXT_STAT SYS_STATUS, RC_CHAN SERVO_OUTPUT_RAW, POSITION GLOBAL_POSITION_INT and
  LOCAL_POSITION_NED, EXTRA1 ATTITUDE, EXTRA3 SYSTEM_TIME; EXTRA2 (VFR_HUD) and PARAMS
  (PARAM_VALUE) have none here. ODOMETRY is in none of ArduPilot's lists in the sources we read;
  this SITL puts it with POSITION, as the integrator measured it cut together with
  LOCAL_POSITION_NED (a project choice, not an ArduSub fact).
- **Defaults**: in ArduSub 3.x/4.0 (``GCS_MAVLINK::var_info`` in ``ArduSub/GCS_Mavlink.cpp``)
  every ``SRn_*`` defaults to 0: nothing streams until a client asks. Newer ArduPilot moved the
  table to ``GCS_MAVLink_Parameters.cpp`` with per-vehicle ``AP_MAV_DEFAULT_STREAM_RATE_*``; for
  ArduSub those are RAW_SENS 2, EXT_STAT 2, RC_CHAN 2, POSITION 3, EXTRA1 10, EXTRA2 10, EXTRA3 3,
  PARAMS 0 Hz. The SITL uses the old, all-zero defaults (``ARDUSUB_LEGACY_DEFAULTS``); the
  newer ones are ``ARDUSUB_CURRENT_DEFAULTS``. At boot every message of a group gets the
  group's interval (``initialise_message_intervals_from_streamrates``, once, in
  ``GCS_MAVLINK::update_send``), so a PARAM_SET of ``SRn_*`` acts at the next boot only
  (``@RebootRequired``).
- **REQUEST_DATA_STREAM** (``GCS_MAVLINK::handle_request_data_stream``,
  ``libraries/GCS_MAVLink/GCS_Common.cpp``): ``start_stop`` 0 means rate 0, 1 means
  ``req_message_rate``, anything else is ignored; ``MAV_DATA_STREAM_ALL`` sets every group but
  PARAMS ("internal"); an unknown stream id is ignored. The group's rate is *set* (the SRn_
  parameter changes; saved on vehicles that persist stream rates) and then
  ``initialise_message_intervals_for_stream`` gives **every message of the group** the
  group's interval with ``set_ap_message_interval``, the same call SET_MESSAGE_INTERVAL ends in.
  So the last request wins, per message and per link: a ground station's REQUEST_DATA_STREAM
  replaces what a companion set with SET_MESSAGE_INTERVAL on the same link (behind
  mavlink-router or MAVProxy the companion and the GCS share the vehicle's one link).
- **Interval of a group** (``GCS_MAVLINK::get_interval_for_stream``): 0 Hz stops the messages
  (interval 0 removes them from their bucket in ``set_ap_message_interval``), else
  ``1000 / rate`` whole milliseconds, at most 60000 ms. The rate is an ``int16``
  (``req_message_rate`` is a uint16 stored in an AP_Int16).

Pure functions over a parameter lookup: the values live in the vehicle's parameter table.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

M = mavlink

SR_GROUPS: tuple[str, ...] = ("RAW_SENS", "EXT_STAT", "RC_CHAN", "POSITION", "EXTRA1", "EXTRA2",
                              "EXTRA3", "PARAMS")
"""ArduSub's ``SRn_*`` suffixes (``ArduSub/GCS_Mavlink.cpp`` var_info)."""

INTERNAL_GROUPS = frozenset({"PARAMS"})
"""Groups MAV_DATA_STREAM_ALL leaves alone (``handle_request_data_stream``)."""

DATA_STREAM_GROUP: dict[int, str] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: "RAW_SENS",
    M.MAV_DATA_STREAM_EXTENDED_STATUS: "EXT_STAT",
    M.MAV_DATA_STREAM_RC_CHANNELS: "RC_CHAN",
    M.MAV_DATA_STREAM_POSITION: "POSITION",
    M.MAV_DATA_STREAM_EXTRA1: "EXTRA1",
    M.MAV_DATA_STREAM_EXTRA2: "EXTRA2",
    M.MAV_DATA_STREAM_EXTRA3: "EXTRA3",
}
"""REQUEST_DATA_STREAM ``req_stream_id`` -> group (MAV_DATA_STREAM_RAW_CONTROLLER has no messages
in ArduSub and no SRn_ parameter in the ArduSub table: ignored)."""

GROUP_MESSAGES: dict[str, tuple[int, ...]] = {
    "RAW_SENS": (M.MAVLINK_MSG_ID_SCALED_PRESSURE, M.MAVLINK_MSG_ID_SCALED_PRESSURE2),
    "EXT_STAT": (M.MAVLINK_MSG_ID_SYS_STATUS,),
    "RC_CHAN": (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_RC_CHANNELS),
    "POSITION": (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                 M.MAVLINK_MSG_ID_ODOMETRY),
    "EXTRA1": (M.MAVLINK_MSG_ID_ATTITUDE,),
    "EXTRA2": (M.MAVLINK_MSG_ID_VFR_HUD,),
    "EXTRA3": (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_BATTERY_STATUS,
               M.MAVLINK_MSG_ID_EKF_STATUS_REPORT),
    "PARAMS": (),
}
"""The messages of each group that this SITL can send (see the module doc)."""

DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    stream_id: GROUP_MESSAGES[group] for stream_id, group in DATA_STREAM_GROUP.items()}
"""``req_stream_id`` -> its messages (the view the vehicle's older code used)."""

ARDUSUB_LEGACY_DEFAULTS: dict[str, float] = dict.fromkeys(SR_GROUPS, 0.0)
"""ArduSub 3.x/4.0 defaults (``ArduSub/GCS_Mavlink.cpp``): every SRn_* is 0 Hz."""

ARDUSUB_CURRENT_DEFAULTS: dict[str, float] = {
    "RAW_SENS": 2.0, "EXT_STAT": 2.0, "RC_CHAN": 2.0, "POSITION": 3.0, "EXTRA1": 10.0,
    "EXTRA2": 10.0, "EXTRA3": 3.0, "PARAMS": 0.0}
"""Newer ArduPilot's ArduSub defaults (``AP_MAV_DEFAULT_STREAM_RATE_*``,
``libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp``), Hz."""

INT16_MIN, INT16_MAX = -32768, 32767
MAX_INTERVAL_MS = 60000


def param_name(link: int, group: str) -> str:
    """The parameter of ``group`` on link ``link``: ``SR0_EXTRA1`` (ArduPilot's naming)."""
    return f"SR{link}_{group}"


def group_interval(rate_hz: float) -> float | None:
    """The interval (s) ArduPilot gives every message of a group at ``rate_hz`` (its int16
    SRn_ value), or None when the rate is 0 (the messages stop). ``get_interval_for_stream``:
    ``1000 / rate`` in whole ms (C integer division), at most 60 s; a negative int16 rate
    becomes a huge unsigned interval, capped to 60 s."""
    rate = int(rate_hz)
    if rate == 0:
        return None
    if rate < 0:
        return MAX_INTERVAL_MS / 1000.0
    return min(1000 // rate, MAX_INTERVAL_MS) / 1000.0


@dataclass(frozen=True)
class StreamRequest:
    """What one REQUEST_DATA_STREAM changes on a link: the new ``SRn_*`` values (name -> Hz) and
    the new interval of every message of the groups concerned (msg id -> s, None = stopped)."""

    params: dict[str, float]
    intervals: dict[int, float | None]


def request_data_stream(link: int, req_stream_id: int, req_message_rate: int,
                        start_stop: int) -> StreamRequest | None:
    """ArduPilot's ``handle_request_data_stream`` on link ``link``: None when the request is
    ignored (``start_stop`` not 0/1, unknown stream id), else what it sets (see the module doc).
    ``req_message_rate`` is in Hz (the uint16 field, stored as an int16)."""
    if start_stop == 0:
        freq = 0
    elif start_stop == 1:
        freq = int(req_message_rate) & 0xFFFF
        if freq > INT16_MAX:
            freq -= 0x10000
    else:
        return None
    if req_stream_id == M.MAV_DATA_STREAM_ALL:
        groups = [g for g in SR_GROUPS if g not in INTERNAL_GROUPS]
    elif req_stream_id in DATA_STREAM_GROUP:
        groups = [DATA_STREAM_GROUP[req_stream_id]]
    else:
        return None
    interval = group_interval(freq)
    return StreamRequest(
        params={param_name(link, g): float(freq) for g in groups},
        intervals={msg_id: interval for g in groups for msg_id in GROUP_MESSAGES[g]})


def boot_intervals(link: int, value: Callable[[str], float]) -> dict[int, float | None]:
    """The message intervals at boot from the link's ``SRn_*`` (``value(name)`` in Hz): ArduPilot's
    ``initialise_message_intervals_from_streamrates``. msg id -> s, None = not streamed."""
    return {msg_id: group_interval(value(param_name(link, g)))
            for g in SR_GROUPS for msg_id in GROUP_MESSAGES[g]}


def defaults(link: int, table: Mapping[str, float] | None = None) -> dict[str, float]:
    """The ``SRn_*`` parameter defaults of link ``link`` (name -> Hz), ArduSub's legacy zeros
    unless ``table`` (group -> Hz) is given."""
    src = ARDUSUB_LEGACY_DEFAULTS if table is None else table
    return {param_name(link, g): float(src.get(g, 0.0)) for g in SR_GROUPS}


__all__ = ["ARDUSUB_CURRENT_DEFAULTS", "ARDUSUB_LEGACY_DEFAULTS", "DATA_STREAM_GROUP",
           "DATA_STREAM_GROUPS", "GROUP_MESSAGES", "SR_GROUPS", "StreamRequest", "boot_intervals",
           "defaults", "group_interval", "param_name", "request_data_stream"]
