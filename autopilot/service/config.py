"""The service's configuration (``config/service.yaml``), validated key by key at start."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.allocation import AllocationConfig
from autopilot.ardusub.identity import GCS_SYSID_DEFAULT, VEHICLE_SYSID_DEFAULT
from autopilot.ardusub.modes import ArduSubMode
from autopilot.ardusub.outputs import (
    COMPANION_SYSID_KINDS,
    DEFAULT_OUTPUT,
    MANUAL,
    OUTPUTS,
    PASSTHROUGH_CHANNELS_DEFAULT,
    START_MODES,
    VALID_MODES,
)
from autopilot.ardusub.rc import PILOT_GAIN_DEFAULT, RC_OVERRIDE_CHANNELS
from autopilot.ardusub.sticks import (
    ACRO_YAW_P_DEFAULT,
    PILOT_SPEED_DN_DEFAULT,
    PILOT_SPEED_UP_DEFAULT,
    THR_DZ_DEFAULT,
)
from autopilot.config import ConfigError, Section, config_file, load_yaml
from autopilot.control.registry import build_controller, controller_names, load_gains
from autopilot.core.safety import Geofence
from autopilot.core.shaping import ShapingConfig
from autopilot.estimation import EstimatorConfig, load_estimator_config
from autopilot.guidance import ReferencePath, depth_profile_of, load_path
from autopilot.link.transport import LinkSettings
from autopilot.service.gcs import GCS_TIMEOUT_DEFAULT, LOSS_ACTIONS, GcsSettings, parse_host_port
from autopilot.service.scheduler import LOCKSTEP_TIMEOUT_S, STATE_SPIN_S
from autopilot.service.streams import DEFAULT_MIN_RATES
from autopilot.telemetry.publisher import TelemetrySettings
from autopilot.vehicle import VehicleModel, load_vehicle


@dataclass(frozen=True)
class OutputConfig:
    """Section ``output``: the stage kind (``autopilot.core.output.OUTPUT_STAGES``), ArduSub's pilot
    gain (MANUAL_CONTROL only, in (0, 1]), the RC channels of passthrough, the flight mode to
    request, whether to arm at start / disarm on exit, and the pilot's stick dead band (fraction of
    full stick; a GCS stick beyond it takes control from the core).

    ``mode`` defaults to the kind's flight mode (``autopilot.ardusub.outputs.START_MODES``: MANUAL;
    GUIDED for ``ardusub-guided``). For ``ardusub-guided``, ``mavlink.source_system`` defaults to
    the vehicle's sysid (``mavlink.vehicle_sysid``) instead of the GCS sysid 255: it sends as the
    vehicle's companion (component 191). Another mode or sysid given with it is an error."""

    kind: str = DEFAULT_OUTPUT
    pilot_gain: float = PILOT_GAIN_DEFAULT
    passthrough_channels: tuple[int, ...] = PASSTHROUGH_CHANNELS_DEFAULT
    mode: ArduSubMode = ArduSubMode.MANUAL
    arm: bool = True
    disarm_on_exit: bool = True
    pilot_dead_band: float = 0.05
    shaping: ShapingConfig = field(default_factory=ShapingConfig)
    """``output.shaping``: the wrench's low-pass and rate limit before allocation
    (``autopilot.core.shaping``; off by default)."""


DEPTH_MODES = ("off", "4dof", "depth-hold")
"""``control.depth``: off (the plane only, throttle neutral), ``4dof`` (the heave law's force as
the throttle stick, in MANUAL) or ``depth-hold`` (ArduSub's ALT_HOLD: climb-rate and yaw-rate
sticks); docs/control-law.md, heave channel."""


@dataclass(frozen=True)
class DepthConfig:
    """The depth channel: ``mode`` (:data:`DEPTH_MODES`); the depth filter's water density
    ``water_density`` (kg/m^3, fresh 997) and ``surface_pressure`` (Pa; None: learnt from the
    first samples); ArduSub's ALT_HOLD stick parameters (``output.alt_hold``: PILOT_SPEED_UP,
    PILOT_SPEED_DN cm/s, THR_DZ, ACRO_YAW_P; set them to the vehicle's)."""

    mode: str = "off"
    water_density: float = 997.0
    surface_pressure: float | None = None
    pilot_speed_up: float = PILOT_SPEED_UP_DEFAULT
    pilot_speed_dn: float = PILOT_SPEED_DN_DEFAULT
    thr_dz: int = THR_DZ_DEFAULT
    acro_yaw_p: float = ACRO_YAW_P_DEFAULT

    @property
    def enabled(self) -> bool:
        """The heave channel flies (``mode`` is not ``off``)."""
        return self.mode != "off"


