"""The typed channels of the MCAP recording and the Foxglove live view.

One control cycle, one status or event, or one raw MAVLink packet becomes a few channel messages,
each a JSON object valid against its channel's JSON Schema (``CHANNELS``). The same messages go
to ``flight.mcap`` (:mod:`autopilot.telemetry.mcap_log`) and to the Foxglove WebSocket server
(:mod:`autopilot.telemetry.foxglove`), so a recording and the live view show the same thing.

Frames. The core works in NED (x north, y east, z down; psi about z down, clockwise seen from
above) with body FRD velocities. Foxglove's 3-D panel draws a right-handed z-up world, so the
channels use three frames:

- ``world``: z up, the display frame (x east, y north: ENU);
- ``ned``: the core's frame, a child of ``world`` by the fixed rotation of pi about
  (1, 1, 0)/sqrt(2) (quaternion ``NED_IN_WORLD``), which swaps x and y and flips z;
- ``base_link``: the vehicle's body FRD frame, a child of ``ned`` at (x, y, 0) rotated by psi
  about the NED z axis (the model is the horizontal plane: depth is drawn as 0).

Every pose (``foxglove.PoseInFrame``, ``foxglove.PosesInFrame``) is in ``ned``, and ``/tf``
(``foxglove.FrameTransform``) carries ``world -> ned`` (once a second) and ``ned -> base_link``
(every cycle), so the 3-D panel with display frame ``world`` draws the vehicle, its trail and the
reference path the right way up.

Timestamps. Every message's ``timestamp`` ({sec, nsec}) is on the vehicle's clock: the cycle's
``t`` (s since the vehicle booted, :mod:`autopilot.service.vehicle_clock`) for everything derived
from a cycle, the status' or event's ``t`` for those. Raw MAVLink carries both the vehicle-clock
estimate and the local wall time its bytes crossed the link (``local_time``).
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autopilot.telemetry.schema import (
    EventSample,
    StateSample,
    StatusSample,
    encode_event,
    encode_status,
)

JSON_SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"

WORLD_FRAME = "world"
NED_FRAME = "ned"
BODY_FRAME = "base_link"
_S2 = math.sqrt(0.5)
NED_IN_WORLD = (_S2, _S2, 0.0, 0.0)
"""Quaternion (x, y, z, w) of the NED frame in the z-up ``world`` (ENU) frame."""

PATH_DECIMATION = 10
"""One trail pose every this many cycles (10: every 0.1 s at 100 Hz)."""
PATH_MAX_POSES = 3000
"""The trails keep at most this many poses (the oldest are dropped)."""
PATH_PERIOD_S = 0.5
"""The trails are published every this many seconds (vehicle clock)."""
STATIC_TF_PERIOD_S = 1.0
"""``world -> ned`` is repeated this often (vehicle clock), so a player seeking anywhere has it."""


# ------------------------------------------------------------------------------- JSON schemas
def _num() -> dict[str, Any]:
    # Non-finite numbers are written as null (as in the Zenoh records).
    return {"type": ["number", "null"]}


def _obj(props: Mapping[str, Any], required: Sequence[str] | None = None,
         title: str | None = None, description: str | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": dict(props),
                           "required": list(props) if required is None else list(required)}
    if title:
        out["title"] = title
    if description:
        out["description"] = description
    return out


_TIME = _obj({"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0,
                                                                 "maximum": 999_999_999}},
             description="vehicle-clock time")
_VEC3 = _obj({"x": _num(), "y": _num(), "z": _num()})
_QUAT = _obj({"x": _num(), "y": _num(), "z": _num(), "w": _num()})
_POSE = _obj({"position": _VEC3, "orientation": _QUAT})
_ARRAY = {"type": "array", "items": _num()}


def _vec3_named(names: Sequence[str], doc: str) -> dict[str, Any]:
    return _obj({n: _num() for n in names}, description=doc)


def _custom(title: str, description: str, props: Mapping[str, Any]) -> dict[str, Any]:
    return _obj({"timestamp": _TIME, "t": _num(), **props}, title=title, description=description)


_STATE_VECTOR = {"type": "array", "items": _num(), "minItems": 3, "maxItems": 3}

SCHEMAS: dict[str, dict[str, Any]] = {
    # Foxglove's well-known schemas (https://docs.foxglove.dev/docs/visualization/message-schemas),
    # JSON form: the 3-D panel recognises them by name.
    "foxglove.FrameTransform": _obj(
        {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
         "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT},
        title="foxglove.FrameTransform"),
    "foxglove.PoseInFrame": _obj({"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
                                 title="foxglove.PoseInFrame"),
    "foxglove.PosesInFrame": _obj({"timestamp": _TIME, "frame_id": {"type": "string"},
                                   "poses": {"type": "array", "items": _POSE}},
                                  title="foxglove.PosesInFrame"),
    "uuv.Estimate": _custom("uuv.Estimate", "the estimate: NED pose (m, m, rad), body FRD velocity "
                            "(m/s, m/s, rad/s)", {n: _num() for n in ("x", "y", "psi", "u", "v", "r")}),
    "uuv.Reference": _custom("uuv.Reference", "the reference pose (NED m, m, rad) and its rate",
                             {n: _num() for n in ("x", "y", "psi", "x_dot", "y_dot", "psi_dot")}),
    "uuv.Error": _custom("uuv.Error", "eta_ref - eta (NED m, m; rad, wrapped) and the distance (m)",
                         {n: _num() for n in ("e_x", "e_y", "e_psi", "distance")}),
    "uuv.Velocity": _custom("uuv.Velocity", "V_c of the kinematic law, body FRD (m/s, m/s, rad/s)",
                            {n: _num() for n in ("u", "v", "r")}),
    "uuv.Wrench": _custom("uuv.Wrench", "tau sent (body FRD N, N, N m) and the wrench ArduSub will "
                          "produce from the message (achieved)",
                          {"X": _num(), "Y": _num(), "N": _num(),
                           "achieved": _vec3_named(("X", "Y", "N"), "N, N, N m")}),
    "uuv.Thrusts": _custom("uuv.Thrusts", "allocated thrust per thruster (N)", {"thrust": _ARRAY}),
    "uuv.Setpoint": _custom("uuv.Setpoint", "the values sent: MANUAL_CONTROL sticks in [-1, 1] or "
                            "PWM (us), per channel", {"message": {"type": "string"},
                                                     "values": _ARRAY, "scaled": {"type": "boolean"}}),
    "uuv.Mode": _custom("uuv.Mode", "the core's mode each cycle and the watchdog's causes",
                        {"mode": {"type": "string"}, "engaged": {"type": "boolean"},
                         "failsafe": {"type": "boolean"},
                         "causes": {"type": "array", "items": {"type": "string"}}}),
    "uuv.State": _obj({"timestamp": _TIME, "schema": {"const": 1}, "kind": {"const": "state"},
                       "t": _num(), "seq": {"type": "integer"},
                       **{n: _STATE_VECTOR for n in ("eta", "nu", "eta_ref", "eta_ref_dot", "error",
                                                      "v_c", "tau")},
                       "thrust": _ARRAY, "output": _ARRAY,
                       "internals": {"type": "object", "additionalProperties": _STATE_VECTOR}},
                      title="uuv.State",
                      description="the Zenoh state record (docs/telemetry.md) with a timestamp"),
    "uuv.Status": _obj({"timestamp": _TIME, "schema": {"const": 1}, "kind": {"const": "status"},
                        "t": _num(), "seq": {"type": "integer"}, "mode": {"type": "string"},
                        "vehicle_mode": {"type": "string"}, "armed": {"type": "boolean"},
                        "failsafe": {"type": "array", "items": {"type": "string"}},
                        "counters": {"type": "object", "additionalProperties": {"type": "integer"}},
                        "loop": {"type": "object", "additionalProperties": _num()},
                        "hold": {"type": "string"}},
                       required=("timestamp", "t", "seq", "mode", "failsafe"), title="uuv.Status",
                       description="the 1 Hz status record (docs/telemetry.md)"),
    "uuv.Event": _obj({"timestamp": _TIME, "schema": {"const": 1}, "kind": {"const": "event"},
                       "t": _num(), "seq": {"type": "integer"}, "event": {"type": "string"},
                       "cause": {"type": "string"}, "detail": {"type": "string"}},
                      title="uuv.Event", description="an event record (docs/telemetry.md)"),
    "uuv.MavlinkPacket": _obj(
        {"timestamp": _TIME, "local_time": {"type": "number", "description": "Unix time, s"},
         "direction": {"enum": ["in", "out"]}, "msgid": {"type": "integer"},
         "name": {"type": "string"}, "sysid": {"type": "integer"}, "compid": {"type": "integer"},
         "seq": {"type": "integer"}, "raw": {"type": "string", "contentEncoding": "base64"},
         "fields": {"type": "object"}},
        required=("timestamp", "local_time", "direction", "msgid", "name", "sysid", "compid", "raw"),
        title="uuv.MavlinkPacket", description="one raw MAVLink packet (base64) and its decoded fields"),
}


@dataclass(frozen=True)
class Channel:
    """One channel: topic, schema name (a key of ``SCHEMAS``) and what it carries."""

    topic: str
    schema: str
    doc: str

    def schema_bytes(self) -> bytes:
        return json.dumps(SCHEMAS[self.schema], separators=(",", ":")).encode()


CHANNELS: tuple[Channel, ...] = (
    Channel("/tf", "foxglove.FrameTransform", "world -> ned (1 Hz), ned -> base_link (each cycle)"),
    Channel("/vehicle/pose", "foxglove.PoseInFrame", "the estimated pose, frame ned, each cycle"),
    Channel("/reference/pose", "foxglove.PoseInFrame", "the reference pose, frame ned, each cycle"),
    Channel("/vehicle/path", "foxglove.PosesInFrame", "the estimated trail, 2 Hz"),
    Channel("/reference/path", "foxglove.PosesInFrame", "the reference path so far, 2 Hz"),
    Channel("/estimate", "uuv.Estimate", "eta (NED) and nu (body FRD), each cycle"),
    Channel("/reference", "uuv.Reference", "eta_ref and its rate (NED), each cycle"),
    Channel("/error", "uuv.Error", "the tracking error, each cycle"),
    Channel("/command/velocity", "uuv.Velocity", "V_c (body FRD), each cycle"),
    Channel("/command/tau", "uuv.Wrench", "tau sent and achieved (body FRD), each cycle"),
    Channel("/thrusters", "uuv.Thrusts", "thrust per thruster, each cycle"),
    Channel("/setpoint", "uuv.Setpoint", "the output values sent, each cycle"),
    Channel("/mode", "uuv.Mode", "mode, engaged, failsafe and causes, each cycle"),
    Channel("/state", "uuv.State", "the full state record, each cycle"),
    Channel("/status", "uuv.Status", "the service's status, 1 Hz"),
    Channel("/events", "uuv.Event", "events: failsafe, mode, commands"),
    Channel("/mavlink/in", "uuv.MavlinkPacket", "every accepted packet from the vehicle"),
    Channel("/mavlink/out", "uuv.MavlinkPacket", "every packet sent to the vehicle"),
)
CHANNEL_BY_TOPIC: dict[str, Channel] = {c.topic: c for c in CHANNELS}
PER_CYCLE_TOPICS = ("/vehicle/pose", "/reference/pose", "/estimate", "/reference", "/error",
                    "/command/velocity", "/command/tau", "/thrusters", "/setpoint", "/mode", "/state")
"""The topics with exactly one message per control cycle (``/tf`` has one more each second)."""


# ------------------------------------------------------------------------------- messages
@dataclass(frozen=True)
class ChannelMessage:
    """One encoded message: topic, vehicle-clock time (ns) and the JSON bytes."""

    topic: str
    time_ns: int
    data: bytes


@dataclass(frozen=True)
class CycleRecord:
    """What one control cycle hands to the channels: the state sample (vehicle time ``t``, s), the
    achieved wrench (body FRD N, N, N m), the output message's name, the core's mode and causes."""

    state: StateSample
    achieved_tau: np.ndarray
    message: str = ""
    scaled: bool = False
    mode: str = ""
    engaged: bool = False
    failsafe: bool = False
    causes: tuple[str, ...] = ()


def time_ns(t: float) -> int:
    """Seconds (vehicle clock) to integer nanoseconds, >= 0 (NaN -> 0)."""
    return max(0, round(t * 1e9)) if math.isfinite(t) else 0


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _f(v: Any) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _fl(arr: Any) -> list[float | None]:
    return [v if math.isfinite(v) else None for v in np.asarray(arr, dtype=float).reshape(-1).tolist()]


def _dumps(obj: Mapping[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def yaw_quaternion(psi: float) -> dict[str, float | None]:
    """The rotation by ``psi`` (rad) about the NED z axis, as Foxglove's {x, y, z, w}."""
    return {"x": 0.0, "y": 0.0, "z": _f(math.sin(psi / 2.0)), "w": _f(math.cos(psi / 2.0))}


