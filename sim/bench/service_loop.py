"""Benchmarks of the companion service's hot path (issue 6, "Performance").

Cheap cases (``uuv-autopilot bench service_loop``, ``CASES``), all offline, no sockets:

- ``control cycle``: one full cycle as the service runs it: fuse one ATTITUDE (and every second
  cycle one LOCAL_POSITION_NED) decoded from MAVLink, ``estimate_at`` the cycle time, the mission
  reference (paper circle, §4.2), the hybrid law BB+BSMC (eq. 6-18), the allocation, the
  MANUAL_CONTROL output stage and its pack, and the telemetry state sample encoded to JSON;
- the same cycle's pieces on their own, so the table shows where the time goes.

Process level (``python -m sim.bench.service_loop [--seconds S] [--rates 100,200,400,800]``,
:func:`measure_service`): the service as a subprocess (``python -m autopilot run``) against a
*fake vehicle* in this process, a UDP socket that answers like ArduSub (HEARTBEAT armed in
MANUAL at 1 Hz, ATTITUDE at 100 Hz and LOCAL_POSITION_NED at 50 Hz, stamped on its own clock):

- latency from a state message leaving the fake vehicle to the next MANUAL_CONTROL arriving
  back (median, p99; loopback UDP both ways included);
- loop timing jitter at 100 Hz: p50/p99 of the service's ``cycles.csv`` ``lateness_ms``;
- for each rate (``control.rate`` in a temporary YAML config), the share of missed cycles
  (gaps in the cycle times of ``cycles.csv``); the highest rate with < 1 % is reported;
- CPU share (utime + stime from ``/proc/<pid>/stat`` over the window) and resident memory
  (``VmRSS`` from ``/proc/<pid>/status``) of the service process, against the fake vehicle and
  flying the SITL vehicle as in the demo (:func:`measure_demo_load`).

Latency is given twice: as the fake vehicle sees it (state sent -> next MANUAL_CONTROL received,
loopback UDP both ways) and inside the service (its .tlog stamps: state received -> MANUAL_CONTROL
sent).

Issue 12 (``main``'s default: ``--only answer,relay,1khz,demo``), each pair measured in the same run:

- ``answer``: the service in this process against a fake vehicle (ATTITUDE every 10 ms): the time
  from a state being handled to the setpoint that *answers* it (the first cycle that had it)
  leaving, and the share of cycles that had the state stamped at their own deadline, timer-only
  and state-triggered (:func:`measure_answer_latency`);

- ``relay``: the state -> setpoint latency through a UDP relay (:class:`Relay`) between the SITL
  (real time, default streams: ATTITUDE at 50 Hz) and the service at 100 Hz: from an ATTITUDE
  leaving the relay for the service to the next MANUAL_CONTROL reaching the relay, p50 / p99 over
  >= 1000 ATTITUDEs, with the timer-only loop (``control.state_trigger: false``, before issue 12)
  and with state-triggered cycles, back to back;
- ``1khz``: the service at ``control.rate`` 1000 against the SITL at real time, the share of
  missed cycles (gaps in ``cycles.csv``) and the lateness;
- ``relay`` and ``1khz`` again with each tuning asked for, a row each: ``--realtime-priority``
  (SCHED_FIFO) and ``--cpu-wake-latency`` (the PM QoS request, ``control.cpu_wake_latency``; 0 s
  by default where ``/dev/cpu_dma_latency`` is writable, docs/performance.md "Idle cores");
- ``demo``: ``uuv-autopilot demo`` lock-stepped and ``--realtime`` (x5): missed cycles and wall
  time per path (its ``demo.json``).
"""

from __future__ import annotations

import argparse
import math
import os
import select
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.config import config_file
from autopilot.core.output import AllocatedOutput
from autopilot.link.decode import decode_measurements
from autopilot.service.config import load_service_config
from autopilot.service.cpu_latency import DEVICE as CPU_LATENCY_DEVICE
from autopilot.service.wiring import build_autopilot
from autopilot.telemetry.schema import StateSample, encode_state
from autopilot.vehicle.model import wrap_angle_float
from sim.bench import Case
from sim.processes import free_tcp_port, stop_popen

ROOT = Path(__file__).resolve().parents[2]
PERIOD = 0.01  # s, the default 100 Hz loop


# ----------------------------------------------------------------------------- offline cycle