@dataclass(frozen=True)
class ServiceConfig:
    """The validated ``config/service.yaml``: times in s (``heartbeat_timeout``, ``link_timeout``,
    ``state_timeout``), ``rate`` and ``streams`` in Hz, the geofence in NED metres.

    Names are resolved once, here: ``vehicle_model`` is the loaded vehicle of ``vehicle``,
    ``path`` the loaded reference path of ``mission_path``, ``layout`` the vehicle's thrusters
    (None for a vehicle without any); the names stay for reports. ``gcs``: the optional ground-station
    link (``mavlink.gcs_listen``, ``gcs_timeout``, ``gcs_loss_action``; ``autopilot.service.gcs``)."""

    source: str
    vehicle: str
    link: LinkSettings
    heartbeat_timeout: float
    link_timeout: float
    streams: dict[str, float]
    rate: float
    controller: str
    gains: dict[str, Any]
    estimator: EstimatorConfig
    allocation: AllocationConfig
    output: OutputConfig
    mission_path: str
    mission_frame: str
    state_timeout: float
    geofence: Geofence
    telemetry: TelemetrySettings
    recording_dir: str
    record_tlog: bool
    record_cycles: bool
    vehicle_model: VehicleModel
    path: ReferencePath
    gcs: GcsSettings = field(default_factory=GcsSettings)
    min_rates: dict[str, float] = field(default_factory=dict)
    """``mavlink.min_rates``: message name -> the minimum rate (Hz, vehicle clock) the estimator
    needs; below it, the MEASUREMENT_RATE_LOW failsafe (``autopilot.service.streams``)."""
    record_mcap: bool = True
    """``recording.mcap``: write ``flight.mcap`` in the run directory (``autopilot.service.channel_tap``)."""
    foxglove: tuple[str, int] | None = None
    """``foxglove.listen`` (HOST:PORT, "" = off): serve the live view over the Foxglove WebSocket
    protocol (``autopilot.telemetry.foxglove``)."""
    state_trigger: bool = True
    """``control.state_trigger``: a cycle runs as soon as the state sample crossing its deadline
    has been handled, the timer as the fallback (``autopilot.service.scheduler``); false: on the
    timer only (the loop before issue 12, kept for comparison: ``sim.bench.service_loop``)."""
    state_spin: float = STATE_SPIN_S
    """``control.state_spin`` (s, local; 0 = off): the loop polls its socket for this window
    around an expected state sample instead of sleeping through it, so the datagram does not
    wait for the loop's wake-up (``autopilot.service.scheduler``, "Poll for the state"); it costs
    up to the window's length in CPU per state sample. Off under ``realtime_priority`` (a
    SCHED_FIFO loop that polls would starve the core's ordinary processes)."""
    realtime_priority: int = 0
    """``control.realtime_priority``: 0 (the default) leaves the scheduling to the OS; 1..99 runs
    the control loop's thread under ``SCHED_FIFO`` at that priority (Linux, needs root or
    CAP_SYS_NICE; refused with a warning otherwise), as ArduPilot runs its own main loop on
    Linux boards: the cycle then preempts ordinary processes the moment its datagram or timer
    wakes it. Only the loop's thread: the recorder, telemetry and Zenoh threads stay ordinary."""
    cpu_wake_latency: float | None = None
    """``control.cpu_wake_latency`` (s; None, the default: no request): while the service runs it
    asks the kernel to keep every CPU out of idle states slower than this to leave (Linux PM QoS,
    ``autopilot.service.cpu_latency``; needs root, refused with a warning otherwise). A core that
    went idle between two cycles runs the next state datagram about three times slower on our
    machines (docs/performance.md, "Idle cores"); 0 keeps the cores polling, at the cost of power."""
    lockstep: bool = False
    """``sitl.lockstep``: the vehicle is a lock-stepped SITL (``sim --lockstep``) whose time is
    driven by our setpoints: cycles are triggered by its steps, its stamps are checked against the
    expected stepping (``autopilot.service.scheduler.LockstepClock``). Never for a real vehicle."""
    lockstep_timeout: float = LOCKSTEP_TIMEOUT_S
    """``sitl.lockstep_timeout`` (s of wall time): in lockstep, no step from the SITL for this long
    means it is dead, and the loop falls back to timer cycles (neutral setpoints, the watchdog).
    Longer than the SITL's own time-out (``sim --lockstep-timeout``, 1 s), so a merely starved
    pair never leaves lockstep."""
    depth: DepthConfig = field(default_factory=DepthConfig)
    """``control.depth`` and its settings (:class:`DepthConfig`)."""

    def model(self) -> VehicleModel:
        """The vehicle model named by ``vehicle`` (loaded once, at validation)."""
        return self.vehicle_model


