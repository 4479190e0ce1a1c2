"""Stream ownership: the service measures the rate of every stream it asked for and asks again
when someone else took it over.

On ArduSub the rates are per link, and the last request wins, per message: a ground station's
or router's REQUEST_DATA_STREAM (MAVProxy resends one every few seconds) gives every message of
a group the group's rate, replacing what the service set with SET_MESSAGE_INTERVAL on the same
link (``GCS_MAVLINK::handle_request_data_stream`` -> ``initialise_message_intervals_for_stream``
-> ``set_ap_message_interval``, ``libraries/GCS_MAVLink/GCS_Common.cpp``; docs/ardusub.md,
"Stream ownership"). The service cannot stop that; it can notice and ask again.

:class:`StreamMonitor` is pure: it is told each arrival and each request with the local
monotonic time (s) and answers with rates (Hz of the *vehicle's* clock: a local rate divided by
``clock_rate``, vehicle s per local s, so a SITL at ``--speed`` is judged by its own seconds),
the streams to ask for again, and whether every stream the estimator needs arrives at its
minimum rate (``rates_ok``, the core's MEASUREMENT_RATE_LOW failsafe).

Rules:

- a rate is the number of arrivals in the last ``window`` s (local) over that window;
- a stream is judged only once it has arrived at least once and ``window`` s have passed since
  (start-up is a wait, not a shortfall; a stream the vehicle never sends is never judged), and
  ``grace`` s after each request of it (the window must hold the answer to the request);
- below ``ok_fraction`` of the asked rate, it is short: asked again at once, then every
  ``grace`` s while it stays short. An episode starts at the first shortfall and ends when the
  rate is back at ``ok_fraction`` or more: one STATUSTEXT per episode, a log line at most every
  ``log_every`` s;
- ``rates_ok`` is false while a stream with a minimum rate (``mavlink.min_rates``) arrives below
  it, judged once it has first arrived and ``window`` s have passed since.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

RATE_WINDOW_S = 1.0
"""Sliding window (local s) of the rate measurement."""

OK_FRACTION = 0.9
"""A stream below this fraction of the asked rate is short (asked again)."""

REQUEST_GRACE_S = 1.25
"""After a request, the rate is not judged for this long (local s): one window plus a margin for
the request's round trip."""

LOG_EVERY_S = 5.0
"""At most one log line per stream per this many local s while it stays short."""

CHECK_PERIOD_S = 0.1
"""The supervisor checks the streams this often (local s): a drop is asked again within about
window x (1 - ok_fraction) + this period, far inside the 2 s target."""

DEFAULT_MIN_RATES: dict[str, float] = {"ATTITUDE": 10.0, "LOCAL_POSITION_NED": 5.0}
"""Minimum rates (Hz, vehicle clock) the estimator needs, for the streams that are asked for."""


@dataclass(frozen=True)
class Shortfall:
    """A stream below ``OK_FRACTION`` of what was asked: ``asked_hz`` and ``measured_hz`` (Hz,
    vehicle clock); ``new_episode`` on its first check below; ``log`` when a log line is due."""

    name: str
    asked_hz: float
    measured_hz: float
    new_episode: bool
    log: bool


@dataclass(frozen=True)
class StreamCheck:
    """One check: the streams to ask for again, and those whose shortfall episode ended."""

    short: tuple[Shortfall, ...] = ()
    recovered: tuple[str, ...] = ()


@dataclass
class _Stream:
    asked: float
    minimum: float
    arrivals: deque[float] = field(default_factory=deque)
    first: float | None = None
    requested: float = -math.inf
    short: bool = False
    last_log: float = -math.inf
    total: int = 0
    episodes: int = 0


