"""Start the SITL vehicle and the service as separate processes on loopback (demo and tests).

Every process is started with ``python -m autopilot`` from the current interpreter, bound to
127.0.0.1, on free ports; ``stop()`` sends SIGINT, waits, and kills what does not exit;
``stop_all()`` does it for several processes at once (one wait for all, not one after the other).
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

_PORT_LINE = re.compile(r"listening on udp ([\d.]+):(\d+)")


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port on 127.0.0.1 that was free a moment ago (bind port 0, read it, close); ``kind`` is
    ``socket.SOCK_DGRAM`` (UDP) or ``socket.SOCK_STREAM`` (TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_port() -> int:
    """A free UDP port on 127.0.0.1 (:func:`free_port`)."""
    return free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    """A free TCP port on 127.0.0.1 (:func:`free_port`)."""
    return free_port(socket.SOCK_STREAM)


def stop_popen(popen: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
    """Send ``sig``, wait ``timeout`` s, then SIGKILL; returns the exit code."""
    if popen.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            popen.send_signal(sig)
        try:
            popen.wait(timeout)
        except subprocess.TimeoutExpired:
            popen.kill()
            popen.wait(5)
    return int(popen.returncode)


def stop_all_popen(popens: Sequence[subprocess.Popen], sig: int = signal.SIGINT,
                   timeout: float = 10.0) -> list[int]:
    """Send ``sig`` to every process at once, wait up to ``timeout`` s (in all) for them to exit,
    then SIGKILL the ones left; returns the exit codes, in order."""
    for popen in popens:
        if popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                popen.send_signal(sig)
    deadline = time.monotonic() + timeout
    for popen in popens:
        try:
            popen.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            popen.kill()
            popen.wait(5)
    return [int(p.returncode) for p in popens]


@dataclass
class Process:
    name: str
    popen: subprocess.Popen[str]
    log_path: Path | None = None
    started: float = field(default_factory=time.monotonic)
    """When it was started (``time.monotonic()``, s)."""

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGKILL after ``timeout`` s; returns the exit code."""
        return stop_popen(self.popen, signal.SIGINT, timeout)


def stop_all(procs: Sequence[Process], timeout: float = 10.0) -> list[int]:
    """SIGINT to all of ``procs`` at once, SIGKILL to those still running after ``timeout`` s;
    returns the exit codes, in order (:func:`stop_all_popen`)."""
    return stop_all_popen([p.popen for p in procs], signal.SIGINT, timeout)


def _spawn(name: str, args: Sequence[str], log_path: Path | None,
           stdout_pipe: bool = False) -> Process:
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    err = open(log_path, "w") if log_path is not None else subprocess.DEVNULL  # noqa: SIM115
    popen = subprocess.Popen(
        [sys.executable, "-m", "autopilot", *args], stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE if stdout_pipe else err, stderr=err, text=True, env=env)
    return Process(name, popen, log_path)


def spawn_sitl(extra: Sequence[str] = (), *, listen: str = "127.0.0.1:0",
               log_path: Path | None = None, lockstep: bool = False) -> Process:
    """Start ``uuv-autopilot sim --listen ...`` without waiting for it (:func:`sitl_port` waits
    for its port): the caller can do something else while it imports."""
    args = ["sim", "--listen", listen, *(["--lockstep"] if lockstep else []), *extra]
    return _spawn("sitl", args, log_path, stdout_pipe=True)


def sitl_port(proc: Process, timeout: float = 20.0) -> int:
    """The UDP port a :func:`spawn_sitl` process reports it is listening on (stops it and raises
    RuntimeError if it does not within ``timeout`` s)."""
    assert proc.popen.stdout is not None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.popen.stdout.readline()
        if not line:
            if proc.popen.poll() is not None:
                break
            continue
        match = _PORT_LINE.search(line)
        if match:
            return int(match.group(2))
    proc.stop()
    raise RuntimeError(f"the SITL vehicle did not report its port (exit {proc.popen.returncode})")


def start_sitl(extra: Sequence[str] = (), *, listen: str = "127.0.0.1:0",
               log_path: Path | None = None, timeout: float = 20.0,
               lockstep: bool = False) -> tuple[Process, int]:
    """Start ``uuv-autopilot sim --listen ...`` (``--lockstep`` with ``lockstep``: fly it with
    ``start_service(..., lockstep=True)``); returns the process and its bound UDP port."""
    proc = spawn_sitl(extra, listen=listen, log_path=log_path, lockstep=lockstep)
    return proc, sitl_port(proc, timeout)


def start_service(extra: Sequence[str], *, log_path: Path | None = None,
                  lockstep: bool = False) -> Process:
    """Start ``uuv-autopilot run ...`` with the given flags (``--lockstep`` with ``lockstep``,
    against a lock-stepped SITL)."""
    return _spawn("service", ["run", *(["--lockstep"] if lockstep else []), *extra], log_path)
