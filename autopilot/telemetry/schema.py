"""The telemetry schema, version 1: key expressions, records, and their JSON and binary encodings.

Key expressions (``<prefix>`` is configurable, default ``uuv/bluerov2``; ``<prefix>/**`` is all):

==========================  =========  ==============  ========================================
key                         rate       congestion      payload
==========================  =========  ==============  ========================================
``<prefix>/state``          every      DROP            :class:`StateSample` (JSON or binary)
                            cycle
``<prefix>/status``         1 Hz       BLOCK           :class:`StatusSample` (JSON)
``<prefix>/events``         on change  BLOCK           :class:`EventSample` (JSON)
``<prefix>/latest/state``   queryable  -               the last state, same encoding as state
``<prefix>/latest/status``  queryable  -               the last status (JSON)
``<prefix>/alive``          token      -               liveliness token of the service
``<prefix>/command/<op>``   operator   BLOCK (sender)  a command *to* the service (JSON, below)
``<prefix>/command``        anyone     BLOCK (sender)  a request: always refused with an event
==========================  =========  ==============  ========================================

``command`` (to the service; put it with congestion control BLOCK so it is never dropped):
``{"schema": 1, "command": NAME}`` with NAME one of :data:`COMMANDS`: ``clear_geofence``
(release a latched geofence failsafe), ``pause`` (neutral thrust and hold until ``resume``),
``resume``, ``arm``, ``disarm``. The service answers each with an ``event`` ``command`` whose
``cause`` is the command and ``detail`` ``accepted`` or ``rejected: <why>``. Only an operator's
own key ``<prefix>/command/<op>`` is obeyed (Zenoh's access control lets only that principal put
there); a command put on ``<prefix>/command`` is answered ``rejected: not an operator ...``.

JSON records (encoding ``application/json``) are objects with ``"schema": 1`` and ``"kind"``
(``"state"``, ``"status"`` or ``"event"``); non-finite numbers are written as ``null``.

``state`` (one per control cycle, all vectors 3 long unless said, frames named):
``t`` vehicle-clock time (s); ``seq`` cycle number (increases by one per cycle);
``eta`` estimated pose NED [x m, y m, psi rad]; ``nu`` estimated body FRD velocity
[u m/s, v m/s, r rad/s]; ``eta_ref``, ``eta_ref_dot`` the reference pose (NED) and its rate;
``error`` tracking error eta_ref - eta (NED, psi wrapped; the paper's [e_x, e_y, e_psi] of
eq. 8/11); ``v_c`` the kinematic law's commanded body FRD velocity V_c [u_c, v_c, r_c] (eq. 8 CB or
eq. 11 BB); ``tau`` the body FRD wrench after the soft start [X N, Y N, N N m] (eq. 12-18);
``thrust`` allocated thrust per thruster (N, length n); ``output`` the values sent on the wire
(MANUAL_CONTROL units or PWM us, length m); ``internals`` controller signals by name, each a
3-vector, e.g. ``L_kin`` (the kinematic shunting outputs L_1..L_3, eq. 6-7 driven by the errors
of eq. 11), ``S`` (the sliding surface S = e_dot + 2 Gamma e + Gamma^2 int e, eq. 12) and
``L_dyn`` (the BSMC shunting output L_4). With a depth channel (``control.depth``, docs/control-law.md
heave channel) two more internals, additive within version 1: ``depth`` = [z m, z_ref m, w m/s]
(depth estimate, its reference and the heave velocity, NED down) and ``heave`` = [w_c m/s, Z N,
achieved Z N] (the heave law's commanded heave velocity, its heave force and the force the
actuators produce, body FRD z positive down).

``status`` (1 Hz): ``t``, ``seq``, ``mode`` (service state, e.g. ``waiting``, ``engaged``,
``failsafe``), ``vehicle_mode`` (ArduSub mode name), ``armed``, ``failsafe`` (list of active
causes, empty when none), ``counters`` (name -> int, e.g. packets, bad_packets, gated,
overruns), ``loop`` (name -> float, e.g. period_s, jitter_p99_s, overrun_ratio).

``event`` (failsafe transitions and other edges): ``t``, ``seq``, ``event`` (e.g.
``failsafe_enter``, ``failsafe_clear``), ``cause``, ``detail``.

Binary state (encoding ``application/octet-stream;uuv.state.v1``), little-endian, for the state
only (status and events are low-rate and always JSON)::

    header   "<4sBBHQd"  magic b"UUVT", schema 1, kind 1 (state), reserved 0, seq uint64, t float64
    vectors  "<21d"      eta, nu, eta_ref, eta_ref_dot, error, v_c, tau (7 x 3 float64)
    thrust   "<B" n, then "<nd"
    output   "<B" m, then "<md"
    internals"<B" k, then k x (name: "<B" length + UTF-8 bytes, value "<3d")

NaN is kept as NaN in binary. :func:`decode_state` accepts either encoding.
"""

