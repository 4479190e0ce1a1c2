"""The SITL vehicle's mission protocol: mission, fence and rally stores, answered ArduPilot style.

The vehicle stores what is uploaded and hands it back; it does not fly it (AUTO is not simulated).
The state machine follows ArduPilot's ``MissionItemProtocol`` (libraries/GCS_MAVLink/
MissionItemProtocol.cpp, MissionItemProtocol_Waypoints.cpp, _Fence.cpp, _Rally.cpp) and the
dispatch in ``GCS_MAVLINK::handle_mission_*`` (libraries/GCS_MAVLink/GCS_Common.cpp). Traps kept:

- **Item 0 of the mission is home.** ``MISSION_REQUEST_LIST`` (type 0) answers ``MISSION_COUNT``
  with home counted: 1 on a fresh vehicle whose home is set. Item 0 is always reported as home
  (``AP_Mission::read_cmd_from_storage``), whatever was uploaded there. ``MISSION_CLEAR_ALL``
  leaves 0 items (``AP_Mission::clear``) until home is set again (at arming).
- **A mission upload writes in place.** ``MISSION_COUNT`` truncates the stored mission at once
  and each accepted item replaces or appends (``MissionItemProtocol_Waypoints``), so a failed
  upload leaves a mixed mission. Rally points are written in place as well; fence items are
  buffered and replace the fence only when the upload completes.
- **Upload timing.** The vehicle requests each item with ``MISSION_REQUEST_INT`` and asks again
  after 1 s without an answer; 8 s without an item ends the upload with ``MISSION_ACK
  OPERATION_CANCELLED`` (``MissionItemProtocol::update``, ``upload_timeout_ms``).
- **One transfer at a time.** While an upload runs, list and item requests (from anyone) and a
  ``MISSION_COUNT`` from another sender get ``MISSION_ACK DENIED``; an item out of order gets
  ``INVALID_SEQUENCE`` (the upload goes on); an item from another sender gets ``DENIED``.
- Every ack and count is addressed to the sender (sysid, compid). An unknown mission type gets
  ``MISSION_ACK UNSUPPORTED``. ``MISSION_ACK`` from a client is ignored.
- Fence items must be ``MAV_CMD_NAV_FENCE_*`` and rally items ``MAV_CMD_NAV_RALLY_POINT``;
  anything else ends that upload with ``MAV_MISSION_UNSUPPORTED``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

M = mavlink
REQUEST_RETRY_S = 1.0       # MissionItemProtocol::update: 1000 ms + stream slowdown
UPLOAD_TIMEOUT_S = 8.0      # MissionItemProtocol upload_timeout_ms
MAX_ITEMS = {M.MAV_MISSION_TYPE_MISSION: 724, M.MAV_MISSION_TYPE_FENCE: 84, M.MAV_MISSION_TYPE_RALLY: 100}
"""Storage-bound limits of a typical 16 kB-storage board (order of magnitude, not exact)."""

FENCE_COMMANDS = frozenset({
    M.MAV_CMD_NAV_FENCE_RETURN_POINT, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
RALLY_COMMANDS = frozenset({M.MAV_CMD_NAV_RALLY_POINT})

ITEM_FIELDS = ("frame", "command", "current", "autocontinue", "param1", "param2", "param3",
               "param4", "x", "y", "z")


@dataclass(frozen=True)
class Item:
    """One stored item, as MISSION_ITEM_INT carries it (x, y in degE7 for global frames)."""

    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


@dataclass
class _Upload:
    sysid: int
    compid: int
    count: int
    next_seq: int = 0
    last_receive_t: float = 0.0
    last_request_t: float = 0.0
    buffer: list[Item] = field(default_factory=list)


Sender = Callable[[mavlink.MAVLink_message], None]
HomeSource = Callable[[], "Item | None"]


class MissionServer:
    """The three stores (mission, fence, rally) and their transfer state machines."""

    def __init__(self, mav: mavlink.MAVLink, home: HomeSource,
                 statustext: Callable[[int, str], None]) -> None:
        self._mav = mav
        self._home = home
        self._text = statustext
        self.items: dict[int, list[Item]] = {t: [] for t in MAX_ITEMS}
        self._uploads: dict[int, _Upload] = {}
        self.home_set()

    # -------------------------------------------------------------- stores
    def home_set(self) -> None:
        """Home was (re)written: the mission has at least item 0 (AP_Mission::write_home_to_storage)."""
        home = self._home()
        wp = self.items[M.MAV_MISSION_TYPE_MISSION]
        if home is not None and not wp:
            wp.append(home)

    def count(self, mission_type: int) -> int:
        return len(self.items.get(mission_type, []))

    def _item(self, mission_type: int, seq: int) -> Item | None:
        items = self.items[mission_type]
        if mission_type == M.MAV_MISSION_TYPE_MISSION and seq == 0:
            return self._home() or (items[0] if items else None)
        return items[seq] if 0 <= seq < len(items) else None

    # ------------------------------------------------------------ messages
    def _ack(self, sysid: int, compid: int, result: int, mission_type: int) -> None:
        self._mav.send(self._mav.mission_ack_encode(sysid, compid, result, mission_type))

    def _known(self, msg: mavlink.MAVLink_message) -> bool:
        mission_type = int(getattr(msg, "mission_type", 0))
        if mission_type in MAX_ITEMS:
            return True
        self._ack(msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_UNSUPPORTED, mission_type)
        return False

    def handle(self, msg: mavlink.MAVLink_message, t: float) -> None:
        """Handle one mission message addressed to this vehicle, at simulated time ``t``."""
        kind = msg.get_type()
        if kind == "MISSION_ACK" or not self._known(msg):
            return
        mission_type = int(msg.mission_type)
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        upload = self._uploads.get(mission_type)
        if kind == "MISSION_REQUEST_LIST":
            if upload is not None:
                self._ack(src, comp, M.MAV_MISSION_DENIED, mission_type)
                return
            self._mav.send(self._mav.mission_count_encode(src, comp, self.count(mission_type), mission_type))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if upload is not None:
                self._ack(src, comp, M.MAV_MISSION_DENIED, mission_type)
                return
            item = self._item(mission_type, int(msg.seq))
            if item is None:
                self._ack(src, comp, M.MAV_MISSION_INVALID_SEQUENCE, mission_type)
                return
            self._send_item(src, comp, int(msg.seq), item, mission_type, as_int=kind == "MISSION_REQUEST_INT")
        elif kind == "MISSION_COUNT":
            self._on_count(msg, mission_type, t)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(msg, mission_type, t)
        elif kind == "MISSION_CLEAR_ALL":
            if upload is not None:
                self._ack(src, comp, M.MAV_MISSION_ERROR, mission_type)
                return
            self.items[mission_type] = []
            self._ack(src, comp, M.MAV_MISSION_ACCEPTED, mission_type)

    def _send_item(self, sysid: int, compid: int, seq: int, item: Item, mission_type: int,
                   as_int: bool) -> None:
        cur = 0
        if as_int:
            self._mav.send(self._mav.mission_item_int_encode(
                sysid, compid, seq, item.frame, item.command, cur, item.autocontinue, item.param1,
                item.param2, item.param3, item.param4, item.x, item.y, item.z, mission_type))
            return
        self._mav.send(self._mav.mission_item_encode(
            sysid, compid, seq, item.frame, item.command, cur, item.autocontinue, item.param1, item.param2,
            item.param3, item.param4, item.x * 1e-7, item.y * 1e-7, item.z, mission_type))

    def _on_count(self, msg: mavlink.MAVLink_message, mission_type: int, t: float) -> None:
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        upload = self._uploads.get(mission_type)
        if upload is not None and (upload.sysid, upload.compid) != (src, comp):
            self._ack(src, comp, M.MAV_MISSION_DENIED, mission_type)
            return
        count = int(msg.count)
        if count > MAX_ITEMS[mission_type]:
            self._ack(src, comp, M.MAV_MISSION_NO_SPACE, mission_type)
            self._text(M.MAV_SEVERITY_WARNING, f"Only {MAX_ITEMS[mission_type]} items are supported")
            return
        if mission_type != M.MAV_MISSION_TYPE_FENCE:     # written in place: truncate now
            del self.items[mission_type][count:]
        if count == 0:
            self._uploads.pop(mission_type, None)
            self._complete(src, comp, mission_type, [])
            return
        self._uploads[mission_type] = _Upload(src, comp, count, 0, t, t)
        self._request(mission_type, t)

    def _request(self, mission_type: int, t: float) -> None:
        up = self._uploads[mission_type]
        up.last_request_t = t
        self._mav.send(self._mav.mission_request_int_encode(up.sysid, up.compid, up.next_seq, mission_type))

    def _on_item(self, msg: mavlink.MAVLink_message, mission_type: int, t: float) -> None:
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        up = self._uploads.get(mission_type)
        if up is None:
            self._ack(src, comp, M.MAV_MISSION_ERROR, mission_type)   # no upload in progress
            return
        if int(msg.seq) != up.next_seq:
            self._ack(src, comp, M.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        if (src, comp) != (up.sysid, up.compid):
            self._ack(src, comp, M.MAV_MISSION_DENIED, mission_type)
            return
        item = _item_of(msg)
        allowed = {M.MAV_MISSION_TYPE_FENCE: FENCE_COMMANDS, M.MAV_MISSION_TYPE_RALLY: RALLY_COMMANDS}
        if mission_type in allowed and item.command not in allowed[mission_type]:
            self._ack(src, comp, M.MAV_MISSION_UNSUPPORTED, mission_type)
            self._uploads.pop(mission_type, None)
            return
        if mission_type == M.MAV_MISSION_TYPE_FENCE:
            up.buffer.append(item)
        else:
            items = self.items[mission_type]
            if up.next_seq < len(items):
                items[up.next_seq] = item
            else:
                items.append(item)
        up.last_receive_t = t
        up.next_seq += 1
        if up.next_seq >= up.count:
            self._uploads.pop(mission_type, None)
            self._complete(src, comp, mission_type, up.buffer)
            return
        self._request(mission_type, t)

    def _complete(self, sysid: int, compid: int, mission_type: int, buffer: list[Item]) -> None:
        if mission_type == M.MAV_MISSION_TYPE_FENCE:
            self.items[mission_type] = list(buffer)
        self._ack(sysid, compid, M.MAV_MISSION_ACCEPTED, mission_type)
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            self._text(M.MAV_SEVERITY_INFO, "Flight plan received")

    def update(self, t: float) -> None:
        """Re-request a missing item after 1 s; cancel an upload idle for 8 s."""
        for mission_type, up in list(self._uploads.items()):
            if t - up.last_receive_t > UPLOAD_TIMEOUT_S:
                del self._uploads[mission_type]
                self._ack(up.sysid, up.compid, M.MAV_MISSION_OPERATION_CANCELLED, mission_type)
            elif t - up.last_request_t > REQUEST_RETRY_S:
                self._request(mission_type, t)

    @property
    def receiving(self) -> bool:
        return bool(self._uploads)


def _item_of(msg: mavlink.MAVLink_message) -> Item:
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":     # float lat/lon: ArduPilot converts to degE7
        x, y = round(float(x) * 1e7), round(float(y) * 1e7)
    return Item(int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue), float(msg.param1),
                float(msg.param2), float(msg.param3), float(msg.param4), int(x), int(y), float(msg.z))


def home_item(lat_deg: float, lon_deg: float, alt_msl_m: float) -> Item:
    """Mission item 0 as ArduPilot reports home: NAV_WAYPOINT, frame GLOBAL (altitude MSL)."""
    return Item(M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                round(lat_deg * 1e7), round(lon_deg * 1e7), float(alt_msl_m))


MISSION_MESSAGES = ("MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_COUNT",
                    "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL", "MISSION_ACK")

__all__ = ["MISSION_MESSAGES", "Item", "MissionServer", "home_item"]
