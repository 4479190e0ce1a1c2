"""MAVLink messages -> typed measurements (``autopilot.estimation.measurements``) and vehicle status.

Every measurement carries the vehicle's own time stamp (s, vehicle clock: ``time_boot_ms / 1000``
or ``time_usec / 1e6``), never the time of arrival, so a faster-than-real-time SITL and a replayed
log give the same estimates. Mapping (frames named; units SI):

- LOCAL_POSITION_NED (``time_boot_ms``) -> POSITION ``[x, y]`` (m, NED);
- ATTITUDE (``time_boot_ms``) -> HEADING ``[psi]`` (rad, yaw from north, wrapped to [-pi, pi))
  and YAW_RATE ``[r]`` (rad/s, body FRD z rate ``yawspeed``);
- ODOMETRY (``time_usec``) -> BODY_VELOCITY ``[u, v]`` (m/s, body FRD) only when
  ``child_frame_id`` (the frame of the twist) is body-fixed (MAV_FRAME_BODY_FRD, or the deprecated
  MAV_FRAME_BODY_OFFSET_NED); its variances come from ``velocity_covariance`` when known; and
  YAW_RATE ``[r]`` from ``yawspeed``;
- HEARTBEAT -> :class:`VehicleStatus` (armed, mode, type).

Vertical measurements for the depth filter (``autopilot.estimation.depth_filter``) go in
``Decoded.vertical``, apart from the planar estimator's ``measurements``:

- SCALED_PRESSURE2 (``time_boot_ms``; the Bar30 on ArduSub) -> ``pressure`` (Pa: ``press_abs``
  hPa x 100);
- LOCAL_POSITION_NED -> ``depth`` ``z`` (m, NED down) and ``heave_rate`` ``vz`` (m/s, NED down).

A message with a non-finite field yields no measurement for that field and a rejection reason;
nothing here raises on what came off the wire.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import isfinite

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.ardusub.modes import ardusub_mode_name
from autopilot.estimation.depth_filter import DEPTH, HEAVE_RATE, HPA, PRESSURE, DepthMeasurement
from autopilot.estimation.measurements import Measurement, MeasurementKind
from autopilot.vehicle.model import wrap_angle_float

BODY_VELOCITY_FRAMES = frozenset({mavlink2.MAV_FRAME_BODY_FRD, mavlink2.MAV_FRAME_BODY_OFFSET_NED})
_VEHICLE_TYPES_NOT = frozenset({mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER})


@dataclass(frozen=True, init=False)
class Decoded:
    """The measurements one message gave, and why any of its fields were rejected."""

    measurements: tuple[Measurement, ...]
    rejected: tuple[str, ...]
    vertical: tuple[DepthMeasurement, ...]
    """Depth, heave rate and pressure for the depth filter (module docstring)."""

    def __init__(self, measurements: tuple[Measurement, ...] = (), rejected: tuple[str, ...] = (),
                 vertical: tuple[DepthMeasurement, ...] = ()) -> None:
        # the frozen __init__'s work (one object.__setattr__ per field) in one step, as
        # Measurement does: one is built per state message, several per cycle
        d = self.__dict__
        d["measurements"], d["rejected"], d["vertical"] = measurements, rejected, vertical


@dataclass(frozen=True)
class VehicleStatus:
    """What a vehicle's HEARTBEAT says: armed flag, ArduSub custom mode, MAV_TYPE, MAV_STATE."""

    sysid: int
    compid: int
    armed: bool
    custom_mode: int
    mode_name: str
    vehicle_type: int
    system_status: int


EMPTY = Decoded()


def _source(msg: mavlink2.MAVLink_message) -> str:
    return f"{msg.get_type()}:{msg.get_srcSystem()}"


def _vertical_of_local_position(msg: mavlink2.MAVLink_local_position_ned_message, t: float,
                                src: str) -> tuple[DepthMeasurement, ...]:
    z, vz = float(msg.z), float(msg.vz)
    out = []
    if isfinite(z):
        out.append(DepthMeasurement(DEPTH, t, z, None, src))
    if isfinite(vz):
        out.append(DepthMeasurement(HEAVE_RATE, t, vz, None, src))
    return tuple(out)


def decode_local_position_ned(msg: mavlink2.MAVLink_local_position_ned_message) -> Decoded:
    """LOCAL_POSITION_NED -> POSITION [x, y] (m, NED) at time_boot_ms; z and vz (m, m/s, NED
    down) as vertical measurements."""
    t = msg.time_boot_ms / 1000.0
    src = _source(msg)
    vertical = _vertical_of_local_position(msg, t, src)
    if not (isfinite(msg.x) and isfinite(msg.y)):
        return Decoded(rejected=(f"{src}: non-finite position x={msg.x!r} y={msg.y!r}",), vertical=vertical)
    return Decoded((Measurement.of(MeasurementKind.POSITION, t, msg.x, msg.y, source=src),),
                   vertical=vertical)