from __future__ import annotations

import functools
import json
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autopilot.core.modes import COMMANDS as CORE_COMMANDS

SCHEMA_VERSION = 1
DEFAULT_PREFIX = "uuv/bluerov2"

ENCODINGS = ("json", "binary")
JSON_ENCODING = "application/json"
BINARY_STATE_ENCODING = "application/octet-stream;uuv.state.v1"

KIND_STATE = 1
MAGIC = b"UUVT"
_HEADER = struct.Struct("<4sBBHQd")
_VECTORS = struct.Struct("<21d")
_COUNT = struct.Struct("<B")
_VEC3 = struct.Struct("<3d")

Array = NDArray[np.float64]


class SchemaError(ValueError):
    """A payload is not a valid record of this schema version."""


@dataclass(frozen=True)
class TelemetryKeys:
    """The key expressions under one prefix (see the module table)."""

    prefix: str = DEFAULT_PREFIX

    def __post_init__(self) -> None:
        p = self.prefix
        if not p or p.startswith("/") or p.endswith("/") or any(c in p for c in "*$?#"):
            raise ValueError(f"telemetry prefix {p!r}: expected a plain key like uuv/bluerov2")

    @property
    def state(self) -> str:
        return f"{self.prefix}/state"

    @property
    def status(self) -> str:
        return f"{self.prefix}/status"

    @property
    def events(self) -> str:
        return f"{self.prefix}/events"

    @property
    def latest(self) -> str:
        """The queryable's key expression: answers ``latest/state`` and ``latest/status``."""
        return f"{self.prefix}/latest/*"

    @property
    def latest_state(self) -> str:
        return f"{self.prefix}/latest/state"

    @property
    def latest_status(self) -> str:
        return f"{self.prefix}/latest/status"

    @property
    def alive(self) -> str:
        return f"{self.prefix}/alive"

    @property
    def command(self) -> str:
        """Command *requests* from anyone (see :func:`decode_command`): the service answers each
        with a refusal event. Operators put on :meth:`operator_command` instead."""
        return f"{self.prefix}/command"

    def operator_command(self, operator: str) -> str:
        """Where operator ``operator`` (a usrpwd user or a certificate common name) puts its
        commands: only that principal may put there (``autopilot.telemetry.access``)."""
        return f"{self.prefix}/command/{operator}"

    @property
    def all(self) -> str:
        return f"{self.prefix}/**"


_ZERO3 = np.zeros(3)


def _vec(value: Any, length: int | None = 3) -> Array:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if length is not None and arr.shape != (length,):
        raise SchemaError(f"expected {length} numbers, got {arr.shape[0]}")
    return arr


