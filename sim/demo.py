"""``uuv-autopilot demo``: the SITL vehicle, the service and a telemetry subscriber, end to end.

For each path (the paper's circle, then its straight line) it starts the SITL vehicle (BlueROV2
by default) and the companion service as separate processes on loopback, watches the service's
Zenoh telemetry, lets the mission fly for ``--duration`` s of vehicle time, stops both, and then
measures the tracking on the simulator's *ground truth* (its ``--truth`` log), not on the
service's own estimate. It prints a metrics table like ``compare``'s, writes plots and a JSON
report, and exits 0 only when every path was tracked within ``--bound`` m after the transient.

Beside each live flight it flies the offline reference: the very core the service builds from
the same configuration (``autopilot.service.wiring.build_autopilot``), through ``sim.runner``
with the service's measurement schedule (``sim.schedule``), so the table shows what the offline
run predicts next to what the live one did.

``--noise paper`` gives the SITL the paper's sensor noise and the offline reference the same
(``sim.noise.SITL_NOISE``); ``--laws BB+BSMC,CB+SAT`` flies each law in turn. A smoothness table
(docs/smoothness.md) follows the metrics: the commanded wrench's total variation and reversals
of at least 1 % of the axis's thrust range, the sticks on the wire (the recorded tlog's
MANUAL_CONTROL), each live beside its offline prediction; the JSON adds the law's terms' shares
of the wrench's variation and ``offline_over_live``.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from autopilot.vehicle.model import wrap_angle
from sim.metrics import compute_metrics
from sim.processes import Process, free_tcp_port, sitl_port, spawn_sitl, start_service, stop_all

if TYPE_CHECKING:
    from autopilot.telemetry.view import TelemetrySubscriber

PATHS = {"circle": "paper_circle", "straight": "paper_straight", "helix": "helix"}
DEPTH_PATHS = frozenset({"helix"})
"""Paths with depth: flown with ``--depth-mode`` from the surface, their depth measured too."""
DEFAULT_DURATION_S = 60.0
PATH_DURATION_S = {"helix": 90.0}
"""Vehicle seconds a path needs to be flown whole (the helix: a 15 s dive and two 31 s turns);
without ``--duration`` the run's flights last the longest of its paths' (60 s otherwise)."""


def _sensor_model_names() -> list[str]:
    """``sim.noise.sensor_model_names()`` (the ``config/sensors`` models), without importing
    ``sim.noise``: it imports the estimator (filterpy, scipy: about 1 s) before the demo has
    started a process."""
    from autopilot.config import config_names

    return [n for n in config_names("sensors") if n not in ("none", "paper")]


SITL_LOCKSTEP_TIMEOUT_S = 1.0
"""Wall seconds the demo's lock-stepped SITL waits for a setpoint before it free-runs
(``sim --lockstep-timeout``, whose default is the same 1 s): long enough for a service that the machine's
load (the demo's own other flights among it) holds off the CPU, short enough for a dead one."""


def _lockstep(args: argparse.Namespace) -> bool:
    """The flights are lock-stepped (the default; ``--realtime`` for the SITL at ``--speed``)."""
    return bool(getattr(args, "lockstep", True))


def _pace(args: argparse.Namespace) -> str:
    return "lockstep" if _lockstep(args) else f"x{args.speed:g}"


@dataclass
class PathResult:
    path: str
    metrics: dict[str, list[float] | float]
    estimate_rmse: float
    state_samples: int
    state_rate_hz: float
    seq_increasing: bool
    status: dict[str, Any]
    series: dict[str, np.ndarray]
    offline: dict[str, Any]
    law: str = ""
    smooth: dict[str, Any] | None = None
    wall_s: float = 0.0
    """Wall time of the flight, start of the SITL to both processes stopped (s)."""
    depth_mode: str = "off"
    """How the path's depth was flown (``control.depth``; off for a path without depth)."""
    phases: Phases | None = None
    """Wall time of the flight's phases (:class:`Phases`)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--paths", default="circle,straight",
                        help="comma list of circle, straight, helix (dive to 2 m, a circle, a helix "
                             "down to 4 m: flown with --depth-mode from the surface)")
    parser.add_argument("--depth-mode", choices=("4dof", "depth-hold"), default="4dof",
                        help="how the depth paths fly (control.depth): the heave law in MANUAL, or "
                             "ArduSub's ALT_HOLD with climb-rate sticks")
    parser.add_argument("--depth-bound", type=float, default=0.1,
                        help="a depth path passes if its depth RMSE after the transient is below this, m")
    parser.add_argument("--duration", type=float, default=None,
                        help="vehicle seconds per path (default 60; 90 with the helix)")
    parser.add_argument("--speed", type=float, default=5.0,
                        help="SITL speed-up (sim s per wall s) with --realtime")
    parser.add_argument("--realtime", "--no-lockstep", dest="lockstep", action="store_false",
                        help="fly the SITL on its own clock at --speed (the service's deadline timing "
                             "on a loaded machine shows, and runs differ) instead of lock-stepped "
                             "(the default: one period per setpoint, deterministic, as fast as the "
                             "processes allow; sim --lockstep, run --lockstep)")
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help="flights at once, each its own SITL + service pair on its own ports "
                             "(default: one per core lock-stepped, the offline references flown "
                             "meanwhile in a worker process; 1 with --realtime)")
    parser.add_argument("--vehicle", default="bluerov2")
    parser.add_argument("--controller", default="BB+BSMC")
    parser.add_argument("--noise", choices=("none", "paper", *_sensor_model_names()), default="none",
                        help="the SITL's sensor noise (`uuv-autopilot sim --noise`): the paper's (§4.3) "
                             "or a BlueROV2's DVL, USBL, compass, gyro and Bar30 through ArduSub's EKF "
                             "(config/sensors/bluerov2.yaml); the offline reference gets the same noise")
    parser.add_argument("--seed", type=int, default=0, help="seed of the SITL's (and the offline) noise")
    parser.add_argument("--laws", default="",
                        help="comma list of laws to fly in turn (e.g. BB+BSMC,CB+SAT; default: "
                             "--controller); the first is the report's main one")
    parser.add_argument("--settle", type=float, default=20.0, help="transient excluded from RMSE, s")
    parser.add_argument("--bound", type=float, default=0.5,
                        help="pass if the position RMSE after the transient is below this, m")
    parser.add_argument("--out", default="out/demo", help="plots, logs and report go here")
    parser.add_argument("--mcap", action="store_true",
                        help="also record each flight as MCAP (flight_<path>.mcap in --out, for Foxglove). "
                             "Off by default: at --speed 5 the service then encodes 5x the channels a real "
                             "vehicle's flight does, and the loop misses more deadlines")


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as fh:
        rows = list(csv.reader(fh))
    if len(rows) < 2:
        raise RuntimeError(f"{path}: no data")
    header, data = rows[0], np.array(rows[1:], dtype=float)
    return {name: data[:, i] for i, name in enumerate(header)}


def _collect(sub: TelemetrySubscriber, until_t: float | None, wall_deadline: float, service: Process,
             abort: threading.Event | None = None) -> tuple[list[Any], list[Any], float | None]:
    """Drain telemetry until the vehicle time passes ``until_t`` s after the first engaged state
    (or the wall clock passes ``wall_deadline``, the service exits, or ``abort`` is set)."""
    import queue

    # StateSample / StatusSample records, told apart by their key (so Any to the checker).
    states: list[Any] = []
    statuses: list[Any] = []
    t_engaged: float | None = None
    while time.monotonic() < wall_deadline and service.alive() and not (abort and abort.is_set()):
        try:
            item = sub.records.get(timeout=0.2)
        except queue.Empty:
            continue
        rec: Any = item.record
        if item.key.endswith("/state"):
            states.append(rec)
            if t_engaged is None and np.any(np.asarray(rec.tau) != 0.0):
                t_engaged = rec.t
            if t_engaged is not None and until_t is not None and rec.t - t_engaged >= until_t:
                break
        elif item.key.endswith("/status"):
            statuses.append(rec)
    return states, statuses, t_engaged


class FlightAbortedError(RuntimeError):
    """A flight stopped early because another flight of the same demo failed (not a failure of
    its own: the demo reports the one that failed)."""


@dataclass
class Phases:
    """Wall time (s) of a flight's phases: ``start``, the SITL's start to the service's telemetry
    reached; ``fly``, the mission flown (telemetry drained to the end of the mission); ``stop``,
    both processes told to stop to both exited; ``analyse``, the live tables (and the wait for the
    offline reference, if it was not done yet)."""

    start: float = 0.0
    fly: float = 0.0
    stop: float = 0.0
    analyse: float = 0.0

    def as_json(self) -> dict[str, float]:
        return {f"{k}_s": round(v, 3) for k, v in vars(self).items()}


def spawn_flight_sitl(path: str, args: argparse.Namespace, out: Path) -> Process:
    """Start the SITL vehicle of the flight of ``path`` (its log and truth in ``out/<path>``)
    without waiting for its port (:func:`sim.processes.sitl_port`)."""
    run_dir = out / path
    run_dir.mkdir(parents=True, exist_ok=True)
    return spawn_sitl(["--vehicle", args.vehicle,
                       # lock-stepped, a service starved for 0.2 s (the SITL's default) on a loaded
                       # machine would let the SITL free-run: missed cycles, a different flight
                       *(["--lockstep-timeout", str(SITL_LOCKSTEP_TIMEOUT_S)] if _lockstep(args)
                         else ["--speed", str(args.speed)]),
                       *(["--depth", "0.0"] if path in DEPTH_PATHS else []),
                       "--truth", str(run_dir / "truth.csv"), "--noise", args.noise,
                       "--seed", str(args.seed)],
                      log_path=run_dir / "sitl.log", lockstep=_lockstep(args))


def fly(path: str, args: argparse.Namespace, out: Path, *,
        offline: Callable[[], dict[str, Any]] | None = None,
        abort: threading.Event | None = None) -> PathResult:
    """Fly ``path`` with ``args.controller``: the SITL and the service as processes on free
    loopback ports (``out/<path>`` holds their logs, the truth and the recordings), the telemetry
    drained here, then the analysis. ``offline`` returns the offline reference
    (:func:`offline_reference`; computed here, after the flight, without it); ``abort`` set by
    another thread ends the flight early with :class:`FlightAbortedError`."""
    if abort is not None and abort.is_set():
        raise FlightAbortedError(f"{path}: not flown")
    run_dir = out / path
    truth_path = run_dir / "truth.csv"
    zport = free_tcp_port()
    phases = Phases()
    sitl = spawn_flight_sitl(path, args, out)
    wall0 = sitl.started
    depth = path in DEPTH_PATHS
    port = sitl_port(sitl)
    service = None
    sub = None
    try:
        service = start_service(
            ["--vehicle-address", f"127.0.0.1:{port}", "--vehicle", args.vehicle,
             "--controller", args.controller, "--mission", PATHS[path],
             "--zenoh-listen", f"tcp/127.0.0.1:{zport}", "--record", str(run_dir / "rec"),
             *(["--depth-mode", args.depth_mode] if depth else []),
             *([] if args.mcap else ["--no-mcap"])],
            log_path=run_dir / "service.log", lockstep=_lockstep(args))
        # imported once both processes are starting (it pulls in the core: about 1 s of CPU)
        from autopilot.telemetry.view import TelemetrySubscriber

        deadline = time.monotonic() + 20.0
        while sub is None and time.monotonic() < deadline and service.alive():
            if abort is not None and abort.is_set():
                raise FlightAbortedError(f"{path}: stopped before its flight")
            try:
                sub = TelemetrySubscriber(f"tcp/127.0.0.1:{zport}", f"uuv/{args.vehicle}")
            except Exception:  # Zenoh raises (in about a millisecond) until the endpoint listens
                time.sleep(0.02)
        if sub is None:
            raise RuntimeError("could not connect to the service's Zenoh endpoint"
                               + ("" if service.alive() else
                                  f" (the service exited: see {run_dir / 'service.log'})"))
        phases.start = time.monotonic() - wall0
        # lock-stepped, the pace is the machine's: budget it as at least 2x real time
        wall_budget = 30.0 + 3.0 * (args.duration + 5.0) / (2.0 if _lockstep(args) else args.speed)
        states, statuses, t_engaged = _collect(sub, args.duration + 1.0, time.monotonic() + wall_budget,
                                               service, abort)
        # the states from the first engaged one: how many came before depends on when the
        # subscriber connected, not on the flight
        states = [s for s in states if t_engaged is not None and s.t >= t_engaged]
        phases.fly = time.monotonic() - wall0 - phases.start
    finally:
        t_stop = time.monotonic()
        if sub is not None:
            sub.close()
        stop_all([p for p in (service, sitl) if p is not None])
        phases.stop = time.monotonic() - t_stop
    if abort is not None and abort.is_set():
        raise FlightAbortedError(f"{path}: stopped during its flight")
    if args.mcap:
        copy_mcap(run_dir / "rec", out / f"flight_{path}.mcap")
    wall = time.monotonic() - wall0
    t_analyse = time.monotonic()
    result = analyse(path, args, run_dir, truth_path, states, statuses, offline)
    phases.analyse = time.monotonic() - t_analyse
    result.wall_s = wall
    result.phases = phases
    return result


def copy_mcap(rec_dir: Path, target: Path) -> Path | None:
    """Copy the service's newest ``flight.mcap`` (``rec_dir/<stamp>/``) to ``target`` so the
    demo's folder holds one per path to open in Foxglove; None (and a note) if there is none."""
    import shutil

    found = sorted(rec_dir.glob("*/flight.mcap"))
    if not found:
        print(f"demo: no flight.mcap under {rec_dir}", file=sys.stderr)
        return None
    shutil.copyfile(found[-1], target)
    print(f"demo: {target} (open in Foxglove with docs/foxglove-layout.json)", file=sys.stderr)
    return target


def analyse(path: str, args: argparse.Namespace, run_dir: Path, truth_path: Path,
            states: list[Any], statuses: list[Any],
            offline: Callable[[], dict[str, Any]] | None = None) -> PathResult:
    """The live flight's figures (on the truth log, the cycle log, the telemetry) beside its
    offline reference: ``offline()`` if given (e.g. a worker process's result), else
    :func:`offline_reference` computed here."""
    cycles_files = sorted((run_dir / "rec").glob("*/cycles.csv"))
    if not cycles_files:
        raise RuntimeError(f"{run_dir}: the service wrote no cycle log")
    cyc = _read_csv(cycles_files[-1])
    truth = _read_csv(truth_path)
    engaged = np.flatnonzero(cyc["engaged"] > 0.5)
    if engaged.size == 0:
        raise RuntimeError(f"{path}: the service never engaged (see {run_dir}/service.log)")
    sel = slice(engaged[0], None)
    t = cyc["t"][sel]
    t_rel = t - t[0]
    keep = t_rel <= args.duration
    t, t_rel = t[keep], t_rel[keep]

    def col(name: str) -> np.ndarray:
        return cyc[name][sel][keep]

    x = np.interp(t, truth["t"], truth["x"])
    y = np.interp(t, truth["t"], truth["y"])
    psi = np.interp(t, truth["t"], np.unwrap(truth["psi"]))
    eta_true = np.stack([x, y, wrap_angle(psi)], -1)
    eta_ref = np.stack([col("x_ref"), col("y_ref"), col("psi_ref")], -1)
    vc = np.stack([col("u_c"), col("v_c"), col("r_c")], -1)
    tau = np.stack([col("tau_x"), col("tau_y"), col("tau_n")], -1)
    metrics = compute_metrics(t_rel, eta_true, eta_ref, vc, tau, settle=args.settle).as_json()
    depth_series: dict[str, np.ndarray] = {}
    if path in DEPTH_PATHS:
        if "z_ref" not in cyc or "depth" not in truth:
            raise RuntimeError(f"{path}: no depth in the cycle log or the truth ({run_dir})")
        z_ref, z_true = col("z_ref"), np.interp(t, truth["t"], truth["depth"])
        late = t_rel >= args.settle
        err = z_ref[late] - z_true[late]
        metrics["depth_rmse_after_settle"] = (float(np.sqrt(np.mean(err ** 2))) if np.all(np.isfinite(err))
                                              and err.size else math.nan)
        metrics["depth_err_max_after_settle"] = float(np.max(np.abs(err))) if err.size else math.nan
        depth_series = {"depth_ref": z_ref, "depth_true": z_true}
    est_err = np.hypot(col("x") - x, col("y") - y)
    seqs = [s.seq for s in states]
    # The rate is counted while engaged (before that the clock fit may not exist yet and the
    # service ticks on its own clock): samples per second of vehicle time.
    ts = [s.t for s in states if s.t >= t[0]]
    span = (ts[-1] - ts[0]) if len(ts) > 1 else 0.0
    status = statuses[-1] if statuses else None
    status_dict = ({"failsafe": list(status.failsafe), "counters": dict(status.counters),
                    "loop": dict(status.loop), "mode": status.mode} if status else {})
    series = {"t": t_rel, "eta_true": eta_true, "eta_ref": eta_ref, "tau": tau, "vc": vc,
              "err": np.hypot(eta_ref[:, 0] - x, eta_ref[:, 1] - y), **depth_series}
    reference = dict(offline() if offline is not None else offline_reference(path, args))
    smooth = live_smoothness(t, tau, states, run_dir, args, reference.pop("_thrust_range"))
    return PathResult(path, metrics, float(np.sqrt(np.mean(est_err ** 2))), len(states),
                      (len(ts) - 1) / span if span > 0 else 0.0,
                      bool(np.all(np.diff(seqs) > 0)) if len(seqs) > 1 else False, status_dict,
                      series, reference, args.controller, smooth,
                      depth_mode=args.depth_mode if path in DEPTH_PATHS else "off")


def live_smoothness(t: np.ndarray, tau: np.ndarray, states: list[Any], run_dir: Path,
                    args: argparse.Namespace, thrust_range: list[float]) -> dict[str, Any]:
    """The live flight's smoothness after the settle time (docs/smoothness.md): the commanded
    wrench on the cycle log, the sticks on the wire (the recorded tlog's MANUAL_CONTROL, on the
    vehicle's clock) and the law's terms' shares of the wrench's variation (from the telemetry's
    internals)."""
    from sim.metrics import STICK_REVERSAL_UNITS, reversal_amplitude, smoothness, term_shares, tlog_sticks

    start = float(t[0]) + args.settle
    out: dict[str, Any] = {"tau": smoothness(t, tau, reversal_amplitude(thrust_range), start).as_json()}
    tlogs = sorted((run_dir / "rec").glob("*/*.tlog"))
    if tlogs:
        ts, sticks = tlog_sticks(tlogs[-1], source_system=None)
        keep = (ts >= start) & (ts <= float(t[-1]))
        if np.count_nonzero(keep) > 2:
            out["sticks"] = smoothness(ts[keep], sticks[keep], STICK_REVERSAL_UNITS).as_json()
    with_terms = [s for s in states if s.t >= start and all(k in s.internals for k in _TERMS)]
    if len(with_terms) > 2:
        t_s = np.array([s.t for s in with_terms])
        # strictly increasing times only: a state at or before one already kept is dropped (a
        # repeated stamp, or a lock-stepped SITL's time-out under load putting one out of order)
        ok = t_s > np.concatenate([[-np.inf], np.maximum.accumulate(t_s)[:-1]])
        internals = {k: np.array([s.internals[k] for s in with_terms])[ok] for k in _TERMS}
        out["terms"] = term_shares(t_s[ok], internals)
    return out


_TERMS = ("tau_ff", "tau_accel", "tau_e", "tau_hydro", "tau_switch")


def offline_reference(path: str, args: argparse.Namespace) -> dict[str, Any]:
    """The study's metrics of the core the service flies, flown offline on the same path: the
    service's configuration with the demo's overrides, its measurement schedule, its output, and
    with ``--noise paper`` the SITL's noise (``sim.noise.SITL_NOISE``: the paper's measurement
    noise on what the vehicle reports, its variances in ODOMETRY, no process noise), with
    ``--noise bluerov2`` the SITL's sensor model (``sim.noise.SensorModel``, same seed) on the
    schedule's messages; beside them the same smoothness figures as the live flight's (``smoothness``)."""
    from autopilot.service.config import load_service_config
    from autopilot.service.wiring import build_autopilot
    from autopilot.state import Command
    from sim.metrics import STICK_REVERSAL_UNITS, reversal_amplitude, smoothness, term_shares, thrust_range
    from sim.noise import SITL_NOISE, sensor_model
    from sim.plant import PAPER_SENSOR_NOISE_VARIANCE
    from sim.runner import RunSetup, run_many
    from sim.schedule import MeasurementSchedule

    # a depth path's offline reference flies its horizontal channel (the offline plant is 3-DOF)
    config = load_service_config(None, {"vehicle": args.vehicle, "control.controller": args.controller,
                                        "mission.path": PATHS[path], "control.depth": "off"})
    core = build_autopilot(config)
    noise_name = getattr(args, "noise", "none")
    noisy = noise_name == "paper"
    seed = getattr(args, "seed", 0)
    if noise_name not in ("none", "paper"):   # a vehicle's sensors: the SITL's model, same seed
        sensors = sensor_model(noise_name, seed)
        schedule = MeasurementSchedule.from_streams(config.streams, sensors.variance, sensors)
    else:
        schedule = MeasurementSchedule.from_streams(config.streams,
                                                    PAPER_SENSOR_NOISE_VARIANCE if noisy else None)
    setup = RunSetup.of(core, noise=SITL_NOISE if noisy else None, seed=seed, schedule=schedule)
    log = run_many(config.model(), [setup], args.duration, 1.0 / config.rate)[0]
    out: dict[str, Any] = dict(log.metrics(args.settle).as_json())
    allocator = getattr(core.output, "allocator", None)
    ranges = (thrust_range(allocator) if allocator is not None else np.maximum(
        2.0 * np.max(np.abs(log.tau), axis=0), 1e-9)).tolist()
    start = float(log.t[0]) + args.settle
    # the law's command, as the live cycle log's tau (with an allocated output log.tau is achieved)
    tau_law = log.internals.get("tau_cmd", log.tau)
    smooth: dict[str, Any] = {"tau": smoothness(log.t, tau_law, reversal_amplitude(ranges), start).as_json()}
    commanded = log.internals.get("tau_cmd")
    if commanded is not None and getattr(core.output, "stage", None) is not None:
        # the sticks the core's output stage sends for the logged commands (it keeps no state)
        sticks = np.array([core.output.command(Command(vc, tau, {})).values[:3]
                           for vc, tau in zip(log.velocity_command, commanded, strict=True)]) * 1000.0
        if sticks.ndim == 2 and sticks.shape[1] == 3:
            smooth["sticks"] = smoothness(log.t, sticks, STICK_REVERSAL_UNITS, start).as_json()
    if all(k in log.internals for k in _TERMS):
        smooth["terms"] = term_shares(log.t, log.internals, start)
    out["smoothness"] = smooth
    out["_thrust_range"] = ranges
    return out


def write_plots(results: list[PathResult], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for r in results:
        s = r.series
        with_depth = "depth_true" in s
        fig, axes = plt.subplots(1, 4 if with_depth else 3, figsize=(20 if with_depth else 15, 4.5))
        axes[0].plot(s["eta_ref"][:, 1], s["eta_ref"][:, 0], "k--", label="reference")
        axes[0].plot(s["eta_true"][:, 1], s["eta_true"][:, 0], "r", label="vehicle (truth)")
        axes[0].set(xlabel="y east (m)", ylabel="x north (m)", title=f"{r.path}: trajectory")
        axes[0].axis("equal")
        axes[0].legend()
        axes[1].plot(s["t"], s["err"])
        axes[1].set(xlabel="t (s)", ylabel="position error (m)", title="tracking error (truth)",
                    yscale="log")
        for i, lab in enumerate(("X (N)", "Y (N)", "N (N m)")):
            axes[2].plot(s["t"], s["tau"][:, i], label=lab)
        axes[2].set(xlabel="t (s)", title="commanded tau")
        axes[2].legend()
        if with_depth:
            axes[3].plot(s["t"], s["depth_ref"], "k--", label="reference")
            axes[3].plot(s["t"], s["depth_true"], "b", label="vehicle (truth)")
            axes[3].set(xlabel="t (s)", ylabel="depth (m, down)", title=f"depth ({r.depth_mode})")
            axes[3].invert_yaxis()
            axes[3].legend()
        fig.tight_layout()
        f = out / f"demo_{r.path}.png"
        fig.savefig(f, dpi=90)
        plt.close(fig)
        files.append(f)
    return files


def format_report(results: list[PathResult], args: argparse.Namespace) -> str:
    def v3(x: object) -> str:
        return "[" + ", ".join(f"{float(v):.3g}" for v in x) + "]"  # type: ignore[attr-defined]

    lines = [f"## demo: {args.controller} on {args.vehicle} (SITL {_pace(args)}, "
             f"{args.duration:g} s per path; errors on the simulator's ground truth)", "",
             "| path | pos RMSE after settle (m) | depth RMSE after settle (m) | final error (m) | "
             "estimate RMSE (m) | vc_initial | tau_tv_per_s | tau_reversals_per_s | tau_peak | "
             "state samples (Hz, seq ok) | overruns | failsafe trips |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    offline = ["", "Offline reference: the same core, flown by `sim.runner` on the service's "
               "measurement schedule (no thruster lag, no network; a depth path's horizontal "
               "channel only, the offline plant being 3-DOF):", "",
               "| path | pos RMSE after settle (m) | final error (m) | tau_tv_per_s | "
               "tau_reversals_per_s | tau_peak |", "|---|---|---|---|---|---|"]
    for r in results:
        m = r.metrics
        c = r.status.get("counters", {})
        depth = (f"{float(m['depth_rmse_after_settle']):.3f} ({r.depth_mode})"  # type: ignore[arg-type]
                 if "depth_rmse_after_settle" in m else "-")
        lines.append(
            f"| {r.path} | {m['pos_rmse_after_settle']:.3f} | {depth} | {m['pos_err_final']:.3f} | "
            f"{r.estimate_rmse:.3f} | {v3(m['vc_initial'])} | {v3(m['tau_tv_per_s'])} | "
            f"{v3(m['tau_reversals_per_s'])} | {v3(m['tau_peak'])} | {r.state_samples} "
            f"({r.state_rate_hz:.0f} Hz of vehicle time while engaged, "
            f"{'yes' if r.seq_increasing else 'NO'}) | {c.get('overruns', '?')} | "
            f"{c.get('failsafe_trips', '?')} |")
        o = r.offline
        offline.append(f"| {r.path} | {o['pos_rmse_after_settle']:.3f} | {o['pos_err_final']:.3f} | "
                       f"{v3(o['tau_tv_per_s'])} | {v3(o['tau_reversals_per_s'])} | {v3(o['tau_peak'])} |")
    pace = ("lock-stepped (sim --lockstep, run --lockstep)" if _lockstep(args)
            else f"SITL at x{args.speed:g}, on its own clock")
    timing = ["", f"Timing ({pace}): " + "; ".join(
        f"{r.path}: {r.status.get('counters', {}).get('overruns', '?')} missed cycles, "
        f"{r.wall_s:.1f} s wall for {args.duration:g} s of mission" for r in results)
        + (f"; every flight with its analysis: {args.flights_wall_s:.1f} s wall, "
           f"{args.flights_jobs} at once" if getattr(args, "flights_wall_s", None) else "")]
    return "\n".join(lines + offline + timing)


def _record(r: PathResult) -> dict[str, Any]:
    """One flight's JSON record: the study's metrics on the truth, the estimate's error, the
    service's status, the smoothness figures, and the offline reference with the same."""
    return {**r.metrics, "law": r.law, "wall_s": r.wall_s, "estimate_rmse": r.estimate_rmse,
            "state_samples": r.state_samples, "status": r.status, "smoothness": r.smooth,
            "offline_reference": r.offline, "offline_over_live": offline_over_live(r),
            **({"wall_phases": r.phases.as_json()} if r.phases is not None else {})}


def offline_over_live(r: PathResult) -> dict[str, list[float] | float]:
    """The offline prediction divided by the live figure, per axis (1 = a perfect prediction):
    wrench and stick total variation per second, the tracking RMSE after the settle time."""
    live, off = r.smooth or {}, r.offline.get("smoothness", {})

    def ratio(a: object, b: object) -> list[float] | float:
        x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        q = np.where(np.abs(y) > 0, x / np.where(y == 0, 1.0, y), np.nan)
        return float(q) if q.ndim == 0 else [float(v) for v in q]

    out: dict[str, list[float] | float] = {"pos_rmse_after_settle": ratio(
        r.offline["pos_rmse_after_settle"], r.metrics["pos_rmse_after_settle"])}
    for key in ("tau", "sticks"):
        if key in live and key in off:
            out[f"{key}_tv_per_s"] = ratio(off[key]["tv_per_s"], live[key]["tv_per_s"])
    return out


def format_smoothness(results: list[PathResult], args: argparse.Namespace) -> str:
    """The smoothness table (docs/smoothness.md): per law and path, live and offline."""
    def v3(x: object) -> str:
        return "[" + ", ".join(f"{float(v):.3g}" for v in x) + "]"  # type: ignore[attr-defined]

    lines = ["", f"Smoothness after {args.settle:g} s (noise: {args.noise}): wrench TV (N/s, N/s, "
             "N m/s) and reversals of at least 1 % of the axis's thrust range per s (raw sign "
             "changes beside); sticks on the wire (MANUAL_CONTROL, 1/1000 of travel): TV per s, "
             "reversals of swings >= 10 per s, sign changes among steps >= 10 per s:", "",
             "| law | path | run | pos RMSE (m) | tau TV/s | tau reversals/s | raw | stick TV/s | "
             "stick reversals/s | among steps/s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        for run_name, m, sm in (("live", r.metrics, r.smooth or {}),
                                ("offline", r.offline, r.offline.get("smoothness", {}))):
            cells = [r.law, r.path, run_name, f"{float(m['pos_rmse_after_settle']):.3f}"]  # type: ignore[arg-type]
            for key, columns in (("tau", ("tv_per_s", "reversals_per_s", "raw_reversals_per_s")),
                                 ("sticks", ("tv_per_s", "reversals_per_s", "step_reversals_per_s"))):
                fig = sm.get(key)
                cells += [v3(fig[c]) for c in columns] if fig else ["-"] * len(columns)
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


def _jobs(args: argparse.Namespace, flights: int) -> int:
    """Flights at once: ``--jobs``, else one per core in lockstep (a lock-stepped pair alternates
    its two processes, so about one core each, and lock-stepped flights do not depend on the
    load), one with ``--realtime`` (on its own clock a flight's timing shows the machine's load)."""
    jobs = getattr(args, "jobs", None) or (_cores() if _lockstep(args) else 1)
    return max(1, min(jobs, flights))


def _uses_worker(args: argparse.Namespace) -> bool:
    """Whether the offline references fly in a worker process (:func:`_offline_worker`)."""
    return _lockstep(args) and "fork" in multiprocessing.get_all_start_methods()


@contextlib.contextmanager
def _offline_worker(args: argparse.Namespace) -> Iterator[ProcessPoolExecutor | None]:
    """In lockstep, one worker process for the offline references and the plots, so that they
    run while the flights fly instead of after each: forked here, before the demo starts any
    thread, with nothing heavy imported yet (it imports what the offline runs need while the
    SITLs and the services start). None (all in this process, after each flight, as with one
    flight at a time) with ``--realtime``, where nothing else should load the machine while a
    flight keeps its own clock, or where fork is not available."""
    if not _uses_worker(args):
        yield None
        return
    worker = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork"),
                                 initializer=_worker_init)
    try:
        yield worker
    except BaseException:
        _terminate(worker)
        raise
    finally:
        worker.shutdown(wait=True, cancel_futures=True)


def _worker_init() -> None:
    """The worker's initializer: a lower priority (nice 5), so that the lock-stepped flights,
    the critical path, keep the cores and the offline runs fill the gaps; and Ctrl-C (it reaches
    the whole process group) ignored: the demo ends the worker itself (:func:`_terminate`)."""
    with contextlib.suppress(OSError, AttributeError):
        os.nice(5)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _terminate(worker: ProcessPoolExecutor | None) -> None:
    """End ``worker``'s process now (a flight failed: its offline run in progress is not
    wanted); ProcessPoolExecutor has no public way before Python 3.14."""
    if worker is not None:
        for process in list((getattr(worker, "_processes", None) or {}).values()):
            process.terminate()


def _with_law(args: argparse.Namespace, law: str) -> argparse.Namespace:
    """A copy of ``args`` flying ``law`` (each concurrent flight has its own)."""
    return argparse.Namespace(**{**vars(args), "controller": law})


def _warm_plots() -> None:
    """Import matplotlib (Agg) in the worker while the flights fly (about 1 s off the tail)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot


def fly_all(plan: list[tuple[str, str, Path]], args: argparse.Namespace,
            worker: ProcessPoolExecutor | None = None,
            on_result: Callable[[PathResult], None] | None = None) -> list[PathResult] | None:
    """Fly every ``(law, path, folder)`` of ``plan``, :func:`_jobs` at once (each flight its own
    SITL + service pair on its own free ports, in its own thread here), the offline references
    in ``worker`` meanwhile; ``on_result`` sees each result as it comes. Returns the results in
    ``plan``'s order, or None if a flight failed (each failure reported on stderr; the other
    flights are stopped)."""
    jobs = _jobs(args, len(plan))
    abort = threading.Event()
    offline: list[Callable[[], dict[str, Any]] | None] = [
        worker.submit(offline_reference, path, _with_law(args, law)).result if worker else None
        for law, path, _ in plan]
    if worker is not None:
        worker.submit(_warm_plots)

    def one(i: int) -> PathResult:
        law, path, where = plan[i]
        if not abort.is_set():  # one write, so that the flights' lines do not interleave
            sys.stderr.write(f"demo: flying {path} with {law} ({args.duration:g} s, {_pace(args)}"
                             f"{f', {jobs} flights at once' if jobs > 1 else ''}) ...\n")
        return fly(path, _with_law(args, law), where, offline=offline[i], abort=abort)

    results: list[PathResult | None] = [None] * len(plan)
    failed = False
    with ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="demo-flight") as pool:
        futures = {pool.submit(one, i): i for i in range(len(plan))}
        try:
            for future in as_completed(futures):
                i = futures[future]
                law, path, _ = plan[i]
                try:
                    result = results[i] = future.result()
                    if on_result is not None and not failed:
                        on_result(result)
                except FlightAbortedError:
                    print(f"demo: {path} with {law} stopped: another flight failed", file=sys.stderr)
                except RuntimeError as exc:
                    print(f"demo: {path} with {law} failed: {exc}", file=sys.stderr)
                    failed = True
                    abort.set()
        except BaseException:  # an unexpected error or Ctrl-C: stop the other flights, then raise
            abort.set()
            raise
    if failed:
        return None
    return [r for r in results if r is not None]


def run(args: argparse.Namespace) -> int:
    paths = [p.strip() for p in args.paths.split(",") if p.strip()]
    unknown = [p for p in paths if p not in PATHS]
    if unknown or not paths:
        print(f"unknown path(s) {unknown}; choose from {', '.join(PATHS)}", file=sys.stderr)
        return 2
    if args.duration is None:
        args.duration = max(PATH_DURATION_S.get(p, DEFAULT_DURATION_S) for p in paths)
    for name in ("duration", "speed"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            print(f"--{name} must be a finite number > 0, got {value}", file=sys.stderr)
            return 2
    if not (math.isfinite(args.depth_bound) and args.depth_bound > 0):
        print(f"--depth-bound must be a finite number > 0, got {args.depth_bound}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.settle) and args.settle >= 0):
        print(f"--settle must be a finite number of seconds >= 0, got {args.settle}", file=sys.stderr)
        return 2
    if args.settle >= args.duration:
        # as compare does: a settle time at or past the end still leaves an after-settle RMSE
        half = args.duration / 2.0
        print(f"demo: settle time {args.settle:g} s is not before the end of the {args.duration:g} s "
              f"flights: using {half:g} s", file=sys.stderr)
        args.settle = half
    jobs = getattr(args, "jobs", None)
    if jobs is not None and jobs < 1:
        print(f"--jobs must be at least 1, got {jobs}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    laws = [law.strip() for law in args.laws.split(",") if law.strip()] or [args.controller]
    main_law = laws[0]
    # (law, path, folder): another law's flights get their own folder (logs, truth) inside --out
    plan = [(law, p, out if law == main_law else out / law.replace("+", "_")) for law in laws for p in paths]
    _warm_kernels()
    with _offline_worker(args) as worker:
        return _fly_and_report(plan, args, out, laws, paths, worker)


def _warm_kernels() -> None:
    """On a cold kernel cache (the first run after an install or a change of a kernel), compile
    the kernels once here, before the flights: otherwise every service and SITL process would
    compile them at once, for tens of seconds, while the demo waits for their endpoints."""
    from autopilot import jit

    if jit.is_warm():
        return
    print("demo: compiling the kernels once (numba; cached for later runs) ...", file=sys.stderr)
    t0 = time.monotonic()
    jit.warm()
    print(f"demo: kernels compiled in {time.monotonic() - t0:.1f} s", file=sys.stderr)


def _fly_and_report(plan: list[tuple[str, str, Path]], args: argparse.Namespace, out: Path,
                    laws: list[str], paths: list[str], worker: ProcessPoolExecutor | None) -> int:
    main_law = laws[0]
    wall0 = time.monotonic()
    plots: dict[str, Future[list[Path]]] = {}

    def plot(r: PathResult) -> None:  # the main law's plots, in the worker as each flight ends
        if worker is not None and r.law == main_law:
            plots[r.path] = worker.submit(write_plots, [r], out)

    flown = fly_all(plan, args, worker, plot)
    if flown is None:
        _terminate(worker)
        return 1
    args.flights_wall_s, args.flights_jobs = time.monotonic() - wall0, _jobs(args, len(plan))
    results = [r for r in flown if r.law == main_law]
    others = [r for r in flown if r.law != main_law]
    args.controller = main_law
    print(format_report(results, args))
    print(format_smoothness(results + others, args))
    files = ([f for r in results for f in plots[r.path].result()] if worker is not None
             else write_plots(results, out))
    report: dict[str, Any] = {r.path: _record(r) for r in results}
    if others:
        report["other_laws"] = {law: {r.path: _record(r) for r in others if r.law == law}
                                for law in laws[1:]}
    (out / "demo.json").write_text(json.dumps(report, indent=2))
    ok = all(r.metrics["pos_rmse_after_settle"] < args.bound for r in results)
    depth_ok = all(float(r.metrics["depth_rmse_after_settle"]) < args.depth_bound  # type: ignore[arg-type]
                   for r in results if "depth_rmse_after_settle" in r.metrics)
    print(f"\nplots: {', '.join(str(f) for f in files)}; report: {out / 'demo.json'}")
    print(f"tracking {'holds' if ok else 'FAILED'}: every path's RMSE after {args.settle:g} s "
          f"{'<' if ok else 'not <'} {args.bound:g} m")
    if any(p in DEPTH_PATHS for p in paths):
        print(f"depth {'holds' if depth_ok else 'FAILED'} ({args.depth_mode}): every depth path's depth "
              f"RMSE after {args.settle:g} s {'<' if depth_ok else 'not <'} {args.depth_bound:g} m")
    return 0 if ok and depth_ok else 1