def _shaping(sec: Section) -> ShapingConfig:
    """``output.shaping``: ``time_constant`` (s, 0 = off) and ``rate_limit`` (N/s, N/s, N m/s;
    ``[]`` = off)."""
    tc = sec.take_float("time_constant", 0.0, min=0.0, max=1.0)
    rate = sec.take_vector("rate_limit", ())
    if rate and (len(rate) != 3 or min(rate) <= 0.0):
        raise sec.error("rate_limit", f"expected [] or 3 numbers > 0 (N/s, N/s, N m/s), got {list(rate)}")
    sec.done()
    return ShapingConfig(tc, (rate[0], rate[1], rate[2]) if rate else None)


def _resolve(name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() or p.exists() else config_file(p)


def _range(sec: Section, name: str) -> tuple[float, float]:
    lo, hi = sec.take_vector(name, (-1e9, 1e9), length=2)
    if lo >= hi:
        raise sec.error(name, f"expected [min, max] with min < max, got [{lo}, {hi}]")
    return lo, hi


def _min_rates(mav: Section, streams: Mapping[str, float]) -> dict[str, float]:
    """``mavlink.min_rates`` (name -> Hz): each a MAVLink message asked for in ``streams``, at a
    minimum in [0, its asked rate]; absent, ``DEFAULT_MIN_RATES`` for the streams asked for."""
    if not mav.has("min_rates"):
        return {n: hz for n, hz in DEFAULT_MIN_RATES.items() if streams.get(n, 0.0) > 0}
    sec = mav.take_section("min_rates")
    out: dict[str, float] = {}
    for name in list(sec.keys()):
        if not hasattr(mavlink2, f"MAVLINK_MSG_ID_{name}"):
            raise sec.error(name, "not a MAVLink message name")
        if streams.get(name, 0.0) <= 0:
            raise sec.error(name, "not asked for in mavlink.streams: its rate is not measured")
        out[name] = sec.take_float(name, min=0.0, max=streams[name])
    sec.done()
    return out


def service_config_from_mapping(data: Mapping[str, Any], source: str) -> ServiceConfig:
    """Validate a service mapping; a bad or unknown key raises ConfigError naming ``source``
    and the key."""
    root = Section(data, source)
    vehicle = root.take_str("vehicle", "bluerov2")
    try:
        model = load_vehicle(vehicle)
    except ConfigError as exc:
        raise root.error("vehicle", f"{vehicle!r}: {exc.problem}") from exc

    mav = root.take_section("mavlink")
    heartbeat_timeout = mav.take_float("heartbeat_timeout", 30.0, positive=True)
    link_timeout = mav.take_float("link_timeout", 3.0, positive=True)
    streams_sec = mav.take_section("streams")
    streams: dict[str, float] = {}
    for name in list(streams_sec.keys()):
        streams[name] = streams_sec.take_float(name, min=0.0, max=1000.0)
    for name in streams:
        if not hasattr(mavlink2, f"MAVLINK_MSG_ID_{name}"):
            raise streams_sec.error(name, "not a MAVLink message name")
    min_rates = _min_rates(mav, streams)
    gcs_listen = mav.take_str("gcs_listen", "")
    if gcs_listen:
        try:
            parse_host_port(gcs_listen)
        except ValueError as exc:
            raise mav.error("gcs_listen", str(exc)) from None
    gcs = GcsSettings(gcs_listen, mav.take_float("gcs_timeout", GCS_TIMEOUT_DEFAULT, min=0.5, max=60.0),
                      mav.take_str("gcs_loss_action", "neutral", choices=LOSS_ACTIONS))
    sysid_given = mav.has("source_system")
    link = LinkSettings.from_section(mav)

    ctl = root.take_section("control")
    rate = ctl.take_float("rate", 100.0, min=1.0, max=1000.0)
    state_trigger = ctl.take_bool("state_trigger", True)
    realtime_priority = ctl.take_int("realtime_priority", 0, min=0, max=99)
    wake_raw = ctl.take_raw("cpu_wake_latency", None)
    cpu_wake_latency = None if wake_raw is None else ctl.take_float("cpu_wake_latency", wake_raw,
                                                                    min=0.0, max=1.0)
    state_spin = ctl.take_float("state_spin", STATE_SPIN_S, min=0.0, max=0.05)
    controller = ctl.take_str("controller", "BB+BSMC")
    gains_file = _resolve(ctl.take_str("gains", "controller.yaml"))
    if controller not in controller_names():
        raise ctl.error("controller", f"unknown controller {controller!r}; known: "
                                      f"{', '.join(controller_names())}")
    gains = load_gains(gains_file)
    try:
        build_controller(controller, model, gains, source=str(gains_file))
    except ConfigError:
        raise
    except (KeyError, ValueError) as exc:
        raise ctl.error("controller", str(exc)) from exc
    estimator = load_estimator_config(_resolve(ctl.take_str("estimator", "estimator.yaml")))
    allocation = AllocationConfig.load(_resolve(ctl.take_str("allocation", "allocation.yaml")))
    depth_mode = ctl.take_str("depth", "off", choices=DEPTH_MODES)
    water_density = ctl.take_float("water_density", 997.0, min=900.0, max=1100.0)
    surface_raw = ctl.take_raw("surface_pressure", None)
    surface_pressure = None if surface_raw is None else ctl.take_float("surface_pressure", surface_raw,
                                                                       min=50_000.0, max=200_000.0)
    if depth_mode != "off":
        _check_depth_channel(ctl, vehicle, gains, str(gains_file))
    ctl.done()

    out = root.take_section("output")
    kind = out.take_str("kind", DEFAULT_OUTPUT, choices=OUTPUTS)
    gain = out.take_float("pilot_gain", PILOT_GAIN_DEFAULT, min=0.1, max=1.0)
    raw_channels = out.take_vector("passthrough_channels", PASSTHROUGH_CHANNELS_DEFAULT)
    if any(c != int(c) for c in raw_channels):
        raise out.error("passthrough_channels", f"RC channels are whole numbers, got {list(raw_channels)}")
    channels = tuple(int(c) for c in raw_channels)
    if any(c < 1 or c > RC_OVERRIDE_CHANNELS for c in channels):
        raise out.error("passthrough_channels",
                        f"RC channels are 1..{RC_OVERRIDE_CHANNELS}, got {list(channels)}")
    # The defaults follow the kind: the flight mode it flies in, and (for the companion kinds) the
    # vehicle's own sysid instead of the GCS sysid. A mismatch given explicitly is an error.
    default_mode = ArduSubMode.ALT_HOLD.name if depth_mode == "depth-hold" else START_MODES[kind].name
    mode_name = out.take_str("mode", default_mode, choices=[m.name for m in ArduSubMode])
    if depth_mode != "off" and kind != MANUAL:
        raise out.error("kind", f"control.depth {depth_mode} sends MANUAL_CONTROL sticks: output.kind "
                                f"must be {MANUAL}, got {kind}")
    wanted_mode = {"4dof": ArduSubMode.MANUAL, "depth-hold": ArduSubMode.ALT_HOLD}.get(depth_mode)
    if wanted_mode is not None and mode_name != wanted_mode.name:
        raise out.error("mode", f"control.depth {depth_mode} flies in {wanted_mode.name} only, got "
                                f"{mode_name}; remove the key to take that default")
    alt = out.take_section("alt_hold")
    depth = DepthConfig(depth_mode, water_density, surface_pressure,
                        alt.take_float("pilot_speed_up", PILOT_SPEED_UP_DEFAULT, min=20.0, max=500.0),
                        alt.take_float("pilot_speed_dn", PILOT_SPEED_DN_DEFAULT, min=0.0, max=500.0),
                        alt.take_int("thr_dz", THR_DZ_DEFAULT, min=0, max=400),
                        alt.take_float("acro_yaw_p", ACRO_YAW_P_DEFAULT, min=1.0, max=10.0))
    alt.done()
    valid = VALID_MODES.get(kind)
    if kind in COMPANION_SYSID_KINDS and valid is not None and ArduSubMode[mode_name] not in valid:
        raise out.error("mode", f"output.kind {kind} flies in "
                                f"{', '.join(sorted(m.name for m in valid))} only, got {mode_name}; "
                                f"remove the key to take the kind's default")
    output = OutputConfig(kind, gain, channels, ArduSubMode[mode_name], out.take_bool("arm", True),
                          out.take_bool("disarm_on_exit", True),
                          out.take_float("pilot_dead_band", 0.05, min=0.0, max=0.5),
                          _shaping(out.take_section("shaping")))
    out.done()
    if kind in COMPANION_SYSID_KINDS:
        own = link.vehicle_sysid if link.vehicle_sysid is not None else VEHICLE_SYSID_DEFAULT
        if not sysid_given:
            link = dataclasses.replace(link, source_system=own)
        elif link.source_system != own:
            gcs_note = (" (ArduSub's GCS sysid, SYSID_MYGCS)" if link.source_system == GCS_SYSID_DEFAULT
                        else "")
            raise mav.error("source_system",
                            f"output.kind {kind} sends as the vehicle's companion: source_system must "
                            f"be the vehicle's sysid {own} (mavlink.vehicle_sysid), got "
                            f"{link.source_system}{gcs_note}; remove the key to take that default and "
                            f"leave the GCS sysid to the pilot's ground station")

    mis = root.take_section("mission")
    mission_path = mis.take_str("path", "paper_circle")
    mission_frame = mis.take_str("frame", "absolute", choices=("absolute", "relative"))
    mis.done()
    try:
        path = load_path(mission_path)
    except ConfigError as exc:
        raise mis.error("path", f"{mission_path!r}: {exc}") from exc
    if depth.enabled and depth_profile_of(path) is None:
        raise mis.error("path", f"{mission_path!r} has no depth (z): control.depth {depth.mode} needs a "
                                "path with depth (e.g. helix, or a path file with z)")

    saf = root.take_section("safety")
    state_timeout = saf.take_float("state_timeout", 0.5, positive=True)
    fence = saf.take_section("geofence")
    enabled = fence.take_bool("enabled", False)
    (x0, x1), (y0, y1) = _range(fence, "x"), _range(fence, "y")
    fence.done()
    saf.done()

    tel_sec = root.take_section("telemetry")
    try:
        telemetry = TelemetrySettings.from_section(tel_sec)
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise root.error("telemetry", str(exc)) from exc

    rec = root.take_section("recording")
    recording_dir = rec.take_str("directory", "runs")
    record_tlog = rec.take_bool("tlog", True)
    record_cycles = rec.take_bool("cycle_log", True)
    record_mcap = rec.take_bool("mcap", True)
    rec.done()
    fox = root.take_section("foxglove")
    foxglove = _foxglove_address(fox, fox.take_str("listen", ""))
    fox.done()
    sim = root.take_section("sitl")
    lockstep = sim.take_bool("lockstep", False)
    lockstep_timeout = sim.take_float("lockstep_timeout", LOCKSTEP_TIMEOUT_S, positive=True)
    sim.done()
    root.done()
    return ServiceConfig(
        source=source, vehicle=vehicle, link=link, heartbeat_timeout=heartbeat_timeout,
        link_timeout=link_timeout, streams=streams, rate=rate, controller=controller, gains=gains,
        estimator=estimator, allocation=allocation, output=output, mission_path=mission_path,
        mission_frame=mission_frame, state_timeout=state_timeout,
        geofence=Geofence(enabled, x0, x1, y0, y1), telemetry=telemetry,
        recording_dir=recording_dir, record_tlog=record_tlog, record_cycles=record_cycles,
        vehicle_model=model, path=path, gcs=gcs, min_rates=min_rates, depth=depth,
        record_mcap=record_mcap, foxglove=foxglove, lockstep=lockstep, lockstep_timeout=lockstep_timeout,
        state_trigger=state_trigger, state_spin=state_spin, realtime_priority=realtime_priority,
        cpu_wake_latency=cpu_wake_latency,
    )


def _check_depth_channel(ctl: Section, vehicle: str, gains: Mapping[str, Any], gains_source: str) -> None:
    """control.depth on: the vehicle needs heave parameters and the gains a valid ``heave``."""
    from autopilot.control.heave import heave_model, heave_settings

    try:
        heave_model(vehicle)
    except (ConfigError, ValueError) as exc:
        raise ctl.error("depth", f"vehicle {vehicle!r} has no heave model ({exc})") from exc
    heave_settings(gains, gains_source)


def _foxglove_address(sec: Section, text: str) -> tuple[str, int] | None:
    """``foxglove.listen``: "" (off) or HOST:PORT (``autopilot.telemetry.foxglove.parse_address``)."""
    if not text:
        return None
    from autopilot.telemetry.foxglove import parse_address

    try:
        return parse_address(text)
    except ValueError as exc:
        raise sec.error("listen", str(exc)) from exc


def load_service_config(path: str | os.PathLike[str] | None = None,
                        overrides: Mapping[str, Any] | None = None) -> ServiceConfig:
    """Load and validate the service config; ``overrides`` maps dotted keys to values
    (``{"mavlink.url": "udpout:127.0.0.1:14551"}``) applied before validation."""
    p = Path(path) if path is not None else config_file("service.yaml")
    data = load_yaml(p)
    for dotted, value in (overrides or {}).items():
        node = data
        *parents, leaf = dotted.split(".")
        for key in parents:
            child = node.get(key)
            if not isinstance(child, dict):
                child = {}
                node[key] = child
            node = child
        node[leaf] = value
    return service_config_from_mapping(data, str(p))