class StreamMonitor:
    """The rates of the streams ``asked`` (message name -> Hz) and their minimums ``min_rates``
    (name -> Hz; names not asked for are ignored). All times are local monotonic s."""

    def __init__(self, asked: Mapping[str, float], min_rates: Mapping[str, float] | None = None, *,
                 window: float = RATE_WINDOW_S, ok_fraction: float = OK_FRACTION,
                 grace: float = REQUEST_GRACE_S, log_every: float = LOG_EVERY_S) -> None:
        if not (window > 0 and 0 < ok_fraction <= 1 and grace >= 0 and log_every >= 0):
            raise ValueError("window > 0 s, 0 < ok_fraction <= 1, grace >= 0 s and log_every >= 0 s "
                             "are required")
        mins = dict(min_rates or {})
        self._streams = {name: _Stream(float(hz), float(mins.get(name, 0.0)))
                         for name, hz in asked.items() if hz > 0}
        self.window = window
        self.ok_fraction = ok_fraction
        self.grace = grace
        self.log_every = log_every

    @property
    def names(self) -> tuple[str, ...]:
        """The streams watched (asked for at a rate > 0)."""
        return tuple(self._streams)

    def total(self, name: str) -> int:
        """Arrivals of ``name`` since start (0 for a stream not watched)."""
        s = self._streams.get(name)
        return 0 if s is None else s.total

    @property
    def episodes(self) -> int:
        """Shortfall episodes since start, over all streams."""
        return sum(s.episodes for s in self._streams.values())

    def arrived(self, name: str, now: float) -> None:
        """One message ``name`` arrived at local time ``now`` (s); other names are ignored."""
        s = self._streams.get(name)
        if s is None:
            return
        s.total += 1
        if s.first is None:
            s.first = now
        s.arrivals.append(now)
        self._prune(s, now)

    def requested(self, now: float, names: Iterable[str] | None = None) -> None:
        """The streams ``names`` (all when None) were asked for at local time ``now`` (s)."""
        for name in self._streams if names is None else names:
            s = self._streams.get(name)
            if s is not None:
                s.requested = now

    def reset(self) -> None:
        """Forget every arrival (the vehicle restarted): each stream is a start-up wait again."""
        for s in self._streams.values():
            s.arrivals.clear()
            s.first = None
            s.short = False

    def _prune(self, s: _Stream, now: float) -> None:
        horizon = now - self.window
        while s.arrivals and s.arrivals[0] <= horizon:
            s.arrivals.popleft()

    def rate(self, name: str, now: float, clock_rate: float = 1.0) -> float:
        """The rate of ``name`` (Hz of the vehicle's clock) over the last window before ``now``;
        ``clock_rate`` is vehicle s per local s (1 for a real vehicle). 0 for a stream not watched."""
        s = self._streams.get(name)
        if s is None:
            return 0.0
        self._prune(s, now)
        return len(s.arrivals) / (self.window * (clock_rate if clock_rate > 0 else 1.0))

    def rates(self, now: float, clock_rate: float = 1.0) -> dict[str, float]:
        """Every watched stream's rate (Hz, vehicle clock), by name."""
        return {name: self.rate(name, now, clock_rate) for name in self._streams}

    def _settled(self, s: _Stream, now: float) -> bool:
        return s.first is not None and now - s.first >= self.window

    def check(self, now: float, clock_rate: float = 1.0) -> StreamCheck:
        """Judge every stream at local time ``now`` (s): which to ask for again (the caller
        sends the requests, then calls :meth:`requested`), which recovered."""
        short: list[Shortfall] = []
        recovered: list[str] = []
        for name, s in self._streams.items():
            if not self._settled(s, now) or now - s.requested < self.grace:
                continue
            measured = self.rate(name, now, clock_rate)
            if measured < self.ok_fraction * s.asked:
                new = not s.short
                if new:
                    s.short = True
                    s.episodes += 1
                log = new or now - s.last_log >= self.log_every
                if log:
                    s.last_log = now
                short.append(Shortfall(name, s.asked, measured, new, log))
            elif s.short:
                s.short = False
                recovered.append(name)
        return StreamCheck(tuple(short), tuple(recovered))

    def rates_ok(self, now: float, clock_rate: float = 1.0) -> bool:
        """False while a stream with a minimum rate arrives below it at local time ``now`` (s);
        true before it first arrived and for ``window`` s after (start-up is a wait)."""
        return not self.low(now, clock_rate)

    def low(self, now: float, clock_rate: float = 1.0) -> tuple[str, ...]:
        """The streams below their minimum rate at local time ``now`` (s) (see :meth:`rates_ok`)."""
        return tuple(name for name, s in self._streams.items()
                     if s.minimum > 0 and self._settled(s, now)
                     and self.rate(name, now, clock_rate) < s.minimum)


__all__ = ["CHECK_PERIOD_S", "DEFAULT_MIN_RATES", "LOG_EVERY_S", "OK_FRACTION", "RATE_WINDOW_S",
           "REQUEST_GRACE_S", "Shortfall", "StreamCheck", "StreamMonitor"]
