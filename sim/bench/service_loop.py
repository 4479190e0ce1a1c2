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
sent). The loop is deadline driven, not event driven: a setpoint leaves at the next cycle
deadline, so the latency is the phase between the vehicle's stamps and the cycle deadlines plus
the cycle's compute, bounded by one period plus the lateness.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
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
                      float(np.percentile(lateness, 50)) if lateness.size else math.nan,
                      float(np.percentile(lateness, 99)) if lateness.size else math.nan,
                      float(np.percentile(lat, 50)) if lat.size else math.nan,
                      float(np.percentile(lat, 99)) if lat.size else math.nan,
                      float(np.percentile(internal, 50)) if internal.size else math.nan,
                      float(np.percentile(internal, 99)) if internal.size else math.nan,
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="process-level benchmark of the companion service")
    parser.add_argument("--seconds", type=float, default=8.0, help="run per rate, s (default %(default)s)")
    parser.add_argument("--rates", default="100,200,400,800", help="control rates to try, Hz")
    args = parser.parse_args(argv)
    rates = [float(r) for r in args.rates.split(",")]
    print(format_results(measure_service(rates, args.seconds)))
    demo = measure_demo_load(args.seconds)
    print(f"\ndemo load (SITL circle at real time, telemetry on, {demo.seconds:.0f} s): service CPU "
          f"{100 * demo.cpu_share:.0f} % of one core, RSS {demo.rss_mib:.0f} MiB; "
          f"SITL CPU {100 * demo.sitl_cpu_share:.0f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