def decode_scaled_pressure2(msg: mavlink2.MAVLink_scaled_pressure2_message) -> Decoded:
    """SCALED_PRESSURE2 -> a ``pressure`` vertical measurement (Pa, absolute) at time_boot_ms."""
    if not isfinite(msg.press_abs):
        return Decoded(rejected=(f"{_source(msg)}: non-finite press_abs {msg.press_abs!r}",))
    return Decoded(vertical=(DepthMeasurement(PRESSURE, msg.time_boot_ms / 1000.0,
                                              float(msg.press_abs) * HPA, source=_source(msg)),))


def decode_attitude(msg: mavlink2.MAVLink_attitude_message) -> Decoded:
    """ATTITUDE -> HEADING [psi] (rad, NED yaw) and YAW_RATE [r] (rad/s, body FRD) at time_boot_ms."""
    t = msg.time_boot_ms / 1000.0
    src = _source(msg)
    out: list[Measurement] = []
    rejected: list[str] = []
    if isfinite(msg.yaw):
        out.append(Measurement.of(MeasurementKind.HEADING, t, wrap_angle_float(msg.yaw), source=src))
    else:
        rejected.append(f"{src}: non-finite yaw {msg.yaw!r}")
    if isfinite(msg.yawspeed):
        out.append(Measurement.of(MeasurementKind.YAW_RATE, t, msg.yawspeed, source=src))
    else:
        rejected.append(f"{src}: non-finite yawspeed {msg.yawspeed!r}")
    return Decoded(tuple(out), tuple(rejected))


def _velocity_variance(msg: mavlink2.MAVLink_odometry_message) -> tuple[float, float] | None:
    """var(vx), var(vy) from the upper-triangular 6x6 velocity covariance (indices 0 and 6)."""
    cov = msg.velocity_covariance
    if len(cov) < 7:
        return None
    vx, vy = float(cov[0]), float(cov[6])
    return (vx, vy) if isfinite(vx) and isfinite(vy) and vx > 0 and vy > 0 else None


def decode_odometry(msg: mavlink2.MAVLink_odometry_message) -> Decoded:
    """ODOMETRY -> BODY_VELOCITY [u, v] (m/s, body FRD) and YAW_RATE [r] (rad/s) at time_usec."""
    t = msg.time_usec / 1e6
    src = _source(msg)
    out: list[Measurement] = []
    rejected: list[str] = []
    if msg.child_frame_id not in BODY_VELOCITY_FRAMES:
        rejected.append(f"{src}: velocity frame (child_frame_id) {msg.child_frame_id} is not body-fixed")
    elif not (isfinite(msg.vx) and isfinite(msg.vy)):
        rejected.append(f"{src}: non-finite velocity vx={msg.vx!r} vy={msg.vy!r}")
    else:
        variance = _velocity_variance(msg)
        out.append(Measurement.of(MeasurementKind.BODY_VELOCITY, t, msg.vx, msg.vy,
                                  variance=variance, source=src))
    if isfinite(msg.yawspeed):
        out.append(Measurement.of(MeasurementKind.YAW_RATE, t, msg.yawspeed, source=src))
    else:
        rejected.append(f"{src}: non-finite yawspeed {msg.yawspeed!r}")
    return Decoded(tuple(out), tuple(rejected))


_DECODERS = {
    "LOCAL_POSITION_NED": decode_local_position_ned,
    "ATTITUDE": decode_attitude,
    "ODOMETRY": decode_odometry,
    "SCALED_PRESSURE2": decode_scaled_pressure2,
}

MEASUREMENT_MESSAGES = frozenset(_DECODERS)


def decode_measurements(msg: mavlink2.MAVLink_message) -> Decoded:
    """The measurements in ``msg`` (empty for a type that carries none)."""
    decoder = _DECODERS.get(msg.get_type())
    return EMPTY if decoder is None else decoder(msg)


def decode_heartbeat(msg: mavlink2.MAVLink_message, component: int | None = 1) -> VehicleStatus | None:
    """A vehicle's status from its HEARTBEAT; ``None`` for other messages, for heartbeats of
    non-vehicles (ground stations, onboard controllers, MAV_AUTOPILOT_INVALID) and, unless
    ``component`` is None, of components other than ``component`` (the autopilot is 1: ArduSub's
    armed bit is read from its HEARTBEAT, docs/ardusub.md)."""
    if msg.get_type() != "HEARTBEAT":
        return None
    if component is not None and msg.get_srcComponent() != component:
        return None
    if msg.type in _VEHICLE_TYPES_NOT or msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
        return None
    custom = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    mode = int(msg.custom_mode) if custom else -1
    return VehicleStatus(
        sysid=msg.get_srcSystem(), compid=msg.get_srcComponent(),
        armed=bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED),
        custom_mode=mode, mode_name=ardusub_mode_name(mode) if custom else "NONE",
        vehicle_type=int(msg.type), system_status=int(msg.system_status))
