"""A CPU wake-up latency request (Linux PM QoS) held while the service runs.

``control.cpu_wake_latency`` (s; null, the default: no request). While a process holds
``/dev/cpu_dma_latency`` open with a value written to it, the kernel keeps every CPU out of the idle
states that take longer than that value to leave (the kernel's "CPU latency QoS", its documented
user-space interface: ``Documentation/power/pm_qos_interface.rst``); closing the file withdraws the
request. 0 keeps them in the polling idle state. Real-time Linux tooling does the same
(``cyclictest`` writes 0 there by default; tuned's ``latency-performance`` profile asks for 1 us).

Why a companion wants it: a core that went idle between two cycles comes back slow. Measured on a
2-core VM like our CI machines (docs/performance.md, "Idle cores"), one state datagram and its
cycle cost about three times as long after a 5 ms sleep as back to back, and a state -> setpoint
latency's p99 fell from about 1.2 to 0.8 ms with the request. The cost is power: the cores never
sleep deeply while the service runs (a board whose kernel has no idle state deeper than a
wait-for-interrupt gains, and pays, nothing). Needs root (the device is root's only); refused, it
is a warning and nothing else.
"""

from __future__ import annotations

import logging
import os
import struct
from pathlib import Path

log = logging.getLogger(__name__)

DEVICE = Path("/dev/cpu_dma_latency")
"""The kernel's CPU latency QoS device: a 32-bit native integer (us) written to it is a request."""

MAX_US = 2**31 - 1
_VALUE = struct.Struct("=i")


class CpuLatencyRequest:
    """A held request for CPU wake-ups within ``latency`` s; :meth:`close` withdraws it.
    Open with :meth:`hold`."""

    def __init__(self, fd: int, latency_us: int, device: Path) -> None:
        self._fd: int | None = fd
        self.latency_us = latency_us
        self.device = device

    @staticmethod
    def microseconds(latency: float) -> int:
        """The request's value (whole us, what the kernel takes) for ``latency`` s (>= 0)."""
        if not latency >= 0.0:   # also refuses NaN
            raise ValueError(f"a CPU wake-up latency must be >= 0 s, got {latency}")
        return min(MAX_US, round(latency * 1e6))

    @classmethod
    def hold(cls, latency: float, device: Path = DEVICE) -> CpuLatencyRequest | None:
        """Ask for CPU wake-ups within ``latency`` s and keep the request; None (a warning
        logged, naming the cause) when the device is missing or refused."""
        value = cls.microseconds(latency)
        try:
            fd = os.open(device, os.O_WRONLY)
        except OSError as exc:
            log.warning("control.cpu_wake_latency %.6f s: cannot open %s (%s%s); the CPUs idle as "
                        "the OS chooses", latency, device, exc.strerror or exc,
                        ": needs root" if isinstance(exc, PermissionError) else "")
            return None
        try:
            os.write(fd, _VALUE.pack(value))
        except OSError as exc:
            os.close(fd)
            log.warning("control.cpu_wake_latency %.6f s: %s refused the request (%s); the CPUs "
                        "idle as the OS chooses", latency, device, exc.strerror or exc)
            return None
        log.info("CPU wake-up latency held at %d us while the service runs (%s)", value, device)
        return cls(fd, value, device)

    @property
    def held(self) -> bool:
        """The request is in force (not closed)."""
        return self._fd is not None

    def close(self) -> None:
        """Withdraw the request (idempotent)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)


def current_target_us(device: Path = DEVICE) -> int | None:
    """The kernel's effective CPU latency target (us: the strictest request held), or None when
    the device cannot be read."""
    try:
        with open(device, "rb") as f:
            raw = f.read(_VALUE.size)
    except OSError:
        return None
    return _VALUE.unpack(raw)[0] if len(raw) == _VALUE.size else None


__all__ = ["DEVICE", "CpuLatencyRequest", "current_target_us"]
