"""The service's side of operator commands and of link security: what it tells the vehicle, and when.

- :class:`CommandAnnouncer`: operator commands are answered on Zenoh one event each, but never
  forwarded one-for-one to the autopilot as STATUSTEXT: at most one STATUSTEXT per
  ``interval`` (1 s), the commands in between summarised in it ("UUV-AP 12 cmds: 11 ok, 1
  refused; last pause").
- :class:`SecurityNotices`: while the MAVLink link flies unsigned, the service says so loudly:
  a warning in the log at start, one STATUSTEXT once the vehicle is heard, and
  ``counters["unsigned_link"] = 1`` in the status. The same for an operator channel that is off
  (``counters["command_channel_off"] = 1``, see ``autopilot.telemetry.access``).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.service.config import ServiceConfig

log = logging.getLogger("autopilot.service")

StatusText = Callable[[str, int], None]

STATUSTEXT_MAX = 50   # STATUSTEXT.text is char[50]
UNSIGNED_TEXT = "UUV-AP link UNSIGNED: run setup-signing"


class CommandAnnouncer:
    """At most one STATUSTEXT per ``interval`` s about operator commands, the rest summarised."""

    def __init__(self, statustext: StatusText, interval: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.statustext = statustext
        self.interval = interval
        self.clock = clock
        self.sent = 0                 # STATUSTEXT sent about commands
        self.summarised = 0           # commands folded into a summary
        self._last = -float("inf")
        self._pending: list[tuple[str, str, bool]] = []
        self._timer: asyncio.TimerHandle | None = None

    def announce(self, command: str, detail: str, accepted: bool) -> None:
        """One command answered (on the event loop's thread): send now or fold into the next."""
        self._pending.append((command, detail, accepted))
        now = self.clock()
        wait = self._last + self.interval - now
        if wait <= 0.0:
            self.flush()
            return
        if self._timer is None:
            try:
                loop = asyncio.get_running_loop()
            except RuntimeError:  # not on a loop (a direct call): the next command flushes
                return
            self._timer = loop.call_later(wait, self.flush)

    def flush(self) -> None:
        """Send what is pending as one STATUSTEXT."""
        self._timer = None
        if not self._pending:
            return
        pending, self._pending = self._pending, []
        if len(pending) == 1:
            command, detail, _ = pending[0]
            text = f"UUV-AP {command}: {detail}"
        else:
            ok = sum(1 for _, _, a in pending if a)
            command, detail, _ = pending[-1]
            text = f"UUV-AP {len(pending)} cmds: {ok} ok, {len(pending) - ok} refused; last {command}"
            self.summarised += len(pending)
        self._last = self.clock()
        self.sent += 1
        self.statustext(text[:STATUSTEXT_MAX], mavlink2.MAV_SEVERITY_NOTICE)

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None


class SecurityNotices:
    """Loud about an unsigned MAVLink link and an operator channel that is off."""

    def __init__(self, config: ServiceConfig, statustext: StatusText) -> None:
        self.config = config
        self.statustext = statustext
        self.unsigned = config.link.signing_key is None
        self._told_vehicle = False

    def at_start(self, commands_served: bool | None) -> None:
        """Log at start. ``commands_served``: whether the Zenoh command key is served (None: no
        telemetry at all)."""
        if self.unsigned:
            log.warning("MAVLink signing is OFF: anyone who reaches %s can command the vehicle and "
                        "pose as it. Make a key (uuv-autopilot keygen), install it "
                        "(uuv-autopilot setup-signing) and set mavlink.signing.key_hex in %s",
                        self.config.link.url, self.config.source)
        else:
            log.info("MAVLink signing on (link id %d)", self.config.link.link_id)
        if commands_served is False:
            log.warning("operator commands are OFF on Zenoh: %s",
                        self.config.telemetry.command_access.reason)

    def tick(self, vehicle_seen: bool) -> None:
        """Once the vehicle is heard, tell it (and the GCS behind it) once that the link is unsigned."""
        if self.unsigned and vehicle_seen and not self._told_vehicle:
            self._told_vehicle = True
            self.statustext(UNSIGNED_TEXT[:STATUSTEXT_MAX], mavlink2.MAV_SEVERITY_WARNING)

    def counters(self) -> dict[str, int]:
        return {"unsigned_link": int(self.unsigned)}


__all__ = ["UNSIGNED_TEXT", "CommandAnnouncer", "SecurityNotices"]
