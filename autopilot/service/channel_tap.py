"""The tap that feeds ``flight.mcap`` and the Foxglove live view without slowing the loop.

The control loop (and the MAVLink endpoint, on the same event loop) only append to a bounded
deque: a cycle's :class:`~autopilot.telemetry.channels.CycleRecord`, a status, an event, a raw
packet with its local time. When the deque holds ``queue_size`` items, new ones are dropped and
counted (``dropped``). A writer thread drains it every ``POLL_S``: it encodes the channel
messages (:mod:`autopilot.telemetry.channels`), appends them to the MCAP file
(:mod:`autopilot.telemetry.mcap_log`, flushed every ``flush_interval_s``), and hands them to the
Foxglove server (:mod:`autopilot.telemetry.foxglove`). ``close`` drains what is left, writes
the MCAP summary and stops the server.

Raw MAVLink is stamped on the vehicle's clock by the map the cycles give: each cycle pairs its
vehicle time ``t`` with the local monotonic time it was queued, and the clock rate (1 against a
real vehicle, the SITL's speed-up otherwise) is fitted over about a second of cycles. Packets
queued before the first cycle wait (at most ``MAX_EARLY`` of them) for that first pair.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from pathlib import Path
from typing import Any

from autopilot.telemetry.channels import (
    ChannelMessage,
    CycleRecord,
    MavlinkPackets,
    PathTrails,
    cycle_messages,
    event_message,
    status_message,
    time_ns,
)
from autopilot.telemetry.foxglove import FoxgloveServer
from autopilot.telemetry.mcap_log import McapFile
from autopilot.telemetry.schema import EventSample, StatusSample

log = logging.getLogger("autopilot.service")

POLL_S = 0.01
MAX_EARLY = 10_000
_RATE_WINDOW_NS = 1_000_000_000


class _VehicleClockMap:
    """Local monotonic ns -> vehicle ns, from (vehicle t, local time) pairs of the cycles."""

    def __init__(self) -> None:
        self.anchor: tuple[int, int] | None = None  # (vehicle ns, local ns) of the last cycle
        self._base: tuple[int, int] | None = None  # an older pair, for the rate
        self.rate = 1.0

    def cycle(self, vehicle_ns: int, local_ns: int) -> None:
        if self._base is None:
            self._base = (vehicle_ns, local_ns)
        elif local_ns - self._base[1] >= _RATE_WINDOW_NS:
            dv, dl = vehicle_ns - self._base[0], local_ns - self._base[1]
            if dl > 0 and dv > 0:
                self.rate = min(max(dv / dl, 0.05), 50.0)
            self._base = (vehicle_ns, local_ns)
        self.anchor = (vehicle_ns, local_ns)

    def vehicle_ns(self, local_ns: int) -> int | None:
        if self.anchor is None:
            return None
        v, loc = self.anchor
        return max(0, v + round((local_ns - loc) * self.rate))


class ChannelTap:
    """Feeds the MCAP file at ``mcap_path`` and/or a Foxglove server on ``foxglove`` (host, port)."""

    def __init__(self, mcap_path: Path | None = None, foxglove: tuple[str, int] | None = None, *,
                 queue_size: int = 50_000, flush_interval_s: float = 0.5) -> None:
        self.mcap_path = mcap_path
        self.foxglove_address = foxglove
        self.mcap: McapFile | None = None
        self.server: FoxgloveServer | None = None
        self._queue: collections.deque[tuple[Any, ...]] = collections.deque()
        self._queue_size = queue_size
        self._flush_interval = flush_interval_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._clock = _VehicleClockMap()
        self._trails = PathTrails()
        self._packets = MavlinkPackets()
        self._early: list[tuple[Any, ...]] = []
        self._last_ns: int | None = None
        self.dropped = 0
        self.cycles = 0
        self.errors = 0

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        """Open the MCAP file and the server (a failure is logged; the service flies on)."""
        if self.mcap_path is not None:
            try:
                self.mcap = McapFile(self.mcap_path)
            except OSError as exc:
                log.error("cannot write %s: %s", self.mcap_path, exc)
        if self.foxglove_address is not None:
            server = FoxgloveServer(*self.foxglove_address)
            try:
                host, port = server.start()
                self.server = server
                log.info("Foxglove live view: open ws://%s:%d in Foxglove", host, port)
            except OSError as exc:
                server.close()
                log.error("cannot serve Foxglove on %s:%d: %s", *self.foxglove_address, exc)
        self._thread = threading.Thread(target=self._run, name="channel-tap", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Drain what is queued, finish the MCAP file, stop the server (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
        if self._early:  # no cycle ever ran: the packets keep their local monotonic time
            self._write_packets([(*item[:1], None, *item[2:]) for item in self._early])
            self._early.clear()
        if self.mcap is not None:
            try:
                self.mcap.close()
            except (OSError, ValueError) as exc:
                log.error("closing %s: %s", self.mcap.path, exc)
        if self.server is not None:
            self.server.close()
        if self.dropped:
            log.warning("channel tap dropped %d items (queue full)", self.dropped)

    # -- the loop's side: append only ------------------------------------------------------------
    def _put(self, item: tuple[Any, ...]) -> None:
        if self._stop.is_set():
            return
        if len(self._queue) >= self._queue_size:
            self.dropped += 1
            return
        self._queue.append(item)

    def cycle(self, rec: CycleRecord) -> None:
        """One control cycle (vehicle time ``rec.state.t``)."""
        self._put(("c", time.monotonic_ns(), rec))

    def status(self, sample: StatusSample) -> None:
        self._put(("s", 0, sample))

    def event(self, sample: EventSample) -> None:
        self._put(("e", 0, sample))

    def write(self, raw: bytes, inbound: bool) -> None:
        """One raw MAVLink packet that crossed the link now (``inbound``: from the vehicle)."""
        self._put(("p", time.monotonic_ns(), time.time(), bytes(raw), inbound))

    # -- the writer thread -----------------------------------------------------------------------
    def _run(self) -> None:
        next_flush = time.monotonic() + self._flush_interval
        while True:
            stopping = self._stop.wait(POLL_S)
            try:
                self._drain()
                if self.mcap is not None and (stopping or time.monotonic() >= next_flush):
                    next_flush = time.monotonic() + self._flush_interval
                    self.mcap.flush()
            except Exception as exc:  # never let the recorder take anything down
                self.errors += 1
                if self.errors == 1:
                    log.exception("channel tap: %s", exc)
            if stopping:
                return

    def _drain(self) -> None:
        out: list[ChannelMessage] = []
        queue = self._queue
        while queue:
            item = queue.popleft()
            kind = item[0]
            if kind == "c":
                rec: CycleRecord = item[2]
                ns = time_ns(rec.state.t)
                self._clock.cycle(ns, item[1])
                self.cycles += 1
                self._last_ns = ns
                out += self._trails.update(rec.state.t, rec.state.eta, rec.state.eta_ref)
                out += cycle_messages(rec)
                if self._early:
                    out += self._write_packets(self._early)
                    self._early.clear()
            elif kind == "p":
                if self._clock.anchor is None:
                    if len(self._early) < MAX_EARLY:
                        self._early.append(item)
                    else:
                        self.dropped += 1
                    continue
                out += self._write_packets([item])
            elif kind == "s":
                out.append(status_message(item[2]))
            elif kind == "e":
                out.append(event_message(item[2]))
        if not out:
            return
        if self.mcap is not None:
            try:
                self.mcap.write_all(m for m in out if not m.topic.startswith("/mavlink/"))
            except (OSError, ValueError) as exc:
                self._mcap_failed(exc)
        if self.server is not None:
            self.server.publish(out, self._last_ns)

    def _write_packets(self, items: list[tuple[Any, ...]]) -> list[ChannelMessage]:
        msgs = []
        for _kind, local_ns, wall, raw, inbound in items:
            ns = self._clock.vehicle_ns(local_ns) if local_ns is not None else None
            msgs.append(self._packets.message(raw, inbound, ns if ns is not None else 0, wall))
        if self.mcap is not None:
            try:
                self.mcap.write_all(msgs)
            except (OSError, ValueError) as exc:
                self._mcap_failed(exc)
        return msgs

    def _mcap_failed(self, exc: BaseException) -> None:
        assert self.mcap is not None
        log.error("%s: write failed, MCAP recording stops: %s", self.mcap.path, exc)
        self.errors += 1
        mcap, self.mcap = self.mcap, None
        try:
            mcap.close()
        except Exception:  # the file is already broken
            log.debug("closing a failed MCAP", exc_info=True)
