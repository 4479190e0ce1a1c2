"""The SITL vehicle's MAVLink side: an ArduSub-like protocol state machine, with no sockets.

``SitlVehicle`` takes datagrams (``handle_datagram(data)``) and simulated time steps
(``step(dt)``) and returns the bytes to send; the UDP loop (``sim.sitl.server``) only moves bytes
and keeps the pace. Everything is stamped with the simulated clock ``t`` (s since boot).

What it does, following ArduSub (docs/ardusub.md):

- HEARTBEAT at 1 Hz from component 1: MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_ARDUPILOTMEGA, ArduSub
  mode number in custom_mode, base_mode CUSTOM_MODE_ENABLED (+ SAFETY_ARMED when armed).
- Telemetry streams, off until asked (SR0_* = 0), at rates from SET_MESSAGE_INTERVAL or
  REQUEST_DATA_STREAM, the last request winning per message (sim/sitl/stream_rates.py):
  ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT (flat-earth from an origin), SCALED_PRESSURE2
  (depth), SERVO_OUTPUT_RAW, SYS_STATUS, SYSTEM_TIME, ODOMETRY (body FRD velocities).
- COMMAND_LONG / COMMAND_INT, each answered by COMMAND_ACK; SET_MODE; PARAM_*; TIMESYNC.
- Pilot inputs: MANUAL_CONTROL (scaled by the pilot gain into RC overrides on channels 3-6, as
  ArduSub's ``transform_manual_control_to_rc_override``) and RC_CHANNELS_OVERRIDE; obeyed only
  from SYSID_MYGCS and only when armed; each override expires after 3 s; no accepted pilot input
  for FS_PILOT_TIMEOUT -> neutral (ArduSub's pilot-input failsafe, the disarm action left out).
  Channels 1-6 = pitch, roll, throttle, yaw, forward, lateral go through the vectored mixer; a
  servo output whose SERVOn_FUNCTION is RCINm passes RC channel m straight to its thruster.
- MAVLink 2 signing when a key is set: unsigned and badly signed packets are refused.
  SETUP_SIGNING installs (or clears) the key at run time, as ArduPilot (sim/sitl/signing_setup.py).
- Every refused or malformed input is counted (``counters``), shown by ``status_line()`` and
  reported by a STATUSTEXT at most every 5 s of simulated time. Nothing a peer sends can raise.

- GUIDED: SET_POSITION_TARGET_LOCAL_NED velocity / yaw-rate targets from any sender, flown by a
  model of ArduSub's velocity and yaw loops with its default gains (``sim/sitl/guided.py``).

- STABILIZE, ALT_HOLD, SURFACE: ArduSub's attitude and depth controllers as modelled in
  ``sim/sitl/flight_modes.py``, flown on the 6-DOF plant (``sim/plant6dof.py``, the CLI's default);
  MANUAL: the sticks straight to the mixer, throttle (heave) and roll included.

Simplifications (honest ones): on the 3-DOF plant (``--plant 3dof``: held depth, no attitude)
every mode but GUIDED flies like MANUAL in the horizontal plane; the other modes (ACRO, AUTO,
POSHOLD, CIRCLE) fly like MANUAL; GUIDED holds its depth at entry and roll/pitch level (velocity
targets' vz are not used); disarmed, every output is 1500 us, passthrough included.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.ardusub import sticks
from autopilot.ardusub.identity import VEHICLE_AUTOPILOT, VEHICLE_MAV_TYPE
from autopilot.ardusub.modes import GUIDED_FLAG_MODES, ArduSubMode, ardusub_mode_name, is_ardusub_mode
from autopilot.ardusub.rc import (
    MANUAL_AXIS_INVALID,
    MANUAL_XYR_LIMIT,
    MANUAL_Z_MAX,
    MANUAL_Z_MIN,
    MANUAL_Z_NEUTRAL,
    PILOT_GAIN_DEFAULT,
    PWM_MAX,
    PWM_MIN,
    PWM_NEUTRAL,
    PWM_PER_UNIT,
    RC_FORWARD,
    RC_IGNORE,
    RC_LATERAL,
    RC_OVERRIDE_CHANNELS,
    RC_OVERRIDE_TIMEOUT_S,
    RC_PITCH,
    RC_RELEASABLE_LOW,
    RC_RELEASE,
    RC_RELEASE_EXTENDED,
    RC_ROLL,
    RC_THROTTLE,
    RC_YAW,
)
from autopilot.ardusub.signing import TIMESTAMP_UNITS_PER_S, SafeSigningMAVLink, setup_signing
from sim.noise import SensorModel
from sim.plant import Plant, PlantState, SensorNoise
from sim.plant6dof import Plant6DOF, Plant6State
from sim.sitl import ftp as mavftp
from sim.sitl import messages as status_messages
from sim.sitl import stream_rates
from sim.sitl.ardusub_params import with_ardusub_params
from sim.sitl.battery import Battery
from sim.sitl.flight_modes import GAIN_PARAMS, STABILISED_MODES, Attitude, StabilisedModes, gains_from_params
from sim.sitl.gcs_failsafe import GcsFailsafe
from sim.sitl.guided import GuidedControl
from sim.sitl.mission import Item, MissionServer, home_item
from sim.sitl.params import (
    SERVO_FUNCTION_MOTOR1,
    SERVO_FUNCTION_RCIN1,
    ParamTable,
)
from sim.sitl.signing_setup import handle_setup_signing
from sim.sitl.streams import STATE_MESSAGES, Attitude6, state_message

Array = NDArray[np.float64]

# ArduSub's modes, RC channel map, PWM range, MANUAL_CONTROL ranges and override rules are in
# autopilot.ardusub (modes, rc); MAVLink signing and its check-order fix in autopilot.ardusub.signing.
STATUSTEXT_MIN_INTERVAL = 5.0   # s of simulated time between error reports
GRAVITY = 9.80665               # m/s^2
WATER_DENSITY = 997.0           # kg/m^3, fresh water (ArduSub BARO_SPEC_GRAV default 1.0)
SEA_LEVEL_PRESSURE = 101325.0   # Pa
EARTH_RADIUS = 6378137.0        # m, WGS-84 equatorial, flat-earth offsets from the origin
UINT16_MAX = 65535

# Telemetry messages this vehicle can stream, with their REQUEST_DATA_STREAM groups (ArduPilot's
# grouping in GCS_Common.cpp / Sub's ap_message lists) and a default rate for interval 0.
M = mavlink
STREAMABLE: dict[int, str] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: "HEARTBEAT",
    M.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
    M.MAVLINK_MSG_ID_SCALED_PRESSURE2: "SCALED_PRESSURE2",
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: "SERVO_OUTPUT_RAW",
    M.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
    M.MAVLINK_MSG_ID_SYSTEM_TIME: "SYSTEM_TIME",
    M.MAVLINK_MSG_ID_ODOMETRY: "ODOMETRY",
    # ArduSub's status messages (sim/sitl/messages.py, sim/sitl/battery.py):
    M.MAVLINK_MSG_ID_VFR_HUD: "VFR_HUD",
    M.MAVLINK_MSG_ID_BATTERY_STATUS: "BATTERY_STATUS",
    M.MAVLINK_MSG_ID_SCALED_PRESSURE: "SCALED_PRESSURE",
    M.MAVLINK_MSG_ID_RC_CHANNELS: "RC_CHANNELS",
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: "EKF_STATUS_REPORT",
    M.MAVLINK_MSG_ID_HOME_POSITION: "HOME_POSITION",
}
STATUS_MESSAGES = ("VFR_HUD", "BATTERY_STATUS", "SCALED_PRESSURE", "RC_CHANNELS",
                   "EKF_STATUS_REPORT", "HOME_POSITION")
DEFAULT_RATE_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0, M.MAVLINK_MSG_ID_SCALED_PRESSURE2: 4.0,
}
# REQUEST_DATA_STREAM groups, SRn_* rates and ArduPilot's semantics: sim/sitl/stream_rates.py.
DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = stream_rates.DATA_STREAM_GROUPS
STREAM_LINK = 0  # the UDP socket is the vehicle's one MAVLink link: its rates are SR0_*

# GCS_MAVLINK_Sub::capabilities (ArduSub/GCS_Mavlink.cpp) | GCS_MAVLINK::capabilities
# (libraries/GCS_MAVLink/GCS_Common.cpp: MAVLink 2, COMMAND_INT, MISSION_INT, fence, rally, FTP,
# compass calibration; PARAM_FLOAT is bit 2, renamed PARAM_ENCODE_C_CAST in newer MAVLink).
ARDUSUB_CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_FTP | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION | M.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
PARAM_INDEX_NONE = 65535  # PARAM_VALUE.param_index of a PARAM_SET echo: ArduPilot sends -1
FRAME_BANNER = {1: "VECTORED", 2: "VECTORED_6DOF", 7: "CUSTOM"}  # AP_Motors6DOF::get_frame_string

_HELD_MODES = STABILISED_MODES | {ArduSubMode.GUIDED}
"""Modes whose targets (heading, depth) are taken from the state on entry (sim/sitl/flight_modes.py)."""
_SETPOINT_IDS = frozenset({M.MAVLINK_MSG_ID_MANUAL_CONTROL, M.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE,
                           M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED})
MotorMixer = Callable[[Array, Array], Array]
"""(pilot [roll, pitch, yaw, throttle, forward, lateral] in [-1, 1], MOT_n_DIRECTION (n,)) ->
motor PWM (us, (n,)): ArduSub's AP_Motors6DOF mixer for the vehicle's frame."""


@dataclass
class Counters:
    """What came in and what was refused (all since boot)."""

    datagrams: int = 0
    packets: int = 0
    bad_prefix: int = 0
    bad_crc: int = 0
    bad_length: int = 0
    truncated: int = 0
    bad_signature: int = 0
    malformed: int = 0
    unknown_message: int = 0
    bad_field: int = 0
    wrong_sysid: int = 0
    while_disarmed: int = 0
    not_for_us: int = 0

    REJECTS = ("bad_prefix", "bad_crc", "bad_length", "truncated", "bad_signature", "malformed",
               "unknown_message", "bad_field")

    @property
    def rejected(self) -> int:
        """Inputs refused as invalid (not those merely ignored: wrong sysid, disarmed, not ours)."""
        return sum(getattr(self, name) for name in self.REJECTS)

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class SitlConfig:
    """Identity and environment of the simulated vehicle.

    ``origin`` is the NED origin as (latitude deg, longitude deg, altitude of the surface m
    above MSL); ``unix_time_at_boot`` (s) makes SYSTEM_TIME.time_unix_usec = boot + t_sim;
    ``signing_key`` (32 bytes) turns MAVLink 2 signing on, ``signing_timestamp_at_boot`` in the
    signing epoch's 10 us units; ``sensor_noise`` is added to reported pose and velocity: the paper's
    white noise per report (``SensorNoise``) or a vehicle's sensors held between their updates
    (``sim.noise.SensorModel``, ``--noise bluerov2``).
    """

    system_id: int = 1
    component_id: int = 1
    frame_config: int = 1
    origin: tuple[float, float, float] = (47.3667, 8.55, 400.0)
    unix_time_at_boot: float = 0.0
    signing_key: bytes | None = None
    signing_timestamp_at_boot: int = 0
    sensor_noise: SensorNoise | SensorModel = field(default_factory=SensorNoise)
    pilot_gain: float = PILOT_GAIN_DEFAULT
    max_rate_hz: float = 200.0
    water_density: float = WATER_DENSITY
    """kg/m^3 for the depth sensor's pressure (SCALED_PRESSURE2): fresh 997 (BARO_SPEC_GRAV 1.0)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.water_density) and 900.0 <= self.water_density <= 1100.0):
            raise ValueError(f"water_density must be 900..1100 kg/m^3, got {self.water_density!r}")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(self.signing_key)}")
        if not 1 <= self.system_id <= 255 or not 1 <= self.component_id <= 255:
            raise ValueError("system_id and component_id must be 1..255")
        if not (math.isfinite(self.pilot_gain) and 0.0 < self.pilot_gain <= 1.0):
            raise ValueError(f"pilot_gain must be in (0, 1] (ArduSub JS gain), got {self.pilot_gain!r}")
        if not (math.isfinite(self.max_rate_hz) and self.max_rate_hz > 0.0):
            raise ValueError(f"max_rate_hz must be a finite number > 0 Hz, got {self.max_rate_hz!r}")