@dataclass(frozen=True)
class StateSample:
    """One control cycle (see the module docstring for every field's unit and frame)."""

    t: float
    seq: int
    eta: Array
    nu: Array
    eta_ref: Array = field(default_factory=lambda: _ZERO3)
    eta_ref_dot: Array = field(default_factory=lambda: _ZERO3)
    error: Array = field(default_factory=lambda: _ZERO3)
    v_c: Array = field(default_factory=lambda: _ZERO3)
    tau: Array = field(default_factory=lambda: _ZERO3)
    thrust: Array = field(default_factory=lambda: np.zeros(0))
    output: Array = field(default_factory=lambda: np.zeros(0))
    internals: Mapping[str, Array] = field(default_factory=dict)

    @functools.cached_property
    def json_bytes(self) -> bytes:
        """:func:`state_to_json` of this sample, encoded once: the Zenoh publisher and the
        MCAP / Foxglove channels both send it."""
        return state_to_json(self)


@dataclass(frozen=True)
class StatusSample:
    """The service's 1 Hz status."""

    t: float
    seq: int
    mode: str
    vehicle_mode: str = ""
    armed: bool = False
    failsafe: tuple[str, ...] = ()
    counters: Mapping[str, int] = field(default_factory=dict)
    loop: Mapping[str, float] = field(default_factory=dict)
    hold: str = ""
    """Why the pilot holds the autopilot (mode ``held``), else empty."""


@dataclass(frozen=True)
class EventSample:
    """One event, e.g. a failsafe transition."""

    t: float
    seq: int
    event: str
    cause: str = ""
    detail: str = ""


_STATE_VECTORS = ("eta", "nu", "eta_ref", "eta_ref_dot", "error", "v_c", "tau")


def _json_list(arr: Array) -> list[float | None]:
    return [v if math.isfinite(v) else None for v in np.asarray(arr, dtype=float).reshape(-1).tolist()]


def _json_float(v: float) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _from_json_list(values: Any, name: str, length: int | None = 3) -> Array:
    if not isinstance(values, list):
        raise SchemaError(f"state.{name}: expected a list, got {values!r}")
    try:
        return _vec([math.nan if v is None else float(v) for v in values], length)
    except (TypeError, ValueError) as exc:
        raise SchemaError(f"state.{name}: {exc}") from exc


