"""``flight.mcap``: the channels of :mod:`autopilot.telemetry.channels` in an MCAP file.

Written with the ``mcap`` library (pure Python; zstd chunks). Every channel has a JSON Schema
(``jsonschema`` schema encoding) and JSON messages; log time and publish time are both the
vehicle's clock in ns (``ChannelMessage.time_ns``), so a player, the plots and the 3-D panel
share one timeline. The file's ``uuv`` metadata record says so, and names the frames.

:class:`McapFile` itself is synchronous and not thread-safe: the service drives it from one writer
thread (:mod:`autopilot.service.channel_tap`); the offline study writes from its own thread
(:func:`write_run_log`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from autopilot.telemetry.channels import (
    CHANNELS,
    JSON_SCHEMA_ENCODING,
    MESSAGE_ENCODING,
    ChannelMessage,
    CycleRecord,
    PathTrails,
    cycle_messages,
)
from autopilot.telemetry.schema import StateSample
from autopilot.vehicle.model import wrap_angle

PROFILE = ""
LIBRARY = "uuv-autopilot"
CLOCK_METADATA = {
    "log_time": "vehicle clock, ns since the vehicle booted (the control cycle's t)",
    "publish_time": "same as log_time",
    "frames": "world (z up, ENU) -> ned (x north, y east, z down) -> base_link (body FRD)",
}


class McapFile:
    """An MCAP file with every channel of ``CHANNELS`` registered up front."""

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = 1 << 20,
                 metadata: Mapping[str, str] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._ids: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        for ch in CHANNELS:
            schema_id = self._writer.register_schema(name=ch.schema, encoding=JSON_SCHEMA_ENCODING,
                                                     data=ch.schema_bytes())
            self._ids[ch.topic] = self._writer.register_channel(
                topic=ch.topic, message_encoding=MESSAGE_ENCODING, schema_id=schema_id,
                metadata={"description": ch.doc})
            self._seq[ch.topic] = 0
        self._writer.add_metadata("uuv", {**CLOCK_METADATA, **(metadata or {})})
        self.messages = 0
        self.closed = False

    def write(self, msg: ChannelMessage) -> None:
        """Append one message (log and publish time ``msg.time_ns``)."""
        self._seq[msg.topic] += 1
        self._writer.add_message(self._ids[msg.topic], log_time=msg.time_ns, data=msg.data,
                                 publish_time=msg.time_ns, sequence=self._seq[msg.topic])
        self.messages += 1

    def write_all(self, msgs: Iterable[ChannelMessage]) -> None:
        for m in msgs:
            self.write(m)

    def flush(self) -> None:
        """Close the chunk in progress and flush the file (a crash then loses only what follows)."""
        if not self.closed:
            self._writer.flush()

    def close(self) -> None:
        """Write the summary and footer and close the file (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()

    def __enter__(self) -> McapFile:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def write_run_log(path: str | os.PathLike[str], log: Any, *, name: str = "",
                  t0: float = 0.0) -> Path:
    """One offline run (``sim.runner.RunLog`` of a single vehicle) as an MCAP file.

    The run's ``t`` (s from engage) plus ``t0`` is the clock. The channels carry what the
    controller was given (``log.estimate``), as the service's do; the plant's truth
    (``log.state``) is not written. There is no output stage offline: thrusts and setpoint values
    are empty and the achieved wrench is tau."""
    t = np.asarray(log.t, dtype=float)
    est = np.asarray(log.estimate, dtype=float)
    ref = np.asarray(log.reference, dtype=float)
    vc = np.asarray(log.velocity_command, dtype=float)
    tau = np.asarray(log.tau, dtype=float)
    if est.ndim != 2:
        raise ValueError("write_run_log takes a single vehicle's log (RunLog.vehicle(i))")
    ref_dot = np.gradient(ref, t, axis=0) if len(t) > 1 else np.zeros_like(ref)
    internals = {k: np.asarray(v, dtype=float) for k, v in log.internals.items()
                 if np.asarray(v).ndim == 2 and np.asarray(v).shape[1] == 3}
    trails = PathTrails()
    with McapFile(path, metadata={"source": "offline study (sim.runner RunLog)", "run": name}) as f:
        for k in range(len(t)):
            eta, nu = est[k, :3], est[k, 3:6]
            error = np.array([ref[k, 0] - eta[0], ref[k, 1] - eta[1],
                              float(wrap_angle(ref[k, 2] - eta[2]))])
            state = StateSample(t=t0 + float(t[k]), seq=k + 1, eta=eta, nu=nu, eta_ref=ref[k],
                                eta_ref_dot=ref_dot[k], error=error, v_c=vc[k], tau=tau[k],
                                internals={n: v[k] for n, v in internals.items()})
            f.write_all(trails.update(state.t, eta, ref[k]))
            f.write_all(cycle_messages(CycleRecord(state, tau[k], message="", mode="engaged",
                                                   engaged=True)))
    return Path(path)