def ned_pose(eta: Sequence[float] | np.ndarray) -> dict[str, Any]:
    """A ``foxglove.Pose`` in the ``ned`` frame from [x m, y m, psi rad] (depth 0)."""
    x, y, psi = (float(v) for v in eta[:3])
    return {"position": {"x": _f(x), "y": _f(y), "z": 0.0},
            "orientation": yaw_quaternion(psi if math.isfinite(psi) else 0.0)}


def static_transform(ns: int) -> ChannelMessage:
    """``/tf``: world (z up, ENU) -> ned."""
    qx, qy, qz, qw = NED_IN_WORLD
    return ChannelMessage("/tf", ns, _dumps({
        "timestamp": _stamp(ns), "parent_frame_id": WORLD_FRAME, "child_frame_id": NED_FRAME,
        "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
        "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}}))


def cycle_messages(rec: CycleRecord) -> list[ChannelMessage]:
    """The per-cycle messages of one control cycle (one on each of ``PER_CYCLE_TOPICS`` and the
    ``ned -> base_link`` transform)."""
    s = rec.state
    ns = time_ns(s.t)
    head = b'{"timestamp":' + _dumps(_stamp(ns)) + b',"t":' + _dumps_value(_f(s.t)) + b","
    eta, nu, ref, ref_dot, err, v_c, tau = (_fl(v) for v in (s.eta, s.nu, s.eta_ref, s.eta_ref_dot,
                                                             s.error, s.v_c, s.tau))
    pose = ned_pose(np.asarray(s.eta, dtype=float))
    ref_pose = _dumps(ned_pose(np.asarray(s.eta_ref, dtype=float)))
    stamp = _dumps(_stamp(ns))
    e_x, e_y = (v if v is not None else math.nan for v in err[:2])
    dist = _f(math.hypot(e_x, e_y))

    def msg(topic: str, body: Mapping[str, Any]) -> ChannelMessage:
        return ChannelMessage(topic, ns, head + _dumps(body)[1:])

    def frame(topic: str, pose_json: bytes) -> ChannelMessage:
        return ChannelMessage(topic, ns, b'{"timestamp":' + stamp + b',"frame_id":"' + NED_FRAME.encode()
                              + b'","pose":' + pose_json + b"}")

    return [
        ChannelMessage("/tf", ns, _dumps({
            "timestamp": _stamp(ns), "parent_frame_id": NED_FRAME, "child_frame_id": BODY_FRAME,
            "translation": pose["position"], "rotation": pose["orientation"]})),
        frame("/vehicle/pose", _dumps(pose)),
        frame("/reference/pose", ref_pose),
        msg("/estimate", dict(zip(("x", "y", "psi", "u", "v", "r"), eta + nu, strict=True))),
        msg("/reference", dict(zip(("x", "y", "psi", "x_dot", "y_dot", "psi_dot"), ref + ref_dot,
                                   strict=True))),
        msg("/error", {"e_x": err[0], "e_y": err[1], "e_psi": err[2], "distance": dist}),
        msg("/command/velocity", {"u": v_c[0], "v": v_c[1], "r": v_c[2]}),
        msg("/command/tau", {"X": tau[0], "Y": tau[1], "N": tau[2],
                             "achieved": dict(zip(("X", "Y", "N"), _fl(rec.achieved_tau), strict=True))}),
        msg("/thrusters", {"thrust": _fl(s.thrust)}),
        msg("/setpoint", {"message": rec.message, "values": _fl(s.output), "scaled": bool(rec.scaled)}),
        msg("/mode", {"mode": rec.mode, "engaged": bool(rec.engaged), "failsafe": bool(rec.failsafe),
                      "causes": list(rec.causes)}),
        ChannelMessage("/state", ns, _with_timestamp(s.json_bytes, _stamp(ns))),
    ]


def _dumps_value(v: Any) -> bytes:
    return json.dumps(v, allow_nan=False).encode()


def _with_timestamp(record: bytes, ts: Mapping[str, int]) -> bytes:
    # The schema's compact JSON object with a leading "timestamp" member.
    return b'{"timestamp":' + _dumps(ts) + b"," + record[1:]


def status_message(s: StatusSample) -> ChannelMessage:
    ns = time_ns(s.t)
    return ChannelMessage("/status", ns, _with_timestamp(encode_status(s), _stamp(ns)))


def event_message(e: EventSample) -> ChannelMessage:
    ns = time_ns(e.t)
    return ChannelMessage("/events", ns, _with_timestamp(encode_event(e), _stamp(ns)))


@dataclass
class PathTrails:
    """The vehicle's and the reference's trails (``foxglove.PosesInFrame`` in ``ned``), one pose
    every ``decimation`` cycles, at most ``max_poses``, published every ``period_s`` (vehicle s)."""

    decimation: int = PATH_DECIMATION
    max_poses: int = PATH_MAX_POSES
    period_s: float = PATH_PERIOD_S
    vehicle: list[dict[str, Any]] = field(default_factory=list)
    reference: list[dict[str, Any]] = field(default_factory=list)
    _count: int = 0
    _last_publish: float = -math.inf
    _last_static: float = -math.inf

    def update(self, t: float, eta: np.ndarray, eta_ref: np.ndarray) -> list[ChannelMessage]:
        """Add one cycle (vehicle time t, s); the trail messages and the static transform when due."""
        out: list[ChannelMessage] = []
        ns = time_ns(t)
        if not t - self._last_static < STATIC_TF_PERIOD_S:
            self._last_static = t
            out.append(static_transform(ns))
        if self._count % self.decimation == 0 and np.all(np.isfinite(eta[:2])):
            for trail, pose in ((self.vehicle, eta), (self.reference, eta_ref)):
                trail.append(ned_pose(pose))
                if len(trail) > self.max_poses:
                    del trail[: len(trail) - self.max_poses]
        self._count += 1
        if not t - self._last_publish < self.period_s and self.vehicle:
            self._last_publish = t
            ts = _stamp(ns)
            out.append(ChannelMessage("/vehicle/path", ns, _dumps(
                {"timestamp": ts, "frame_id": NED_FRAME, "poses": self.vehicle})))
            out.append(ChannelMessage("/reference/path", ns, _dumps(
                {"timestamp": ts, "frame_id": NED_FRAME, "poses": self.reference})))
        return out


# ------------------------------------------------------------------------------- raw MAVLink
def _mavlink_decoder() -> Any:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    return mav


class MavlinkPackets:
    """Raw MAVLink bytes -> ``/mavlink/in`` and ``/mavlink/out`` messages (decoded fields too)."""

    def __init__(self) -> None:
        self._mav = _mavlink_decoder()

    def message(self, raw: bytes, inbound: bool, ns: int, local_time: float) -> ChannelMessage:
        """One packet crossing the link at vehicle time ``ns`` (ns) and Unix time ``local_time`` (s)."""
        msgid, sysid, compid, seq, name, fields = -1, 0, 0, 0, "", {}
        if raw[:1] == b"\xfd" and len(raw) >= 10:
            seq, sysid, compid = raw[4], raw[5], raw[6]
            msgid = raw[7] | raw[8] << 8 | raw[9] << 16
        elif raw[:1] == b"\xfe" and len(raw) >= 6:
            seq, sysid, compid, msgid = raw[2], raw[3], raw[4], raw[5]
        try:
            msg = self._mav.decode(bytearray(raw))
            name = msg.get_type()
            fields = {k: _json_field(v) for k, v in msg.to_dict().items() if k != "mavpackettype"}
        except Exception:  # a packet pymavlink cannot decode still goes out raw
            name = "UNKNOWN"
        direction = "in" if inbound else "out"
        return ChannelMessage(f"/mavlink/{direction}", ns, _dumps({
            "timestamp": _stamp(ns), "local_time": local_time, "direction": direction,
            "msgid": msgid, "name": name, "sysid": sysid, "compid": compid, "seq": seq,
            "raw": base64.b64encode(raw).decode(), "fields": fields}))


def _json_field(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (bytes, bytearray)):
        return base64.b64encode(bytes(v)).decode()
    if isinstance(v, (list, tuple)):
        return [_json_field(x) for x in v]
    if isinstance(v, (int, str, bool)) or v is None:
        return v
    return str(v)