class _Cycle:
    """The service's per-cycle work: the core it builds (``build_autopilot``) stepped on decoded
    MAVLink, its setpoint packed, the telemetry sample encoded."""

    def __init__(self) -> None:
        cfg = load_service_config(overrides={"recording.directory": "", "telemetry.enabled": False})
        self.core = build_autopilot(cfg)
        self.core.start_requests()  # the vehicle does what the service asks at start
        self.core.observe_vehicle(armed=True, mode=int(cfg.output.mode))
        self.tx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=191)
        self.vehicle = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx = mavlink2.MAVLink(None)
        self.k = 0
        for _ in range(20):  # initialise the estimator with a position and a heading fix
            self._fuse(self.k * PERIOD)
            self.k += 1
        self.core.step(self.k * PERIOD, PERIOD)  # engage

    def _fuse(self, t: float) -> None:
        """One cycle's inbound traffic: ATTITUDE every cycle, LOCAL_POSITION_NED every second one."""
        ms = round(t * 1000.0)
        psi = 0.1 * t
        heading = wrap_angle_float(psi)
        msgs = [mavlink2.MAVLink_attitude_message(ms, 0.0, 0.0, heading, 0.0, 0.0, 0.1)]
        if self.k % 2 == 0:
            msgs.append(mavlink2.MAVLink_local_position_ned_message(
                ms, 5.0 * math.cos(0.1 * t), 7.0 + 5.0 * math.sin(0.1 * t), 5.0, -0.5 * math.sin(0.1 * t),
                0.5 * math.cos(0.1 * t), 0.0))
        for msg in msgs:
            for parsed in self.rx.parse_buffer(msg.pack(self.vehicle)) or []:
                for m in decode_measurements(parsed).measurements:
                    self.core.add_measurement(m)

    def step(self) -> bytes:
        t = self.k * PERIOD
        self._fuse(t - 0.003)  # the measurements arrive a little before the deadline
        r = self.core.step(t, PERIOD)
        assert r.estimate is not None and r.reference is not None and r.command is not None
        assert r.setpoint.message is not None
        packet = r.setpoint.message.pack(self.tx)
        est, ref, command = r.estimate, r.reference, r.command
        internals = {k: np.asarray(v, dtype=float) for k, v in command.internals.items() if np.size(v) == 3}
        encode_state(StateSample(t=t, seq=self.k, eta=est.eta, nu=est.nu, eta_ref=ref.eta,
                                 eta_ref_dot=ref.eta_dot, error=ref.eta - est.eta, v_c=command.velocity,
                                 tau=command.tau, thrust=r.setpoint.thrusts,
                                 output=np.asarray(r.setpoint.values, dtype=float), internals=internals))
        self.k += 1
        return packet



def _p50_p99(values: np.ndarray) -> tuple[float, float]:
    """The median and 99th percentile of ``values`` (NaN, NaN when there are none)."""
    if not values.size:
        return math.nan, math.nan
    p50, p99 = np.percentile(values, [50, 99])
    return float(p50), float(p99)

def _cycle_case() -> Callable[[], object]:
    return _Cycle().step


def _piece(name: str) -> Callable[[], Callable[[], object]]:
    def setup() -> Callable[[], object]:
        c = _Cycle()
        for _ in range(50):
            c.step()
        t = c.k * PERIOD
        core = c.core
        assert core.estimator is not None and isinstance(core.output, AllocatedOutput)
        est = core.estimator.estimate_at(t)
        ref = core.mission.reference(t)
        command = core.controller.step(est, ref, PERIOD)
        allocator, stage = core.output.allocator, core.output.stage
        allocation = allocator.allocate(command.tau)
        estimator = core.estimator
        pieces: dict[str, Callable[[], object]] = {
            "estimate_at": lambda: estimator.estimate_at(t),
            "mission": lambda: core.mission.reference(t),
            "controller": lambda: core.controller.step(est, ref, PERIOD),
            "allocation": lambda: allocator.allocate(command.tau),
            "output": lambda: stage.setpoint(allocation).message.pack(c.tx),  # type: ignore[union-attr]
        }
        return pieces[name]
    return setup


CASES: list[Case] = [
    Case("control cycle (fuse + estimate + mission + BB+BSMC + allocate + output + telemetry)",
         _cycle_case, unit="cycle"),
    *(Case(f"cycle piece: {name}", _piece(name), unit="call")
      for name in ("estimate_at", "mission", "controller", "allocation", "output")),
]


# ------------------------------------------------------------------------- process level