class _Outbox:
    """The file pymavlink's MAVLink object writes packed packets to."""

    def __init__(self) -> None:
        self.packets: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.packets.append(bytes(data))

    def take(self) -> list[bytes]:
        out, self.packets = self.packets, []
        return out


@dataclass
class _Stream:
    interval: float  # s
    next_due: float  # s, simulated


def _finite(*values: float) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


class SitlVehicle:
    """The protocol state machine of one simulated ArduSub vehicle (see module doc)."""

    def __init__(self, plant: Plant | Plant6DOF, mixer: MotorMixer, config: SitlConfig | None = None,
                 state: PlantState | Plant6State | None = None) -> None:
        self.plant = plant
        self.mixer = mixer
        self.config = config or SitlConfig()
        self.state: PlantState | Plant6State = state or plant.initial_state()
        # ArduSub's STABILIZE / ALT_HOLD / SURFACE (sim/sitl/flight_modes.py): flown on the 6-DOF
        # plant; on the 3-DOF plant (no attitude, held depth) every mode flies like MANUAL.
        self._mode_axes: list[float] | None = None
        self.motor_count = plant.thrusters.count
        self.params = with_ardusub_params(ParamTable.defaults(self.motor_count, self.config.frame_config),
                                          self.config.system_id, self.config.pilot_gain)
        self.battery = Battery(capacity_mah=self.params["BATT_CAPACITY"])
        self.flight_modes = StabilisedModes(gains_from_params(self.params), self.config.pilot_gain)
        self.counters = Counters()
        self.last_datagram_valid = False
        """The last datagram handed to :meth:`handle_datagram` held at least one valid MAVLink message."""
        self.setpoints_received = 0
        """Valid MANUAL_CONTROL, RC_CHANNELS_OVERRIDE and SET_POSITION_TARGET_LOCAL_NED messages
        handled (obeyed or not): the lock-stepped server steps once per setpoint (sim/sitl/server.py)."""
        self.armed = False
        self.mode = int(ArduSubMode.MANUAL)
        self.pilot_failsafe = False
        self.tick = 0
        self._overrides: dict[int, tuple[int, float]] = {}
        self._last_pilot_input: float | None = None
        self._streams: dict[int, _Stream] = {M.MAVLINK_MSG_ID_HEARTBEAT: _Stream(1.0, 0.0)}
        self._last_report_t = -math.inf
        self._reported_rejects = 0
        self._gcs_heartbeat_t: float | None = None
        self.heartbeats_sent = 0
        """HEARTBEATs sent (stream and :meth:`message_now`)."""
        self._last_heartbeat: mavlink.MAVLink_heartbeat_message | None = None
        self.gcs_failsafe = GcsFailsafe()  # ArduSub's failsafe_gcs_check (sim/sitl/gcs_failsafe.py)
        self.guided = GuidedControl()  # ArduSub's GUIDED velocity control (sim/sitl/guided.py)
        self._outbox = _Outbox()
        self._mav = SafeSigningMAVLink(self._outbox, self.config.system_id, self.config.component_id)
        self._mav.robust_parsing = True
        if self.config.signing_key is not None:
            setup_signing(self._mav, self.config.signing_key, link_id=0,
                          timestamp=self.config.signing_timestamp_at_boot)
        self.pwm = np.full(self.motor_count, float(PWM_NEUTRAL))
        self.missions = MissionServer(self._mav, self._home_item, self._statustext)
        self._apply_intervals(stream_rates.boot_intervals(STREAM_LINK, self.params.__getitem__))

    # ----------------------------------------------------------------- time
    @property
    def t(self) -> float:
        """Simulated time since boot (s)."""
        return self.state.t

    @property
    def time_boot_ms(self) -> int:
        """Simulated time since boot in ms, wrapped to 32 bits (MAVLink ``time_boot_ms``)."""
        return round(float(self.t * 1000.0)) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        """Simulated time since boot in us (MAVLink ``time_usec``)."""
        return round(float(self.t * 1e6))

    def step(self, dt: float) -> list[bytes]:
        """Advance the simulated time by ``dt`` (s): failsafes, outputs, physics, due telemetry."""
        self._check_pilot_input()
        gcs_fs = self.gcs_failsafe.check(self.t, self.params, self.armed)
        if gcs_fs.warning:
            self._statustext(M.MAV_SEVERITY_WARNING, gcs_fs.warning)
        if gcs_fs.disarm:
            self._set_armed(False)
        elif gcs_fs.mode is not None:
            self._enter_mode(gcs_fs.mode)
        self.guided.update(dt, active=self.mode == ArduSubMode.GUIDED, armed=self.armed, t=self.t,
                           eta=self.state.eta, nu=self.state.nu)
        self._mode_axes = self._stabilised_axes(dt)
        self.pwm = self.servo_outputs()
        self.state = self._physics(dt)
        self.battery.step([float(p) for p in self.pwm], dt, self.armed)
        self.missions.update(self.t)
        self.tick += 1
        if self._mav.signing.secret_key is not None:
            now = self.config.signing_timestamp_at_boot + int(self.t * TIMESTAMP_UNITS_PER_S)
            self._mav.signing.timestamp = max(self._mav.signing.timestamp, now)
        self._send_due_streams()
        self._maybe_report_errors()
        return self._outbox.take()

    def _physics(self, dt: float) -> PlantState | Plant6State:
        """One plant step at the current servo outputs (the 6-DOF or the 3-DOF plant)."""
        plant, state = self.plant, self.state
        if isinstance(plant, Plant6DOF):
            assert isinstance(state, Plant6State)   # the plant's own initial state
            return plant.step(state, self.pwm, dt)
        assert isinstance(state, PlantState)
        return plant.step(state, self.pwm, dt)

    # ----------------------------------------------------------------- input
    def handle_datagram(self, data: bytes) -> list[bytes]:
        """Parse one UDP datagram (never raises) and return the replies to send."""
        self.counters.datagrams += 1
        try:
            msgs = self._mav.parse_buffer(data) or []
        except Exception:  # a parser bug must not take the vehicle down
            msgs = []
            self.counters.malformed += 1
        if self._mav.buf_len() > 0:
            self.counters.truncated += 1
        self._reset_parser()
        self.last_datagram_valid = any(m.get_msgId() >= 0 for m in msgs)
        for msg in msgs:
            try:
                self._handle(msg)
            except Exception:  # counted, never fatal
                self.counters.malformed += 1
        return self._outbox.take()

    def _reset_parser(self) -> None:
        # A datagram holds whole packets: never let a truncated one swallow the next datagram.
        self._mav.buf = bytearray()
        self._mav.buf_index = 0
        self._mav.expected_length = mavlink.HEADER_LEN_V1 + 2

    def _classify_bad(self, reason: str) -> None:
        r = reason.lower()
        if "prefix" in r:
            self.counters.bad_prefix += 1
        elif "crc" in r:
            self.counters.bad_crc += 1
        elif "signature" in r:
            self.counters.bad_signature += 1
        elif "length" in r or "unpack" in r or "bad message" in r:
            self.counters.bad_length += 1
        else:
            self.counters.malformed += 1

    def _handle(self, msg: mavlink.MAVLink_message) -> None:
        msg_id = msg.get_msgId()
        if msg_id == mavlink.MAVLINK_MSG_ID_BAD_DATA:
            self._classify_bad(str(getattr(msg, "reason", "")))
            return
        if msg_id == mavlink.MAVLINK_MSG_ID_UNKNOWN:
            self.counters.unknown_message += 1
            return
        self.counters.packets += 1
        if msg_id in _SETPOINT_IDS:
            self.setpoints_received += 1
        handler = self._HANDLERS.get(msg_id)
        if handler is not None:
            handler(self, msg)

    def _for_us(self, msg: mavlink.MAVLink_message, allow_broadcast: bool = True) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        ok_sys = ts == self.config.system_id or (allow_broadcast and ts == 0)
        ok_comp = tc in (0, self.config.component_id)
        if not (ok_sys and ok_comp):
            self.counters.not_for_us += 1
        return ok_sys and ok_comp

    # ------------------------------------------------------------ handlers
    def _on_heartbeat(self, msg: mavlink.MAVLink_message) -> None:
        if msg.get_srcSystem() == int(self.params["SYSID_MYGCS"]):
            self._gcs_heartbeat_t = self.t
            self.gcs_failsafe.seen(self.t)

    def _on_setup_signing(self, msg: mavlink.MAVLink_message) -> None:
        """SETUP_SIGNING: install the key at run time, as ArduPilot (sim/sitl/signing_setup.py)."""
        if not self._for_us(msg, allow_broadcast=False):
            return
        now = self.config.signing_timestamp_at_boot + int(self.t * TIMESTAMP_UNITS_PER_S)
        refusal = handle_setup_signing(self._mav, msg, armed=self.armed, now_timestamp=now)
        if refusal is not None:
            self._statustext(M.MAV_SEVERITY_WARNING, refusal)

    def _on_command_long(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_us(msg):
            return
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._command(msg, msg.command, params)

    def _on_command_int(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_us(msg):
            return
        params = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        self._command(msg, msg.command, params)

    def _command(self, msg: mavlink.MAVLink_message, command: int, p: list[float]) -> None:
        result = self._run_command(command, p)
        self._mav.send(self._mav.command_ack_encode(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _run_command(self, command: int, p: list[float]) -> int:
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not _finite(p[0]) or p[0] not in (0.0, 1.0):
                self.counters.bad_field += 1
                return M.MAV_RESULT_DENIED
            self._set_armed(p[0] == 1.0)
            return M.MAV_RESULT_ACCEPTED
        if command == M.MAV_CMD_DO_SET_MODE:
            if not _finite(p[0], p[1]):
                self.counters.bad_field += 1
                return M.MAV_RESULT_DENIED
            return self._set_mode(int(p[0]), int(p[1]))
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            if not _finite(p[0], p[1]):
                self.counters.bad_field += 1
                return M.MAV_RESULT_DENIED
            return self._set_interval(int(p[0]), p[1])
        if command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            if not _finite(p[0]):
                self.counters.bad_field += 1
                return M.MAV_RESULT_DENIED
            msg_id = int(p[0])
            stream = self._streams.get(msg_id)
            interval = -1 if stream is None else round(float(stream.interval * 1e6))
            if msg_id not in STREAMABLE:
                interval = 0
            self._mav.send(self._mav.message_interval_encode(msg_id, interval))
            return M.MAV_RESULT_ACCEPTED
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            if not _finite(p[0]):
                self.counters.bad_field += 1
                return M.MAV_RESULT_DENIED
            return self._send_requested(int(p[0]))
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_autopilot_version()
            return M.MAV_RESULT_ACCEPTED
        if command == M.MAV_CMD_GET_HOME_POSITION:   # GCS_MAVLINK::handle_command_get_home_position
            self._send_stream_message(M.MAVLINK_MSG_ID_HOME_POSITION)
            return M.MAV_RESULT_ACCEPTED
        # Everything else, MAV_CMD_REQUEST_PROTOCOL_VERSION included (ArduPilot has no handler
        # and its dialect no PROTOCOL_VERSION message), is unsupported.
        return M.MAV_RESULT_UNSUPPORTED

    def _set_armed(self, armed: bool) -> None:
        if armed and not self.armed:
            self._last_pilot_input = self.t  # the pilot-input failsafe clock starts at arming
            self.pilot_failsafe = False
            self._statustext(M.MAV_SEVERITY_INFO, "Arming motors")
            self.missions.home_set()  # ArduSub sets home at arming
        elif not armed and self.armed:
            self._overrides.clear()
            self._statustext(M.MAV_SEVERITY_INFO, "Disarming motors")
        self.armed = armed

    def _set_mode(self, base_mode: int, custom_mode: int) -> int:
        if not base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or not is_ardusub_mode(custom_mode):
            return M.MAV_RESULT_DENIED
        self._enter_mode(custom_mode)
        return M.MAV_RESULT_ACCEPTED

    def _enter_mode(self, mode: int) -> None:
        """Switch mode; a stabilised mode's init() takes its targets from the current state."""
        attitude = self.attitude()
        if mode != self.mode and mode in _HELD_MODES and attitude is not None:
            self.flight_modes.enter(mode, attitude)
        self.mode = mode

    def attitude(self) -> Attitude | None:
        """What the stabilised modes read from the (true) 6-DOF state; None on the 3-DOF plant."""
        s = self.state
        if not isinstance(s, Plant6State):
            return None
        _, _, z, phi, theta, psi = s.pose
        return Attitude(z, s.ned_velocity[2], phi, theta, psi, *s.velocity[3:])

    def _stabilised_axes(self, dt: float) -> list[float] | None:
        """The mixer inputs of STABILIZE / ALT_HOLD / SURFACE this step (None in the other modes)."""
        attitude = self.attitude()
        if attitude is None or self.mode not in _HELD_MODES:
            return None
        if not self.armed:
            self.flight_modes.relax(attitude)
            return None
        if self.mode == ArduSubMode.GUIDED:   # depth and roll/pitch held; the rest is guided.py's
            roll, pitch, throttle = self.flight_modes.hold_depth_and_level(attitude, dt)
            return [roll, pitch, 0.0, throttle, 0.0, 0.0]

        def rc(ch: int) -> float:
            v = self.rc_channel(ch)
            return float(PWM_NEUTRAL) if v is None else float(v)

        axes, switch = self.flight_modes.update(self.mode, rc, attitude, self.t, dt, self.pilot_failsafe)
        if switch is not None:   # SURFACE reached the surface: ALT_HOLD (ModeReason SURFACE_COMPLETE)
            self._enter_mode(switch)
        return axes

    def _on_set_mode(self, msg: mavlink.MAVLink_message) -> None:
        if msg.target_system != self.config.system_id:
            self.counters.not_for_us += 1
            return
        result = self._set_mode(msg.base_mode, msg.custom_mode)
        self._mav.send(self._mav.command_ack_encode(
            M.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        if msg_id not in STREAMABLE:
            return M.MAV_RESULT_DENIED
        if interval_us == -1:
            if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
                return M.MAV_RESULT_DENIED   # a vehicle never goes silent
            self._streams.pop(msg_id, None)
            return M.MAV_RESULT_ACCEPTED
        if interval_us == 0:
            interval = 1.0 / DEFAULT_RATE_HZ.get(msg_id, 10.0)
        elif interval_us > 0:
            interval = interval_us * 1e-6
        else:
            self.counters.bad_field += 1
            return M.MAV_RESULT_DENIED
        self._set_stream(msg_id, interval)
        return M.MAV_RESULT_ACCEPTED

    def _set_stream(self, msg_id: int, interval: float) -> None:
        interval = max(interval, 1.0 / self.config.max_rate_hz)
        self._streams[msg_id] = _Stream(interval, self.t + interval)

    def _on_request_data_stream(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_us(msg):
            return
        # ArduPilot: the group's SRn_ is set and every message of it gets the group's interval,
        # replacing what SET_MESSAGE_INTERVAL set on this link (sim/sitl/stream_rates.py).
        change = stream_rates.request_data_stream(STREAM_LINK, msg.req_stream_id,
                                                  msg.req_message_rate, msg.start_stop)
        if change is None:
            return
        for name, rate in change.params.items():
            self.params = self.params.with_value(name, rate)[0]
        self._apply_intervals(change.intervals)

    def _apply_intervals(self, intervals: dict[int, float | None]) -> None:
        """Message id -> interval (s), None = stop: ArduPilot's ``set_ap_message_interval``."""
        for msg_id, interval in intervals.items():
            if interval is None:
                self._streams.pop(msg_id, None)
            else:
                self._set_stream(msg_id, interval)

    def _send_requested(self, msg_id: int) -> int:
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._send_autopilot_version()
            return M.MAV_RESULT_ACCEPTED
        if msg_id in STREAMABLE:
            self._send_stream_message(msg_id)
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_DENIED

    def _send_autopilot_version(self) -> None:
        caps = ARDUSUB_CAPABILITIES
        version = (0 << 24) | (1 << 16) | (0 << 8) | M.FIRMWARE_VERSION_TYPE_DEV
        self._mav.send(self._mav.autopilot_version_encode(
            caps, version, 0, 0, 0, b"uuvsitl\0", b"\0" * 8, b"\0" * 8, 0, 0,
            0x5517_0000_0000_0000 | self.config.system_id))

    # ---------------------------------------------------------- parameters
    def _send_param(self, name: str, index: int | None = None) -> None:
        """PARAM_VALUE of ``name``, with its index (or ``index``: PARAM_INDEX_NONE after a set)."""
        own = self.params.index_of(name)
        spec = self.params.specs[own]
        self._mav.send(self._mav.param_value_encode(
            name.encode("ascii"), float(self.params[name]), spec.param_type, len(self.params),
            own if index is None else index))

    def _param_error(self, msg: mavlink.MAVLink_message, name: str, index: int, error: int) -> None:
        # GCS_MAVLINK::send_param_error (GCS_Param.cpp): PARAM_ERROR to the sender.
        self._mav.send(self._mav.param_error_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), name.encode("ascii", "replace")[:16], index, error))

    def _on_param_request_list(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_us(msg):
            return
        # GCS_MAVLINK::handle_param_request_list sends the banner first (send_banner).
        self._statustext(M.MAV_SEVERITY_INFO, "ArduSub V4.5.0 (uuv-autopilot SITL)")
        self._statustext(M.MAV_SEVERITY_INFO,
                         f"Frame: {FRAME_BANNER.get(int(self.params['FRAME_CONFIG']), 'CUSTOM')}")
        for name in self.params:
            self._send_param(name)

    def _on_param_request_read(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_us(msg):
            return
        # GCS_Param.cpp param_io_timer: an unknown index or name gets PARAM_ERROR DOES_NOT_EXIST.
        if msg.param_index >= 0:
            if msg.param_index >= len(self.params):
                self.counters.bad_field += 1
                self._param_error(msg, "", msg.param_index, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
                return
            name = self.params.specs[msg.param_index].name
        else:
            name = msg.param_id
        if self.params.index_of(name) < 0:
            self._param_error(msg, name, msg.param_index, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        self._send_param(name)

    def _on_param_set(self, msg: mavlink.MAVLink_message) -> None:
        if not self._for_us(msg, allow_broadcast=False):
            return
        # GCS_MAVLINK::handle_param_set (libraries/GCS_MAVLink/GCS_Param.cpp):
        # - unknown name: PARAM_ERROR DOES_NOT_EXIST, no PARAM_VALUE (ArduPilot 4.5 and older send
        #   nothing at all: the client times out);
        # - NaN or infinite value: PARAM_ERROR VALUE_OUT_OF_RANGE, no PARAM_VALUE;
        # - a value not allowed: "Param write denied (NAME)", PARAM_ERROR PERMISSION_DENIED and
        #   PARAM_VALUE with the unchanged value. (ArduPilot denies only read-only parameters and
        #   stores any other value; the SITL also denies values it cannot act on, e.g. a frame
        #   its thrusters do not have.)
        # - accepted: PARAM_VALUE with the new value and param_index -1 (65535).
        name = msg.param_id
        if self.params.index_of(name) < 0:
            self._param_error(msg, name, -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        if not _finite(msg.param_value):
            self.counters.bad_field += 1
            self._param_error(msg, name, -1, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
            return
        self.params, problem = self.params.with_value(name, float(msg.param_value))
        if problem is not None:
            self.counters.bad_field += 1
            self._statustext(M.MAV_SEVERITY_WARNING, f"Param write denied ({name})")
            self._param_error(msg, name, -1, M.MAV_PARAM_ERROR_PERMISSION_DENIED)
        elif name == "BATT_CAPACITY":
            self.battery.capacity_mah = self.params[name]
        elif name in GAIN_PARAMS:   # the stabilised modes' stick scaling (sim/sitl/flight_modes.py)
            self.flight_modes.gains = gains_from_params(self.params, self.flight_modes.gains)
        self._send_param(name, PARAM_INDEX_NONE)

    # -------------------------------------------------------------- timesync
    def _on_timesync(self, msg: mavlink.MAVLink_message) -> None:
        if msg.tc1 != 0:
            return
        self._mav.send(self._mav.timesync_encode(round(self.t * 1e9), msg.ts1))

    # --------------------------------------------------------- pilot input
    def _pilot_input_allowed(self, msg: mavlink.MAVLink_message) -> bool:
        if msg.get_srcSystem() != int(self.params["SYSID_MYGCS"]):
            self.counters.wrong_sysid += 1
            return False
        if not self._for_us(msg, allow_broadcast=False):
            return False
        self.gcs_failsafe.seen(self.t)  # ArduSub: an RC override counts as a GCS heartbeat
        if not self.armed:
            self.counters.while_disarmed += 1
            return False
        return True

    def _on_manual_control(self, msg: mavlink.MAVLink_message) -> None:
        # MANUAL_CONTROL has only target (system), no target_component.
        if msg.get_srcSystem() != int(self.params["SYSID_MYGCS"]):
            self.counters.wrong_sysid += 1
            return
        if msg.target != self.config.system_id:
            self.counters.not_for_us += 1
            return
        self.gcs_failsafe.seen(self.t)  # ArduSub: MANUAL_CONTROL counts as a GCS heartbeat
        if not self.armed:
            self.counters.while_disarmed += 1
            return
        axes = []
        xyr = (-MANUAL_XYR_LIMIT, MANUAL_XYR_LIMIT, 0)
        for value, lo, hi, neutral in ((msg.x, *xyr), (msg.y, *xyr),
                                       (msg.z, MANUAL_Z_MIN, MANUAL_Z_MAX, MANUAL_Z_NEUTRAL), (msg.r, *xyr)):
            if value == MANUAL_AXIS_INVALID:          # the spec's "axis invalid"
                value = neutral
            elif not lo <= value <= hi:
                self.counters.bad_field += 1
                value = min(max(value, lo), hi)
            axes.append(value)
        x, y, z, r = axes
        # ArduSub Sub::transform_manual_control_to_rc_override (joystick.cpp), gain = JS gain
        # (default 0.5): each channel constrain_int16'd, a float truncated to whole microseconds,
        # with the arithmetic the service's ALT_HOLD output inverts (autopilot/ardusub/sticks.py)
        p = self.flight_modes.stick_params()
        channels = {RC_THROTTLE: sticks.throttle_pwm(z, p), RC_YAW: sticks.axis_pwm(r, p),
                    RC_FORWARD: sticks.axis_pwm(x, p), RC_LATERAL: sticks.axis_pwm(y, p)}
        for ch, value in channels.items():
            self._overrides[ch] = (value, self.t)
        self._pilot_input()

    def _on_rc_override(self, msg: mavlink.MAVLink_message) -> None:
        if not self._pilot_input_allowed(msg):
            return
        for ch in range(1, RC_OVERRIDE_CHANNELS + 1):
            value = getattr(msg, f"chan{ch}_raw")
            if ch in RC_RELEASABLE_LOW:
                if value == RC_IGNORE:
                    continue
                if value == RC_RELEASE:
                    self._overrides.pop(ch, None)
                    continue
            else:
                if value in (0, RC_IGNORE):
                    continue
                if value == RC_RELEASE_EXTENDED:
                    self._overrides.pop(ch, None)
                    continue
            if not 800 <= value <= 2200:     # not a pulse width at all
                self.counters.bad_field += 1
                continue
            self._overrides[ch] = (value, self.t)
        self._pilot_input()

    def _on_set_position_target_local_ned(self, msg: mavlink.MAVLink_message) -> None:
        # ArduSub takes it in GUIDED from any sender: no SYSID_MYGCS check (sim/sitl/guided.py).
        if self._for_us(msg):
            self.guided.on_target(msg, t=self.t, heading=float(self.state.eta[2]),
                                  in_guided=self.mode == ArduSubMode.GUIDED)

    def _pilot_input(self) -> None:
        self._last_pilot_input = self.t
        if self.pilot_failsafe:
            self.pilot_failsafe = False
            self._statustext(M.MAV_SEVERITY_INFO, "Manual control regained")

    def _check_pilot_input(self) -> None:
        if not self.armed or self._last_pilot_input is None:
            return
        if self.t - self._last_pilot_input > self.params["FS_PILOT_TIMEOUT"] and not self.pilot_failsafe:
            self.pilot_failsafe = True
            self._overrides.clear()
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Lost manual control")

    def rc_channel(self, channel: int) -> int | None:
        """The live override of an RC channel (us), None if none or expired (after 3 s)."""
        entry = self._overrides.get(channel)
        # RC_OVERRIDE_TIME (RC_Channels::has_active_overrides): 0 disables overrides, < 0 never expires.
        timeout = self.params.get("RC_OVERRIDE_TIME", RC_OVERRIDE_TIMEOUT_S)
        if entry is None or timeout == 0 or (timeout > 0 and self.t - entry[1] >= timeout):
            return None
        return entry[0]

    def pilot_axes(self) -> Array:
        """[roll, pitch, yaw, throttle, forward, lateral] in [-1, 1] from RC channels 2,1,4,3,5,6."""
        def norm(ch: int) -> float:
            v = self.rc_channel(ch)
            return 0.0 if v is None else (min(max(v, PWM_MIN), PWM_MAX) - PWM_NEUTRAL) / PWM_PER_UNIT
        return np.array([norm(RC_ROLL), norm(RC_PITCH), norm(RC_YAW), norm(RC_THROTTLE),
                         norm(RC_FORWARD), norm(RC_LATERAL)])

    def servo_outputs(self) -> Array:
        """PWM (us) of servo outputs 1..n (wired to thrusters 1..n) from SERVOn_FUNCTION."""
        if not self.armed:
            return np.full(self.motor_count, float(PWM_NEUTRAL))
        directions = np.array([self.params[f"MOT_{n}_DIRECTION"] for n in range(1, self.motor_count + 1)])
        if self.mode == ArduSubMode.GUIDED:
            axes = self.guided.axes()
            if self._mode_axes is not None:   # the 6-DOF plant: depth and roll/pitch held
                axes[0], axes[1], axes[3] = self._mode_axes[0], self._mode_axes[1], self._mode_axes[3]
        elif self._mode_axes is not None and self.mode in STABILISED_MODES:
            axes = np.asarray(self._mode_axes, dtype=float)
        else:   # MANUAL (ArduSub/mode_manual.cpp): the sticks straight to the mixer
            axes = self.pilot_axes()
        motors = np.asarray(self.mixer(axes, directions), dtype=float)
        out = np.full(self.motor_count, float(PWM_NEUTRAL))
        for n in range(1, self.motor_count + 1):
            function = int(self.params[f"SERVO{n}_FUNCTION"])
            if SERVO_FUNCTION_MOTOR1 <= function < SERVO_FUNCTION_MOTOR1 + self.motor_count:
                out[n - 1] = motors[function - SERVO_FUNCTION_MOTOR1]
            elif SERVO_FUNCTION_RCIN1 <= function < SERVO_FUNCTION_RCIN1 + 16:
                v = self.rc_channel(function - SERVO_FUNCTION_RCIN1 + 1)
                out[n - 1] = PWM_NEUTRAL if v is None else min(max(v, PWM_MIN), PWM_MAX)
        return out

    # ------------------------------------------------------------ telemetry
    def _send_due_streams(self) -> None:
        t = self.t + 1e-9
        for msg_id, stream in self._streams.items():
            if t >= stream.next_due:
                self._send_stream_message(msg_id)
                stream.next_due += stream.interval
                if stream.next_due <= t:  # fell behind (rate change): restart the phase
                    stream.next_due = self.t + stream.interval

    def _measured(self) -> tuple[Array, Array]:
        noise = self.config.sensor_noise
        if isinstance(noise, SensorModel):   # errors held between sensor updates, on the sim clock
            return noise.measure_at(self.state.eta, self.state.nu, self.t)
        return noise.measure(self.state.eta, self.state.nu, self.tick)

    def _measured_depth(self) -> float:
        """The depth sensor's z (m, down): the true depth plus the noise model's depth noise."""
        noise = self.config.sensor_noise
        if isinstance(noise, SensorModel):
            return float(self.state.depth) + noise.depth_error(self.t)
        return float(self.state.depth) + noise.depth_sample(self.tick)

    def _attitude6(self) -> Attitude6 | None:
        s = self.state
        if not isinstance(s, Plant6State):
            return None
        return Attitude6(s.pose[3], s.pose[4], s.velocity[3], s.velocity[4], s.ned_velocity[2],
                         s.velocity[2])

    def _send_stream_message(self, msg_id: int) -> None:
        mav = self._mav
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            heartbeat = self.heartbeat()
            self.heartbeats_sent += 1
            self._last_heartbeat = heartbeat
            mav.send(heartbeat)
            return
        eta, nu = self._measured()
        psi = float(eta[2])
        c, s = math.cos(psi), math.sin(psi)
        vn, ve = c * nu[0] - s * nu[1], s * nu[0] + c * nu[1]
        depth = self._measured_depth()
        att6 = self._attitude6()
        vd = 0.0 if att6 is None else att6.vz
        boot_ms = self.time_boot_ms
        name = STREAMABLE.get(msg_id, "")
        if name in STATE_MESSAGES:
            noise = self.config.sensor_noise
            mav.send(state_message(mav, name, boot_ms, self.time_usec, eta, nu, depth,
                                   None if noise.is_zero else noise.variance, attitude=att6))
        elif msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat0, lon0, alt0 = self.config.origin
            lat = lat0 + math.degrees(eta[0] / EARTH_RADIUS)
            lon = lon0 + math.degrees(eta[1] / (EARTH_RADIUS * math.cos(math.radians(lat0))))
            hdg = round(float(math.degrees(psi) * 100)) % 36000
            mav.send(mav.global_position_int_encode(
                boot_ms, round(float(lat * 1e7)), round(float(lon * 1e7)),
                round(float((alt0 - depth) * 1000)),
                round(float(-depth * 1000)), round(float(vn * 100)), round(float(ve * 100)),
                round(float(vd * 100)), hdg))
        elif msg_id == M.MAVLINK_MSG_ID_SCALED_PRESSURE2:
            # The Bar30 on ArduSub: absolute pressure (hPa) = p_atm + rho g z (AP_Baro, water density
            # from BARO_SPEC_GRAV; docs/ardusub.md); water temperature 15 degC.
            press = (SEA_LEVEL_PRESSURE + self.config.water_density * GRAVITY * depth) / 100.0
            mav.send(mav.scaled_pressure2_encode(boot_ms, press, 0.0,
                                                 status_messages.WATER_TEMPERATURE_CDEG, 0))
        elif msg_id == M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            raw = [round(float(p)) for p in self.pwm] + [0] * (16 - self.motor_count)
            mav.send(mav.servo_output_raw_encode(self.time_usec & 0xFFFFFFFF, 0, *raw))
        elif msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                       | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
            c16 = self._clamp16
            cnt = self.counters
            mav.send(mav.sys_status_encode(
                # ArduPilot sets the GEOFENCE health bit whenever the fence has not failed
                # (GCS_MAVLINK::update_sensor_status_flags), present or not; BATTERY when monitored.
                sensors | M.MAV_SYS_STATUS_SENSOR_BATTERY, sensors | M.MAV_SYS_STATUS_SENSOR_BATTERY,
                sensors | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_GEOFENCE,
                0, round(self.battery.voltage * 1000),
                round(self.battery.current_a * 100), self.battery.remaining_percent(), 0, c16(cnt.rejected),
                c16(cnt.bad_prefix + cnt.bad_crc + cnt.bad_length + cnt.truncated + cnt.malformed),
                c16(cnt.bad_signature), c16(cnt.unknown_message), c16(cnt.bad_field)))
        elif name in STATUS_MESSAGES:
            self._send_status_message(msg_id, float(math.hypot(vn, ve)), psi, depth, -vd)
        elif msg_id == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            unix_us = round(float((self.config.unix_time_at_boot + self.t) * 1e6))
            mav.send(mav.system_time_encode(unix_us, boot_ms))

    def _send_status_message(self, msg_id: int, speed: float, psi: float, depth: float = 0.0,
                             climb: float = 0.0) -> None:
        """The ArduSub status messages of sim/sitl/messages.py (``depth`` m down, ``climb`` m/s up)."""
        mav, sm, boot_ms = self._mav, status_messages, self.time_boot_ms
        if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            throttle = round(abs(self.pilot_axes()[3]) * 100) if self.armed else 0
            mav.send(sm.vfr_hud(mav, speed, psi, throttle, depth, climb))
        elif msg_id == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            b = self.battery
            mav.send(sm.battery_status(mav, b.voltage, b.current_a, b.consumed_mah, b.consumed_wh,
                                       b.remaining_percent()))
        elif msg_id == M.MAVLINK_MSG_ID_SCALED_PRESSURE:
            mav.send(sm.scaled_pressure(mav, boot_ms))
        elif msg_id == M.MAVLINK_MSG_ID_RC_CHANNELS:
            live = {ch: v for ch in range(1, 19) if (v := self.rc_channel(ch)) is not None}
            mav.send(sm.rc_channels(mav, boot_ms, live))
        elif msg_id == M.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            mav.send(sm.ekf_status_report(mav))
        elif msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            lat, lon, alt = self.config.origin
            mav.send(sm.home_position(mav, lat, lon, alt, self.time_usec))

    def _home_item(self) -> Item:
        """Home, as mission item 0: the NED origin at the surface (set at boot and at arming)."""
        return home_item(*self.config.origin)

    def _on_mission(self, msg: mavlink.MAVLink_message) -> None:
        if self._for_us(msg):   # ArduPilot's routing handles broadcasts locally too
            self.missions.handle(msg, self.t)

    def _on_file_transfer(self, msg: mavlink.MAVLink_message) -> None:
        if msg.target_system in (0, self.config.system_id) and msg.target_component in (
                0, self.config.component_id):
            mavftp.answer(self._mav, msg)
        else:
            self.counters.not_for_us += 1

    @staticmethod
    def _clamp16(n: int) -> int:
        return min(n, UINT16_MAX)

    def message_now(self, msg_id: int) -> list[bytes]:
        """One streamable message (``STREAMABLE``) stamped now, out of its stream: the lock-stepped
        server's end-of-step SYSTEM_TIME and its HEARTBEAT to a new peer (sim/sitl/server.py)."""
        self._send_stream_message(msg_id)
        return self._outbox.take()

    def repeat_heartbeat(self) -> list[bytes]:
        """A HEARTBEAT with the status of the last one sent (a new packet), or the current one
        before any: the lock-stepped server's wall-clock heartbeat (sim/sitl/server.py), a sign
        of life that tells nothing new, so that when it lands in the simulated time (the
        machine's pace) does not change what the companion learns, nor when."""
        last = self._last_heartbeat
        if last is None:
            return self.message_now(M.MAVLINK_MSG_ID_HEARTBEAT)
        self._mav.send(self._mav.heartbeat_encode(last.type, last.autopilot, last.base_mode,
                                                  last.custom_mode, last.system_status))
        return self._outbox.take()

    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        base = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                | M.MAV_MODE_FLAG_STABILIZE_ENABLED)
        if self.mode in GUIDED_FLAG_MODES:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if self.pilot_failsafe:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        return self._mav.heartbeat_encode(VEHICLE_MAV_TYPE, VEHICLE_AUTOPILOT, base, self.mode, status)

    def _statustext(self, severity: int, text: str) -> None:
        self._mav.send(self._mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def _maybe_report_errors(self) -> None:
        rejected = self.counters.rejected
        if rejected == self._reported_rejects or self.t - self._last_report_t < STATUSTEXT_MIN_INTERVAL:
            return
        c = self.counters
        self._statustext(M.MAV_SEVERITY_WARNING,
                         f"SITL rx bad {rejected - self._reported_rejects}: crc {c.bad_crc} len "
                         f"{c.bad_length + c.truncated} sig {c.bad_signature} unk {c.unknown_message}")
        self._reported_rejects = rejected
        self._last_report_t = self.t

    # --------------------------------------------------------------- status
    def status_line(self) -> str:
        """One line for the -v log: time, arming, mode, pose, PWM and the input counters."""
        x, y, psi = self.state.eta
        u, v, r = self.state.nu
        c = self.counters
        pwm = " ".join(f"{int(p)}" for p in self.pwm)
        return (f"t={self.t:7.2f}s {'ARMED' if self.armed else 'disarmed'} {ardusub_mode_name(self.mode)}"
                f"{' FAILSAFE' if self.pilot_failsafe else ''} x={x:+.2f} y={y:+.2f} "
                f"z={float(self.state.depth):+.2f} "
                f"psi={math.degrees(psi):+.1f}deg u={u:+.2f} v={v:+.2f} r={r:+.2f} pwm=[{pwm}] "
                f"rx={c.packets} bad={c.rejected} (prefix {c.bad_prefix} crc {c.bad_crc} "
                f"len {c.bad_length} trunc {c.truncated} sig {c.bad_signature} unknown "
                f"{c.unknown_message} field {c.bad_field} malformed {c.malformed}) ignored "
                f"(sysid {c.wrong_sysid} disarmed {c.while_disarmed} target {c.not_for_us})")

    _HANDLERS: ClassVar[dict[int, Callable[[SitlVehicle, mavlink.MAVLink_message], None]]] = {
        M.MAVLINK_MSG_ID_HEARTBEAT: _on_heartbeat,
        M.MAVLINK_MSG_ID_SETUP_SIGNING: _on_setup_signing,
        M.MAVLINK_MSG_ID_COMMAND_LONG: _on_command_long,
        M.MAVLINK_MSG_ID_COMMAND_INT: _on_command_int,
        M.MAVLINK_MSG_ID_SET_MODE: _on_set_mode,
        M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: _on_request_data_stream,
        M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _on_param_request_list,
        M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
        M.MAVLINK_MSG_ID_PARAM_SET: _on_param_set,
        M.MAVLINK_MSG_ID_TIMESYNC: _on_timesync,
        M.MAVLINK_MSG_ID_MANUAL_CONTROL: _on_manual_control,
        M.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: _on_rc_override,
        M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: _on_file_transfer,
        M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: _on_mission,
        M.MAVLINK_MSG_ID_MISSION_REQUEST_INT: _on_mission,
        M.MAVLINK_MSG_ID_MISSION_REQUEST: _on_mission,
        M.MAVLINK_MSG_ID_MISSION_COUNT: _on_mission,
        M.MAVLINK_MSG_ID_MISSION_ITEM_INT: _on_mission,
        M.MAVLINK_MSG_ID_MISSION_ITEM: _on_mission,
        M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: _on_mission,
        M.MAVLINK_MSG_ID_MISSION_ACK: _on_mission,
        M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: _on_set_position_target_local_ned,
    }


__all__ = ["Counters", "MotorMixer", "SitlConfig", "SitlVehicle"]