def _dumps(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


# ------------------------------------------------------------------------- state
def state_to_json(s: StateSample) -> bytes:
    """The state as a compact JSON object (UTF-8)."""
    obj: dict[str, Any] = {"schema": SCHEMA_VERSION, "kind": "state", "t": _json_float(s.t),
                           "seq": int(s.seq)}
    for name in _STATE_VECTORS:
        obj[name] = _json_list(getattr(s, name))
    obj["thrust"] = _json_list(s.thrust)
    obj["output"] = _json_list(s.output)
    obj["internals"] = {k: _json_list(v) for k, v in s.internals.items()}
    return _dumps(obj)


def state_to_binary(s: StateSample) -> bytes:
    """The state in the packed little-endian layout of the module docstring."""
    thrust = np.asarray(s.thrust, dtype=float).reshape(-1)
    output = np.asarray(s.output, dtype=float).reshape(-1)
    if len(thrust) > 255 or len(output) > 255 or len(s.internals) > 255:
        raise SchemaError("binary state holds at most 255 thrusters, outputs and internals")
    vectors = np.concatenate([_vec(getattr(s, name)) for name in _STATE_VECTORS])
    parts = [_HEADER.pack(MAGIC, SCHEMA_VERSION, KIND_STATE, 0, int(s.seq), float(s.t)),
             _VECTORS.pack(*vectors.tolist()),
             _COUNT.pack(len(thrust)), struct.pack(f"<{len(thrust)}d", *thrust.tolist()),
             _COUNT.pack(len(output)), struct.pack(f"<{len(output)}d", *output.tolist()),
             _COUNT.pack(len(s.internals))]
    for name, value in s.internals.items():
        raw = name.encode()
        if len(raw) > 255:
            raise SchemaError(f"internal name too long: {name!r}")
        parts += [_COUNT.pack(len(raw)), raw, _VEC3.pack(*_vec(value).tolist())]
    return b"".join(parts)


COMMANDS = CORE_COMMANDS
"""The operator commands (the core decides them: ``autopilot.core.modes.COMMANDS``)."""


def encode_command(command: str) -> bytes:
    """The JSON payload of an operator command (``<prefix>/command``)."""
    if command not in COMMANDS:
        raise SchemaError(f"unknown command {command!r}; known: {', '.join(COMMANDS)}")
    return json.dumps({"schema": SCHEMA_VERSION, "command": command}).encode()


def _is_schema(value: object) -> bool:
    """The schema field is this version as a JSON integer (``true`` and ``1.0`` are not 1)."""
    return type(value) is int and value == SCHEMA_VERSION


def decode_command(payload: bytes) -> str:
    """The command named by a ``<prefix>/command`` payload; SchemaError when it is not one."""
    try:
        data = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as exc:
        raise SchemaError(f"command is not JSON: {exc}") from exc
    if not isinstance(data, dict) or not _is_schema(data.get("schema")):
        raise SchemaError(f"command needs schema {SCHEMA_VERSION} (an integer): {data!r}")
    command = data.get("command")
    if command not in COMMANDS:
        raise SchemaError(f"unknown command {command!r}; known: {', '.join(COMMANDS)}")
    return str(command)


def encode_state(s: StateSample, encoding: str = "json") -> bytes:
    """The state in ``encoding`` (``json`` or ``binary``)."""
    if encoding == "json":
        return s.json_bytes
    if encoding == "binary":
        return state_to_binary(s)
    raise ValueError(f"unknown telemetry encoding {encoding!r}; expected one of {ENCODINGS}")


def _state_from_binary(payload: bytes) -> StateSample:
    try:
        magic, version, kind, _reserved, seq, t = _HEADER.unpack_from(payload, 0)
        if magic != MAGIC or kind != KIND_STATE:
            raise SchemaError("not a binary state record")
        if version != SCHEMA_VERSION:
            raise SchemaError(f"schema version {version}, this reader knows {SCHEMA_VERSION}")
        off = _HEADER.size
        vec = np.array(_VECTORS.unpack_from(payload, off)).reshape(7, 3)
        off += _VECTORS.size
        arrays = []
        for _ in range(2):
            (n,) = _COUNT.unpack_from(payload, off)
            off += 1
            arrays.append(np.array(struct.unpack_from(f"<{n}d", payload, off)))
            off += 8 * n
        (k,) = _COUNT.unpack_from(payload, off)
        off += 1
        internals: dict[str, Array] = {}
        for _ in range(k):
            (ln,) = _COUNT.unpack_from(payload, off)
            name = bytes(payload[off + 1: off + 1 + ln]).decode()
            off += 1 + ln
            internals[name] = np.array(_VEC3.unpack_from(payload, off))
            off += _VEC3.size
        if off != len(payload):
            raise SchemaError(f"{len(payload) - off} trailing bytes")
    except (struct.error, UnicodeDecodeError) as exc:
        raise SchemaError(f"truncated or corrupt binary state: {exc}") from exc
    eta, nu, eta_ref, eta_ref_dot, error, v_c, tau = vec  # the 7 rows of _STATE_VECTORS
    return StateSample(float(t), int(seq), eta, nu, eta_ref, eta_ref_dot, error, v_c, tau,
                       thrust=arrays[0], output=arrays[1], internals=internals)


def _load_json(payload: bytes, kind: str) -> dict[str, Any]:
    try:
        obj = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SchemaError(f"not JSON: {exc}") from exc
    if not isinstance(obj, dict):
        raise SchemaError("expected a JSON object")
    if not _is_schema(obj.get("schema")):
        raise SchemaError(f"schema version {obj.get('schema')!r}, this reader knows {SCHEMA_VERSION}")
    if obj.get("kind") != kind:
        raise SchemaError(f"expected kind {kind!r}, got {obj.get('kind')!r}")
    return obj


def _number(obj: Mapping[str, Any], key: str) -> float:
    v = obj.get(key)
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SchemaError(f"{key}: expected a number, got {v!r}")
    return float(v)


def _int(obj: Mapping[str, Any], key: str) -> int:
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise SchemaError(f"{key}: expected an integer, got {v!r}")
    return v


def decode_state(payload: bytes | bytearray | memoryview) -> StateSample:
    """A state record from JSON or binary bytes; SchemaError if it is neither."""
    data = bytes(payload)
    if data[:4] == MAGIC:
        return _state_from_binary(data)
    obj = _load_json(data, "state")
    eta, nu, eta_ref, eta_ref_dot, error, v_c, tau = (_from_json_list(obj.get(name), name)
                                                      for name in _STATE_VECTORS)
    internals = obj.get("internals", {})
    if not isinstance(internals, dict):
        raise SchemaError("state.internals: expected an object")
    return StateSample(
        _number(obj, "t"), _int(obj, "seq"), eta, nu, eta_ref, eta_ref_dot, error, v_c, tau,
        thrust=_from_json_list(obj.get("thrust", []), "thrust", None),
        output=_from_json_list(obj.get("output", []), "output", None),
        internals={str(k): _from_json_list(v, f"internals.{k}") for k, v in internals.items()})


def state_as_dict(s: StateSample) -> dict[str, Any]:
    """The state as the JSON object of the schema (for printing a binary sample as JSON)."""
    return json.loads(state_to_json(s))


# ------------------------------------------------------------------------- status and events
def encode_status(s: StatusSample) -> bytes:
    """The status as a compact JSON object."""
    return _dumps({"schema": SCHEMA_VERSION, "kind": "status", "t": _json_float(s.t), "seq": int(s.seq),
                   "mode": s.mode, "vehicle_mode": s.vehicle_mode, "armed": bool(s.armed),
                   "failsafe": list(s.failsafe),
                   "counters": {k: int(v) for k, v in s.counters.items()},
                   "loop": {k: _json_float(v) for k, v in s.loop.items()}, "hold": s.hold})


def decode_status(payload: bytes | bytearray | memoryview) -> StatusSample:
    """A status record from JSON bytes; SchemaError if invalid."""
    obj = _load_json(bytes(payload), "status")
    failsafe = obj.get("failsafe", [])
    counters = obj.get("counters", {})
    loop = obj.get("loop", {})
    if not isinstance(failsafe, list) or not isinstance(counters, dict) or not isinstance(loop, dict):
        raise SchemaError("status: failsafe must be a list, counters and loop objects")
    return StatusSample(_number(obj, "t"), _int(obj, "seq"), str(obj.get("mode", "")),
                        str(obj.get("vehicle_mode", "")), bool(obj.get("armed", False)),
                        tuple(str(f) for f in failsafe),
                        {str(k): _int(counters, k) for k in counters},
                        {str(k): _number(loop, k) for k in loop}, str(obj.get("hold", "")))


def encode_event(e: EventSample) -> bytes:
    """The event as a compact JSON object."""
    return _dumps({"schema": SCHEMA_VERSION, "kind": "event", "t": _json_float(e.t), "seq": int(e.seq),
                   "event": e.event, "cause": e.cause, "detail": e.detail})


def decode_event(payload: bytes | bytearray | memoryview) -> EventSample:
    """An event record from JSON bytes; SchemaError if invalid."""
    obj = _load_json(bytes(payload), "event")
    return EventSample(_number(obj, "t"), _int(obj, "seq"), str(obj.get("event", "")),
                       str(obj.get("cause", "")), str(obj.get("detail", "")))


def make_state(t: float, seq: int, eta: Sequence[float] | Array, nu: Sequence[float] | Array,
               **fields: Any) -> StateSample:
    """Build a StateSample converting every vector to float arrays (a convenience for callers)."""
    conv: dict[str, Any] = {}
    for name, value in fields.items():
        if name == "internals":
            conv[name] = {k: _vec(v) for k, v in value.items()}
        elif name in ("thrust", "output"):
            conv[name] = _vec(value, None)
        else:
            conv[name] = _vec(value)
    return StateSample(float(t), int(seq), _vec(eta), _vec(nu), **conv)