def _cpu_seconds(pid: int) -> float:
    stat = Path(f"/proc/{pid}/stat").read_text()
    fields = stat[stat.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


@dataclass(frozen=True)
class RateResult:
    rate_hz: float
    cycles: int
    missed: int
    lateness_p50_ms: float
    lateness_p99_ms: float
    latency_p50_ms: float
    latency_p99_ms: float
    internal_p50_ms: float
    internal_p99_ms: float
    cpu_share: float
    rss_mib: float

    @property
    def missed_share(self) -> float:
        return self.missed / max(1, self.cycles + self.missed)


class FakeVehicle:
    """A UDP socket that plays ArduSub for the service: heartbeat armed in MANUAL, state streams."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = int(self.sock.getsockname()[1])
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx = mavlink2.MAVLink(None)
        self.rx.robust_parsing = True
        self.peer: tuple[str, int] | None = None

    def _send(self, msg: mavlink2.MAVLink_message) -> float:
        if self.peer is None:
            return math.nan
        self.sock.sendto(msg.pack(self.mav), self.peer)
        return time.perf_counter()

    def fly(self, seconds: float) -> list[float]:
        """Serve for ``seconds`` s; returns the latencies (s) from each state message sent to the
        first MANUAL_CONTROL that arrives after it."""
        t0 = time.perf_counter()
        k = 0
        last_state_sent = math.nan
        last_hb = -math.inf
        latencies: list[float] = []
        answered = True
        while True:
            deadline = t0 + k * PERIOD
            now = time.perf_counter()
            if now > t0 + seconds:
                break
            while now < deadline:
                ready, _, _ = select.select([self.sock], [], [], deadline - now)
                if ready:
                    while True:
                        try:
                            data, addr = self.sock.recvfrom(65535)
                        except BlockingIOError:
                            break
                        arrived = time.perf_counter()
                        self.peer = addr
                        for msg in self.rx.parse_buffer(data) or []:
                            if msg.get_type() == "MANUAL_CONTROL" and not answered:
                                latencies.append(arrived - last_state_sent)
                                answered = True
                now = time.perf_counter()
            if now - last_hb >= 1.0:
                last_hb = now
                self._send(mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
                    19, mavlink2.MAV_STATE_ACTIVE, 3))
            t = k * PERIOD
            ms = round(t * 1000.0)
            self._send(mavlink2.MAVLink_attitude_message(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            if k % 2 == 0:
                self._send(mavlink2.MAVLink_local_position_ned_message(ms, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0))
            last_state_sent = time.perf_counter()
            answered = False
            k += 1
        return latencies

    def close(self) -> None:
        self.sock.close()


def _tlog_records(path: Path) -> list[tuple[float, int, int]]:
    """(wall time s, source system, message id) of every packet in a .tlog (8-byte big-endian us
    stamp + one raw MAVLink 1 or 2 packet per record)."""
    data = path.read_bytes()
    out, i = [], 0
    while i + 8 + 8 <= len(data):
        stamp = int.from_bytes(data[i:i + 8], "big") / 1e6
        p = i + 8
        if data[p] == mavlink2.PROTOCOL_MARKER_V2:
            n = data[p + 1]
            size = 12 + n + (13 if data[p + 2] & mavlink2.MAVLINK_IFLAG_SIGNED else 0)
            src, msgid = data[p + 5], int.from_bytes(data[p + 7:p + 10], "little")
        elif data[p] == mavlink2.PROTOCOL_MARKER_V1:
            n = data[p + 1]
            size = 8 + n
            src, msgid = data[p + 3], data[p + 5]
        else:
            break
        out.append((stamp, src, msgid))
        i = p + size
    return out


_STATE_IDS = (mavlink2.MAVLINK_MSG_ID_ATTITUDE, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED)


def _internal_latencies(tlog: Path, since: float) -> np.ndarray:
    """From the service's own tlog: for each MANUAL_CONTROL sent, the time (s) since the newest
    ATTITUDE / LOCAL_POSITION_NED received (both stamped by the service as they pass the link)."""
    last_in = math.nan
    out = []
    for stamp, src, msgid in _tlog_records(tlog):
        if src == 1 and msgid in _STATE_IDS:
            last_in = stamp
        elif src != 1 and msgid == mavlink2.MAVLINK_MSG_ID_MANUAL_CONTROL and stamp >= since:
            out.append(stamp - last_in)
    arr = np.asarray(out)
    return arr[np.isfinite(arr)]


def _config_for_rate(rate: float, tmp: Path) -> Path:
    data = yaml.safe_load(config_file("service.yaml").read_text())
    data["control"]["rate"] = float(rate)
    path = tmp / f"service-{int(rate)}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def measure_rate(rate: float, seconds: float = 8.0, settle: float = 3.0) -> RateResult:
    """Service at ``rate`` Hz against the fake vehicle for ``seconds`` s (the first ``settle`` s
    are start-up and not measured)."""
    tmp = Path(tempfile.mkdtemp(prefix="uuv-bench-"))
    vehicle = FakeVehicle()
    zport = free_tcp_port()
    err = (tmp / "service.err").open("w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "run", "--config", str(_config_for_rate(rate, tmp)),
         "--vehicle-address", f"127.0.0.1:{vehicle.port}", "--record", str(tmp / "rec"),
         "--zenoh-listen", f"tcp/127.0.0.1:{zport}", "--duration", str(seconds + 10.0)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err)
    try:
        # The service talks first (udpout): wait for its first datagram to learn its address.
        ready, _, _ = select.select([vehicle.sock], [], [], 30.0)
        if not ready:
            raise RuntimeError(f"the service sent nothing in 30 s: {(tmp / 'service.err').read_text()}")
        _, vehicle.peer = vehicle.sock.recvfrom(65535)
        vehicle.fly(settle)  # start-up: handshake, estimator initialisation, engage
        measured_from = time.time()
        cpu0, wall0 = _cpu_seconds(proc.pid), time.perf_counter()
        latencies = vehicle.fly(seconds - settle)
        cpu_share = (_cpu_seconds(proc.pid) - cpu0) / (time.perf_counter() - wall0)
        rss = _rss_mib(proc.pid)
    finally:
        stop_popen(proc, signal.SIGTERM)
        err.close()
        vehicle.close()
    run = sorted((tmp / "rec").iterdir())[-1]
    internal = _internal_latencies(run / "service.tlog", measured_from) * 1e3
    d = np.genfromtxt(run / "cycles.csv", delimiter=",", names=True)
    engaged = d[d["engaged"] > 0.5]
    t = engaged["t"]
    gaps = np.diff(t)
    period = 1.0 / rate
    missed = int(np.sum(np.maximum(0, np.round(gaps / period) - 1)))
    lateness = engaged["lateness_ms"]
    lat = np.asarray(latencies) * 1e3
    shutil.rmtree(tmp, ignore_errors=True)
    return RateResult(rate, len(t), missed,
                      *_p50_p99(lateness),
                      *_p50_p99(lat),
                      *_p50_p99(internal),
                      cpu_share, rss)


def measure_service(rates: Sequence[float] = (100.0, 200.0, 400.0, 800.0),
                    seconds: float = 8.0) -> list[RateResult]:
    """One :func:`measure_rate` per rate; stops after the first rate with >= 1 % missed cycles."""
    results = []
    for rate in rates:
        r = measure_rate(rate, seconds)
        results.append(r)
        if r.missed_share >= 0.01:
            break
    return results


@dataclass(frozen=True)
class DemoLoad:
    seconds: float
    cpu_share: float
    rss_mib: float
    sitl_cpu_share: float


def measure_demo_load(seconds: float = 10.0, settle: float = 4.0) -> DemoLoad:
    """CPU share and resident memory of the service flying the SITL vehicle round the paper
    circle at real time with Zenoh telemetry on, as in the demo (no subscriber)."""
    tmp = Path(tempfile.mkdtemp(prefix="uuv-bench-demo-"))
    sitl = subprocess.Popen([sys.executable, "-m", "autopilot", "sim", "--listen", "127.0.0.1:0"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    service = None
    try:
        assert sitl.stdout is not None  # stdout=PIPE
        ready, _, _ = select.select([sitl.stdout], [], [], 30.0)
        line = sitl.stdout.readline() if ready and sitl.stdout else ""
        port = int(line.rsplit(":", 1)[-1]) if "listening" in line else 0
        if not port:
            raise RuntimeError(f"SITL did not start: {line!r}")
        service = subprocess.Popen(
            [sys.executable, "-m", "autopilot", "run", "--vehicle-address", f"127.0.0.1:{port}",
             "--record", str(tmp / "rec"), "--duration", str(seconds + settle + 10.0),
             "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(settle)
        c0, s0, w0 = _cpu_seconds(service.pid), _cpu_seconds(sitl.pid), time.perf_counter()
        time.sleep(seconds)
        wall = time.perf_counter() - w0
        load = DemoLoad(seconds, (_cpu_seconds(service.pid) - c0) / wall, _rss_mib(service.pid),
                        (_cpu_seconds(sitl.pid) - s0) / wall)
    finally:
        for proc in (service, sitl):
            if proc is None:
                continue
            stop_popen(proc, signal.SIGTERM)
        if sitl.stdout:
            sitl.stdout.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return load


def format_results(results: Sequence[RateResult]) -> str:
    lines = ["| rate Hz | engaged cycles | missed | missed % | lateness p50 / p99 ms | "
             "state sent -> setpoint back p50 / p99 ms (UDP, fake vehicle) | "
             "state in -> setpoint out p50 / p99 ms (service tlog) | CPU % | RSS MiB |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r.rate_hz:.0f} | {r.cycles} | {r.missed} | {100 * r.missed_share:.2f} | "
                     f"{r.lateness_p50_ms:.2f} / {r.lateness_p99_ms:.2f} | "
                     f"{r.latency_p50_ms:.2f} / {r.latency_p99_ms:.2f} | "
                     f"{r.internal_p50_ms:.2f} / {r.internal_p99_ms:.2f} | {100 * r.cpu_share:.0f} | "
                     f"{r.rss_mib:.0f} |")
    held = [r.rate_hz for r in results if r.missed_share < 0.01]
    lines.append(f"\nhighest rate held with < 1 % missed cycles: {max(held):.0f} Hz" if held
                 else "\nno rate held with < 1 % missed cycles")
    return "\n".join(lines)


# ------------------------------------------------------------------------------- issue 12

_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)   # Linux: kernel receive stamps (timespec)
_TIMESPEC = struct.Struct("@qq")

class Relay:
    """A UDP relay on loopback between the service (udpout to :attr:`port`) and a vehicle at
    ``vehicle``: every datagram is forwarded both ways, and the latency from each ATTITUDE sent on
    to the service to the first MANUAL_CONTROL that comes back after it is recorded (a MAVLink 2
    header's message id is read in place; nothing is parsed on the timed path).

    The figure is the service's alone, counted honestly: an ATTITUDE is stamped (wall clock, s)
    just *before* the relay's ``sendto`` puts it in the service's socket (loopback delivers in
    the sender's call, so the service may even have handled it before that call returns), and a
    MANUAL_CONTROL by the kernel as it lands in the relay's socket (``SO_TIMESTAMPNS``: the
    moment the service's ``sendto`` delivered it), so neither the relay's own wake-up nor its
    turn at the CPU counts. Where the kernel gives no stamp the relay's clock on reading is used
    (later: an upper bound)."""

    def __init__(self, vehicle: tuple[str, int]) -> None:
        self.vehicle = vehicle
        self.to_service = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_service.bind(("127.0.0.1", 0))
        try:
            self.to_service.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
            self.kernel_stamps = True
        except OSError:
            self.kernel_stamps = False
        self.to_vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_vehicle.bind(("127.0.0.1", 0))
        self.port = int(self.to_service.getsockname()[1])
        self.service: tuple[str, int] | None = None
        self.latencies: list[float] = []
        self.unanswered = 0
        self.recording = False
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True, name="relay")
        self._thread.start()

    @staticmethod
    def _ids(data: bytes) -> list[int]:
        out, i = [], 0
        while i + 10 <= len(data):
            if data[i] == mavlink2.PROTOCOL_MARKER_V2:
                n = data[i + 1]
                out.append(int.from_bytes(data[i + 7:i + 10], "little"))
                i += 12 + n + (13 if data[i + 2] & mavlink2.MAVLINK_IFLAG_SIGNED else 0)
            elif data[i] == mavlink2.PROTOCOL_MARKER_V1:
                out.append(data[i + 5])
                i += 8 + data[i + 1]
            else:
                break
        return out

    @staticmethod
    def _kernel_stamp(ancdata: list[tuple[int, int, bytes]]) -> float | None:
        """The SO_TIMESTAMPNS receive time (s, wall clock) in a ``recvmsg`` answer, if any."""
        for level, kind, payload in ancdata:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(payload) >= 16:
                sec, nsec = _TIMESPEC.unpack_from(payload)
                return sec + nsec * 1e-9
        return None

    def _run(self) -> None:
        pending: float | None = None
        socks = [self.to_service, self.to_vehicle]
        while not self._stop:
            ready, _, _ = select.select(socks, [], [], 0.1)
            for sock in ready:
                try:
                    if sock is self.to_service:
                        data, anc, _, addr = sock.recvmsg(65535, 256)
                    else:
                        data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.to_service:   # from the service: on to the vehicle
                    arrived = self._kernel_stamp(anc) if self.kernel_stamps else None
                    if arrived is None:
                        arrived = time.time()
                    self.service = addr
                    self.to_vehicle.sendto(data, self.vehicle)
                    if pending is not None and mavlink2.MAVLINK_MSG_ID_MANUAL_CONTROL in self._ids(data):
                        if self.recording:
                            self.latencies.append(arrived - pending)
                        pending = None
                elif self.service is not None:   # from the vehicle: on to the service
                    is_state = mavlink2.MAVLINK_MSG_ID_ATTITUDE in self._ids(data)
                    sent = time.time()
                    self.to_service.sendto(data, self.service)
                    if is_state:
                        if pending is not None and self.recording:
                            self.unanswered += 1
                        pending = sent

    def close(self) -> None:
        self._stop = True
        self._thread.join(2.0)
        self.to_service.close()
        self.to_vehicle.close()


def _sitl(*extra: str) -> tuple[subprocess.Popen[str], int]:
    proc = subprocess.Popen([sys.executable, "-m", "autopilot", "sim", "--listen", "127.0.0.1:0", *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], 30.0)
    line = proc.stdout.readline() if ready else ""
    if "listening" not in line:
        stop_popen(proc, signal.SIGTERM)
        raise RuntimeError(f"SITL did not start: {line!r}")
    return proc, int(line.rsplit(":", 1)[-1])


def _service(config: Path, port: int, record: Path, seconds: float) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "autopilot", "run", "--config", str(config), "--vehicle-address",
         f"127.0.0.1:{port}", "--record", str(record), "--no-telemetry", "--no-mcap",
         "--duration", str(seconds)], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _config(tmp: Path, name: str, **control: object) -> Path:
    data = yaml.safe_load(config_file("service.yaml").read_text())
    data["control"].update(control)
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


Tuning = tuple[tuple[str, object], ...]
"""``control`` keys set for one measurement beyond the bundled config (empty: as shipped)."""


def tuning_label(tuning: Tuning) -> str:
    """How a row names its tuning: ``SCHED_FIFO 50``, ``cpu_wake_latency 0 s``."""
    return ", ".join(f"SCHED_FIFO {v}" if k == "realtime_priority" else f"{k} {v} s" for k, v in tuning)


def tunings(realtime_priority: int, cpu_wake_latency: float | None) -> list[Tuning]:
    """The tuned rows the command line asks for, each apart (their effects are told apart)."""
    out: list[Tuning] = []
    if realtime_priority:
        out.append((("realtime_priority", realtime_priority),))
    if cpu_wake_latency is not None:
        out.append((("cpu_wake_latency", cpu_wake_latency),))
    return out


@dataclass(frozen=True)
class RelayLatency:
    state_trigger: bool
    messages: int
    unanswered: int
    p50_ms: float
    p99_ms: float
    tuning: Tuning = ()

    @property
    def label(self) -> str:
        loop = "state-triggered" if self.state_trigger else "timer only (before)"
        return f"{loop}, {tuning_label(self.tuning)}" if self.tuning else loop


def measure_relay_latency(state_trigger: bool, messages: int = 1000, settle: float = 4.0,
                          tuning: Tuning = ()) -> RelayLatency:
    """The SITL at real time, the relay, the service at 100 Hz (default streams): the latency of
    at least ``messages`` ATTITUDEs after ``settle`` s (start-up); ``tuning``: ``control`` keys
    set beyond the bundled config (SCHED_FIFO, the CPU wake-up latency request)."""
    tmp = Path(tempfile.mkdtemp(prefix="uuv-bench-relay-"))
    sitl, port = _sitl()
    relay = Relay(("127.0.0.1", port))
    seconds = settle + messages / 50.0 + 2.0
    service = _service(_config(tmp, "relay", state_trigger=state_trigger, **dict(tuning)), relay.port,
                       tmp / "rec", seconds + 10.0)
    try:
        time.sleep(settle)
        relay.recording = True
        deadline = time.monotonic() + seconds + 10.0
        while len(relay.latencies) < messages and time.monotonic() < deadline:
            time.sleep(0.1)
        relay.recording = False
    finally:
        stop_popen(service, signal.SIGTERM)
        relay.close()
        stop_popen(sitl, signal.SIGTERM)
        if sitl.stdout:
            sitl.stdout.close()
    lat = np.asarray(relay.latencies) * 1e3
    shutil.rmtree(tmp, ignore_errors=True)
    return RelayLatency(state_trigger, int(lat.size), relay.unanswered, *_p50_p99(lat), tuning)


@dataclass(frozen=True)
class SitlRate:
    rate_hz: float
    cycles: int
    missed: int
    lateness_p50_ms: float
    lateness_p99_ms: float
    tuning: Tuning = ()

    @property
    def missed_share(self) -> float:
        return self.missed / max(1, self.cycles + self.missed)


def measure_sitl_rate(rate: float = 1000.0, seconds: float = 10.0, settle: float = 4.0,
                      tuning: Tuning = ()) -> SitlRate:
    """The service at ``rate`` Hz against the SITL at real time (not lock-stepped) for
    ``seconds`` s after ``settle``: missed cycles are the gaps in ``cycles.csv`` while engaged;
    ``tuning``: ``control`` keys set beyond the bundled config."""
    tmp = Path(tempfile.mkdtemp(prefix="uuv-bench-1khz-"))
    sitl, port = _sitl()
    service = _service(_config(tmp, f"rate{int(rate)}", rate=float(rate), **dict(tuning)), port,
                       tmp / "rec", settle + seconds)
    try:
        service.wait(settle + seconds + 30.0)
    finally:
        stop_popen(service, signal.SIGTERM)
        stop_popen(sitl, signal.SIGTERM)
        if sitl.stdout:
            sitl.stdout.close()
    run = sorted((tmp / "rec").iterdir())[-1]
    d = np.genfromtxt(run / "cycles.csv", delimiter=",", names=True)
    engaged = d[d["engaged"] > 0.5]
    t = engaged["t"]
    keep = t >= t[0] + 1.0 if t.size else t > 0
    t, late = t[keep], engaged["lateness_ms"][keep]
    missed = int(np.sum(np.maximum(0, np.round(np.diff(t) * rate) - 1))) if t.size > 1 else 0
    shutil.rmtree(tmp, ignore_errors=True)
    return SitlRate(rate, int(t.size), missed, *_p50_p99(late), tuning)


@dataclass(frozen=True)
class DemoRun:
    lockstep: bool
    wall_s: float
    paths: dict[str, tuple[int, float]]   # path -> (missed cycles, wall s)
    exit_code: int


def measure_demo(lockstep: bool, duration: float = 60.0) -> DemoRun:
    """``uuv-autopilot demo`` (both paths, ``duration`` s each), lock-stepped or ``--realtime``."""
    tmp = Path(tempfile.mkdtemp(prefix="uuv-bench-demo-"))
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "autopilot", "demo", "--out", str(tmp), "--duration",
                           str(duration), *([] if lockstep else ["--realtime"])],
                          cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    wall = time.perf_counter() - t0
    paths: dict[str, tuple[int, float]] = {}
    report = tmp / "demo.json"
    if report.exists():
        import json

        for name, rec in json.loads(report.read_text()).items():
            if isinstance(rec, dict) and "status" in rec:
                overruns = rec["status"].get("counters", {}).get("overruns", -1)
                paths[name] = (int(overruns), float(rec.get("wall_s", math.nan)))
    shutil.rmtree(tmp, ignore_errors=True)
    return DemoRun(lockstep, wall, paths, proc.returncode)


@dataclass(frozen=True)
class AnswerLatency:
    state_trigger: bool
    states: int
    own_deadline_share: float
    p50_ms: float
    p99_ms: float


def measure_answer_latency(state_trigger: bool, seconds: float = 12.0, settle: float = 4.0) -> AnswerLatency:
    """The service in this process against a fake vehicle (ATTITUDE every 10 ms, stamped on the
    deadline grid): for each state stamp, the time from its being handled to the setpoint of the
    first cycle that had it (the cycle that *answers* it) leaving, and the share of cycles that
    had the state stamped at their own deadline. The relay cannot tell a setpoint that answers a
    state from one computed just before it arrived; this can."""
    import asyncio

    from autopilot.service.app import CompanionService

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    config = load_service_config(overrides={
        "recording.directory": "", "telemetry.enabled": False, "control.state_trigger": state_trigger,
        "mavlink.url": f"udpout:127.0.0.1:{sock.getsockname()[1]}"})
    service = CompanionService(config)
    handled: dict[float, float] = {}
    newest = {"stamp": -math.inf}
    answers: list[tuple[float, float]] = []   # (newest stamp at the cycle's start, sent at)
    on_state, cycle = service.session.on_state, service._cycle

    def state(mtype: str, stamp: float, local: float) -> None:
        if mtype == "ATTITUDE":
            handled.setdefault(stamp, time.monotonic())
            newest["stamp"] = max(newest["stamp"], stamp)
        if on_state is not None:
            on_state(mtype, stamp, local)

    def recorded(t: float, local_now: float, lateness: float, dt: float | None = None) -> None:
        had = newest["stamp"]
        cycle(t, local_now, lateness, dt)
        answers.append((had, time.monotonic()))
        own.append(had >= t - 0.0005)

    own: list[bool] = []
    service.session.on_state = state
    service._cycle = recorded  # type: ignore[method-assign]
    thread = threading.Thread(target=lambda: asyncio.run(service.run(duration=settle + seconds + 20.0)),
                              daemon=True)
    thread.start()
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    peer = None
    t0 = time.monotonic()
    k = 0
    try:
        while time.monotonic() - t0 < settle + seconds:
            due = t0 + k * PERIOD
            while time.monotonic() < due:
                try:
                    _, peer = sock.recvfrom(65535)
                except BlockingIOError:
                    time.sleep(0.0002)
            if peer is not None:
                if k % 50 == 0:
                    sock.sendto(mavlink2.MAVLink_heartbeat_message(
                        mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                        mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
                        19, mavlink2.MAV_STATE_ACTIVE, 3).pack(mav), peer)
                ms = k * 10
                attitude = mavlink2.MAVLink_attitude_message(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                sock.sendto(attitude.pack(mav), peer)
                if k % 2 == 0:
                    sock.sendto(mavlink2.MAVLink_local_position_ned_message(
                        ms, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0).pack(mav), peer)
            k += 1
    finally:
        if service._loop is not None:
            service._loop.call_soon_threadsafe(service.stop)
        thread.join(10.0)
        sock.close()
    since = t0 + settle
    had = np.array([a[0] for a in answers])
    sent = np.array([a[1] for a in answers])
    lat = []
    for stamp, at in handled.items():
        if at < since:
            continue
        i = int(np.argmax(had >= stamp - 0.0005))
        if had[i] >= stamp - 0.0005 and sent[i] >= at:
            lat.append(sent[i] - at)
    arr = np.asarray(lat) * 1e3
    n_own = len(own) - len(own) // 3   # the last two thirds: after start-up
    share = float(np.mean(own[-n_own:])) if own else math.nan
    return AnswerLatency(state_trigger, int(arr.size), share,
                         *_p50_p99(arr))


def format_issue12(latency: Sequence[RelayLatency], rate: SitlRate | Sequence[SitlRate] | None,
                   demos: Sequence[DemoRun], answers: Sequence[AnswerLatency] = ()) -> str:
    lines: list[str] = []
    if answers:
        lines += ["| loop | states | cycles with the state of their own deadline | state handled -> "
                  "the setpoint answering it leaves, p50 ms | p99 ms |", "|---|---|---|---|---|"]
        for a in answers:
            lines.append(f"| {'state-triggered' if a.state_trigger else 'timer only (before)'} | "
                         f"{a.states} | {100 * a.own_deadline_share:.0f} % | {a.p50_ms:.2f} | "
                         f"{a.p99_ms:.2f} |")
        lines.append("")
    if latency:
        lines += ["| loop | ATTITUDEs | unanswered | state -> setpoint p50 ms | p99 ms |",
                  "|---|---|---|---|---|"]
        for r in latency:
            lines.append(f"| {r.label} | "
                         f"{r.messages} | {r.unanswered} | {r.p50_ms:.2f} | {r.p99_ms:.2f} |")
        by = {r.state_trigger: r for r in latency if not r.tuning}
        if True in by and False in by and by[True].p99_ms > 0:
            lines.append(f"\np99 timer / state-triggered: {by[False].p99_ms / by[True].p99_ms:.1f}x; "
                         f"p50: {by[False].p50_ms / max(by[True].p50_ms, 1e-9):.1f}x (target p99 < 1 ms)")
    rates = [] if rate is None else [rate] if isinstance(rate, SitlRate) else list(rate)
    for r1 in rates:
        how = f", {tuning_label(r1.tuning)}" if r1.tuning else ""
        lines.append(f"\nservice at {r1.rate_hz:.0f} Hz{how} against the SITL at real time: "
                     f"{r1.cycles} engaged cycles, {r1.missed} missed "
                     f"({100 * r1.missed_share:.2f} %, target < 1 %), lateness p50/p99 "
                     f"{r1.lateness_p50_ms:.2f}/{r1.lateness_p99_ms:.2f} ms")
    if demos:
        lines += ["", "| demo | wall s (whole command) | per path: missed cycles, wall s | exit |",
                  "|---|---|---|---|"]
        for d in demos:
            per = "; ".join(f"{p}: {m}, {w:.1f} s" for p, (m, w) in d.paths.items())
            lines.append(f"| {'lockstep' if d.lockstep else 'realtime x5'} | {d.wall_s:.1f} | {per} | "
                         f"{d.exit_code} |")
        by_mode = {d.lockstep: d for d in demos}
        if True in by_mode and False in by_mode:
            lines.append(f"\ndemo wall time realtime / lockstep: "
                         f"{by_mode[False].wall_s / by_mode[True].wall_s:.2f}x")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="process-level benchmark of the companion service")
    parser.add_argument("--seconds", type=float, default=8.0, help="run per rate, s (default %(default)s)")
    parser.add_argument("--rates", default="100,200,400,800", help="control rates to try, Hz")
    parser.add_argument("--only", default="answer,relay,1khz,demo",
                        help="comma list of: answer, relay, 1khz, demo (issue 12), sweep (the fake-vehicle "
                             "rate sweep and the demo load); default %(default)s")
    parser.add_argument("--messages", type=int, default=1000, help="ATTITUDEs per relay run")
    parser.add_argument("--demo-duration", type=float, default=60.0, help="demo s per path")
    parser.add_argument("--realtime-priority", type=int, default=0,
                        help="also measure relay and 1khz with the loop under SCHED_FIFO at this "
                             "priority (control.realtime_priority; needs root); 0: not (default)")
    parser.add_argument("--cpu-wake-latency", type=float, default=None, metavar="S",
                        help="also measure relay and 1khz with this CPU wake-up latency request "
                             "(control.cpu_wake_latency, s; needs root); default: 0 where "
                             "/dev/cpu_dma_latency is writable, else not; -1: not")
    args = parser.parse_args(argv)
    only = {w.strip() for w in args.only.split(",") if w.strip()}
    if "sweep" in only:
        rates = [float(r) for r in args.rates.split(",")]
        print(format_results(measure_service(rates, args.seconds)))
        demo = measure_demo_load(args.seconds)
        print(f"\ndemo load (SITL circle at real time, telemetry on, {demo.seconds:.0f} s): service CPU "
              f"{100 * demo.cpu_share:.0f} % of one core, RSS {demo.rss_mib:.0f} MiB; "
              f"SITL CPU {100 * demo.sitl_cpu_share:.0f} %")
    answers = ([measure_answer_latency(trigger) for trigger in (False, True)]
               if "answer" in only else [])
    wake = args.cpu_wake_latency
    if wake is None:
        wake = 0.0 if os.access(CPU_LATENCY_DEVICE, os.W_OK) else -1.0
    tuned = tunings(args.realtime_priority, wake if wake >= 0.0 else None)
    latency = ([measure_relay_latency(trigger, args.messages) for trigger in (False, True)]
               + [measure_relay_latency(True, args.messages, tuning=t) for t in tuned]
               if "relay" in only else [])
    khz = max(args.seconds, 10.0)
    rate = ([measure_sitl_rate(1000.0, khz)] + [measure_sitl_rate(1000.0, khz, tuning=t) for t in tuned]
            if "1khz" in only else None)
    demos = ([measure_demo(lockstep, args.demo_duration) for lockstep in (True, False)]
             if "demo" in only else [])
    if answers or latency or rate or demos:
        print(format_issue12(latency, rate, demos, answers))
    return 0


if __name__ == "__main__":
    sys.exit(main())
