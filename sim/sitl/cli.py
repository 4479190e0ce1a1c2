"""``uuv-autopilot sim``: run the SITL vehicle, a simulated ArduSub vehicle on UDP.

    uuv-autopilot sim --listen 127.0.0.1:14550 [--vehicle bluerov2] [--speed 1] [--out HOST:PORT]
                      [--truth truth.csv|truth.npz] [--signing-key HEX] [--seed N]
                      [--current VN,VE] [--current-variation M/S] [--noise paper|bluerov2|bluerov2_dvl] [-v]
                      [--plant 6dof|3dof] [--depth M] [--water-density KG/M3]
                      [--lockstep [--lockstep-period 0.01] [--lockstep-timeout 1]]

The first line on stdout names the bound address (``--listen 127.0.0.1:0`` picks a free port):
``SITL <vehicle> listening on udp 127.0.0.1:PORT``. SIGINT/SIGTERM stop it cleanly (truth log
closed, exit status 0). ``-v`` prints one status line per second on stderr.

``--plant 6dof`` (the default) flies the vehicle's 6-DOF model (``sim.plant6dof``: depth, roll and
pitch, buoyancy, ArduSub's STABILIZE / ALT_HOLD / SURFACE in ``sim.sitl.flight_modes``), starting
at ``--depth``; ``--plant 3dof`` the horizontal-plane model at the held ``--depth`` (``sim.plant``).

``--lockstep``: one control period of physics per setpoint received, free-running at real time
after ``--lockstep-timeout`` s of wall time without one (``sim.sitl.server``; 1 s by default, so
that a companion merely starved of CPU is waited for and the flight stays deterministic); fly
the service with ``run --lockstep`` (``sitl.lockstep``) and ``control.rate`` =
1 / ``--lockstep-period``.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import time
from types import FrameType

from autopilot.ardusub.signing import signing_timestamp
from autopilot.config import ConfigError
from autopilot.vehicle.model import load_vehicle_yaml
from sim.noise import SensorModel, sensor_model, sensor_model_names
from sim.plant import (
    DEFAULT_PHYSICS_RATE,
    DEFAULT_THRUSTER_TIME_CONSTANT,
    PAPER_SENSOR_NOISE_VARIANCE,
    Plant,
    SensorNoise,
    WaterCurrent,
    plant_for_vehicle,
)
from sim.plant6dof import Plant6DOF, plant6_for_vehicle
from sim.sitl import build_mixer, frame_config_of
from sim.sitl.server import LOCKSTEP_TIMEOUT, ScriptedPilot, SitlServer, load_script, parse_address
from sim.sitl.truth import TruthRecorder, ZenohTruth
from sim.sitl.vehicle import SitlConfig, SitlVehicle

log = logging.getLogger(__name__)


def _floats(text: str, count: int, what: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != count:
        raise ValueError(f"{what}: expected {count} comma-separated numbers, got {text!r}")
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", default="127.0.0.1:14550", metavar="HOST:PORT",
                        help="UDP address to bind, udpin-style: answers whoever talks to it "
                             "(port 0 = a free port; default %(default)s)")
    parser.add_argument("--out", metavar="HOST:PORT", help="also send everything to this address "
                        "(udpout-style)")
    parser.add_argument("--vehicle", default="bluerov2", help="vehicle in config/vehicles "
                        "(default %(default)s; e.g. bluerov2_heavy, paper_uuv) or a YAML path")
    parser.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    parser.add_argument("--rate", type=float, default=DEFAULT_PHYSICS_RATE,
                        help="physics rate, Hz (RK4 step 1/rate; default %(default)s)")
    parser.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    parser.add_argument("--truth", metavar="PATH", help="write the true state to PATH (.csv or .npz)")
    parser.add_argument("--truth-zenoh", metavar="ENDPOINT", action="append", default=[],
                        help="also publish the truth on Zenoh, connecting to this tcp/127.0.0.1:PORT "
                             "endpoint (peer mode, multicast scouting off); repeatable")
    parser.add_argument("--truth-zenoh-listen", metavar="ENDPOINT", action="append", default=[],
                        help="listen for Zenoh peers on this tcp/127.0.0.1:PORT endpoint")
    parser.add_argument("--truth-key", default="uuv/sitl/truth", help="Zenoh key of the truth rows")
    parser.add_argument("--signing-key", metavar="HEX", help="MAVLink 2 signing key, 64 hex digits")
    parser.add_argument("--seed", type=int, default=0, help="seed of the current and sensor noise")
    parser.add_argument("--current", default="0,0", metavar="VN,VE",
                        help="constant water current in NED, m/s (default %(default)s)")
    parser.add_argument("--current-variation", type=float, default=0.0, metavar="M/S",
                        help="RMS of the slow seeded current variation per axis, m/s")
    parser.add_argument("--noise", choices=("none", "paper", *sensor_model_names()), default="none",
                        help="sensor noise on the reported pose, velocity and depth: the paper's "
                             "white noise on every report (§4.3), or a BlueROV2's DVL, USBL, compass, "
                             "gyro and Bar30 as ArduSub's EKF reports them (config/sensors/bluerov2.yaml; "
                             "bluerov2_dvl: no USBL, dead reckoning alone; docs/smoothness.md)")
    parser.add_argument("--depth", type=float, default=5.0,
                        help="initial depth (6dof) or held depth (3dof), m (default %(default)s)")
    parser.add_argument("--plant", choices=("6dof", "3dof"), default="6dof",
                        help="physics: the 6-DOF model (depth, attitude, stabilised modes) or the "
                             "horizontal-plane 3-DOF one (default %(default)s)")
    parser.add_argument("--water-density", type=float, default=997.0, metavar="KG/M3",
                        help="water density for the depth sensor's pressure, kg/m^3 (fresh 997, "
                             "sea about 1025; default %(default)s)")
    parser.add_argument("--origin", default="47.3667,8.55,400", metavar="LAT,LON,ALT",
                        help="NED origin: degrees, degrees, surface altitude m above MSL")
    parser.add_argument("--thruster-lag", type=float, default=DEFAULT_THRUSTER_TIME_CONSTANT,
                        metavar="S", help="thruster first-order time constant, s")
    parser.add_argument("--sysid", type=int, default=1, help="the vehicle's MAVLink system id")
    parser.add_argument("--script", metavar="JSON", help="scripted pilot inputs on the simulated clock "
                        "(for reproducible runs and tests; see sim.sitl.server.load_script)")
    parser.add_argument("--lockstep", action="store_true",
                        help="advance one control period per setpoint received (MANUAL_CONTROL, "
                             "RC_CHANNELS_OVERRIDE, SET_POSITION_TARGET_LOCAL_NED), free-running at "
                             "real time after --lockstep-timeout without one; for `run --lockstep`")
    parser.add_argument("--lockstep-period", type=float, default=0.01, metavar="S",
                        help="lockstep: simulated s per setpoint, the service's 1/control.rate "
                             "(a whole number of physics steps; default %(default)s)")
    parser.add_argument("--lockstep-timeout", type=float, default=LOCKSTEP_TIMEOUT, metavar="S",
                        help="lockstep: wall s without a setpoint before free-running (a dead "
                             "companion; default %(default)s)")
    parser.add_argument("-v", "--verbose", action="store_true", help="one status line per second")


def _signing_key(text: str | None) -> bytes | None:
    if text is None:
        return None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise ValueError("--signing-key must be 64 hex digits (a 32-byte key)")
    return key


def build_server(args: argparse.Namespace) -> SitlServer:
    """Everything ``run`` starts, from parsed arguments (errors raise ValueError/ConfigError)."""
    if not 20.0 <= args.rate <= 5000.0:
        raise ValueError(f"--rate must be 20..5000 Hz (RK4 step 0.2 ms..50 ms), got {args.rate:g}")
    lockstep = getattr(args, "lockstep", False)
    if lockstep and args.speed != 1.0:
        raise ValueError("--speed does not apply with --lockstep (it steps per setpoint and "
                         "free-runs at real time)")
    origin = _floats(args.origin, 3, "--origin")
    current_ned = _floats(args.current, 2, "--current")
    current = WaterCurrent((current_ned[0], current_ned[1]), args.current_variation, seed=args.seed)
    if not (math.isfinite(args.depth) and 0.0 <= args.depth <= 300.0):
        raise ValueError(f"--depth must be 0..300 m, got {args.depth:g}")
    plant: Plant | Plant6DOF
    six = getattr(args, "plant", "6dof") == "6dof"
    if six and "hydrodynamics_6dof" not in load_vehicle_yaml(args.vehicle)[0]:
        log.warning("vehicle %s has no hydrodynamics_6dof: flying the 3-DOF plant", args.vehicle)
        six = False
    if not six:
        plant, layout = plant_for_vehicle(args.vehicle, current, args.depth, args.thruster_lag)
    else:
        plant, layout = plant6_for_vehicle(args.vehicle, current, args.depth, args.thruster_lag)
    noise: SensorNoise | SensorModel = (
        SensorNoise(PAPER_SENSOR_NOISE_VARIANCE, args.seed) if args.noise == "paper"
        else sensor_model(args.noise, args.seed) if args.noise not in ("none", None) else SensorNoise())
    key = _signing_key(args.signing_key)
    now = time.time()
    config = SitlConfig(system_id=args.sysid, frame_config=frame_config_of(layout),
                        origin=(origin[0], origin[1], origin[2]), unix_time_at_boot=now,
                        signing_key=key, signing_timestamp_at_boot=signing_timestamp(now),
                        sensor_noise=noise, max_rate_hz=args.rate,
                        water_density=getattr(args, "water_density", 997.0))
    vehicle = SitlVehicle(plant, build_mixer(layout), config)
    zenoh = None
    if args.truth_zenoh or args.truth_zenoh_listen:
        zenoh = ZenohTruth(args.truth_key, listen=args.truth_zenoh_listen, connect=args.truth_zenoh)
    truth = TruthRecorder(args.truth, plant.thrusters.count, zenoh) if (args.truth or zenoh) else None
    script = None
    if args.script:
        script = ScriptedPilot(load_script(args.script), int(vehicle.params["SYSID_MYGCS"]),
                               config.system_id, key, signing_timestamp(now))
    out = parse_address(args.out) if args.out else None
    listen = parse_address(args.listen)
    status = (lambda line: print(line, file=sys.stderr, flush=True)) if args.verbose else None
    return SitlServer(vehicle, listen, out, args.speed, args.rate, truth, script, args.duration, status,
                      lockstep=args.lockstep_period if lockstep else None,
                      lockstep_timeout=args.lockstep_timeout)


def run(args: argparse.Namespace) -> int:
    try:
        server = build_server(args)
    except (ValueError, ConfigError, OSError) as exc:
        print(f"sim: {exc}", file=sys.stderr)
        return 2
    stop = {"requested": False}

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop["requested"] = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    host, port = server.address
    print(f"SITL {args.vehicle} listening on udp {host}:{port}", flush=True)
    status = 0
    wall0 = time.monotonic()
    try:
        server.run(lambda: stop["requested"])
    except FloatingPointError as exc:  # the plant refuses to go non-finite: stop, say why
        print(f"sim: physics diverged ({exc}); try a higher --rate", file=sys.stderr)
        status = 1
    finally:
        server.close()
        if server.truth is not None:
            server.truth.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    v = server.vehicle
    log.info("SITL stopped at t=%.2f s after %.2f s wall: %d packets, %d rejected, %d overruns",
             v.t, time.monotonic() - wall0, v.counters.packets, v.counters.rejected, server.overruns)
    if server.lockstep is not None:
        log.info("lockstep: %d periods on a setpoint, %d free-run", server.lockstep_steps,
                 server.lockstep_timeouts)
    return status
